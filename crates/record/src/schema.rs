//! JSON Schemas (`jsonschema` encoding) of the recorded payloads.
//!
//! The field tables are generated with the structs in `messages` (one declaration each); a
//! test checks that the JSON of every payload has exactly the properties of its schema. Float arrays allow `null`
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

/// What a field's Rust type is in a schema: its [`Field`] kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    U64,
    U32,
    F64s(usize),
}

/// The Rust types a payload field may have.
pub trait FieldType {
    const KIND: Kind;
}

impl FieldType for u64 {
    const KIND: Kind = Kind::U64;
}

impl FieldType for u32 {
    const KIND: Kind = Kind::U32;
}

impl<const N: usize> FieldType for [f64; N] {
    const KIND: Kind = Kind::F64s(N);
}

impl Field {
    /// The field `name` of kind `kind` (from its Rust type, [`FieldType`]).
    pub const fn new(name: &'static str, kind: Kind, description: &'static str) -> Self {
        match kind {
            Kind::U64 => Field::U64(name, description),
            Kind::U32 => Field::U32(name, description),
            Kind::F64s(n) => Field::F64s(name, n, description),
        }
    }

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

// the payloads' schemas are declared with their structs (`messages`, `payload!`)
pub use crate::messages::{
    ACTUATOR_COMMAND, CONTROLLER_TELEMETRY, EVENT_RECORD, PLANT_STATUS, SENSOR_SAMPLE, TRUTH_SAMPLE,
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
