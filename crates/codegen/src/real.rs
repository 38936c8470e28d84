//! The arithmetic a generated controller computes in: IEEE double or single precision,
//! every operation rounded once (no fused multiply-add, as the C is compiled with
//! `-ffp-contract=off`), so the Rust executor and the C agree bit for bit.
use std::ops::{Add, Mul, Sub};

/// A floating-point type the controller can run in.
pub trait Real:
    Copy + PartialOrd + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self>
{
    const ZERO: Self;
    /// The nearest value of this type (round to nearest, ties to even).
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
}

/// The word length the coefficients are stored in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// IEEE double (53-bit significand).
    F64,
    /// IEEE single (24-bit significand).
    F32,
    /// 32-bit fixed point, Q(m).(31 − m) with m the integer bits the largest coefficient of
    /// its block needs (one binary point per section or matrix): analysis only.
    Q31,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
            Precision::Q31 => "q31",
        }
    }

    /// The nearest representable value of `v` when `scale_max` is the largest magnitude of
    /// its block (which sets the binary point of Q31).
    pub fn round(self, v: f64, scale_max: f64) -> f64 {
        match self {
            Precision::F64 => v,
            Precision::F32 => v as f32 as f64,
            Precision::Q31 => {
                let lsb = q31_lsb(scale_max);
                (v / lsb).round() * lsb
            }
        }
    }
}

/// The weight of the least significant bit of a Q(m).(31 − m) word whose range covers
/// `max_abs` (m ≥ 0 integer bits, sign bit apart).
pub fn q31_lsb(max_abs: f64) -> f64 {
    let m = if max_abs > 0.0 {
        // the smallest m with max_abs < 2^m, at least 0
        (max_abs.log2().floor() as i32 + 1).max(0)
    } else {
        0
    };
    2f64.powi(m - 31)
}

/// The rounding of a whole block: every entry rounded with the block's own binary point.
pub fn round_block(p: Precision, values: &mut [f64]) {
    let max = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for v in values {
        *v = p.round(*v, max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn q31_keeps_31_fraction_bits_below_one_and_fewer_above() {
        assert_eq!(q31_lsb(0.9), 2f64.powi(-31));
        assert_eq!(q31_lsb(1.5), 2f64.powi(-30));
        assert_eq!(q31_lsb(2.0), 2f64.powi(-29));
        let mut b = [0.3, -1.7, 1e-12];
        round_block(Precision::Q31, &mut b);
        assert_eq!(b[2], 0.0, "below the block's lsb");
        assert!((b[0] - 0.3).abs() <= 2f64.powi(-31));
        assert_eq!(Precision::F32.round(0.1, 1.0), 0.1f32 as f64);
    }
}
