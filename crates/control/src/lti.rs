//! Linear time-invariant building blocks: transfer functions as products of rational
//! factors, their state-space realization and the Tustin (bilinear) discretization.
use nalgebra::{Complex, DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// One rational factor num(s)/den(s), coefficients from the highest power down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Factor {
    pub num: Vec<f64>,
    pub den: Vec<f64>,
}

/// gain · Π factors, a proper continuous-time SISO transfer function.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferFunction {
    pub gain: f64,
    #[serde(default)]
    pub factors: Vec<Factor>,
}

/// Why a transfer function cannot be realized.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LtiError {
    #[error("{0}: the denominator is empty or its leading coefficient is zero")]
    BadDenominator(String),
    #[error("{0}: improper (numerator degree above denominator degree)")]
    Improper(String),
    #[error("{0}: a coefficient is not finite")]
    NotFinite(String),
    #[error("{0}: a numerator is empty (write [0.0] for a zero factor)")]
    EmptyNumerator(String),
    #[error("{0}: the order is {1}; at most {MAX_ORDER} is supported")]
    TooLarge(String, usize),
    #[error("{0}: a pole at s = 2/ts = {1} rad/s makes the Tustin map singular (I − A·ts/2 has no inverse); move the pole or change ts")]
    TustinSingular(String, f64),
}

/// Largest total order (sum of the factors' denominator degrees) of a transfer function.
pub const MAX_ORDER: usize = 64;

fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut r = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            r[i + j] += x * y;
        }
    }
    r
}

fn poly_eval(p: &[f64], s: Complex<f64>) -> Complex<f64> {
    p.iter().fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
}

impl TransferFunction {
    /// A pure gain.
    pub fn gain(k: f64) -> Self {
        Self {
            gain: k,
            factors: vec![],
        }
    }

    /// Whether this is the unit gain (no factors).
    pub fn is_unity(&self) -> bool {
        self.gain == 1.0 && self.factors.is_empty()
    }

    /// Numerator and denominator polynomials of the product.
    pub fn polynomials(&self) -> (Vec<f64>, Vec<f64>) {
        let mut num = vec![self.gain];
        let mut den = vec![1.0];
        for f in &self.factors {
            num = poly_mul(&num, &f.num);
            den = poly_mul(&den, &f.den);
        }
        (num, den)
    }

    /// Check that every factor is finite and proper; `name` goes into the message.
    pub fn validate(&self, name: &str) -> Result<(), LtiError> {
        if !self.gain.is_finite() {
            return Err(LtiError::NotFinite(name.into()));
        }
        let order: usize = self
            .factors
            .iter()
            .map(|f| f.den.len().max(f.num.len()).saturating_sub(1))
            .fold(0, usize::saturating_add);
        if order > MAX_ORDER {
            return Err(LtiError::TooLarge(name.into(), order));
        }
        for f in &self.factors {
            if f.num.is_empty() {
                return Err(LtiError::EmptyNumerator(name.into()));
            }
            if f.num.iter().chain(&f.den).any(|c| !c.is_finite()) {
                return Err(LtiError::NotFinite(name.into()));
            }
            if f.den.first().is_none_or(|&c| c == 0.0) {
                return Err(LtiError::BadDenominator(name.into()));
            }
            let nd = f.num.iter().skip_while(|&&c| c == 0.0).count();
            if nd > f.den.len() {
                return Err(LtiError::Improper(name.into()));
            }
        }
        Ok(())
    }

    /// G(s).
    pub fn response(&self, s: Complex<f64>) -> Complex<f64> {
        let (n, d) = self.polynomials();
        poly_eval(&n, s) / poly_eval(&d, s)
    }

    /// The Tustin map at period `ts` as a cascade of the factors' sections, each factor
    /// realized and discretized on its own (Tustin is a substitution, so the cascade is the
    /// map of the product exactly). A factor's order is that of its own polynomials (the
    /// paper's are first and second order), so a pole near z = 1 is set by two or three
    /// coefficients rather than by the expanded polynomial, whose roots near z = 1 move by
    /// √ε under rounding (docs/writing-your-own-controller.md, "Realization").
    pub fn tustin_cascade(&self, ts: f64) -> DiscreteSs {
        let mut out = DiscreteSs::gain(self.gain);
        for f in &self.factors {
            let section = TransferFunction {
                gain: 1.0,
                factors: vec![f.clone()],
            };
            out = out.then(&section.state_space().tustin(ts));
        }
        out
    }

    /// Controllable canonical realization (A, B, C, D).
    pub fn state_space(&self) -> ContinuousSs {
        let (num, den) = self.polynomials();
        let n = den.len() - 1;
        let a0 = den[0];
        let den: Vec<f64> = den.iter().map(|c| c / a0).collect();
        let mut numf = vec![0.0; n + 1];
        let off = n + 1 - num.len().min(n + 1);
        for (i, c) in num.iter().rev().take(n + 1).rev().enumerate() {
            numf[off + i] = c / a0;
        }
        let d = numf[0];
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, 1);
        let mut c = DMatrix::zeros(1, n);
        if n > 0 {
            for i in 0..n - 1 {
                a[(i, i + 1)] = 1.0;
            }
            for j in 0..n {
                a[(n - 1, j)] = -den[n - j];
                // strictly proper part: b_j − d·a_j
                c[(0, j)] = numf[n - j] - d * den[n - j];
            }
            b[(n - 1, 0)] = 1.0;
        }
        ContinuousSs {
            a,
            b,
            c,
            d: DMatrix::from_element(1, 1, d),
        }
    }
}

/// Continuous-time state space.
#[derive(Debug, Clone)]
pub struct ContinuousSs {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

impl ContinuousSs {
    /// Whether the Tustin map at period ts exists: I − A·ts/2 is invertible, i.e. no pole
    /// sits at s = 2/ts. `name` goes into the error.
    pub fn check_tustin(&self, ts: f64, name: &str) -> Result<(), LtiError> {
        let n = self.a.nrows();
        let i = DMatrix::<f64>::identity(n, n);
        match (&i - &self.a * (ts / 2.0)).try_inverse() {
            // a pole within ~1e-12 (relative) of 2/ts counts as on it: the map's gain there
            // would exceed 1e12
            Some(m) if m.iter().all(|v| v.is_finite() && v.abs() <= 1e12) => Ok(()),
            _ => Err(LtiError::TustinSingular(name.into(), 2.0 / ts)),
        }
    }

    /// Tustin (bilinear) discretization with period ts, s = (2/ts)(z − 1)/(z + 1).
    ///
    /// With a pole at s = 2/ts the map does not exist; [`Self::check_tustin`] (run at load by
    /// `ControllerConfig::check_sampling`) reports that, and here the matrices are NaN so the
    /// controller can never run on a silently replaced map.
    pub fn tustin(&self, ts: f64) -> DiscreteSs {
        let n = self.a.nrows();
        let i = DMatrix::<f64>::identity(n, n);
        let m = (&i - &self.a * (ts / 2.0))
            .try_inverse()
            .unwrap_or_else(|| DMatrix::from_element(n, n, f64::NAN));
        let a = &m * (&i + &self.a * (ts / 2.0));
        let b = &m * &self.b * ts;
        let c = &self.c * &m;
        let d = &self.d + &self.c * &m * &self.b * (ts / 2.0);
        DiscreteSs::new(a, b, c, d)
    }
}

/// Discrete-time state space with its state, x[k+1] = A x + B u, y = C x + D u.
#[derive(Debug, Clone)]
pub struct DiscreteSs {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
    pub x: DVector<f64>,
    /// Scratch for the next state (no allocation per sample).
    next: DVector<f64>,
}

impl DiscreteSs {
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>) -> Self {
        let n = a.nrows();
        Self {
            a,
            b,
            c,
            d,
            x: DVector::zeros(n),
            next: DVector::zeros(n),
        }
    }

    /// A static gain k (no state).
    pub fn gain(k: f64) -> Self {
        Self::new(
            DMatrix::zeros(0, 0),
            DMatrix::zeros(0, 1),
            DMatrix::zeros(1, 0),
            DMatrix::from_element(1, 1, k),
        )
    }

    /// The series connection: `self`, then `next` driven by its output (states of `self`
    /// first; A lower block triangular).
    pub fn then(&self, next: &DiscreteSs) -> DiscreteSs {
        let (n1, n2) = (self.a.nrows(), next.a.nrows());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, n1), (n2, n2)).copy_from(&next.a);
        a.view_mut((n1, 0), (n2, n1))
            .copy_from(&(&next.b * &self.c));
        let mut b = DMatrix::zeros(n1 + n2, self.b.ncols());
        b.view_mut((0, 0), (n1, self.b.ncols())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.b.ncols()))
            .copy_from(&(&next.b * &self.d));
        let mut c = DMatrix::zeros(next.c.nrows(), n1 + n2);
        c.view_mut((0, 0), (next.c.nrows(), n1))
            .copy_from(&(&next.d * &self.c));
        c.view_mut((0, n1), (next.c.nrows(), n2)).copy_from(&next.c);
        DiscreteSs::new(a, b, c, &next.d * &self.d)
    }

    /// One sample of a SISO system: y[k] = C x + D u, then x ← A x + B u.
    pub fn step(&mut self, u: f64) -> f64 {
        let mut y = self.d[(0, 0)] * u;
        for j in 0..self.x.len() {
            y += self.c[(0, j)] * self.x[j];
        }
        // x ← A x + B u, in place of a fresh vector
        self.next.gemv(1.0, &self.a, &self.x, 0.0);
        self.next.axpy(u, &self.b.column(0), 1.0);
        std::mem::swap(&mut self.x, &mut self.next);
        y
    }

    /// One sample of a MIMO system: `y` ← C x + D u, then x ← A x + B u (no allocation).
    /// `u` and `y` have the lengths of B's columns and C's rows.
    pub fn step_mimo(&mut self, u: &[f64], y: &mut [f64]) {
        let n = self.x.len();
        for (r, yr) in y.iter_mut().enumerate() {
            let mut acc = 0.0;
            for j in 0..n {
                acc += self.c[(r, j)] * self.x[j];
            }
            for (j, uj) in u.iter().enumerate() {
                acc += self.d[(r, j)] * uj;
            }
            *yr = acc;
        }
        for i in 0..n {
            let mut acc = 0.0;
            for j in 0..n {
                acc += self.a[(i, j)] * self.x[j];
            }
            for (j, uj) in u.iter().enumerate() {
                acc += self.b[(i, j)] * uj;
            }
            self.next[i] = acc;
        }
        std::mem::swap(&mut self.x, &mut self.next);
    }

    /// The poles: the eigenvalues of A.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        if self.a.nrows() == 0 {
            return vec![];
        }
        self.a.complex_eigenvalues().iter().copied().collect()
    }

    /// Zero the state.
    pub fn reset(&mut self) {
        self.x.fill(0.0);
    }

    /// H(z) at z = e^{jωT} of a SISO system.
    pub fn response(&self, omega_rad_s: f64, ts: f64) -> Complex<f64> {
        let n = self.a.nrows();
        let z = Complex::from_polar(1.0, omega_rad_s * ts);
        if n == 0 {
            return Complex::new(self.d[(0, 0)], 0.0);
        }
        let m = DMatrix::from_fn(n, n, |i, j| {
            (if i == j { z } else { Complex::new(0.0, 0.0) }) - Complex::new(self.a[(i, j)], 0.0)
        });
        let b = self.b.map(|v| Complex::new(v, 0.0));
        let x = m.lu().solve(&b).unwrap_or_else(|| DMatrix::zeros(n, 1));
        let cx = self.c.map(|v| Complex::new(v, 0.0)) * x;
        cx[(0, 0)] + self.d[(0, 0)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn tilt() -> TransferFunction {
        crate::config::tilt_compensator(5.0)
    }

    #[test]
    fn realization_matches_the_transfer_function() {
        let g = tilt();
        let ss = g.state_space();
        for w in [0.01, 0.3, 2.0, 40.0, 900.0] {
            let s = Complex::new(0.0, w);
            let n = ss.a.nrows();
            let m = DMatrix::from_fn(n, n, |i, j| {
                (if i == j { s } else { Complex::new(0.0, 0.0) }) - Complex::new(ss.a[(i, j)], 0.0)
            });
            let x = m.lu().solve(&ss.b.map(|v| Complex::new(v, 0.0))).unwrap();
            let h = (ss.c.map(|v| Complex::new(v, 0.0)) * x)[(0, 0)] + ss.d[(0, 0)];
            assert!(
                (h - g.response(s)).norm() < 1e-9 * g.response(s).norm(),
                "w={w}"
            );
        }
    }

    #[test]
    fn tustin_maps_the_bilinear_frequency_exactly() {
        let g = tilt();
        let ts = 200e-6;
        let d = g.state_space().tustin(ts);
        for w in [0.05, 1.0, 100.0, 3000.0] {
            let z = Complex::from_polar(1.0, w * ts);
            let s = (z - 1.0) / (z + 1.0) * (2.0 / ts);
            let expect = g.response(s);
            assert!(
                (d.response(w, ts) - expect).norm() < 1e-9 * expect.norm(),
                "w={w}"
            );
        }
    }

    #[test]
    fn step_of_first_order_lag_converges_to_dc_gain() {
        let g = TransferFunction {
            gain: 4.0,
            factors: vec![Factor {
                num: vec![200.0 * PI],
                den: vec![1.0, 200.0 * PI],
            }],
        };
        let mut d = g.state_space().tustin(200e-6);
        let mut y = 0.0;
        for _ in 0..5000 {
            y = d.step(1.0);
        }
        assert!((y - 4.0).abs() < 1e-9);
    }

    #[test]
    fn empty_numerators_huge_orders_and_a_pole_at_2_over_ts_are_errors() {
        let empty = TransferFunction {
            gain: 1.0,
            factors: vec![Factor {
                num: vec![],
                den: vec![1.0],
            }],
        };
        assert_eq!(
            empty.validate("g"),
            Err(LtiError::EmptyNumerator("g".into()))
        );
        let huge = TransferFunction {
            gain: 1.0,
            factors: vec![Factor {
                num: vec![1.0],
                den: vec![1.0; 100],
            }],
        };
        assert_eq!(huge.validate("g"), Err(LtiError::TooLarge("g".into(), 99)));
        let ts = 200e-6;
        let on_pole = TransferFunction {
            gain: 1.0,
            factors: vec![Factor {
                num: vec![1.0],
                den: vec![1.0, -2.0 / ts],
            }],
        };
        on_pole.validate("g").expect("valid as a transfer function");
        let ss = on_pole.state_space();
        assert!(matches!(
            ss.check_tustin(ts, "g"),
            Err(LtiError::TustinSingular(..))
        ));
        assert!(ss.tustin(ts).step(1.0).is_nan());
        tilt().state_space().check_tustin(ts, "g").expect("regular");
    }

    #[test]
    fn invalid_transfer_functions_are_rejected() {
        let bad = TransferFunction {
            gain: 1.0,
            factors: vec![Factor {
                num: vec![1.0, 0.0, 0.0],
                den: vec![1.0, 1.0],
            }],
        };
        assert_eq!(bad.validate("g"), Err(LtiError::Improper("g".into())));
        let bad = TransferFunction {
            gain: 1.0,
            factors: vec![Factor {
                num: vec![1.0],
                den: vec![0.0, 1.0],
            }],
        };
        assert_eq!(bad.validate("g"), Err(LtiError::BadDenominator("g".into())));
    }
}
