//! Payloads column-wise: each field of many messages as one contiguous column, the layout
//! numpy and plotting want (the Python package's `read_recording`).

/// One field of many messages.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// An integer field, widened to u64.
    U64(Vec<u64>),
    /// A `[f64; width]` field, row-major: message i's values are `values[i*width..(i+1)*width]`.
    F64s { width: usize, values: Vec<f64> },
}

/// A payload that can be laid out column-wise (implemented with its protobuf form,
/// [`super::proto`], from the same field list).
pub trait Columnar: Sized {
    /// Every field of `msgs` as a column, in field order; empty for no messages.
    fn columns(msgs: &[Self]) -> Vec<(&'static str, Column)>;
}

/// A field that knows its column.
pub(crate) trait ColumnField {
    /// An empty column for `n` values of this field.
    fn empty(&self, n: usize) -> Column;
    /// Appends this value.
    fn push_to(&self, c: &mut Column);
}

macro_rules! int_column {
    ($t:ty) => {
        impl ColumnField for $t {
            fn empty(&self, n: usize) -> Column {
                Column::U64(Vec::with_capacity(n))
            }
            fn push_to(&self, c: &mut Column) {
                if let Column::U64(v) = c {
                    v.push(u64::from(*self));
                }
            }
        }
    };
}
int_column!(u64);
int_column!(u32);

impl<const N: usize> ColumnField for [f64; N] {
    fn empty(&self, n: usize) -> Column {
        Column::F64s {
            width: N,
            values: Vec::with_capacity(n * N),
        }
    }
    fn push_to(&self, c: &mut Column) {
        if let Column::F64s { values, .. } = c {
            values.extend_from_slice(self);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::ActuatorCommand;

    #[test]
    fn columns_hold_every_message_in_order() {
        let msgs: Vec<ActuatorCommand> = (0..3)
            .map(|k| ActuatorCommand {
                seq: k,
                u: [k as f64, 1.0, 2.0, 3.0],
            })
            .collect();
        let cols = ActuatorCommand::columns(&msgs);
        assert_eq!(cols[0], ("seq", Column::U64(vec![0, 1, 2])));
        let Column::F64s { width, values } = &cols[1].1 else {
            panic!("u is a float column");
        };
        assert_eq!(
            (*width, values.len(), values[4], values[8]),
            (4, 12, 1.0, 2.0)
        );
        assert!(ActuatorCommand::columns(&[]).is_empty());
    }
}
