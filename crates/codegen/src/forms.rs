//! The three layouts of linear arithmetic a realization is built from (super::realization):
//! a dense state space, the delta-operator increment form, and a polynomial ratio in
//! transposed direct form II; each with its coefficients rounded to a word length and the
//! f64 state space the rounded coefficients implement. And the Tustin sections of one
//! factor in the last two forms.
use levsim_control::lti::{DiscreteSs, TransferFunction};
use nalgebra::DMatrix;

use super::real::{round_block, Precision};

/// x[k+1] = A x + B u, y = C x + D u.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

/// The increment form x[k+1] = x + E x + F u, y = C x + D u (E = A − I).
#[derive(Debug, Clone, PartialEq)]
pub struct Increment {
    pub e: DMatrix<f64>,
    pub f: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

/// A ratio of polynomials in z, b0 z^n + … + b_n over z^n + a_1 z^(n−1) + … + a_n, in
/// transposed direct form II (`b` has n + 1 entries, `a` holds a_1…a_n).
#[derive(Debug, Clone, PartialEq)]
pub struct Df2t {
    pub b: Vec<f64>,
    pub a: Vec<f64>,
}

pub(crate) fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut r = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            r[i + j] += x * y;
        }
    }
    r
}

/// (z − 1)^k (z + 1)^(n − k), highest power first.
fn bilinear_basis(k: usize, n: usize) -> Vec<f64> {
    let mut p = vec![1.0];
    for _ in 0..k {
        p = poly_mul(&p, &[1.0, -1.0]);
    }
    for _ in k..n {
        p = poly_mul(&p, &[1.0, 1.0]);
    }
    p
}

/// The Tustin map of num(s)/den(s), s = K (z − 1)/(z + 1), K = 2/ts, as a ratio in z of
/// the denominator's degree, normalized to a monic denominator (eq. 14–16's factors are
/// first and second order).
pub(crate) fn tustin_section(num: &[f64], den: &[f64], ts: f64) -> Df2t {
    let n = den.len() - 1;
    let k = 2.0 / ts;
    let in_z = |p: &[f64]| {
        // p's coefficient of s^j is p[len − 1 − j]
        let mut out = vec![0.0; n + 1];
        for (i, c) in p.iter().rev().enumerate() {
            let term = bilinear_basis(i, n);
            let w = c * k.powi(i as i32);
            for (o, t) in out.iter_mut().zip(term) {
                *o += w * t;
            }
        }
        out
    };
    let (b, a) = (in_z(num), in_z(den));
    let a0 = a[0];
    Df2t {
        b: b.iter().map(|v| v / a0).collect(),
        a: a[1..].iter().map(|v| v / a0).collect(),
    }
}

/// The increment form of one factor's Tustin section: with M = (I − A_c ts/2)⁻¹ the Tustin
/// map is A = M (I + A_c ts/2), so A − I = M A_c ts exactly; B, C, D as the Tustin map's.
pub(crate) fn increment_section(tf: &TransferFunction, ts: f64) -> Increment {
    let cs = tf.state_space();
    let n = cs.a.nrows();
    let d = cs.tustin(ts);
    let i = DMatrix::<f64>::identity(n, n);
    let m = (&i - &cs.a * (ts / 2.0))
        .try_inverse()
        .unwrap_or_else(|| DMatrix::from_element(n, n, f64::NAN));
    Increment {
        e: &m * &cs.a * ts,
        f: d.b,
        c: d.c,
        d: d.d,
    }
}

fn rounded_matrix(p: Precision, m: &DMatrix<f64>) -> DMatrix<f64> {
    let mut v: Vec<f64> = m.iter().copied().collect();
    round_block(p, &mut v);
    DMatrix::from_vec(m.nrows(), m.ncols(), v)
}

impl Dense {
    pub fn rounded(&self, p: Precision) -> Self {
        Self {
            a: rounded_matrix(p, &self.a),
            b: rounded_matrix(p, &self.b),
            c: rounded_matrix(p, &self.c),
            d: rounded_matrix(p, &self.d),
        }
    }

    pub fn to_discrete(&self) -> DiscreteSs {
        DiscreteSs::new(
            self.a.clone(),
            self.b.clone(),
            self.c.clone(),
            self.d.clone(),
        )
    }
}

impl Increment {
    /// The increment form of a discrete law (E = A − I in f64).
    pub fn of(d: &DiscreteSs) -> Self {
        let n = d.a.nrows();
        Self {
            e: &d.a - DMatrix::<f64>::identity(n, n),
            f: d.b.clone(),
            c: d.c.clone(),
            d: d.d.clone(),
        }
    }

    pub fn rounded(&self, p: Precision) -> Self {
        Self {
            e: rounded_matrix(p, &self.e),
            f: rounded_matrix(p, &self.f),
            c: rounded_matrix(p, &self.c),
            d: rounded_matrix(p, &self.d),
        }
    }

    pub fn to_discrete(&self) -> DiscreteSs {
        let n = self.e.nrows();
        DiscreteSs::new(
            DMatrix::<f64>::identity(n, n) + &self.e,
            self.f.clone(),
            self.c.clone(),
            self.d.clone(),
        )
    }
}

impl Df2t {
    pub fn rounded(&self, p: Precision) -> Self {
        let (mut b, mut a) = (self.b.clone(), self.a.clone());
        round_block(p, &mut b);
        round_block(p, &mut a);
        Self { b, a }
    }

    /// The controllable canonical realization of the ratio: `TransferFunction::state_space`'s
    /// companion form, which is algebra on the coefficients whatever the variable (s or z).
    pub fn to_discrete(&self) -> DiscreteSs {
        let ratio = TransferFunction {
            gain: 1.0,
            factors: vec![levsim_control::lti::Factor {
                num: self.b.clone(),
                den: [&[1.0][..], &self.a].concat(),
            }],
        };
        let c = ratio.state_space();
        DiscreteSs::new(c.a, c.b, c.c, c.d)
    }
}
