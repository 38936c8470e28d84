//! What a plant run is given and what it reports: options, policies, errors, the counters
//! of the timing contract (from levsim-sim) and the summary (docs/design.md, "Timing
//! contract").
use levsim_engine::{EngineKind, Initial};
use levsim_model::params::Params;
use levsim_record::plant_config::{PlantConfig, PlantConfigError, PlantConfigText};
use levsim_rt::clock::RtRequest;
use levsim_rt::latency::Percentiles;
use levsim_rt::wake::{WakeMode, WakeReport};
pub use levsim_sim::policy::{
    sanitize, Counters, MissingPolicy, OverrunPolicy, TickError, DAC_LIMIT_V, DEFAULT_DEADLINE_US,
};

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
            command_deadline_us: DEFAULT_DEADLINE_US,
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
/// `levsim-plant`'s exit code when its run ended with the disk lost (it ran to its end, or
/// until stopped, as asked; the loss is also on the `events` topic and in `--json`).
pub const EXIT_LEVITATION_LOST: i32 = 4;

#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error(transparent)]
    Ipc(#[from] levsim_ipc::services::IpcError),
    #[error(transparent)]
    Tick(#[from] TickError),
    #[error(transparent)]
    Params(#[from] levsim_model::params::ParamError),
    #[error(
        "no controller connected to levsim/{instance}/u within {seconds} s (lockstep needs one)"
    )]
    NoController { instance: String, seconds: f64 },
    #[error("lockstep: the recorder stopped acknowledging (at tick {seq}, {seconds} s)")]
    RecorderSilent { seq: u64, seconds: f64 },
    #[error("cannot publish the effective configuration: {0}")]
    EffectiveConfig(#[source] PlantConfigError),
    #[error("interrupted during setup")]
    Interrupted,
    #[error("--initial rest needs a nonlinear engine (carrier or averaged); the sampled engine is linear and has no contact")]
    RestNeedsNonlinear,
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
    /// Stopped by SIGINT/SIGTERM before the end of the run.
    pub interrupted: bool,
}
