//! The time-domain check of a robustness study (`levsim robust --time-domain`): per sample,
//! the pulse experiment of the controller configuration run in process, in lockstep, on a
//! nonlinear engine (no IPC). The controller is the real one, built as `levsim-controller`
//! builds it from the *nominal* plant: its trim (ū, ζ_trim) and the model's feedthrough taps.
//! Recorded per sample: the peak excursions, touchdown, loss of levitation (when and why)
//! and whether the outcome agrees with the linear study's stability verdict.
use serde::{Deserialize, Serialize};

use levsim_control::config::ControllerConfig;
use levsim_control::controller::{Controller, PlantTrim};
use levsim_control::feedthrough::FirTaps;
use levsim_control::setup::controller_setup;
use levsim_engine::levitation::LevitationMonitor;
use levsim_engine::{EngineKind, Initial};
use levsim_model::geometry::Geometry;
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;

/// What the time-domain check runs.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct TimeDomain {
    /// `averaged` or `carrier` (the nonlinear engines).
    pub engine: EngineKind,
    /// Length of the experiment (s).
    pub duration_s: f64,
}

/// One sample's time-domain outcome.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TimeResult {
    /// Largest |z| (m), |θ| or |φ| (rad) and |x| or |y| (m) while levitated.
    pub peak_z_m: f64,
    pub peak_tilt_rad: f64,
    pub peak_lateral_m: f64,
    /// The disk touched the landing stops at some tick.
    pub touchdown: bool,
    /// When levitation was lost (s), and why; `None`: held to the end.
    pub lost_at_s: Option<f64>,
    pub lost_because: Option<String>,
    /// Levitation held exactly when the linear study called the loop stable.
    pub agrees_with_linear: bool,
}

/// The nominal controller's parts every sample shares.
pub struct TimeShared {
    pub td: TimeDomain,
    ctrl: ControllerConfig,
    trim: PlantTrim,
    taps: FirTaps,
}

impl TimeShared {
    /// The controller of `ctrl` set up on the nominal system `nominal`.
    pub fn new(td: TimeDomain, nominal: &CoupledSystem, ctrl: &ControllerConfig) -> Self {
        let (trim, taps) = controller_setup(nominal, ctrl.feedthrough.model_taps);
        TimeShared {
            td,
            ctrl: ctrl.clone(),
            trim,
            taps,
        }
    }

    /// Runs the experiment on the plant `params` (the sample's parameters, before the
    /// mismatch is applied: the engine applies the realism itself); `linear_stable` is the
    /// linear study's verdict. `Err`: the plant or the controller cannot be built.
    pub fn run(&self, params: &Params, linear_stable: bool) -> Result<TimeResult, String> {
        let sys = CoupledSystem::new(params).map_err(|e| e.to_string())?;
        let mut engine = levsim_engine::build(self.td.engine, &sys, &Initial::default());
        let mut ctrl = Controller::new(&self.ctrl, self.trim.clone(), &self.taps)
            .map_err(|e| e.to_string())?;
        let mut monitor = LevitationMonitor::new(Geometry::new(params), false, false);
        let ticks = (self.td.duration_s / sys.ts).round() as u64;
        let mut r = TimeResult {
            peak_z_m: 0.0,
            peak_tilt_rad: 0.0,
            peak_lateral_m: 0.0,
            touchdown: false,
            lost_at_s: None,
            lost_because: None,
            agrees_with_linear: false,
        };
        for k in 0..ticks {
            let out = engine.output();
            r.touchdown |= out.touchdown;
            if let Some(cause) = monitor.check(k, &out.q, out.touchdown) {
                r.lost_at_s = Some(k as f64 * sys.ts);
                r.lost_because = Some(cause.describe().to_string());
                break;
            }
            let q = out.q;
            r.peak_lateral_m = r.peak_lateral_m.max(q[0].abs()).max(q[1].abs());
            r.peak_z_m = r.peak_z_m.max(q[2].abs());
            r.peak_tilt_rad = r.peak_tilt_rad.max(q[3].abs()).max(q[4].abs());
            let (u, _) = ctrl.step(k, &out.zeta);
            engine.step(&u);
        }
        r.agrees_with_linear = linear_stable == r.lost_at_s.is_none();
        Ok(r)
    }
}

/// What the time-domain outcomes say together.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TimeSummary {
    pub engine: EngineKind,
    pub duration_s: f64,
    pub evaluated: u64,
    pub held: u64,
    pub lost: u64,
    pub touched_down: u64,
    /// Samples whose outcome disagrees with the linear verdict (index order).
    pub disagree: Vec<u64>,
    /// p50, p95, p99 and the largest peak |z| (m) and peak tilt (rad) of the held samples.
    #[serde(deserialize_with = "crate::nan_json::array")]
    pub peak_z_m: [f64; 4],
    #[serde(deserialize_with = "crate::nan_json::array")]
    pub peak_tilt_rad: [f64; 4],
}

/// The summary of `(index, outcome)` pairs.
pub fn summarize(td: &TimeDomain, results: &[(u64, &TimeResult)]) -> TimeSummary {
    let held: Vec<&TimeResult> = results
        .iter()
        .map(|(_, r)| *r)
        .filter(|r| r.lost_at_s.is_none())
        .collect();
    let quantiles = |f: &dyn Fn(&TimeResult) -> f64| {
        let mut v: Vec<f64> = held.iter().map(|r| f(r)).collect();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| super::statistics::quantile(&v, p);
        [
            q(0.5),
            q(0.95),
            q(0.99),
            v.last().copied().unwrap_or(f64::NAN),
        ]
    };
    TimeSummary {
        engine: td.engine,
        duration_s: td.duration_s,
        evaluated: results.len() as u64,
        held: held.len() as u64,
        lost: (results.len() - held.len()) as u64,
        touched_down: results.iter().filter(|(_, r)| r.touchdown).count() as u64,
        disagree: results
            .iter()
            .filter(|(_, r)| !r.agrees_with_linear)
            .map(|(i, _)| *i)
            .collect(),
        peak_z_m: quantiles(&|r| r.peak_z_m),
        peak_tilt_rad: quantiles(&|r| r.peak_tilt_rad),
    }
}
