//! The plant's per-tick policies and what they count: the missing-command and overrun
//! policies, the counters of the timing contract (docs/design.md, "Timing contract"), the
//! check of an incoming command and the errors that end a tick.

/// What the plant does when a command misses its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum MissingPolicy {
    /// Hold the previous command (zero-order hold continues).
    Hold,
    /// Fall back to the trim command ū.
    Trim,
}

/// What the plant does after an integration ends past the next tick boundary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum OverrunPolicy {
    /// Resume at the next boundary of the t_0 + k·ts grid and count the skipped slots.
    Skip,
    /// Run the late ticks back to back until the schedule is caught up.
    CatchUp,
}

/// What ends a run inside the tick itself.
#[derive(Debug, thiserror::Error)]
pub enum TickError {
    #[error("lockstep: no command for tick {seq} within {seconds} s (controller silent or dead)")]
    ControllerSilent { seq: u64, seconds: f64 },
    #[error("the disk state became non-finite at tick {0}")]
    NonFinite(u64),
    #[error("initial rest needs a nonlinear engine (averaged or carrier)")]
    RestNeedsNonlinear,
    #[error("{0}")]
    Params(#[from] levsim_model::params::ParamError),
}

/// Counters of the timing contract, declared once with the status payload they are
/// published in (`levsim_record::messages::PlantStatus`, the fields marked `=> name`). Every
/// tick is answered or missed: `answered_commands + missed_commands = ticks`.
pub use levsim_record::messages::Counters;

/// The command deadline after each tick a real-time plant gives by default (µs).
pub const DEFAULT_DEADLINE_US: u64 = 150;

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

/// "No value" for one timing field of a tick (e.g. the round trip when no answer came).
pub const NONE: u64 = u64::MAX;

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
