//! How a controller's linear law is laid out in arithmetic: the realizations the generated C
//! can use, built from the controller file, with their coefficients rounded to a word length
//! and, for the analysis, the exact f64 state space those rounded coefficients implement.
//!
//! - `ss`: the dense state space the Rust controller steps (each reference loop the cascade
//!   of its factors' Tustin sections, `TransferFunction::tustin_cascade`; a `[state_space]`
//!   law as given). In f64 the generated C computes what `levsim-controller` computes.
//! - `sos`: each factor's Tustin section as a first- or second-order section in transposed
//!   direct form II, y = b0 u + s0, s_i = (b_{i+1} u − a_{i+1} y) + s_{i+1}.
//! - `delta`: each section (or the whole `[state_space]` law) in the increment (delta
//!   operator) form x ← x + E x + F u with E = A − I computed without cancellation, so a
//!   pole near z = 1 is stored as its small distance from 1 rather than as 1 − ε.
//! - `direct`: each loop as one polynomial ratio (the product of its sections) in
//!   transposed direct form II, the textbook form whose roots near z = 1 move by ~√ε.
use levsim_control::closed_loop::MimoController;
use levsim_control::config::Loops;
use levsim_control::lti::{DiscreteSs, TransferFunction};
use levsim_control::state_space::{InputSpace, OutputSpace};
use nalgebra::DMatrix;

use super::real::{round_block, Precision};

/// A realization of the law (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Realization {
    Ss,
    Sos,
    Delta,
    Direct,
}

impl Realization {
    pub const ALL: [Realization; 4] = [
        Realization::Ss,
        Realization::Sos,
        Realization::Delta,
        Realization::Direct,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Realization::Ss => "ss",
            Realization::Sos => "sos",
            Realization::Delta => "delta",
            Realization::Direct => "direct",
        }
    }

    /// Whether a `[state_space]` law can be laid out this way (sections need factors).
    pub fn fits_state_space(self) -> bool {
        matches!(self, Realization::Ss | Realization::Delta)
    }
}

impl std::str::FromStr for Realization {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Realization::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| format!("unknown realization `{s}` (ss, sos, delta or direct)"))
    }
}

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

/// One SISO transfer function (a reference loop or the lateral compensator) realized.
#[derive(Debug, Clone, PartialEq)]
pub enum Chain {
    Dense(Dense),
    Sos { gain: f64, sections: Vec<Df2t> },
    Delta { gain: f64, sections: Vec<Increment> },
    Direct(Df2t),
}

/// The law realized: the reference loops of Fig. 8, or a `[state_space]` law.
// one per controller, built once: the variants' sizes do not matter
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Law {
    Loops {
        /// G_z, G_φ, G_θ.
        g: [Chain; 3],
        lateral: Chain,
        g_x: f64,
        g_y: f64,
    },
    StateSpace {
        form: MimoForm,
        input: InputSpace,
        output: OutputSpace,
    },
}

/// A `[state_space]` law's layout.
#[derive(Debug, Clone, PartialEq)]
pub enum MimoForm {
    Dense(Dense),
    Increment(Increment),
}

fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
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
fn tustin_section(num: &[f64], den: &[f64], ts: f64) -> Df2t {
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
fn increment_section(tf: &TransferFunction, ts: f64) -> Increment {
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

impl Chain {
    /// `tf` at period `ts` in realization `r`.
    pub fn new(tf: &TransferFunction, ts: f64, r: Realization) -> Self {
        let section = |f: &levsim_control::lti::Factor| TransferFunction {
            gain: 1.0,
            factors: vec![f.clone()],
        };
        match r {
            Realization::Ss => {
                let d = tf.tustin_cascade(ts);
                Chain::Dense(Dense {
                    a: d.a,
                    b: d.b,
                    c: d.c,
                    d: d.d,
                })
            }
            Realization::Sos => Chain::Sos {
                gain: tf.gain,
                sections: tf
                    .factors
                    .iter()
                    .map(|f| tustin_section(&f.num, &f.den, ts))
                    .collect(),
            },
            Realization::Delta => Chain::Delta {
                gain: tf.gain,
                sections: tf
                    .factors
                    .iter()
                    .map(|f| increment_section(&section(f), ts))
                    .collect(),
            },
            Realization::Direct => {
                let mut b = vec![tf.gain];
                let mut a = vec![1.0];
                for f in &tf.factors {
                    let s = tustin_section(&f.num, &f.den, ts);
                    b = poly_mul(&b, &s.b);
                    a = poly_mul(&a, &[&[1.0][..], &s.a].concat());
                }
                Chain::Direct(Df2t {
                    b,
                    a: a[1..].to_vec(),
                })
            }
        }
    }

    /// Number of states.
    pub fn states(&self) -> usize {
        match self {
            Chain::Dense(d) => d.a.nrows(),
            Chain::Sos { sections, .. } => sections.iter().map(|s| s.a.len()).sum(),
            Chain::Delta { sections, .. } => sections.iter().map(|s| s.e.nrows()).sum(),
            Chain::Direct(p) => p.a.len(),
        }
    }

    /// The same chain with every coefficient rounded to `p` (each matrix, section or
    /// polynomial a block with its own binary point for Q31).
    pub fn rounded(&self, p: Precision) -> Self {
        let g = |v: f64| p.round(v, v.abs());
        match self {
            Chain::Dense(d) => Chain::Dense(d.rounded(p)),
            Chain::Sos { gain, sections } => Chain::Sos {
                gain: g(*gain),
                sections: sections.iter().map(|s| s.rounded(p)).collect(),
            },
            Chain::Delta { gain, sections } => Chain::Delta {
                gain: g(*gain),
                sections: sections.iter().map(|s| s.rounded(p)).collect(),
            },
            Chain::Direct(s) => Chain::Direct(s.rounded(p)),
        }
    }

    /// The f64 state space these coefficients implement.
    pub fn to_discrete(&self) -> DiscreteSs {
        match self {
            Chain::Dense(d) => d.to_discrete(),
            Chain::Sos { gain, sections } => sections
                .iter()
                .fold(DiscreteSs::gain(*gain), |acc, s| acc.then(&s.to_discrete())),
            Chain::Delta { gain, sections } => sections
                .iter()
                .fold(DiscreteSs::gain(*gain), |acc, s| acc.then(&s.to_discrete())),
            Chain::Direct(s) => s.to_discrete(),
        }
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

    /// The controllable canonical realization of the ratio (as `TransferFunction::state_space`
    /// does in s).
    pub fn to_discrete(&self) -> DiscreteSs {
        let n = self.a.len();
        let b0 = self.b[0];
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, 1);
        let mut c = DMatrix::zeros(1, n);
        if n > 0 {
            for i in 0..n - 1 {
                a[(i, i + 1)] = 1.0;
            }
            for j in 0..n {
                a[(n - 1, j)] = -self.a[n - 1 - j];
                c[(0, j)] = self.b[n - j] - b0 * self.a[n - 1 - j];
            }
            b[(n - 1, 0)] = 1.0;
        }
        DiscreteSs::new(a, b, c, DMatrix::from_element(1, 1, b0))
    }
}

impl MimoForm {
    pub fn states(&self) -> usize {
        match self {
            MimoForm::Dense(d) => d.a.nrows(),
            MimoForm::Increment(i) => i.e.nrows(),
        }
    }
}

impl Law {
    /// The law of a controller file at `ts` in realization `r`.
    pub fn new(
        loops: &Loops,
        state_space: Option<&DiscreteSs>,
        spaces: (InputSpace, OutputSpace),
        ts: f64,
        r: Realization,
    ) -> Self {
        match state_space {
            None => Law::Loops {
                g: [&loops.g_z, &loops.g_phi, &loops.g_theta].map(|g| Chain::new(g, ts, r)),
                lateral: Chain::new(&loops.lateral, ts, r),
                g_x: loops.g_x,
                g_y: loops.g_y,
            },
            Some(k) => Law::StateSpace {
                form: match r {
                    Realization::Delta => MimoForm::Increment(Increment::of(k)),
                    _ => MimoForm::Dense(Dense {
                        a: k.a.clone(),
                        b: k.b.clone(),
                        c: k.c.clone(),
                        d: k.d.clone(),
                    }),
                },
                input: spaces.0,
                output: spaces.1,
            },
        }
    }

    pub fn rounded(&self, p: Precision) -> Self {
        match self {
            Law::Loops {
                g,
                lateral,
                g_x,
                g_y,
            } => Law::Loops {
                g: g.clone().map(|c| c.rounded(p)),
                lateral: lateral.rounded(p),
                g_x: p.round(*g_x, g_x.abs()),
                g_y: p.round(*g_y, g_y.abs()),
            },
            Law::StateSpace {
                form,
                input,
                output,
            } => Law::StateSpace {
                form: match form {
                    MimoForm::Dense(d) => MimoForm::Dense(d.rounded(p)),
                    MimoForm::Increment(i) => MimoForm::Increment(i.rounded(p)),
                },
                input: *input,
                output: *output,
            },
        }
    }

    /// The law these coefficients implement, as one MIMO system for the loop analyses.
    pub fn to_mimo(&self, cancels_feedthrough: bool) -> MimoController {
        let mut k = match self {
            Law::Loops {
                g,
                lateral,
                g_x,
                g_y,
            } => MimoController::from_sections(
                &g.clone().map(|c| c.to_discrete()),
                &lateral.to_discrete(),
                *g_x,
                *g_y,
            ),
            Law::StateSpace {
                form,
                input,
                output,
            } => {
                let d = match form {
                    MimoForm::Dense(d) => d.to_discrete(),
                    MimoForm::Increment(i) => i.to_discrete(),
                };
                MimoController {
                    a: d.a,
                    b: d.b,
                    c: d.c,
                    d: d.d,
                    input: *input,
                    output: *output,
                    cancels_feedthrough,
                }
            }
        };
        k.cancels_feedthrough = cancels_feedthrough;
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_control::config::tilt_compensator;

    /// Every realization of the tilt compensator (eq. 15) has its frequency response in f64;
    /// the direct form only well above the poles' cluster near z = 1: its expanded
    /// polynomial, even in f64, is 4e-4 off at 0.05 rad/s and 4e-7 at 30 rad/s (the
    /// cluster's (2.5e-4)^4 against coefficients of order 6), the failure the word-length
    /// analysis measures.
    #[test]
    fn every_realization_implements_the_tustin_map() {
        let ts = 200e-6;
        let g = tilt_compensator(5.0);
        let want = g.tustin_cascade(ts);
        for r in Realization::ALL {
            let got = Chain::new(&g, ts, r).to_discrete();
            let low = if r == Realization::Direct {
                700.0
            } else {
                0.05
            };
            for w in [0.05, 1.0, 30.0, 700.0, 9000.0]
                .into_iter()
                .filter(|&w| w >= low)
            {
                let (a, b) = (got.response(w, ts), want.response(w, ts));
                assert!(
                    (a - b).norm() < 1e-7 * b.norm(),
                    "{r:?} at {w} rad/s: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn the_loops_as_sections_are_the_reference_mimo_law() {
        let ts = 200e-6;
        let loops = Loops::default();
        let want = MimoController::new(&loops, ts);
        let got = Law::new(
            &loops,
            None,
            (InputSpace::Decoupled, OutputSpace::Decoupled),
            ts,
            Realization::Ss,
        )
        .to_mimo(true);
        assert_eq!(got.a, want.a);
        assert_eq!(got.b, want.b);
        assert_eq!(got.c, want.c);
        assert_eq!(got.d, want.d);
    }
}
