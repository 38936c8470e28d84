//! Stability margins of the reference loop (Fig. 8) on the sampled model, the feedthrough
//! cancelled as the controller does it (v = P̃ u with P̃ = M P N − M P_ft N).
//!
//! With the controller K (v → [u_z, u_φ, u_θ], negative feedback built in: u = K v) the
//! loop broken at the plant input is L_i = −K P̃ (3×3) and at the output L_o = −P̃ K (5×5),
//! S = (I + L)⁻¹, T = I − S. Definitions as in Seiler, Packard & Gahinet, "An introduction
//! to disk margins", IEEE Control Systems Magazine 40(5), 2020 (MATLAB's `diskmargin`):
//! - loop at a time, channel j broken and the others closed: l_j = 1/S_jj − 1, and the disk
//!   margin α_j = 1 / max_ω |S_jj + (σ − 1)/2|;
//! - all channels at once (independent complex perturbations f_j in the disk D(α, σ)):
//!   α = 1 / max_ω μ(S + (σ − 1)/2 · I), μ over diagonal complex Δ, bounded above by the
//!   D-scaled largest singular value (exact for up to three channels, a guaranteed lower
//!   bound on the margin beyond);
//! - the classical gain margins of l_j: the gain factors k at which k·l_j passes through −1
//!   nearest below and above 1 (the loop is open-loop unstable, so there are two); the
//!   phase margin: the smallest phase change, lag or lead, that takes l_j to −1 where
//!   |l_j| = 1.
use nalgebra::Complex;
use nalgebra::DMatrix;
use serde::Serialize;

pub use super::disk::{disk_variations, mu_upper_bound};
use super::raw_response;
use levsim_control::closed_loop::{closed_loop_radius, MimoController};
use levsim_model::linearize::SampledModel;

type C = Complex<f64>;

/// Names of the input channels, then of the output channels.
pub const INPUT_NAMES: [&str; 3] = ["u_z", "u_phi", "u_theta"];
pub const OUTPUT_NAMES: [&str; 5] = ["v_z", "v_phi", "v_theta", "v_x", "v_y"];

/// The frequency grid: log-spaced from `f_min_hz` to just below the Nyquist frequency.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Grid {
    pub f_min_hz: f64,
    pub points: usize,
}

impl Default for Grid {
    fn default() -> Self {
        Grid {
            f_min_hz: 1e-5,
            points: 1200,
        }
    }
}

impl Grid {
    /// Angular frequencies (rad/s) for sample period `ts`.
    pub fn omegas(&self, ts: f64) -> Vec<f64> {
        let lo = (2.0 * std::f64::consts::PI * self.f_min_hz).ln();
        let hi = ((1.0 - 1e-9) * std::f64::consts::PI / ts).ln();
        let n = self.points.max(2);
        (0..n)
            .map(|k| (lo + (hi - lo) * k as f64 / (n - 1) as f64).exp())
            .collect()
    }
}

/// The loop's frequency responses at one ω.
pub struct LoopAt {
    pub omega: f64,
    /// P̃ (5×3) and K (3×5).
    pub p: DMatrix<C>,
    pub k: DMatrix<C>,
}

impl LoopAt {
    /// L_i = −K P̃ (3×3) or L_o = −P̃ K (5×5).
    pub fn loop_gain(&self, side: Side) -> DMatrix<C> {
        match side {
            Side::Input => -(&self.k * &self.p),
            Side::Output => -(&self.p * &self.k),
        }
    }

    /// S = (I + L)⁻¹ at this side (`None` if I + L is singular here).
    pub fn sensitivity(&self, side: Side) -> Option<DMatrix<C>> {
        let l = self.loop_gain(side);
        let n = l.nrows();
        (DMatrix::identity(n, n) + l).try_inverse()
    }
}

/// Where the loop is broken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Input,
    Output,
}

/// The plant and the controller whose loop is analysed.
pub struct LoopModel<'a> {
    pub plant: &'a SampledModel,
    pub ft: &'a SampledModel,
    pub k: MimoController,
}

impl<'a> LoopModel<'a> {
    pub fn new(plant: &'a SampledModel, ft: &'a SampledModel, k: &MimoController) -> Self {
        LoopModel {
            plant,
            ft,
            k: k.clone(),
        }
    }

    /// The channels of one side: the law's outputs (input side) or inputs (output side).
    pub fn names(&self, side: Side) -> &'static [&'static str] {
        match side {
            Side::Input => self.k.output.names(),
            Side::Output => self.k.input.names(),
        }
    }

    /// The responses at ω (rad/s).
    pub fn at(&self, omega: f64) -> LoopAt {
        let ts = self.plant.ts;
        let k = self.k.response(omega, ts);
        LoopAt {
            omega,
            p: self.k.seen_plant(
                &raw_response(self.plant, omega),
                &raw_response(self.ft, omega),
            ),
            k,
        }
    }
}

/// The classical margins of one broken channel.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelMargins {
    pub channel: String,
    /// Gain factors at the nearest −1 crossings below and above 1 (`None`: none on the grid)
    /// and the frequencies (Hz) where they occur.
    pub gain_margin_low: Option<f64>,
    pub gain_margin_low_hz: Option<f64>,
    pub gain_margin_high: Option<f64>,
    pub gain_margin_high_hz: Option<f64>,
    /// Smallest phase change (deg, lag or lead) that takes l_j to −1 at a gain crossover,
    /// and its frequency (Hz).
    pub phase_margin_deg: Option<f64>,
    pub phase_margin_hz: Option<f64>,
    /// Loop-at-a-time disk margin α and the frequency (Hz) where it is attained, with the
    /// gain and phase variations it guarantees together.
    pub disk_margin: f64,
    pub disk_margin_hz: f64,
    pub disk_gain_range: [f64; 2],
    pub disk_phase_deg: f64,
}

/// The multi-loop disk margin at one side.
#[derive(Debug, Clone, Serialize)]
pub struct MultiLoop {
    pub disk_margin: f64,
    pub disk_margin_hz: f64,
    pub disk_gain_range: [f64; 2],
    pub disk_phase_deg: f64,
    /// Whether the margin is exact (μ equals its D-scaled bound for up to three channels) or
    /// a guaranteed lower bound.
    pub exact: bool,
}

/// σ(S) and σ(T) at one side over the grid (largest and smallest singular values).
#[derive(Debug, Clone, Serialize)]
pub struct SigmaCurves {
    pub freq_hz: Vec<f64>,
    pub s_max: Vec<f64>,
    pub s_min: Vec<f64>,
    pub t_max: Vec<f64>,
    pub t_min: Vec<f64>,
}

/// Everything `levsim margins` reports for one side.
#[derive(Debug, Clone, Serialize)]
pub struct SideMargins {
    pub side: Side,
    pub channels: Vec<ChannelMargins>,
    pub multi_loop: MultiLoop,
    pub sigma: SigmaCurves,
}

/// The margins report.
#[derive(Debug, Clone, Serialize)]
pub struct Margins {
    /// The skew σ of the disks (0: balanced).
    pub skew: f64,
    /// The closed loop's spectral radius (margins assume it is below 1).
    pub spectral_radius: f64,
    pub input: SideMargins,
    pub output: SideMargins,
    pub grid: Grid,
}

/// The maximum of `f` between the grid neighbours of index `k`, by golden section on log ω
/// (`iters` steps, one evaluation each), or the grid point itself if it is higher; `at_k` is
/// f(omegas[k]). Returns (ω, value).
pub fn refine_max(
    f: &dyn Fn(f64) -> f64,
    omegas: &[f64],
    k: usize,
    at_k: f64,
    iters: usize,
) -> (f64, f64) {
    let mut a = omegas[k.saturating_sub(1)].ln();
    let mut b = omegas[(k + 1).min(omegas.len() - 1)].ln();
    let g = 0.618_033_988_75;
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut f1, mut f2) = (f(x1.exp()), f(x2.exp()));
    for _ in 0..iters {
        if f1 > f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - g * (b - a);
            f1 = f(x1.exp());
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (b - a);
            f2 = f(x2.exp());
        }
    }
    let (mut w, mut v) = (omegas[k], at_k);
    for (x, fx) in [(x1, f1), (x2, f2)] {
        if fx > v {
            v = fx;
            w = x.exp();
        }
    }
    (w, v)
}

/// The maximum of `f` over the grid, refined; returns (ω, value).
fn sup(f: &dyn Fn(f64) -> f64, omegas: &[f64]) -> (f64, f64) {
    let (k, v) = omegas.iter().map(|&w| f(w)).enumerate().fold(
        (0, f64::NEG_INFINITY),
        |(bk, bv), (k, v)| {
            if v > bv {
                (k, v)
            } else {
                (bk, bv)
            }
        },
    );
    refine_max(f, omegas, k, v, 50)
}

/// Bisection of a sign change of `g` over log ω in [w0, w1].
fn bisect(g: &dyn Fn(f64) -> f64, w0: f64, w1: f64) -> f64 {
    let (mut a, mut b) = (w0.ln(), w1.ln());
    let ga = g(a.exp());
    for _ in 0..60 {
        let m = 0.5 * (a + b);
        if (g(m.exp()) > 0.0) == (ga > 0.0) {
            a = m;
        } else {
            b = m;
        }
    }
    (0.5 * (a + b)).exp()
}

const HZ: f64 = 1.0 / (2.0 * std::f64::consts::PI);

fn channel_margins(
    lm: &LoopModel<'_>,
    side: Side,
    j: usize,
    skew: f64,
    omegas: &[f64],
) -> ChannelMargins {
    let s_jj = |w: f64| -> C {
        lm.at(w)
            .sensitivity(side)
            .map_or(C::new(f64::INFINITY, 0.0), |s| s[(j, j)])
    };
    let l = |w: f64| -> C { C::new(1.0, 0.0) / s_jj(w) - C::new(1.0, 0.0) };
    let shift = (skew - 1.0) / 2.0;
    let (w_dm, peak) = sup(&|w| (s_jj(w) + shift).norm(), omegas);
    let alpha = 1.0 / peak;
    let (range, phase) = disk_variations(alpha, skew);
    // −1 crossings: Im l = 0 with Re l < 0; the gain factor there is −1/Re l
    let ls: Vec<C> = omegas.iter().map(|&w| l(w)).collect();
    // (gain factor, ω) of the nearest crossing below and above 1
    type Crossing = Option<(f64, f64)>;
    let (mut low, mut high): (Crossing, Crossing) = (None, None);
    let mut pm: Option<(f64, f64)> = None;
    let mut crossing = |gain: f64, w: f64| {
        if gain < 1.0 && low.is_none_or(|(g, _)| gain > g) {
            low = Some((gain, w));
        } else if gain > 1.0 && high.is_none_or(|(g, _)| gain < g) {
            high = Some((gain, w));
        }
    };
    // toward DC and Nyquist l becomes real: a crossing there when negative (at the grid's
    // ends its phase is within ~1e-4 rad of the limit)
    for k in [0, omegas.len() - 1] {
        let v = ls[k];
        if v.re < 0.0 && v.im.abs() <= 1e-3 * v.norm() {
            crossing(-1.0 / v.re, omegas[k]);
        }
    }
    for k in 0..omegas.len() - 1 {
        let (a, b) = (ls[k], ls[k + 1]);
        if a.im.signum() != b.im.signum() && a.im.is_finite() && b.im.is_finite() {
            let w = bisect(&|w| l(w).im, omegas[k], omegas[k + 1]);
            let lw = l(w);
            if lw.re < 0.0 {
                crossing(-1.0 / lw.re, w);
            }
        }
        let (ma, mb) = (a.norm() - 1.0, b.norm() - 1.0);
        if ma.signum() != mb.signum() && ma.is_finite() && mb.is_finite() {
            let w = bisect(&|w| l(w).norm() - 1.0, omegas[k], omegas[k + 1]);
            // the phase change, either way, that takes l(ω) to −1
            let margin = 180.0 - l(w).arg().to_degrees().abs();
            if pm.is_none_or(|(m, _)| margin < m) {
                pm = Some((margin, w));
            }
        }
    }
    ChannelMargins {
        channel: lm.names(side)[j].to_string(),
        gain_margin_low: low.map(|x| x.0),
        gain_margin_low_hz: low.map(|x| x.1 * HZ),
        gain_margin_high: high.map(|x| x.0),
        gain_margin_high_hz: high.map(|x| x.1 * HZ),
        phase_margin_deg: pm.map(|x| x.0),
        phase_margin_hz: pm.map(|x| x.1 * HZ),
        disk_margin: alpha,
        disk_margin_hz: w_dm * HZ,
        disk_gain_range: range,
        disk_phase_deg: phase,
    }
}

/// The multi-loop disk margin at `side`: 1/sup μ(S + shift·I) over the grid, refined.
pub fn multi_loop(lm: &LoopModel<'_>, side: Side, skew: f64, omegas: &[f64]) -> MultiLoop {
    let n = lm.names(side).len();
    let shift = (skew - 1.0) / 2.0;
    let mu = |w: f64| -> f64 {
        match lm.at(w).sensitivity(side) {
            Some(s) => mu_upper_bound(&(s + DMatrix::identity(n, n) * C::new(shift, 0.0))),
            None => f64::INFINITY,
        }
    };
    let (w, peak) = sup(&mu, omegas);
    let alpha = 1.0 / peak;
    let (range, phase) = disk_variations(alpha, skew);
    MultiLoop {
        disk_margin: alpha,
        disk_margin_hz: w * HZ,
        disk_gain_range: range,
        disk_phase_deg: phase,
        exact: n <= 3,
    }
}

fn side_margins(lm: &LoopModel<'_>, side: Side, skew: f64, omegas: &[f64]) -> SideMargins {
    let n = lm.names(side).len();
    let channels = (0..n)
        .map(|j| channel_margins(lm, side, j, skew, omegas))
        .collect();
    let multi_loop = multi_loop(lm, side, skew, omegas);
    let mut sigma = SigmaCurves {
        freq_hz: Vec::new(),
        s_max: Vec::new(),
        s_min: Vec::new(),
        t_max: Vec::new(),
        t_min: Vec::new(),
    };
    for &w in omegas {
        if let Some(s) = lm.at(w).sensitivity(side) {
            let t = DMatrix::identity(n, n) - &s;
            let (ss, ts) = (s.singular_values(), t.singular_values());
            sigma.freq_hz.push(w * HZ);
            sigma.s_max.push(ss.max());
            sigma.s_min.push(ss.min());
            sigma.t_max.push(ts.max());
            sigma.t_min.push(ts.min());
        }
    }
    SideMargins {
        side,
        channels,
        multi_loop,
        sigma,
    }
}

/// The margins of the loop of the law `k` on `plant`/`ft` with disks of skew `skew`.
pub fn margins(
    plant: &SampledModel,
    ft: &SampledModel,
    k: &MimoController,
    skew: f64,
    grid: Grid,
) -> Margins {
    let lm = LoopModel::new(plant, ft, k);
    let omegas = grid.omegas(plant.ts);
    Margins {
        skew,
        spectral_radius: closed_loop_radius(plant, ft, k),
        input: side_margins(&lm, Side::Input, skew, &omegas),
        output: side_margins(&lm, Side::Output, skew, &omegas),
        grid,
    }
}
