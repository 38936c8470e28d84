//! The 4-pole Butterworth smoothing and anti-alias filters (Fig. 3), unity DC gain.
//!
//! Two cascaded sections in normalized form, states [y1, v1, y2, v2] with
//! ẏ = ω v, v̇ = ω(in − y) − (ω/Q) v, so every state is in volts.
use nalgebra::{SMatrix, SVector};

pub type Mat4 = SMatrix<f64, 4, 4>;
pub type Vec4 = SVector<f64, 4>;

/// A 4-pole Butterworth low-pass (A, B, C, 0).
#[derive(Debug, Clone, Copy)]
pub struct Butterworth4 {
    pub a: Mat4,
    pub b: Vec4,
    /// Output row: y2.
    pub c: Vec4,
}

impl Butterworth4 {
    pub fn new(corner_hz: f64) -> Self {
        let w = 2.0 * std::f64::consts::PI * corner_hz;
        let q1 = 1.0 / (2.0 * (std::f64::consts::PI / 8.0).cos());
        let q2 = 1.0 / (2.0 * (3.0 * std::f64::consts::PI / 8.0).cos());
        #[rustfmt::skip]
        let a = Mat4::new(
            0.0, w, 0.0, 0.0,
            -w, -w / q1, 0.0, 0.0,
            0.0, 0.0, 0.0, w,
            w, 0.0, -w, -w / q2,
        );
        Self {
            a,
            b: Vec4::new(0.0, w, 0.0, 0.0),
            c: Vec4::new(0.0, 0.0, 1.0, 0.0),
        }
    }

    /// State derivative for input `input`.
    pub fn derivative(&self, x: &[f64], input: f64) -> [f64; 4] {
        let xv = Vec4::from_column_slice(x);
        let d = self.a * xv + self.b * input;
        [d[0], d[1], d[2], d[3]]
    }

    /// The DC steady state for a constant input.
    pub fn steady_state(input: f64) -> [f64; 4] {
        [input, 0.0, input, 0.0]
    }

    /// Output for a state.
    pub fn output(x: &[f64]) -> f64 {
        x[2]
    }

    /// Frequency response at s.
    pub fn response(&self, s: nalgebra::Complex<f64>) -> nalgebra::Complex<f64> {
        let w = self.b[1];
        let q1 = w / -self.a[(1, 1)];
        let q2 = w / -self.a[(3, 3)];
        let sec = |q: f64| w * w / (s * s + s * (w / q) + w * w);
        sec(q1) * sec(q2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Complex;

    #[test]
    fn butterworth_has_unity_dc_and_minus_3db_at_corner() {
        let f = Butterworth4::new(1e3);
        // DC gain from the state space: −C A⁻¹ B
        let dc = -(f.c.transpose() * f.a.try_inverse().unwrap() * f.b)[0];
        assert!((dc - 1.0).abs() < 1e-12);
        let h = f.response(Complex::new(0.0, 2.0 * std::f64::consts::PI * 1e3));
        assert!((h.norm() - 0.5f64.sqrt()).abs() < 1e-12);
        // 4 poles: −80 dB/decade
        let h10 = f.response(Complex::new(0.0, 2.0 * std::f64::consts::PI * 1e4));
        assert!((h10.norm() - 1e-4).abs() < 2e-6);
    }
}
