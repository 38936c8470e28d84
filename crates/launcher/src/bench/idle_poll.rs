//! `levsim bench --idle-poll`: the bare sleeper plain and with `/dev/cpu_dma_latency` held
//! at 0 µs, back to back, and the default real-time run again while it is held: the ratio of
//! the wake-up latencies and the idle time the polling takes (docs/performance.md).
use super::Baseline;
use super::{baseline, realtime_run, BenchOptions, Load, RealtimeRun, DEFAULT_SPINS};
use crate::LaunchError;
use levsim_rt::idle_poll::{idle_residency_us, IdlePoll};
use serde::Serialize;
use std::time::Instant;

/// The sleeper plain and held, with the share of the CPUs' time each spent polling idle.
#[derive(Debug, Clone, Default, Serialize)]
pub struct IdlePollFigures {
    pub plain_sleeper: Baseline,
    pub held_sleeper: Baseline,
    /// Share of all CPUs' wall time spent in the polling idle state (0…1; `None` without
    /// cpuidle in sysfs), plain and held.
    pub plain_poll_share: Option<f64>,
    pub held_poll_share: Option<f64>,
    /// Plain over held sleeper lateness, p50 and p99.
    pub p50_ratio: f64,
    pub p99_ratio: f64,
    /// The default real-time run while held.
    pub held_run: RealtimeRun,
}

/// `f`'s result and the share of the CPUs' time in the polling idle state while it ran.
fn polled<T>(f: impl FnOnce() -> Result<T, LaunchError>) -> Result<(T, Option<f64>), LaunchError> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    let (before, t) = (idle_residency_us(), Instant::now());
    let v = f()?;
    let wall_us = t.elapsed().as_secs_f64() * 1e6;
    let share = before
        .zip(idle_residency_us())
        .map(|((p0, _), (p1, _))| (p1.saturating_sub(p0)) as f64 / (wall_us * cpus));
    Ok((v, share))
}

/// Measure the sleeper plain, then held, then the default run held (the hold is released
/// at the end, also on an error).
pub fn measure(opts: &BenchOptions, deadline_us: u64) -> Result<IdlePollFigures, LaunchError> {
    let (plain, plain_share) = polled(|| baseline(opts.ticks, deadline_us))?;
    let hold = IdlePoll::hold().map_err(|e| LaunchError::Failed(e.to_string()))?;
    let (held, held_share) = polled(|| baseline(opts.ticks, deadline_us))?;
    let run = realtime_run(opts, "default-idle-poll", DEFAULT_SPINS, Load::Idle)?;
    drop(hold);
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::INFINITY };
    Ok(IdlePollFigures {
        p50_ratio: ratio(plain.lateness_us.p50, held.lateness_us.p50),
        p99_ratio: ratio(plain.lateness_us.p99, held.lateness_us.p99),
        plain_sleeper: plain,
        held_sleeper: held,
        plain_poll_share: plain_share,
        held_poll_share: held_share,
        held_run: run,
    })
}
