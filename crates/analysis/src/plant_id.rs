//! Closed-loop identification of the plant (docs/identification.md): the measured
//! frequency response in the plant's coordinates and in the decoupled ones (M P N, the
//! paper's P̃ once the feedthrough is removed, Fig. 7), which lines to trust, and a
//! state-space model fitted to it with its poles and their uncertainty. Nothing here knows
//! the plant model: only the samples, the excitation and (optionally) a measured FIR of the
//! feedthrough.
use super::fd_subspace::{self, FitOptions, FrfData, OrderRule, StateSpaceFit};
use super::frf::{sigma, FrfEstimate, LineEstimate};
use levsim_base::rng::Rng;
use levsim_control::decoupling::{m_matrix, n_matrix};
use levsim_control::feedthrough::FirTaps;
use nalgebra::{Complex, DMatrix};
use serde::Serialize;
use std::f64::consts::PI;

type C64 = Complex<f64>;

/// The coordinates of the plant input the experiment identifies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputBasis {
    /// u1…u4 (excitation at the DAC): P is 6×4.
    Dac,
    /// [u_z, u_φ, u_θ] = N⁺ u (excitation at the decoupled inputs or the references):
    /// P N is 6×3.
    Decoupled,
}

impl InputBasis {
    pub fn inputs(self) -> usize {
        match self {
            InputBasis::Dac => 4,
            InputBasis::Decoupled => 3,
        }
    }

    /// Right factor taking this basis to the decoupled inputs: N (4×3) or I (3×3).
    pub fn to_decoupled(self) -> DMatrix<C64> {
        match self {
            InputBasis::Dac => n_matrix().map(|v| C64::new(v, 0.0)),
            InputBasis::Decoupled => DMatrix::identity(3, 3),
        }
    }

    /// The plant input in this basis: u1…u4, or N⁺u = [(u1+u2+u3+u4)/4, (u1−u3)/2,
    /// (u4−u2)/2, 0] (N has orthogonal columns, so N⁺ = (NᵀN)⁻¹Nᵀ is this).
    pub fn input_of(self, u: &[f64; 4]) -> [f64; 4] {
        match self {
            InputBasis::Dac => *u,
            InputBasis::Decoupled => [
                0.25 * (u[0] + u[1] + u[2] + u[3]),
                0.5 * (u[0] - u[2]),
                0.5 * (u[3] - u[1]),
                0.0,
            ],
        }
    }

    /// Right factor taking u1…u4 to this basis: I (4×4) or N (4×3).
    pub fn from_dac(self) -> DMatrix<C64> {
        match self {
            InputBasis::Dac => DMatrix::identity(4, 4),
            InputBasis::Decoupled => n_matrix().map(|v| C64::new(v, 0.0)),
        }
    }
}

/// Settings of the identification.
#[derive(Debug, Clone)]
pub struct IdOptions {
    pub basis: InputBasis,
    /// The frozen-disk FIR (`levsim identify`) to remove the feedthrough.
    pub feedthrough: Option<FirTaps>,
    /// Highest line used by the parametric fit (Hz).
    pub fit_max_hz: f64,
    pub max_order: usize,
    /// Monte-Carlo refits for the pole uncertainty.
    pub pole_draws: usize,
    pub seed: u64,
}

impl Default for IdOptions {
    fn default() -> Self {
        Self {
            basis: InputBasis::Decoupled,
            feedthrough: None,
            fit_max_hz: 30.0,
            max_order: 20,
            pole_draws: 30,
            seed: 1,
        }
    }
}

/// A frequency response at the lines: estimate and per-element standard deviation.
#[derive(Debug, Clone)]
pub struct Frf {
    pub freq_hz: Vec<f64>,
    pub g: Vec<DMatrix<C64>>,
    pub sigma: Vec<DMatrix<f64>>,
}

/// Why a line is not trusted.
pub const LOW_COHERENCE: &str = "coherence below 0.9";
pub const LOW_EXCITATION: &str = "excitation below 1 % of the largest line";
pub const ILL_CONDITIONED: &str = "inputs nearly collinear across the experiments (cond > 1e3)";
pub const DISTORTION: &str = "neighbouring non-excited bins above −20 dB (noise or distortion)";
pub const UNCERTAIN: &str = "standard deviation above 5 % of the response";

/// One identified pole, s in rad/s, with its Monte-Carlo standard deviation.
#[derive(Debug, Clone, Serialize)]
pub struct Pole {
    pub re: f64,
    pub im: f64,
    pub sigma_re: f64,
    pub sigma_im: f64,
    pub freq_hz: f64,
    pub damping: f64,
    /// "unstable", "lightly_damped" or "other".
    pub kind: &'static str,
}

/// The fitted model.
#[derive(Debug, Clone, Serialize)]
pub struct Parametric {
    pub order: usize,
    /// "chi_square" (the smallest order that explains the data to its noise) or "mdl".
    pub rule: &'static str,
    /// Weighted cost per order (1 …), and the number of real data values.
    pub costs: Vec<f64>,
    pub data_values: usize,
    /// The decoupled response fitted: "M(P − P_ft)N" or "M P N".
    pub fitted: &'static str,
    pub band_hz: [f64; 2],
    pub lines_used: usize,
    /// Poles below the top of the band, slowest first.
    pub poles: Vec<Pole>,
    #[serde(skip)]
    pub model: Option<StateSpaceFit>,
}

/// Everything identified.
#[derive(Debug, Clone)]
pub struct PlantId {
    pub basis: InputBasis,
    pub estimate: FrfEstimate,
    /// ζ/u in the basis (6 × inputs).
    pub plant: Frf,
    /// M P N (5×3).
    pub decoupled: Frf,
    /// With the feedthrough FIR removed: P − P_ft and M (P − P_ft) N.
    pub plant_mech: Option<Frf>,
    pub decoupled_mech: Option<Frf>,
    /// Naive M P N: Σ Y Uᴴ (Σ U Uᴴ)⁻¹ at the lines, and at the non-excited bins.
    pub naive_decoupled: Vec<Option<DMatrix<C64>>>,
    pub noise_freq_hz: Vec<f64>,
    pub noise_naive_decoupled: Vec<DMatrix<C64>>,
    /// Per line: the reasons it is not trusted (empty = reliable).
    pub unreliable: Vec<Vec<&'static str>>,
    pub parametric: Option<Parametric>,
    pub fit_error: Option<String>,
}

fn left_m() -> DMatrix<C64> {
    m_matrix().map(|v| C64::new(v, 0.0))
}

/// Σ H_i z^{−i} at ω (6×4).
pub fn fir_response(taps: &FirTaps, omega: f64) -> DMatrix<C64> {
    let mut out = DMatrix::zeros(6, 4);
    for (i, h) in taps.taps.iter().enumerate() {
        let z = C64::from_polar(1.0, -omega * taps.ts * (i + 1) as f64);
        for r in 0..6 {
            for c in 0..4 {
                out[(r, c)] += z * h[r][c];
            }
        }
    }
    out
}

/// Apply `f(line, P)` to the estimate and to every period's, and recompute σ.
fn map_lines(
    lines: &[LineEstimate],
    f: impl Fn(&LineEstimate, &DMatrix<C64>) -> DMatrix<C64>,
) -> Frf {
    let mut out = Frf {
        freq_hz: vec![],
        g: vec![],
        sigma: vec![],
    };
    for l in lines {
        let g = f(l, &l.p);
        let per: Vec<DMatrix<C64>> = l.per_period.iter().map(|p| f(l, p)).collect();
        out.sigma.push(sigma(&per, g.nrows(), g.ncols()));
        out.freq_hz.push(l.freq_hz);
        out.g.push(g);
    }
    out
}

fn reasons(l: &LineEstimate, s: &DMatrix<f64>) -> Vec<&'static str> {
    let mut r = vec![];
    if l.coherence_all < 0.9 {
        r.push(LOW_COHERENCE);
    }
    if l.excitation_rel < 0.01 {
        r.push(LOW_EXCITATION);
    }
    if l.cond > 1e3 {
        r.push(ILL_CONDITIONED);
    }
    if l.detection_rel.is_some_and(|d| d > 0.01) {
        r.push(DISTORTION);
    }
    // σ unknown (one period) is not σ large
    if s.iter().all(|v| v.is_finite()) && s.norm() > 0.05 * l.p.norm() {
        r.push(UNCERTAIN);
    }
    r
}

/// From the raw estimate to the plant's responses and the fitted model.
pub fn identify(estimate: FrfEstimate, opts: &IdOptions) -> PlantId {
    let basis = opts.basis;
    let (m, to_dec) = (left_m(), basis.to_decoupled());
    let lines = &estimate.lines;
    // P − P_ft at a line (P itself without a FIR)
    let mech = |l: &LineEstimate, p: &DMatrix<C64>| match &opts.feedthrough {
        Some(t) => p - fir_response(t, 2.0 * PI * l.freq_hz) * basis.from_dac(),
        None => p.clone(),
    };
    let plant = map_lines(lines, |_, p| p.clone());
    let decoupled = map_lines(lines, |_, p| &m * p * &to_dec);
    let (plant_mech, decoupled_mech) = if opts.feedthrough.is_some() {
        (
            Some(map_lines(lines, mech)),
            Some(map_lines(lines, |l, p| &m * mech(l, p) * &to_dec)),
        )
    } else {
        (None, None)
    };
    let naive_decoupled = lines
        .iter()
        .map(|l| l.naive.as_ref().map(|n| &m * n * &to_dec))
        .collect();
    let noise_freq_hz = estimate.noise_lines.iter().map(|n| n.freq_hz).collect();
    let noise_naive_decoupled = estimate
        .noise_lines
        .iter()
        .map(|n| &m * &n.naive * &to_dec)
        .collect();
    let unreliable: Vec<Vec<&'static str>> = lines
        .iter()
        .zip(&plant.sigma)
        .map(|(l, s)| reasons(l, s))
        .collect();
    let (target, fitted) = match &decoupled_mech {
        Some(d) => (d, "M(P − P_ft)N"),
        None => (&decoupled, "M P N"),
    };
    let (parametric, fit_error) = match fit_poles(target, &unreliable, estimate.ts, opts) {
        Ok(mut p) => {
            p.fitted = fitted;
            (Some(p), None)
        }
        Err(e) => (None, Some(e.to_string())),
    };
    PlantId {
        basis,
        plant,
        decoupled,
        plant_mech,
        decoupled_mech,
        naive_decoupled,
        noise_freq_hz,
        noise_naive_decoupled,
        unreliable,
        parametric,
        fit_error,
        estimate,
    }
}

/// The slowest-first poles of a fit below `top_rad_s`.
fn poles_below(fit: &StateSpaceFit, top_rad_s: f64) -> Vec<C64> {
    let mut p: Vec<C64> = fit
        .poles_s
        .iter()
        .copied()
        .filter(|s| s.norm() <= top_rad_s && s.im >= 0.0)
        .collect();
    p.sort_by(|a, b| a.norm().total_cmp(&b.norm()));
    p
}

fn classify(s: C64) -> &'static str {
    let damping = -s.re / s.norm().max(f64::MIN_POSITIVE);
    if s.re > 0.0 {
        "unstable"
    } else if s.im > 0.0 && damping < 0.3 {
        "lightly_damped"
    } else {
        "other"
    }
}

/// Fit the reliable lines up to `fit_max_hz`; the poles' uncertainty from refits of data
/// perturbed by the measured σ (complex Gaussian).
fn fit_poles(
    target: &Frf,
    unreliable: &[Vec<&'static str>],
    ts: f64,
    opts: &IdOptions,
) -> Result<Parametric, fd_subspace::FitError> {
    let keep: Vec<usize> = (0..target.freq_hz.len())
        .filter(|&i| unreliable[i].is_empty() && target.freq_hz[i] <= opts.fit_max_hz)
        .collect();
    if keep.len() < 4 {
        return Err(fd_subspace::FitError(format!(
            "{} reliable lines below {} Hz: too few to fit a model",
            keep.len(),
            opts.fit_max_hz
        )));
    }
    // the fit takes σ of the real and of the imaginary part: |Δ| σ over √2
    let sig = |i: usize| {
        target.sigma[i].map(|v| {
            if v.is_finite() {
                v / std::f64::consts::SQRT_2
            } else {
                0.0
            }
        })
    };
    let data = FrfData {
        ts_s: ts,
        omega_rad_s: keep.iter().map(|&i| 2.0 * PI * target.freq_hz[i]).collect(),
        g: keep.iter().map(|&i| target.g[i].clone()).collect(),
        sigma: keep.iter().map(|&i| sig(i)).collect(),
    };
    let fo = FitOptions {
        max_order: opts.max_order,
        ..FitOptions::default()
    };
    let fit = fd_subspace::fit(&data, &fo)?;
    let top = 2.0 * PI * opts.fit_max_hz;
    let nominal = poles_below(&fit, top);
    // Monte-Carlo: refit at the chosen order with the data perturbed by its σ
    let mut rng = Rng::new(opts.seed);
    let mut draws: Vec<Vec<C64>> = vec![vec![]; nominal.len()];
    for _ in 0..opts.pole_draws {
        let mut d = data.clone();
        for (g, s) in d.g.iter_mut().zip(&data.sigma) {
            for (v, sd) in g.iter_mut().zip(s.iter()) {
                *v += C64::new(sd * rng.normal(), sd * rng.normal());
            }
        }
        let Ok(f) = fd_subspace::fit_order(&d, &fo, fit.order) else {
            continue;
        };
        let mut avail = f.poles_s.clone();
        for (j, p) in nominal.iter().enumerate() {
            let best = avail
                .iter()
                .enumerate()
                .min_by(|a, b| (a.1 - p).norm().total_cmp(&(b.1 - p).norm()));
            if let Some((bi, &q)) = best {
                draws[j].push(q);
                avail.swap_remove(bi);
            }
        }
    }
    let sd = |v: &[f64]| {
        let n = v.len() as f64;
        if n < 2.0 {
            return f64::NAN;
        }
        let m = v.iter().sum::<f64>() / n;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    let poles = nominal
        .iter()
        .zip(&draws)
        .map(|(s, d)| Pole {
            re: s.re,
            im: s.im,
            sigma_re: sd(&d.iter().map(|q| q.re).collect::<Vec<_>>()),
            sigma_im: sd(&d.iter().map(|q| q.im.abs()).collect::<Vec<_>>()),
            freq_hz: s.norm() / (2.0 * PI),
            damping: -s.re / s.norm().max(f64::MIN_POSITIVE),
            kind: classify(*s),
        })
        .collect();
    Ok(Parametric {
        order: fit.order,
        rule: match fit.rule {
            OrderRule::ChiSquare => "chi_square",
            OrderRule::Mdl => "mdl",
        },
        costs: fit.costs.iter().map(|c| c.cost).collect(),
        data_values: fit.data_values,
        fitted: "",
        band_hz: [
            data.omega_rad_s[0] / (2.0 * PI),
            data.omega_rad_s[data.omega_rad_s.len() - 1] / (2.0 * PI),
        ],
        lines_used: keep.len(),
        poles,
        model: Some(fit),
    })
}
