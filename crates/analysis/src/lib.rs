//! The analysis printed by `levsim model`: eigenvalues with labels, scale factors, the
//! decoupled plant, feedthrough, the reference closed loop and the gain intervals.
//!
//! May use: levsim-base, levsim-model, levsim-engine, levsim-control, levsim-record (the
//! recordings a closed-loop identification reads).
use levsim_base::numerics::{
    continuous_equivalent, discrete_response, eigenvalues, eigenvector, matrix_rows,
    SingularResponse,
};
use levsim_control::closed_loop::{closed_loop_radius, gain_interval, GainKind, MimoController};
use levsim_control::config::Loops;
use levsim_control::decoupling::{m_matrix, n_matrix};
use levsim_model::linearize::{carrier_sampled, SampledModel};
use levsim_model::system::{block_of, CoupledSystem};
use nalgebra::{Complex, DMatrix};
use serde::Serialize;
use std::f64::consts::PI;

/// One eigenvalue of Φ as a continuous-time equivalent, with its dominant coordinate.
#[derive(Debug, Clone, Serialize)]
pub struct Eigen {
    pub re: f64,
    pub im: f64,
    pub label: String,
    pub block: String,
}

impl Eigen {
    pub fn freq_hz(&self) -> f64 {
        (self.re * self.re + self.im * self.im).sqrt() / (2.0 * PI)
    }
    pub fn damping(&self) -> f64 {
        let w = (self.re * self.re + self.im * self.im).sqrt();
        if w > 0.0 {
            -self.re / w
        } else {
            1.0
        }
    }
}

/// Labels every eigenvalue of a sampled model by the state block (and, for mechanical
/// modes, the coordinates) that dominate its eigenvector in scaled units.
pub fn labelled_eigenvalues(model: &SampledModel, sys: &CoupledSystem) -> Vec<Eigen> {
    let sc = &sys.params.signal_chain;
    let (sz, sl) = (
        sc.sense_scale_primary_m_per_v,
        sc.sense_scale_lateral_m_per_v,
    );
    let st = sz / sys.geo.r0_m;
    let sense_unit = [sl, sl, sz, st, st];
    let phi = model.scaled_phi();
    let mut out: Vec<Eigen> = eigenvalues(&phi)
        .into_iter()
        .map(|mu| {
            let lam = continuous_equivalent(mu, model.ts);
            let (label, block) = if lam.re > -5000.0 {
                let v = eigenvector(&phi, mu);
                label_vector(model, &v, &sense_unit, lam.norm() < SLOW_MODE_RAD_S)
            } else {
                ("fast".to_string(), "fast".to_string())
            };
            Eigen {
                re: lam.re,
                im: lam.im,
                label,
                block,
            }
        })
        .collect();
    out.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    out
}

/// Modes slower than this are mechanical: every electrical and filter mode of the model is
/// faster than 100 Hz, so below it those states only follow the disk quasi-statically.
const SLOW_MODE_RAD_S: f64 = 2.0 * PI * 20.0;

fn label_vector(
    model: &SampledModel,
    v: &nalgebra::DVector<Complex<f64>>,
    sense_unit: &[f64; 5],
    slow: bool,
) -> (String, String) {
    let averaged = model.formulation == levsim_model::linearize::Formulation::Averaged;
    // Mechanical positions in volts of their decoupled measurement (q / scale factor),
    // every other state in its scaled unit; mechanical rates are derived and not compared.
    let mut pos = Vec::new();
    let mut other = (0usize, 0.0f64);
    for (i, c) in v.iter().enumerate() {
        let full = model.indices[i];
        let m = c.norm();
        if full < 5 {
            pos.push((full, m * model.scales[i] / sense_unit[full]));
        } else if full >= 10 && m > other.1 {
            other = (i, m);
        }
    }
    let top = pos.iter().map(|p| p.1).fold(0.0, f64::max);
    if (slow || top >= 0.1 * other.1) && top > 0.0 {
        let names: Vec<&str> = pos
            .iter()
            .filter(|p| p.1 >= 0.3 * top)
            .map(|p| levsim_model::geometry::COORD_NAMES[p.0])
            .collect();
        return (names.join("+"), "mechanical".to_string());
    }
    let block = block_of(model.indices[other.0], averaged).to_string();
    let name = model.labels[other.0]
        .split('.')
        .next()
        .unwrap_or("")
        .to_string();
    (name, block)
}

/// The frequency response of ζ to u1–u4 (6×4).
pub fn raw_response(model: &SampledModel, omega: f64) -> DMatrix<Complex<f64>> {
    discrete_response(&model.phi, &model.gamma, &model.c, omega, model.ts)
        .unwrap_or_else(SingularResponse::unbounded)
}

/// The frequency response of the decoupled outputs v = M ζ to [u_z, u_φ, u_θ] (5×3).
pub fn decoupled_response(model: &SampledModel, omega: f64) -> DMatrix<Complex<f64>> {
    let r = raw_response(model, omega);
    let m = m_matrix().map(|v| Complex::new(v, 0.0));
    let n = n_matrix().map(|v| Complex::new(v, 0.0));
    m * r * n
}

/// P̃ = M P N − M P_ft N at ω (5×3).
pub fn decoupled_plant(
    plant: &SampledModel,
    ft: &SampledModel,
    omega: f64,
) -> DMatrix<Complex<f64>> {
    decoupled_response(plant, omega) - decoupled_response(ft, omega)
}

/// Response of the kinematic perturbations [z, φ, θ, x, y] (m, rad) to [u_z, u_φ, u_θ].
pub fn kinematic_response(plant: &SampledModel, omega: f64) -> DMatrix<Complex<f64>> {
    let order = [2usize, 4, 3, 0, 1];
    let mut c = DMatrix::zeros(5, plant.n());
    for (r, &q) in order.iter().enumerate() {
        if let Some(i) = plant.local_index(q) {
            c[(r, i)] = 1.0;
        }
    }
    let r = discrete_response(&plant.phi, &plant.gamma, &c, omega, plant.ts)
        .unwrap_or_else(SingularResponse::unbounded);
    r * n_matrix().map(|v| Complex::new(v, 0.0))
}

/// Scale factors from the kinematic responses versus the decoupled plant at `freq_hz`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct ScaleFactors {
    pub z_um_per_v: f64,
    pub theta_mrad_per_v: f64,
    pub phi_mrad_per_v: f64,
    pub x_mm_per_v: f64,
    pub y_mm_per_v: f64,
}

pub fn scale_factors(plant: &SampledModel, ft: &SampledModel, freq_hz: f64) -> ScaleFactors {
    let w = 2.0 * PI * freq_hz;
    let pt = decoupled_plant(plant, ft, w);
    let kin = kinematic_response(plant, w);
    // (row, column) pairs: z/uz, φ/uφ, θ/uθ, x/uφ, y/uθ
    let ratio = |r: usize, c: usize| kin[(r, c)].norm() / pt[(r, c)].norm();
    ScaleFactors {
        z_um_per_v: ratio(0, 0) * 1e6,
        phi_mrad_per_v: ratio(1, 1) * 1e3,
        theta_mrad_per_v: ratio(2, 2) * 1e3,
        x_mm_per_v: ratio(3, 1) * 1e3,
        y_mm_per_v: ratio(4, 2) * 1e3,
    }
}

/// Magnitude of the sampled model's DC gain C (I − Φ)⁻¹ Γ (6×4).
pub fn dc_gain(model: &SampledModel) -> DMatrix<f64> {
    discrete_response(&model.phi, &model.gamma, &model.c, 0.0, model.ts)
        .unwrap_or_else(SingularResponse::unbounded)
        .map(|c| c.re)
}

pub use levsim_model::linearize::markov_parameters;

/// Everything `levsim model --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct ModelReport {
    pub states: StateCounts,
    pub u_bar_v: f64,
    pub c_null_pf: f64,
    pub i_src_ma: [[f64; 2]; 3],
    pub phi_u_rad: [f64; 4],
    pub phi_s_rad: [f64; 6],
    pub demod_gains: [f64; 6],
    pub zeta_trim_v: [f64; 6],
    pub electrode_amplitude_v: [f64; 8],
    pub c_null_output_v: [f64; 6],
    pub eigenvalues_rad_s: Vec<[f64; 2]>,
    pub eigen_labels: Vec<Eigen>,
    pub unstable_rad_s: Vec<f64>,
    pub unstable_labels: Vec<String>,
    pub lightly_damped: Vec<LightlyDamped>,
    pub scale_factors: ScaleFactors,
    pub feedthrough_dc: Vec<Vec<f64>>,
    pub feedthrough_db_vs_hz: Vec<(f64, f64)>,
    pub decoupled_plant_1hz_abs: Vec<Vec<f64>>,
    pub decoupled_offpattern_max_rel: f64,
    pub tilt_low_freq_slope: f64,
    pub first_taps_zeta1_u1: Vec<f64>,
    pub closed_loop_spectral_radius: f64,
    pub gain_intervals: GainIntervals,
    pub magnus_steps_per_carrier: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct StateCounts {
    pub total: usize,
    pub mechanical: usize,
    pub smoothing: usize,
    pub electrical: usize,
    pub anti_alias: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct LightlyDamped {
    pub freq_hz: f64,
    pub damping: f64,
    pub label: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct GainIntervals {
    pub k_z: Option<[f64; 2]>,
    pub k_tilt: Option<[f64; 2]>,
    pub lateral: Option<[f64; 2]>,
}

/// The non-zero pattern of P̃ (README, "Targets"): (1,1),(2,2),(3,3),(4,2),(5,3), 0-based.
pub const DECOUPLED_PATTERN: [(usize, usize); 5] = [(0, 0), (1, 1), (2, 2), (3, 1), (4, 2)];

/// Largest off-pattern entry of |P̃| relative to its row's largest entry.
pub fn off_pattern_ratio(pt: &DMatrix<Complex<f64>>) -> f64 {
    let mut worst: f64 = 0.0;
    for r in 0..pt.nrows() {
        let row_max = (0..pt.ncols())
            .map(|c| pt[(r, c)].norm())
            .fold(0.0, f64::max);
        for c in 0..pt.ncols() {
            if !DECOUPLED_PATTERN.contains(&(r, c)) {
                worst = worst.max(pt[(r, c)].norm() / row_max);
            }
        }
    }
    worst
}

/// The linear models and the analysis of them.
pub struct Analysis {
    pub plant: SampledModel,
    pub ft: SampledModel,
    pub report: ModelReport,
}

/// Build the carrier-level sampled plant and P_ft and analyse them with the controller's
/// law `k`; the gain intervals when asked for and the law is the reference `loops`.
pub fn analyse(
    sys: &CoupledSystem,
    k: &MimoController,
    loops: Option<&Loops>,
    with_gain_intervals: bool,
) -> Analysis {
    let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
    let plant = carrier_sampled(sys, steps, false);
    let ft = carrier_sampled(sys, steps, true);
    let eig = labelled_eigenvalues(&plant, sys);
    let su = &sys.setup;
    let unstable: Vec<&Eigen> = eig.iter().filter(|e| e.re > 0.0).collect();
    let lightly_damped = eig
        .iter()
        .filter(|e| {
            e.block == "mechanical" && e.im > 0.0 && e.damping() < 0.2 && e.freq_hz() < 10.0
        })
        .map(|e| LightlyDamped {
            freq_hz: e.freq_hz(),
            damping: e.damping(),
            label: e.label.clone(),
        })
        .collect();
    let ft_dc = dc_gain(&ft);
    let pt1 = decoupled_plant(&plant, &ft, 2.0 * PI);
    let lo = [0.005, 0.01];
    let m_lo: Vec<f64> = lo
        .iter()
        .map(|f| decoupled_plant(&plant, &ft, 2.0 * PI * f)[(1, 1)].norm())
        .collect();
    let slope = (m_lo[1] / m_lo[0]).ln() / (lo[1] / lo[0]).ln();
    let feedthrough_db_vs_hz = [0.01, 0.1, 1.0, 10.0, 100.0, 1000.0, 2500.0]
        .iter()
        .map(|&f| {
            let r = discrete_response(&ft.phi, &ft.gamma, &ft.c, 2.0 * PI * f, ft.ts)
                .unwrap_or_else(SingularResponse::unbounded);
            (f, 20.0 * r[(0, 0)].norm().log10())
        })
        .collect();
    let taps = markov_parameters(&ft, 4);
    let radius = closed_loop_radius(&plant, &ft, k);
    let gi = |kind| match loops {
        Some(loops) if with_gain_intervals => gain_interval(&plant, &ft, loops, kind),
        _ => None,
    };
    let gain_intervals = GainIntervals {
        k_z: gi(GainKind::Vertical),
        k_tilt: gi(GainKind::Tilt),
        lateral: gi(GainKind::Lateral),
    };
    let report = ModelReport {
        states: StateCounts {
            total: plant.n(),
            mechanical: 10,
            smoothing: 16,
            electrical: 24,
            anti_alias: 24,
        },
        u_bar_v: su.u_bar_v,
        c_null_pf: sys.geo.c_null_f() * 1e12,
        i_src_ma: su.i_src.map(|c| [c.re * 1e3, c.im * 1e3]),
        phi_u_rad: su.phi_u,
        phi_s_rad: su.phi_s,
        demod_gains: su.gains,
        zeta_trim_v: su.zeta_trim_v,
        electrode_amplitude_v: su.electrode_amplitude_v,
        c_null_output_v: su.zeta_trim_v,
        eigenvalues_rad_s: eig.iter().map(|e| [e.re, e.im]).collect(),
        unstable_rad_s: unstable.iter().map(|e| e.re).collect(),
        unstable_labels: unstable.iter().map(|e| e.label.clone()).collect(),
        lightly_damped,
        scale_factors: scale_factors(&plant, &ft, 1.0),
        feedthrough_dc: matrix_rows(&ft_dc),
        feedthrough_db_vs_hz,
        decoupled_plant_1hz_abs: matrix_rows(&pt1.map(|c| c.norm())),
        decoupled_offpattern_max_rel: off_pattern_ratio(&pt1),
        tilt_low_freq_slope: slope,
        first_taps_zeta1_u1: taps.iter().map(|t| t[(0, 0)]).collect(),
        closed_loop_spectral_radius: radius,
        gain_intervals,
        magnus_steps_per_carrier: steps,
        eigen_labels: eig,
    };
    Analysis { plant, ft, report }
}

pub mod calibrate;
pub mod calibrate_data;
pub mod calibrate_model;
pub mod calibrate_report;
pub mod calibrate_stats;
pub mod closed_loop_id;
pub mod design;
pub mod design_report;
pub mod disk;
pub mod explore;
pub mod explore_report;
pub mod explore_retune;
pub mod fd_subspace;
pub mod feedthrough_id;
pub mod frf;
pub mod hessenberg;
pub mod interlacing;
pub mod margins;
pub mod margins_report;
pub mod mismatch;
mod nan_json;
pub mod plant_id;
pub mod plant_id_compare;
pub mod plant_id_report;
pub mod report;
pub mod robust;
pub mod robust_report;
pub mod robust_sample;
pub mod robust_time;
pub mod statistics;
pub mod tune;
pub mod tune_objective;
pub mod tune_structure;
