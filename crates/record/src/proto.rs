//! The `protobuf` recording encoding: every payload as a proto3 message whose fields are the
//! payload's, numbered 1, 2, … in the order of its [`PayloadSchema`] (the same table the JSON
//! Schemas come from), and each channel's schema a binary `google.protobuf.FileDescriptorSet`,
//! the form Foxglove and the official MCAP readers decode (docs/recording.md).
//!
//! Types: `u64` → `uint64`, `u32` → `uint32`, `[f64; N]` → `repeated double` (packed, always N
//! values). Doubles travel as their 8 bytes, so a value reads back bit for bit, NaN and ±∞
//! included (JSON writes those as `null`).
//!
//! Decoding follows proto3: fields in any order, a scalar repeated takes its last value, a
//! missing scalar is 0, an unknown field is skipped, repeated doubles may come packed or one
//! by one. What levsim cannot use is a [`ProtoError`] naming the field: an array with other
//! than its N values, a wrong wire type, a truncated buffer.
use prost::bytes::{Buf, BufMut};
use prost::encoding::{decode_varint, encode_key, encode_varint, WireType};
use prost::Message as _;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{
    DescriptorProto, FieldDescriptorProto, FieldOptions, FileDescriptorProto, FileDescriptorSet,
};

use super::schema::{Field, PayloadSchema};

/// A payload with a protobuf form.
pub trait ProtoPayload: Sized + Default {
    /// The field table the message follows.
    const SCHEMA: &'static PayloadSchema;
    /// The struct's field names in field-number order (checked against [`Self::SCHEMA`]).
    const FIELDS: &'static [&'static str];
    /// Appends the encoded message to `buf`.
    fn encode_proto(&self, buf: &mut Vec<u8>);
    /// Decodes a message; the error names the field.
    fn decode_proto(buf: &[u8]) -> Result<Self, ProtoError>;
}

/// Why a message does not decode as its payload (one line).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtoError {
    /// A field of the payload is malformed.
    #[error("field {field}: {problem}")]
    Field {
        field: &'static str,
        #[source]
        problem: FieldProblem,
    },
    /// A field's key does not decode.
    #[error(transparent)]
    Key(prost::DecodeError),
    /// A field the payload does not have cannot be skipped.
    #[error("field {tag}: {source}")]
    Skip {
        tag: u32,
        #[source]
        source: prost::DecodeError,
    },
}

/// What is wrong with one field of a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FieldProblem {
    /// The field came with a wire type its type cannot have (`expected`: what it takes).
    #[error("wire type {found:?}, expected {expected}")]
    WireType {
        found: WireType,
        expected: &'static str,
    },
    /// A varint (the value, or the length of packed doubles) does not decode.
    #[error(transparent)]
    Varint(prost::DecodeError),
    /// Packed doubles whose length is not a multiple of 8 or overruns the message.
    #[error("packed doubles of {len} bytes")]
    PackedLength { len: u64 },
    /// The message ends inside the field's value.
    #[error("truncated")]
    Truncated,
    /// An array received more than its `max` values.
    #[error("more than {max} values")]
    TooMany { max: usize },
    /// An array received fewer values than it has.
    #[error("{found} values, expected {expected}")]
    TooFew { found: usize, expected: usize },
}

/// One field's wire form. `filled` counts the values an array has received so far.
pub(crate) trait ProtoField {
    fn encode(&self, tag: u32, buf: &mut Vec<u8>);
    fn merge(
        &mut self,
        wire: WireType,
        buf: &mut &[u8],
        filled: &mut usize,
    ) -> Result<(), FieldProblem>;
    /// Whether the field is complete after the whole message (an array has all its values).
    fn complete(&self, filled: usize) -> Result<(), FieldProblem>;
}

macro_rules! varint_field {
    ($t:ty) => {
        impl ProtoField for $t {
            fn encode(&self, tag: u32, buf: &mut Vec<u8>) {
                if *self != 0 {
                    encode_key(tag, WireType::Varint, buf);
                    encode_varint(u64::from(*self), buf);
                }
            }
            fn merge(
                &mut self,
                wire: WireType,
                buf: &mut &[u8],
                _: &mut usize,
            ) -> Result<(), FieldProblem> {
                if wire != WireType::Varint {
                    return Err(FieldProblem::WireType {
                        found: wire,
                        expected: "a varint",
                    });
                }
                let v = decode_varint(buf).map_err(FieldProblem::Varint)?;
                // proto3 truncates a uint32 read from a wider varint
                *self = v as $t;
                Ok(())
            }
            fn complete(&self, _: usize) -> Result<(), FieldProblem> {
                Ok(())
            }
        }
    };
}
varint_field!(u64);
varint_field!(u32);

impl<const N: usize> ProtoField for [f64; N] {
    fn encode(&self, tag: u32, buf: &mut Vec<u8>) {
        encode_key(tag, WireType::LengthDelimited, buf);
        encode_varint((8 * N) as u64, buf);
        for v in self {
            buf.put_f64_le(*v);
        }
    }

    fn merge(
        &mut self,
        wire: WireType,
        buf: &mut &[u8],
        filled: &mut usize,
    ) -> Result<(), FieldProblem> {
        let n = match wire {
            WireType::SixtyFourBit => 1,
            WireType::LengthDelimited => {
                let len = decode_varint(buf).map_err(FieldProblem::Varint)?;
                if len % 8 != 0 || len > buf.len() as u64 {
                    return Err(FieldProblem::PackedLength { len });
                }
                (len / 8) as usize
            }
            found => {
                return Err(FieldProblem::WireType {
                    found,
                    expected: "doubles",
                })
            }
        };
        if buf.remaining() < 8 * n {
            return Err(FieldProblem::Truncated);
        }
        if *filled + n > N {
            return Err(FieldProblem::TooMany { max: N });
        }
        for slot in &mut self[*filled..*filled + n] {
            *slot = buf.get_f64_le();
        }
        *filled += n;
        Ok(())
    }

    fn complete(&self, filled: usize) -> Result<(), FieldProblem> {
        if filled == N {
            Ok(())
        } else {
            Err(FieldProblem::TooFew {
                found: filled,
                expected: N,
            })
        }
    }
}

/// Implements [`ProtoPayload`] and [`Columnar`](crate::columns::Columnar) for a payload
/// struct from its field list (called by `messages::payload!`)
/// (field numbers are the positions, from 1).
macro_rules! proto_payload {
    ($ty:ty, $schema:expr, [$($field:ident),* $(,)?]) => {
        impl $crate::proto::ProtoPayload for $ty {
            const SCHEMA: &'static $crate::schema::PayloadSchema = &$schema;
            const FIELDS: &'static [&'static str] = &[$(stringify!($field)),*];

            fn encode_proto(&self, buf: &mut Vec<u8>) {
                let mut tag = 0u32;
                $(
                    tag += 1;
                    $crate::proto::ProtoField::encode(&self.$field, tag, buf);
                )*
            }

            fn decode_proto(mut buf: &[u8]) -> Result<Self, $crate::proto::ProtoError> {
                use $crate::proto::ProtoError;
                let mut out = Self::default();
                let mut filled = [0usize; [$(stringify!($field)),*].len()];
                while !buf.is_empty() {
                    let (tag, wire) =
                        ::prost::encoding::decode_key(&mut buf).map_err(ProtoError::Key)?;
                    let mut number = 0u32;
                    let mut known = false;
                    $(
                        number += 1;
                        if tag == number {
                            let slot = &mut filled[number as usize - 1];
                            $crate::proto::ProtoField::merge(&mut out.$field, wire, &mut buf, slot)
                                .map_err(|problem| ProtoError::Field {
                                    field: stringify!($field),
                                    problem,
                                })?;
                            known = true;
                        }
                    )*
                    if !known {
                        ::prost::encoding::skip_field(wire, tag, &mut buf, ::prost::encoding::DecodeContext::default())
                            .map_err(|source| ProtoError::Skip { tag, source })?;
                    }
                }
                let mut number = 0usize;
                $(
                    $crate::proto::ProtoField::complete(&out.$field, filled[number])
                        .map_err(|problem| ProtoError::Field {
                            field: stringify!($field),
                            problem,
                        })?;
                    number += 1;
                )*
                let _ = number;
                Ok(out)
            }
        }

        impl $crate::columns::Columnar for $ty {
            fn columns(msgs: &[Self]) -> Vec<(&'static str, $crate::columns::Column)> {
                let Some(first) = msgs.first() else {
                    return Vec::new();
                };
                vec![$({
                    let mut c = $crate::columns::ColumnField::empty(&first.$field, msgs.len());
                    for m in msgs {
                        $crate::columns::ColumnField::push_to(&m.$field, &mut c);
                    }
                    (stringify!($field), c)
                }),*]
            }
        }
    };
}
pub(crate) use proto_payload;

/// `levsim.SensorSample` → (`levsim`, `SensorSample`).
fn split_name(full: &str) -> (&str, &str) {
    full.rsplit_once('.').unwrap_or(("", full))
}

/// The schema of a protobuf channel: a `FileDescriptorSet` (binary) holding one file,
/// `levsim/<Message>.proto`, with the message of `s`.
pub fn descriptor_set(s: &PayloadSchema) -> Vec<u8> {
    let (package, message) = split_name(s.name);
    let field = |(i, f): (usize, &Field)| {
        let (ty, label, packed) = match f {
            Field::U64(..) => (Type::Uint64, Label::Optional, None),
            Field::U32(..) => (Type::Uint32, Label::Optional, None),
            Field::F64s(..) => (Type::Double, Label::Repeated, Some(true)),
        };
        FieldDescriptorProto {
            name: Some(f.name().into()),
            number: Some(i as i32 + 1),
            label: Some(label as i32),
            r#type: Some(ty as i32),
            json_name: Some(f.name().into()),
            options: packed.map(|p| FieldOptions {
                packed: Some(p),
                ..Default::default()
            }),
            ..Default::default()
        }
    };
    let file = FileDescriptorProto {
        name: Some(format!("{package}/{message}.proto")),
        package: Some(package.into()),
        message_type: vec![DescriptorProto {
            name: Some(message.into()),
            field: s.fields.iter().enumerate().map(field).collect(),
            ..Default::default()
        }],
        syntax: Some("proto3".into()),
        ..Default::default()
    };
    FileDescriptorSet { file: vec![file] }.encode_to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::*;
    use crate::schema;

    fn names<P: ProtoPayload>() {
        let table: Vec<&str> = P::SCHEMA.fields.iter().map(Field::name).collect();
        assert_eq!(P::FIELDS, table.as_slice(), "{}", P::SCHEMA.name);
    }

    #[test]
    fn field_numbers_follow_the_schema_table() {
        names::<SensorSample>();
        names::<ActuatorCommand>();
        names::<TruthSample>();
        names::<ControllerTelemetry>();
        names::<PlantStatus>();
        names::<EventRecord>();
    }

    #[test]
    fn round_trip_is_bit_exact_including_nan() {
        let s = SensorSample {
            seq: u64::MAX,
            t_ns: 200_000,
            zeta: [
                f64::NAN,
                -0.0,
                f64::INFINITY,
                1e-300,
                -3.25,
                f64::MIN_POSITIVE,
            ],
            flags: 7,
        };
        let mut buf = Vec::new();
        s.encode_proto(&mut buf);
        let back = SensorSample::decode_proto(&buf).expect("decodes");
        for (a, b) in s.zeta.iter().zip(back.zeta) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!((back.seq, back.t_ns, back.flags), (s.seq, s.t_ns, s.flags));
    }

    #[test]
    fn prost_reads_what_we_write() {
        // prost's own derive as a second decoder of the same wire bytes
        #[derive(Clone, PartialEq, prost::Message)]
        struct Cmd {
            #[prost(uint64, tag = "1")]
            seq: u64,
            #[prost(double, repeated, tag = "2")]
            u: Vec<f64>,
        }
        let c = ActuatorCommand {
            seq: 42,
            u: [1.5, -2.0, 0.0, 9.75],
        };
        let mut buf = Vec::new();
        c.encode_proto(&mut buf);
        let p = Cmd::decode(buf.as_slice()).expect("prost decodes");
        assert_eq!(p.seq, 42);
        assert_eq!(p.u, c.u.to_vec());
        // and the other way: prost's packed encoding, plus an unknown field
        let mut theirs = Cmd {
            seq: 7,
            u: vec![0.5; 4],
        }
        .encode_to_vec();
        encode_key(9, WireType::Varint, &mut theirs);
        encode_varint(3, &mut theirs);
        let ours = ActuatorCommand::decode_proto(&theirs).expect("decodes");
        assert_eq!(ours.seq, 7);
        assert_eq!(ours.u, [0.5; 4]);
    }

    #[test]
    fn unpacked_doubles_are_accepted() {
        let mut buf = Vec::new();
        encode_key(1, WireType::Varint, &mut buf);
        encode_varint(5, &mut buf);
        for v in [1.0f64, 2.0, 3.0, 4.0] {
            encode_key(2, WireType::SixtyFourBit, &mut buf);
            buf.put_f64_le(v);
        }
        let c = ActuatorCommand::decode_proto(&buf).expect("decodes");
        assert_eq!(c.u, [1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn bad_messages_name_the_field() {
        let c = ActuatorCommand {
            seq: 1,
            u: [1.0; 4],
        };
        let mut buf = Vec::new();
        c.encode_proto(&mut buf);
        let cut = ActuatorCommand::decode_proto(&buf[..buf.len() - 3]).unwrap_err();
        assert!(matches!(cut, ProtoError::Field { field: "u", .. }), "{cut}");
        assert!(cut.to_string().contains("field u"), "{cut}");
        let mut long = buf.clone();
        encode_key(2, WireType::SixtyFourBit, &mut long);
        long.put_f64_le(5.0);
        let e = ActuatorCommand::decode_proto(&long).unwrap_err();
        assert_eq!(
            e,
            ProtoError::Field {
                field: "u",
                problem: FieldProblem::TooMany { max: 4 }
            }
        );
        assert_eq!(e.to_string(), "field u: more than 4 values");
        let short = ActuatorCommand::decode_proto(&buf[..2]).unwrap_err();
        assert_eq!(
            short,
            ProtoError::Field {
                field: "u",
                problem: FieldProblem::TooFew {
                    found: 0,
                    expected: 4
                }
            }
        );
        assert!(
            short.to_string().contains("field u: 0 values, expected 4"),
            "{short}"
        );
        let mut wrong = Vec::new();
        encode_key(1, WireType::SixtyFourBit, &mut wrong);
        wrong.put_f64_le(1.0);
        let e = ActuatorCommand::decode_proto(&wrong).unwrap_err();
        assert!(
            matches!(
                e,
                ProtoError::Field {
                    field: "seq",
                    problem: FieldProblem::WireType {
                        found: WireType::SixtyFourBit,
                        ..
                    }
                }
            ),
            "{e}"
        );
        assert_eq!(
            e.to_string(),
            "field seq: wire type SixtyFourBit, expected a varint"
        );
        // the varint's own error is kept as the problem
        let bad_varint = [0x08, 0xff];
        let e = ActuatorCommand::decode_proto(&bad_varint).unwrap_err();
        assert!(
            matches!(
                e,
                ProtoError::Field {
                    field: "seq",
                    problem: FieldProblem::Varint(_)
                }
            ),
            "{e}"
        );
        assert!(std::error::Error::source(&e).is_some());
    }

    #[test]
    fn descriptor_describes_the_table() {
        let bytes = descriptor_set(&schema::TRUTH_SAMPLE);
        let set = FileDescriptorSet::decode(bytes.as_slice()).expect("decodes");
        let file = &set.file[0];
        assert_eq!(file.package(), "levsim");
        let msg = &file.message_type[0];
        assert_eq!(msg.name(), "TruthSample");
        let q = msg.field.iter().find(|f| f.name() == "q").expect("q");
        assert_eq!((q.number(), q.r#type()), (3, Type::Double));
        assert_eq!(q.label(), Label::Repeated);
        assert_eq!(msg.field.len(), schema::TRUTH_SAMPLE.fields.len());
    }
}
