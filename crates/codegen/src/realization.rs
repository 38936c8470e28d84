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

use super::forms::{increment_section, poly_mul, tustin_section, Dense, Df2t, Increment};
use super::real::Precision;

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
