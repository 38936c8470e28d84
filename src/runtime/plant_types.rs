//! What a plant run is given and what it reports: options, policies, errors, the counters
//! of the timing contract and the summary (docs/design.md, "Timing contract"); and the
//! check of an incoming command.
use crate::engine::{EngineKind, Initial};
use crate::ipc::clock::RtRequest;
use crate::ipc::latency::Percentiles;
use crate::ipc::plant_config::{PlantConfig, PlantConfigText};
use crate::ipc::wake::{WakeMode, WakeReport};
use crate::model::params::Params;

/// What the plant does when a command misses its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum MissingPolicy {
    /// Hold the previous command (zero-order hold continues).
    Hold,
    /// Fall back to the trim command ū.
    Trim,
}

/// What the plant does after an integration ends past the next tick boundary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum OverrunPolicy {
    /// Resume at the next boundary of the t_0 + k·ts grid and count the skipped slots.
    Skip,
    /// Run the late ticks back to back until the schedule is caught up.
    CatchUp,
}

/// Options of one plant run.
#[derive(Debug, Clone)]
pub struct PlantOptions {
    pub instance: String,
    pub engine: EngineKind,
    pub lockstep: bool,
    /// Run length; `None` runs until stopped.
    pub duration_s: Option<f64>,
    pub initial: Initial,
    /// Command deadline after t_k (µs), real-time only.
    pub command_deadline_us: u64,
    pub on_missing: MissingPolicy,
    pub overrun: OverrunPolicy,
    /// Lockstep: how long the plant waits for a command (or a controller) before failing.
    pub liveness_timeout_s: f64,
    /// Real time: how long to wait for a controller before starting anyway.
    pub wait_controller_s: f64,
    /// Wait until this many ζ subscribers (controller, recorder, …) are connected.
    pub min_subscribers: usize,
    /// How early before each tick the plant wakes (sleep to t_k − margin, spin to t_k):
    /// tuned to the machine's measured lateness within a CPU budget, or fixed.
    pub wake: WakeMode,
    /// Spin while awaiting the command before sleeping in small steps (µs).
    pub command_spin_us: u64,
    /// Lockstep: never run more than [`RECORDER_LAG`] ticks ahead of the recorder.
    pub wait_recorder: bool,
    pub rt: RtRequest,
    /// Print nothing but errors.
    pub quiet: bool,
}

impl PlantOptions {
    /// The effective configuration this run publishes on `plant_config`: engine, mode,
    /// initial condition and the plant TOML with every default filled in.
    pub fn effective_config(&self, params: &Params) -> Result<Box<PlantConfig>, PlantError> {
        let text = PlantConfigText {
            engine: self.engine.name().into(),
            lockstep: self.lockstep,
            duration_s: self.duration_s,
            initial: self.initial.to_string(),
            toml: toml::to_string(params).ok(),
        };
        PlantConfig::new(&text).map_err(PlantError::EffectiveConfig)
    }
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self {
            instance: "levsim".into(),
            engine: EngineKind::Sampled,
            lockstep: false,
            duration_s: None,
            initial: Initial::default(),
            command_deadline_us: 150,
            on_missing: MissingPolicy::Hold,
            overrun: OverrunPolicy::Skip,
            liveness_timeout_s: 10.0,
            wait_controller_s: 10.0,
            min_subscribers: 1,
            wake: WakeMode::default(),
            command_spin_us: 30,
            wait_recorder: false,
            rt: RtRequest::default(),
            quiet: false,
        }
    }
}

/// A run that could not proceed.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error(transparent)]
    Ipc(#[from] crate::ipc::services::IpcError),
    #[error(transparent)]
    Params(#[from] crate::model::params::ParamError),
    #[error(
        "no controller connected to levsim/{instance}/u within {seconds} s (lockstep needs one)"
    )]
    NoController { instance: String, seconds: f64 },
    #[error("lockstep: no command for tick {seq} within {seconds} s (controller silent or dead)")]
    ControllerSilent { seq: u64, seconds: f64 },
    #[error("lockstep: the recorder stopped acknowledging (at tick {seq}, {seconds} s)")]
    RecorderSilent { seq: u64, seconds: f64 },
    #[error("the disk state became non-finite at tick {0}")]
    NonFinite(u64),
    #[error("cannot publish the effective configuration: {0}")]
    EffectiveConfig(String),
    #[error("--initial rest needs a nonlinear engine (carrier or averaged); the sampled engine is linear and has no contact")]
    RestNeedsNonlinear,
}

/// Counters of the timing contract; all are in `status` and the recording. Every tick is
/// answered or missed: `answered_commands + missed_commands = ticks`.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Counters {
    pub ticks: u64,
    /// Ticks whose command (with the tick's seq) arrived by the deadline.
    pub answered_commands: u64,
    /// Ticks with no command by the deadline (previous command, or ū, held).
    pub missed_commands: u64,
    /// Commands that arrived after their tick's deadline (discarded).
    pub late_commands: u64,
    /// Answered commands with a non-finite value (previous command held).
    pub rejected_commands: u64,
    /// Answered commands beyond ±10 V (clamped, applied).
    pub clamped_commands: u64,
    /// Answered commands dropped by a scheduled command loss or controller kill.
    pub lost_commands: u64,
    /// Commands whose seq answers no tick published yet (discarded).
    pub stray_commands: u64,
    pub overruns: u64,
    pub skipped_ticks: u64,
    /// Events published (fault start/end, touchdown, lift-off, levitation lost).
    pub events_published: u64,
}

/// The end-of-run summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlantSummary {
    pub engine: &'static str,
    pub lockstep: bool,
    pub counters: Counters,
    pub rtt_us: Percentiles,
    pub lateness_us: Percentiles,
    pub step_us: Percentiles,
    /// The adaptive wake-up before each tick, at the end of the run (real time).
    pub wake: Option<WakeReport>,
    /// Timing samples the statistics thread could not take.
    pub stats_dropped: u64,
    pub wall_s: f64,
    pub simulated_s: f64,
    pub realtime: Option<String>,
    pub touched: bool,
    /// Simulated time at which levitation was lost (s), and why.
    pub levitation_lost_at_s: Option<f64>,
    pub levitation_lost_cause: Option<&'static str>,
}

/// Largest DAC voltage the plant accepts (V); larger values are clamped.
pub const DAC_LIMIT_V: f64 = 10.0;

/// Check a command: non-finite → rejected (None), out of range → clamped.
pub fn sanitize(u: &[f64; 4]) -> (Option<[f64; 4]>, bool) {
    if u.iter().any(|v| !v.is_finite()) {
        return (None, false);
    }
    let clamped = u.iter().any(|v| v.abs() > DAC_LIMIT_V);
    (Some(u.map(|v| v.clamp(-DAC_LIMIT_V, DAC_LIMIT_V))), clamped)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_rejects_non_finite_and_clamps_huge() {
        assert_eq!(
            sanitize(&[1.0, 2.0, 3.0, 4.0]),
            (Some([1.0, 2.0, 3.0, 4.0]), false)
        );
        assert_eq!(sanitize(&[f64::NAN, 2.0, 3.0, 4.0]).0, None);
        assert_eq!(sanitize(&[f64::INFINITY, 2.0, 3.0, 4.0]).0, None);
        assert_eq!(
            sanitize(&[1e300, -1e300, 0.0, 0.0]),
            (Some([10.0, -10.0, 0.0, 0.0]), true)
        );
    }
}
