//! JSON Schemas (`jsonschema` encoding) of the recorded payloads.
//!
//! Field names and array lengths mirror the structs in `ipc::messages`; a test checks that the
//! JSON of every payload has exactly the properties of its schema. Float arrays allow `null`
//! because JSON cannot carry NaN/∞ (serde_json writes them as `null`).
use serde_json::{json, Map, Value};

/// One field of a payload.
#[derive(Debug, Clone, Copy)]
pub enum Field {
    /// An unsigned 64-bit integer: (name, description).
    U64(&'static str, &'static str),
    /// An unsigned 32-bit integer: (name, description).
    U32(&'static str, &'static str),
    /// A fixed-length array of f64: (name, length, description).
    F64s(&'static str, usize, &'static str),
}

impl Field {
    /// The JSON field name.
    pub fn name(&self) -> &'static str {
        match *self {
            Field::U64(n, _) | Field::U32(n, _) | Field::F64s(n, _, _) => n,
        }
    }

    fn schema(&self) -> Value {
        match *self {
            Field::U64(_, d) => json!({"type": "integer", "minimum": 0, "description": d}),
            Field::U32(_, d) => {
                json!({"type": "integer", "minimum": 0, "maximum": u32::MAX, "description": d})
            }
            Field::F64s(_, n, d) => json!({
                "type": "array",
                "items": {"type": ["number", "null"]},
                "minItems": n,
                "maxItems": n,
                "description": d,
            }),
        }
    }
}

/// A payload's schema: its name (`levsim.<Type>`) and fields.
#[derive(Debug, Clone, Copy)]
pub struct PayloadSchema {
    /// The MCAP schema name, e.g. `levsim.SensorSample`.
    pub name: &'static str,
    /// One-line description.
    pub description: &'static str,
    /// Fields, in struct order.
    pub fields: &'static [Field],
}

impl PayloadSchema {
    /// The JSON Schema document (draft 2020-12) as bytes.
    pub fn to_json_bytes(&self) -> Vec<u8> {
        let mut props = Map::new();
        for f in self.fields {
            props.insert(f.name().into(), f.schema());
        }
        let required: Vec<&str> = self.fields.iter().map(Field::name).collect();
        let doc = json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.name,
            "description": self.description,
            "type": "object",
            "properties": props,
            "required": required,
        });
        doc.to_string().into_bytes()
    }
}

use Field::{F64s, U32, U64};

/// `/zeta`: `SensorSample`.
pub const SENSOR_SAMPLE: PayloadSchema = PayloadSchema {
    name: "levsim.SensorSample",
    description: "Baseband measurements zeta1-zeta6 as the DSP samples them (V)",
    fields: &[
        U64("seq", "tick index k"),
        U64("t_ns", "simulated time since run start (ns)"),
        F64s("zeta", 6, "zeta1..zeta6 (V)"),
        U32("flags", "FLAG_* bits"),
    ],
};

/// `/u`: `ActuatorCommand`.
pub const ACTUATOR_COMMAND: PayloadSchema = PayloadSchema {
    name: "levsim.ActuatorCommand",
    description: "DAC voltages u1-u4, trim included (V), answering zeta.seq",
    fields: &[
        U64("seq", "the zeta seq this command answers"),
        F64s("u", 4, "u1..u4 (V)"),
    ],
};

/// `/truth`: `TruthSample`.
pub const TRUTH_SAMPLE: PayloadSchema = PayloadSchema {
    name: "levsim.TruthSample",
    description: "Plant ground truth: disk state, electrode drive, forces",
    fields: &[
        U64("seq", "tick index k"),
        U64("t_ns", "simulated time since run start (ns)"),
        F64s("q", 5, "x, y, z (m), theta, phi (rad)"),
        F64s("q_dot", 5, "dq/dt (m/s, rad/s)"),
        F64s(
            "electrode_amplitude_v",
            8,
            "carrier amplitudes E1,E11,E2,E12,E3,E13,E4,E14 (V)",
        ),
        F64s(
            "pair_force_n",
            4,
            "mean net vertical force per primary pair (N)",
        ),
        F64s("u_applied_v", 4, "command applied over this tick (V)"),
        U32("flags", "FLAG_* bits"),
    ],
};

/// `/controller`: `ControllerTelemetry`.
pub const CONTROLLER_TELEMETRY: PayloadSchema = PayloadSchema {
    name: "levsim.ControllerTelemetry",
    description: "Reference controller internals",
    fields: &[
        U64("seq", "tick index k"),
        U64("t_ns", "simulated time since run start (ns)"),
        F64s(
            "v",
            5,
            "decoupled outputs v_z, v_phi, v_theta, v_x, v_y (V)",
        ),
        F64s("feedthrough_v", 5, "feedthrough estimate removed (V)"),
        F64s("loop_out_v", 3, "loop outputs u_z, u_phi, u_theta (V)"),
        F64s(
            "reference_v",
            5,
            "references r_z, r_phi, r_theta, r_x, r_y (V)",
        ),
        F64s(
            "disturbance_v",
            3,
            "injected disturbance d_z, d_phi, d_theta (V)",
        ),
        F64s("u_v", 4, "command sent, trim included (V)"),
        F64s(
            "excitation_v",
            4,
            "identification signal injected, per channel of its point (V)",
        ),
        U32(
            "flags",
            "bit 0: a DAC channel saturated; bit 1: excitation settling",
        ),
        U32(
            "excitation_point",
            "0 none, 1 decoupled inputs, 2 DAC, 3 references",
        ),
        U32("excitation_block", "excitation block (experiment) index"),
        U32(
            "excitation_period",
            "samples per excitation period, 0 when none",
        ),
    ],
};

/// `/status`: `PlantStatus`.
pub const PLANT_STATUS: PayloadSchema = PayloadSchema {
    name: "levsim.PlantStatus",
    description: "Plant timing and health (10 Hz)",
    fields: &[
        U64("tick", "tick count so far"),
        U64("t_ns", "simulated time since run start (ns)"),
        U32("engine", "0 sampled, 1 averaged, 2 carrier"),
        U32("lockstep", "1 in lockstep"),
        U64("answered_commands", "ticks answered by the deadline"),
        U64("missed_commands", "ticks with no command by the deadline"),
        U64(
            "late_commands",
            "commands that arrived after their deadline",
        ),
        U64(
            "rejected_commands",
            "answered commands with a non-finite value",
        ),
        U64(
            "clamped_commands",
            "answered commands beyond +-10 V, clamped",
        ),
        U64(
            "lost_commands",
            "answered commands dropped by a scheduled fault",
        ),
        U64("stray_commands", "commands answering no published tick"),
        U64("overruns", "integrations that ended after the next tick"),
        U64("skipped_ticks", "ticks skipped or caught up after overruns"),
        U64("rtt_p50_ns", "round trip p50 (ns)"),
        U64("rtt_p99_ns", "round trip p99 (ns)"),
        U64("rtt_p999_ns", "round trip p99.9 (ns)"),
        U64("rtt_max_ns", "round trip max (ns)"),
        U64("lateness_p50_ns", "tick wake-up lateness p50 (ns)"),
        U64("lateness_p99_ns", "tick wake-up lateness p99 (ns)"),
        U64("lateness_max_ns", "tick wake-up lateness max (ns)"),
        U64("step_p50_ns", "engine step cost p50 (ns)"),
        U64("step_max_ns", "engine step cost max (ns)"),
        U64(
            "wake_margin_ns",
            "how early the plant wakes before each tick (ns)",
        ),
        U64(
            "stats_dropped",
            "timing samples the statistics thread missed",
        ),
        U32("flags", "FLAG_* bits of the latest sample"),
    ],
};

/// `/events`: `EventRecord`.
pub const EVENT_RECORD: PayloadSchema = PayloadSchema {
    name: "levsim.EventRecord",
    description: "Fault or event announcement",
    fields: &[
        U64("seq", "event count of the publisher"),
        U64("t_ns", "simulated time since run start (ns)"),
        U32("kind", "event kind (publisher-defined)"),
        U32("channel", "channel concerned (publisher-defined)"),
        F64s("value", 2, "event parameters"),
    ],
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::*;
    use serde::Serialize;

    fn check<T: Serialize + Default>(s: &PayloadSchema) {
        let v = serde_json::to_value(T::default()).expect("serialize");
        let obj = v.as_object().expect("object");
        let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
        let mut fields: Vec<&str> = s.fields.iter().map(Field::name).collect();
        keys.sort_unstable();
        fields.sort_unstable();
        assert_eq!(keys, fields, "{}", s.name);
        for f in s.fields {
            if let Field::F64s(n, len, _) = f {
                assert_eq!(
                    obj[*n].as_array().map(Vec::len),
                    Some(*len),
                    "{}.{n}",
                    s.name
                );
            }
        }
        let doc: Value = serde_json::from_slice(&s.to_json_bytes()).expect("schema is JSON");
        assert_eq!(doc["type"], "object");
    }

    #[test]
    fn schemas_match_payload_fields() {
        check::<SensorSample>(&SENSOR_SAMPLE);
        check::<ActuatorCommand>(&ACTUATOR_COMMAND);
        check::<TruthSample>(&TRUTH_SAMPLE);
        check::<ControllerTelemetry>(&CONTROLLER_TELEMETRY);
        check::<PlantStatus>(&PLANT_STATUS);
        check::<EventRecord>(&EVENT_RECORD);
    }

    #[test]
    fn nan_round_trips_as_null() {
        let mut u = ActuatorCommand {
            seq: 3,
            u: [1.0, 2.0, 3.0, 4.0],
        };
        u.u[1] = f64::NAN;
        let s = serde_json::to_string(&u).expect("serialize");
        assert!(s.contains("null"));
        let back: ActuatorCommand = serde_json::from_str(&s).expect("deserialize");
        assert!(back.u[1].is_nan());
        assert_eq!(back.u[2], 3.0);
    }
}
