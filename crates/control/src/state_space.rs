//! A controller of any structure: a MIMO state-space law from the decoupled outputs v (or
//! the measurements ζ) to the decoupled inputs [u_z, u_φ, u_θ] (or the DAC inputs u1–u4),
//! given discrete at the plant's period or continuous with its discretization
//! (docs/writing-your-own-controller.md, "A state-space controller").
//!
//! The law acts on the deviation from the set point, y = v − r (or ζ − ζ_trim), with
//! negative feedback built in: u = K y. The matrices are stepped in the realization the
//! file gives; `levsim controller export` writes cascades of first- and second-order
//! sections, accurate in f64 with poles near z = 1.
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::decoupling::{m_matrix, n_matrix};
use super::lti::{ContinuousSs, DiscreteSs, LtiError};

/// Most states a state-space controller may have (the step costs n² multiply-adds).
pub const MAX_STATES: usize = 256;

/// What the law reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputSpace {
    /// The decoupled outputs minus their set points, v − r = [z, φ, θ, x, y] (5).
    #[default]
    Decoupled,
    /// The measurements after offset (and feedthrough) removal, ζ − ζ_trim (6).
    Zeta,
}

impl InputSpace {
    /// Number of inputs of the law.
    pub fn channels(self) -> usize {
        match self {
            InputSpace::Decoupled => 5,
            InputSpace::Zeta => 6,
        }
    }

    /// The map from ζ − ζ_trim to the law's input: M (eq. 13) or the identity.
    pub fn map(self) -> DMatrix<f64> {
        match self {
            InputSpace::Decoupled => m_matrix(),
            InputSpace::Zeta => DMatrix::identity(6, 6),
        }
    }

    /// The names of the law's inputs.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            InputSpace::Decoupled => &["v_z", "v_phi", "v_theta", "v_x", "v_y"],
            InputSpace::Zeta => &["zeta1", "zeta2", "zeta3", "zeta4", "zeta5", "zeta6"],
        }
    }
}

/// What the law drives.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputSpace {
    /// The decoupled inputs [u_z, u_φ, u_θ] (3), recoupled by N (eq. 13).
    #[default]
    Decoupled,
    /// The DAC deviations from the trim, u1–u4 − ū (4).
    Dac,
}

impl OutputSpace {
    /// Number of outputs of the law.
    pub fn channels(self) -> usize {
        match self {
            OutputSpace::Decoupled => 3,
            OutputSpace::Dac => 4,
        }
    }

    /// The map from the law's output to the DAC deviations: N (eq. 13) or the identity.
    pub fn map(self) -> DMatrix<f64> {
        match self {
            OutputSpace::Decoupled => n_matrix(),
            OutputSpace::Dac => DMatrix::identity(4, 4),
        }
    }

    /// The names of the law's outputs.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            OutputSpace::Decoupled => &["u_z", "u_phi", "u_theta"],
            OutputSpace::Dac => &["u1", "u2", "u3", "u4"],
        }
    }
}

/// Whether the matrices are discrete at `ts_s` or continuous.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Domain {
    #[default]
    Discrete,
    Continuous,
}

/// How a continuous law is discretized at the plant's period.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Discretization {
    /// Bilinear, s = (2/ts)(z − 1)/(z + 1), exact at `prewarp_hz` when given.
    #[default]
    Tustin,
    /// Zero-order hold on the input (matrix exponential).
    Zoh,
}

/// The `[state_space]` table of a controller file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpaceSpec {
    #[serde(default)]
    pub input: InputSpace,
    #[serde(default)]
    pub output: OutputSpace,
    #[serde(default)]
    pub domain: Domain,
    /// Discrete: the period the matrices are for (s); it must be the plant's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ts_s: Option<f64>,
    /// Continuous: how to discretize.
    #[serde(default)]
    pub discretization: Discretization,
    /// Tustin: the frequency (Hz) the map keeps exact, below the Nyquist frequency.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prewarp_hz: Option<f64>,
    /// A (n × n), B (n × inputs), C (outputs × n), D (outputs × inputs), by rows.
    #[serde(default)]
    pub a: Vec<Vec<f64>>,
    #[serde(default)]
    pub b: Vec<Vec<f64>>,
    #[serde(default)]
    pub c: Vec<Vec<f64>>,
    pub d: Vec<Vec<f64>>,
}

/// Why a `[state_space]` table cannot be used; the field is named.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StateSpaceError {
    #[error("state_space.{0}: {1}")]
    Shape(&'static str, String),
    #[error("state_space.{0}: a value is not finite")]
    NotFinite(&'static str),
    #[error("state_space: {0} states; at most {MAX_STATES} are supported")]
    TooLarge(usize),
    #[error("state_space.ts_s: a discrete law needs the period it was designed for (s)")]
    MissingPeriod,
    #[error("state_space.ts_s = {designed} s, but the plant samples at {plant} s")]
    WrongPeriod { designed: f64, plant: f64 },
    #[error("state_space.prewarp_hz = {0} must be in (0, the Nyquist frequency {1} Hz)")]
    Prewarp(f64, f64),
    #[error("state_space.{0} applies to a continuous law only (domain = \"continuous\")")]
    ContinuousOnly(&'static str),
    #[error("state_space: {0}")]
    Tustin(#[from] LtiError),
    #[error("state_space: the zero-order-hold map is not finite (A too large for ts)")]
    Zoh,
}

fn matrix(
    field: &'static str,
    rows: &[Vec<f64>],
    shape: (usize, usize),
) -> Result<DMatrix<f64>, StateSpaceError> {
    let (r, c) = shape;
    // an empty table stands for the r × 0 or 0 × c matrix of a law without states
    if rows.is_empty() && (r == 0 || c == 0) {
        return Ok(DMatrix::zeros(r, c));
    }
    if rows.len() != r || rows.iter().any(|row| row.len() != c) {
        let got: Vec<usize> = rows.iter().map(Vec::len).collect();
        return Err(StateSpaceError::Shape(
            field,
            format!(
                "must be {r} × {c}; got {} rows of lengths {got:?}",
                rows.len()
            ),
        ));
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(StateSpaceError::NotFinite(field));
    }
    Ok(DMatrix::from_fn(r, c, |i, j| rows[i][j]))
}

impl StateSpaceSpec {
    /// The law's matrices as given, checked against its input and output spaces.
    pub fn matrices(&self) -> Result<ContinuousSs, StateSpaceError> {
        let n = self.a.len();
        if n > MAX_STATES {
            return Err(StateSpaceError::TooLarge(n));
        }
        let (ni, no) = (self.input.channels(), self.output.channels());
        Ok(ContinuousSs {
            a: matrix("a", &self.a, (n, n))?,
            b: matrix("b", &self.b, (n, ni))?,
            c: matrix("c", &self.c, (no, n))?,
            d: matrix("d", &self.d, (no, ni))?,
        })
    }

    /// Everything checkable without the plant's period.
    pub fn validate(&self) -> Result<(), StateSpaceError> {
        self.matrices()?;
        if self.domain == Domain::Discrete {
            if self.ts_s.is_none_or(|t| !(t.is_finite() && t > 0.0)) {
                return Err(StateSpaceError::MissingPeriod);
            }
            if self.prewarp_hz.is_some() {
                return Err(StateSpaceError::ContinuousOnly("prewarp_hz"));
            }
            if self.discretization != Discretization::Tustin {
                return Err(StateSpaceError::ContinuousOnly("discretization"));
            }
        }
        Ok(())
    }

    /// The law at the plant's period `ts` (s), its state at zero.
    pub fn discretize(&self, ts: f64) -> Result<DiscreteSs, StateSpaceError> {
        self.validate()?;
        let m = self.matrices()?;
        match self.domain {
            Domain::Discrete => {
                let designed = self.ts_s.unwrap_or(f64::NAN);
                if (designed - ts).abs() > 1e-9 * ts {
                    return Err(StateSpaceError::WrongPeriod {
                        designed,
                        plant: ts,
                    });
                }
                Ok(DiscreteSs::new(m.a, m.b, m.c, m.d))
            }
            Domain::Continuous => match self.discretization {
                Discretization::Tustin => {
                    let t = self.tustin_period(ts)?;
                    m.check_tustin(t, "state_space")?;
                    Ok(m.tustin(t))
                }
                Discretization::Zoh => zoh(&m, ts),
            },
        }
    }

    /// The period the Tustin formulas use: ts, or with prewarping at ω_p the T' with
    /// 2/T' = ω_p / tan(ω_p ts / 2), so the map is exact at ω_p.
    fn tustin_period(&self, ts: f64) -> Result<f64, StateSpaceError> {
        let Some(f) = self.prewarp_hz else {
            return Ok(ts);
        };
        let nyquist = 0.5 / ts;
        if !(f.is_finite() && f > 0.0 && f < nyquist) {
            return Err(StateSpaceError::Prewarp(f, nyquist));
        }
        let w = 2.0 * std::f64::consts::PI * f;
        Ok(2.0 * (w * ts / 2.0).tan() / w)
    }
}

/// Zero-order-hold discretization: exp([[A, B], [0, 0]]·ts) = [[Φ, Γ], [0, I]].
fn zoh(m: &ContinuousSs, ts: f64) -> Result<DiscreteSs, StateSpaceError> {
    let (n, ni) = (m.a.nrows(), m.b.ncols());
    let mut big = DMatrix::zeros(n + ni, n + ni);
    big.view_mut((0, 0), (n, n)).copy_from(&(&m.a * ts));
    big.view_mut((0, n), (n, ni)).copy_from(&(&m.b * ts));
    let e = big.exp();
    if e.iter().any(|v| !v.is_finite()) {
        return Err(StateSpaceError::Zoh);
    }
    let phi = e.view((0, 0), (n, n)).into_owned();
    let gamma = e.view((0, n), (n, ni)).into_owned();
    Ok(DiscreteSs::new(phi, gamma, m.c.clone(), m.d.clone()))
}

/// Writes a discrete law as a `[state_space]` table at period `ts`.
pub fn discrete_spec(
    k: &DiscreteSs,
    input: InputSpace,
    output: OutputSpace,
    ts: f64,
) -> StateSpaceSpec {
    let rows = levsim_base::numerics::matrix_rows;
    StateSpaceSpec {
        input,
        output,
        domain: Domain::Discrete,
        ts_s: Some(ts),
        discretization: Discretization::Tustin,
        prewarp_hz: None,
        a: rows(&k.a),
        b: rows(&k.b),
        c: rows(&k.c),
        d: rows(&k.d),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Complex;

    fn first_order(domain: Domain, disc: Discretization) -> StateSpaceSpec {
        // continuous: 100/(s + 100) from v_z to u_z
        let mut b = vec![vec![0.0; 5]];
        b[0][0] = 100.0;
        StateSpaceSpec {
            input: InputSpace::Decoupled,
            output: OutputSpace::Decoupled,
            domain,
            ts_s: None,
            discretization: disc,
            prewarp_hz: None,
            a: vec![vec![-100.0]],
            b,
            c: vec![vec![1.0], vec![0.0], vec![0.0]],
            d: vec![vec![0.0; 5]; 3],
        }
    }

    fn h(k: &DiscreteSs, w: f64, ts: f64) -> Complex<f64> {
        let r = levsim_base::numerics::discrete_response(&k.a, &k.b, &k.c, w, ts).unwrap();
        r[(0, 0)] + k.d[(0, 0)]
    }

    #[test]
    fn zoh_and_tustin_discretize_a_lag_as_their_formulas_say() {
        let ts = 200e-6;
        let z = first_order(Domain::Continuous, Discretization::Zoh)
            .discretize(ts)
            .unwrap();
        let p = (-100.0f64 * ts).exp();
        assert!((z.a[(0, 0)] - p).abs() < 1e-15);
        assert!((z.b[(0, 0)] - (1.0 - p)).abs() < 1e-13);
        let mut s = first_order(Domain::Continuous, Discretization::Tustin);
        let t = s.discretize(ts).unwrap();
        let want = (1.0 - 100.0 * ts / 2.0) / (1.0 + 100.0 * ts / 2.0);
        assert!((t.a[(0, 0)] - want).abs() < 1e-15);
        // prewarped at 1 kHz, the map is exact there
        s.prewarp_hz = Some(1000.0);
        let t = s.discretize(ts).unwrap();
        let w = 2.0 * std::f64::consts::PI * 1000.0;
        let exact = Complex::new(100.0, 0.0) / Complex::new(100.0, w);
        assert!((h(&t, w, ts) - exact).norm() < 1e-12, "{}", h(&t, w, ts));
    }

    #[test]
    fn shapes_periods_and_values_are_checked_with_the_field_named() {
        let ts = 200e-6;
        let mut s = first_order(Domain::Discrete, Discretization::Tustin);
        assert_eq!(
            s.discretize(ts).unwrap_err(),
            StateSpaceError::MissingPeriod
        );
        s.ts_s = Some(1e-4);
        assert!(matches!(
            s.discretize(ts),
            Err(StateSpaceError::WrongPeriod { .. })
        ));
        s.ts_s = Some(ts);
        s.discretize(ts).expect("discrete at ts");
        s.b[0].pop();
        let e = s.discretize(ts).unwrap_err().to_string();
        assert!(e.contains("state_space.b") && e.contains("1 × 5"), "{e}");
        let mut s = first_order(Domain::Discrete, Discretization::Tustin);
        s.ts_s = Some(ts);
        s.d[2][4] = f64::NAN;
        assert_eq!(s.validate(), Err(StateSpaceError::NotFinite("d")));
        let mut s = first_order(Domain::Continuous, Discretization::Tustin);
        s.prewarp_hz = Some(2500.0);
        assert!(matches!(s.validate(), Ok(())));
        assert!(matches!(
            s.discretize(ts),
            Err(StateSpaceError::Prewarp(..))
        ));
        // a pure gain has no states: empty a, b and c
        let g = StateSpaceSpec {
            a: vec![],
            b: vec![],
            c: vec![],
            ts_s: Some(ts),
            ..first_order(Domain::Discrete, Discretization::Tustin)
        };
        assert_eq!(g.discretize(ts).expect("gain").a.nrows(), 0);
    }
}
