//! The payloads exchanged over iceoryx2 (docs/design.md, "Services").
//!
//! `SensorSample` and `ActuatorCommand` are the contract a foreign controller implements;
//! their layout and iceoryx2 type names are fixed. `TruthSample`, `ControllerTelemetry` and
//! `PlantStatus` are levsim's own and documented in the README.
//!
//! The recorded payloads are each declared once, with [`payload!`]: the struct, its schema
//! and its protobuf coding come from one field list.
//!
//! All payloads derive serde `Serialize`/`Deserialize` so the recorder can write them as JSON
//! (field names = struct field names). JSON has no NaN/∞: serde_json writes non-finite floats
//! as `null`, and the `f64` arrays read `null` back as NaN (see [`nullable_f64_array`]).
#[cfg(feature = "zero-copy")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Deserializer, Serialize};

use crate::schema::{Field, FieldType, PayloadSchema};

/// `flags` bit 0: the disk touches an electrode plate.
pub const FLAG_TOUCHDOWN: u32 = 1 << 0;
/// `flags` bit 1: the command for the previous tick was missing; the plant held the last one.
pub const FLAG_COMMAND_HELD: u32 = 1 << 1;
/// `flags` bit 2: the plant fell back to the trim command (`--on-missing trim`).
pub const FLAG_TRIM_FALLBACK: u32 = 1 << 2;
/// `flags` bit 3: the last command contained a non-finite or out-of-range value and was clamped.
pub const FLAG_COMMAND_CLAMPED: u32 = 1 << 3;
/// `flags` bit 4: an overrun happened before this tick (ticks were skipped or caught up).
pub const FLAG_OVERRUN: u32 = 1 << 4;
/// `flags` bit 5: this is the last sample of the run (the plant is stopping).
pub const FLAG_END_OF_RUN: u32 = 1 << 5;
/// `flags` bit 6: the plant runs in lockstep (the next ζ follows the answer at once).
pub const FLAG_LOCKSTEP: u32 = 1 << 6;
/// `flags` bit 7: levitation was lost (the disk left the gap, touched the landing stops
/// after it had levitated, or left the sampled model's linear range); latched to the end.
pub const FLAG_LEVITATION_LOST: u32 = 1 << 7;
/// `flags` bit 8: the plant was stopped (SIGINT/SIGTERM) before the end of its run. Set, with
/// bit 5, on the plant's final status and on the end-of-run marker ζ it publishes after its
/// last tick so that controllers and recorders started by hand end too: the marker's seq is
/// the first tick not run and its ζ repeats the last sample; it asks for no answer.
pub const FLAG_INTERRUPTED: u32 = 1 << 8;

/// Declares a recorded payload once: the `#[repr(C)]` struct (with its fixed iceoryx2 type
/// name under `zero-copy`), its schema — the field table the JSON Schema and the protobuf
/// descriptor are made from, with a one-line description per field — and its protobuf
/// coding and columns, all from the one field list (field numbers are the positions, from
/// 1). A new field is one line. With `counted in Counters`, the fields marked `=> name` are
/// also the fields of a `Counters` struct, with conversions both ways: a new counter of the
/// timing contract is one line too.
macro_rules! payload {
    (
        $(#[$meta:meta])*
        pub struct $name:ident: $type_name:literal, $schema:ident = ($full:literal, $desc:literal) {
            $( $(#[$fmeta:meta])* pub $field:ident: $ty:ty = $fdesc:literal, )*
        }
    ) => {
        #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
        #[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name($type_name))]
        #[repr(C)]
        $(#[$meta])*
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        #[doc = concat!("The schema of [`", stringify!($name), "`] (`", $full, "`).")]
        pub const $schema: PayloadSchema = PayloadSchema {
            name: $full,
            description: $desc,
            fields: &[$( Field::new(stringify!($field), <$ty as FieldType>::KIND, $fdesc), )*],
        };

        crate::proto::proto_payload!($name, $schema, [$($field),*]);
    };
    (
        $(#[$meta:meta])*
        pub struct $name:ident: $type_name:literal, $schema:ident = ($full:literal, $desc:literal),
            counted in $counters:ident {
            $( $(#[$fmeta:meta])* pub $field:ident: $ty:ty = $fdesc:literal $(=> $counter:ident)?, )*
        }
    ) => {
        payload! {
            $(#[$meta])*
            pub struct $name: $type_name, $schema = ($full, $desc) {
                $( $(#[$fmeta])* pub $field: $ty = $fdesc, )*
            }
        }

        #[doc = concat!("The counters of [`", stringify!($name), "`], the fields marked `=> name` in its declaration, as the plant keeps them.")]
        #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
        pub struct $counters {
            $( $( #[doc = $fdesc] pub $counter: $ty, )? )*
        }

        impl $name {
            /// The counters this status carries.
            pub fn counters(&self) -> $counters {
                $counters { $( $( $counter: self.$field, )? )* }
            }

            /// This status with the counters `c`.
            pub fn with_counters(mut self, c: &$counters) -> Self {
                $( $( self.$field = c.$counter; )? )*
                self
            }
        }
    };
}

payload! {
    /// ζ1–ζ6 as the DSP samples them, offsets included (V). Published every tick.
    pub struct SensorSample: "SensorSample", SENSOR_SAMPLE = ("levsim.SensorSample", "Baseband measurements zeta1-zeta6 as the DSP samples them (V)") {
        /// Tick index k.
        pub seq: u64 = "tick index k",
        /// Simulated time of the sample since the run started (ns).
        pub t_ns: u64 = "simulated time since run start (ns)",
        /// Baseband measurements ζ1–ζ6 (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub zeta: [f64; 6] = "zeta1..zeta6 (V)",
        /// `FLAG_*` bits.
        pub flags: u32 = "FLAG_* bits",
    }
}

payload! {
    /// u1–u4: total DAC voltages (trim offset included, V), answering `SensorSample::seq`.
    pub struct ActuatorCommand: "ActuatorCommand", ACTUATOR_COMMAND = ("levsim.ActuatorCommand", "DAC voltages u1-u4, trim included (V), answering zeta.seq") {
        /// The `SensorSample::seq` this command answers.
        pub seq: u64 = "the zeta seq this command answers",
        /// DAC voltages u1–u4 (V), trim included.
        #[serde(deserialize_with = "nullable_f64_array")]
        pub u: [f64; 4] = "u1..u4 (V)",
    }
}

payload! {
    /// What no DSP can see: the disk's state and the electrode drive. Published every tick.
    pub struct TruthSample: "TruthSample", TRUTH_SAMPLE = ("levsim.TruthSample", "Plant ground truth: disk state, electrode drive, forces") {
        pub seq: u64 = "tick index k",
        pub t_ns: u64 = "simulated time since run start (ns)",
        /// q = [x, y, z, θ, φ] (m, m, m, rad, rad).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub q: [f64; 5] = "x, y, z (m), theta, phi (rad)",
        /// q̇ (m/s, rad/s).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub q_dot: [f64; 5] = "dq/dt (m/s, rad/s)",
        /// Carrier amplitudes of the electrode voltages, [E1, E11, E2, E12, E3, E13, E4, E14] (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub electrode_amplitude_v: [f64; 8] = "carrier amplitudes E1,E11,E2,E12,E3,E13,E4,E14 (V)",
        /// Mean net vertical force of each primary pair, ΔF_k = F_k − F_1k (N).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub pair_force_n: [f64; 4] = "mean net vertical force per primary pair (N)",
        /// The command actually applied over this tick (V, trim included).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub u_applied_v: [f64; 4] = "command applied over this tick (V)",
        /// `FLAG_*` bits (same meaning as in `SensorSample`).
        pub flags: u32 = "FLAG_* bits",
    }
}

payload! {
    /// The reference controller's internals. Published every tick.
    pub struct ControllerTelemetry: "ControllerTelemetry", CONTROLLER_TELEMETRY = ("levsim.ControllerTelemetry", "Reference controller internals") {
        pub seq: u64 = "tick index k",
        pub t_ns: u64 = "simulated time since run start (ns)",
        /// Decoupled outputs after offset and feedthrough removal, [v_z, v_φ, v_θ, v_x, v_y] (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub v: [f64; 5] = "decoupled outputs v_z, v_phi, v_theta, v_x, v_y (V)",
        /// Feedthrough estimate removed from M·(ζ − ζ_trim), [z, φ, θ, x, y] (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub feedthrough_v: [f64; 5] = "feedthrough estimate removed (V)",
        /// Loop outputs [u_z, u_φ, u_θ] before the disturbance is added (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub loop_out_v: [f64; 3] = "loop outputs u_z, u_phi, u_theta (V)",
        /// References [r_z, r_φ, r_θ, r_x, r_y] (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub reference_v: [f64; 5] = "references r_z, r_phi, r_theta, r_x, r_y (V)",
        /// Injected disturbance [d_z, d_φ, d_θ] (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub disturbance_v: [f64; 3] = "injected disturbance d_z, d_phi, d_theta (V)",
        /// The command sent, trim included (V).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub u_v: [f64; 4] = "command sent, trim included (V)",
        /// The identification signal injected this sample, per channel of its point:
        /// [z, φ, θ, 0] or [u1, u2, u3, u4] (V). Absent in recordings made before it existed.
        #[serde(default, deserialize_with = "nullable_f64_array")]
        pub excitation_v: [f64; 4] = "identification signal injected, per channel of its point (V)",
        /// Bit 0: a DAC channel saturated at ±10 V. Bit 1: the excitation is in a settle period.
        pub flags: u32 = "bit 0: a DAC channel saturated; bit 1: excitation settling",
        /// Where the excitation is injected: 0 none, 1 decoupled inputs, 2 DAC, 3 references.
        #[serde(default)]
        pub excitation_point: u32 = "0 none, 1 decoupled inputs, 2 DAC, 3 references",
        /// Excitation block (experiment) index.
        #[serde(default)]
        pub excitation_block: u32 = "excitation block (experiment) index",
        /// Samples per excitation period; 0 when no block is running.
        #[serde(default)]
        pub excitation_period: u32 = "samples per excitation period, 0 when none",
    }
}

payload! {
    /// Plant timing and health, 10 Hz.
    ///
    /// Every tick is either answered (a command with its seq arrived by the deadline) or missed:
    /// `answered_commands + missed_commands = tick`. Among the answered, `rejected_commands`
    /// were non-finite (the previous command was held) and `clamped_commands` exceeded ±10 V.
    // recordings made before a field existed read it as 0
    #[serde(default)]
    pub struct PlantStatus: "PlantStatus", PLANT_STATUS = ("levsim.PlantStatus", "Plant timing and health (10 Hz)"),
        counted in Counters {
        /// Tick count so far.
        pub tick: u64 = "tick count so far" => ticks,
        pub t_ns: u64 = "simulated time since run start (ns)",
        /// 0 sampled, 1 averaged, 2 carrier.
        pub engine: u32 = "0 sampled, 1 averaged, 2 carrier",
        /// 1 when the plant runs in lockstep.
        pub lockstep: u32 = "1 in lockstep",
        /// Ticks whose command (right seq) arrived by the deadline.
        pub answered_commands: u64 = "ticks answered by the deadline" => answered_commands,
        /// Ticks with no command by the deadline (previous command, or ū, held).
        pub missed_commands: u64 = "ticks with no command by the deadline" => missed_commands,
        /// Commands that arrived after their tick's deadline (and were discarded).
        pub late_commands: u64 = "commands that arrived after their deadline" => late_commands,
        /// Answered commands with a non-finite value (previous command held).
        pub rejected_commands: u64 = "answered commands with a non-finite value" => rejected_commands,
        /// Answered commands with a value beyond ±10 V (clamped and applied).
        pub clamped_commands: u64 = "answered commands beyond +-10 V, clamped" => clamped_commands,
        /// Answered commands dropped by a scheduled fault (command loss, controller kill).
        pub lost_commands: u64 = "answered commands dropped by a scheduled fault" => lost_commands,
        /// Commands whose seq answers no tick yet published (discarded).
        pub stray_commands: u64 = "commands answering no published tick" => stray_commands,
        /// Integrations that ended after the next tick boundary.
        pub overruns: u64 = "integrations that ended after the next tick" => overruns,
        /// Ticks skipped after overruns (skip policy) or run back to back (catch-up).
        pub skipped_ticks: u64 = "ticks skipped or caught up after overruns" => skipped_ticks,
        /// Round-trip ζ publish → u received, percentiles over the last status interval (ns);
        /// in the final status (flag `FLAG_END_OF_RUN`) over the whole run.
        pub rtt_p50_ns: u64 = "round trip p50 (ns)",
        pub rtt_p99_ns: u64 = "round trip p99 (ns)",
        pub rtt_p999_ns: u64 = "round trip p99.9 (ns)",
        pub rtt_max_ns: u64 = "round trip max (ns)",
        /// Wake-up lateness of the tick versus its absolute deadline (ns).
        pub lateness_p50_ns: u64 = "tick wake-up lateness p50 (ns)",
        pub lateness_p99_ns: u64 = "tick wake-up lateness p99 (ns)",
        pub lateness_max_ns: u64 = "tick wake-up lateness max (ns)",
        /// Engine step cost over one tick (ns), p50 and max.
        pub step_p50_ns: u64 = "engine step cost p50 (ns)",
        pub step_max_ns: u64 = "engine step cost max (ns)",
        /// How early the plant wakes before each tick to cover its measured lateness (ns).
        pub wake_margin_ns: u64 = "how early the plant wakes before each tick (ns)",
        /// Timing samples the statistics thread could not take (its queue was full).
        pub stats_dropped: u64 = "timing samples the statistics thread missed",
        /// `FLAG_*` bits of the latest sample.
        pub flags: u32 = "FLAG_* bits of the latest sample",
    }
}

payload! {
    /// A fault or event announcement (fault injection, mode change, …). Published when it happens.
    pub struct EventRecord: "EventRecord", EVENT_RECORD = ("levsim.EventRecord", "Fault or event announcement") {
        /// Running count of events from this publisher (0, 1, 2, …).
        pub seq: u64 = "event count of the publisher",
        /// Simulated time of the event since the run started (ns).
        pub t_ns: u64 = "simulated time since run start (ns)",
        /// What happened; the publisher defines and documents the codes.
        pub kind: u32 = "event kind (publisher-defined)",
        /// Which channel it concerns (electrode, loop, …), publisher-defined.
        pub channel: u32 = "channel concerned (publisher-defined)",
        /// Event parameters (units depend on `kind`).
        #[serde(deserialize_with = "nullable_f64_array")]
        pub value: [f64; 2] = "event parameters",
    }
}

/// Deserializes a fixed-size `f64` array in which `null` stands for a non-finite value
/// (serde_json writes NaN and ±∞ as `null`); `null` reads back as NaN.
pub fn nullable_f64_array<'de, D: Deserializer<'de>, const N: usize>(
    d: D,
) -> Result<[f64; N], D::Error> {
    let v: Vec<Option<f64>> = Vec::deserialize(d)?;
    if v.len() != N {
        let expected = format!("{N} numbers");
        return Err(serde::de::Error::invalid_length(
            v.len(),
            &expected.as_str(),
        ));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = x.unwrap_or(f64::NAN);
    }
    Ok(out)
}

/// The recorder's progress: the last ζ seq it has written. In lockstep the plant waits for
/// it (`--wait-recorder`) so a recorder is never overrun.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(
    feature = "zero-copy",
    derive(ZeroCopySend),
    type_name("RecorderProgress")
)]
#[repr(C)]
pub struct RecorderProgress {
    /// Last ζ seq written.
    pub seq: u64,
    /// Messages written so far.
    pub messages: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The counters are the status's marked fields: each one is a field of the recorded
    /// schema under the status's name, and survives the trip status → counters → status.
    #[test]
    fn counters_are_the_status_fields_they_are_declared_with() {
        let c = Counters {
            ticks: 1,
            answered_commands: 2,
            missed_commands: 3,
            late_commands: 4,
            rejected_commands: 5,
            clamped_commands: 6,
            lost_commands: 7,
            stray_commands: 8,
            overruns: 9,
            skipped_ticks: 10,
        };
        let s = PlantStatus {
            rtt_p50_ns: 11,
            ..PlantStatus::default()
        }
        .with_counters(&c);
        assert_eq!(s.counters(), c);
        assert_eq!((s.tick, s.skipped_ticks, s.rtt_p50_ns), (1, 10, 11));
        let status = serde_json::to_value(s).expect("json");
        let counters = serde_json::to_value(c).expect("json");
        let counters = counters.as_object().expect("object");
        assert_eq!(counters.len(), 10);
        for (name, v) in counters {
            let field = if name == "ticks" {
                "tick"
            } else {
                name.as_str()
            };
            assert!(
                PLANT_STATUS.fields.iter().any(|f| f.name() == field),
                "{name}"
            );
            assert_eq!(&status[field], v, "{name}");
        }
    }
}
