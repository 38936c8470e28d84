//! The plant process (DESIGN.md "Timing contract"): publish ζ[k] at t_k = t_0 + k·ts,
//! wait for the u answering k until the command deadline, integrate [t_k, t_{k+1}] with
//! that command held, count everything that goes wrong, publish `status` at 10 Hz.
use crate::engine::{self, Engine, EngineKind, Initial, PlantOutput};
use crate::faults::injector::Injector;
use crate::faults::{EVENT_LIFTOFF, EVENT_TOUCHDOWN};
use crate::ipc::clock::{now_ns, setup_realtime, wait_until_ns, RtReport, RtRequest};
use crate::ipc::messages::*;
use crate::ipc::services::{Events, Ipc, Progress, Pub, Status, Sub, Truth, Zeta, U};
use crate::model::params::Params;
use crate::model::system::CoupledSystem;
use hdrhistogram::Histogram;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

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
    /// Spin tail before each tick (µs): sleep to t_k − spin, then spin to t_k.
    pub spin_us: u64,
    /// Spin while awaiting the command before sleeping in small steps (µs).
    pub command_spin_us: u64,
    /// Lockstep: never run more than [`RECORDER_LAG`] ticks ahead of the recorder.
    pub wait_recorder: bool,
    pub rt: RtRequest,
    /// Print nothing but errors.
    pub quiet: bool,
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
            spin_us: 10,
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
    #[error("--initial rest needs a nonlinear engine (carrier or averaged); the sampled engine is linear and has no contact")]
    RestNeedsNonlinear,
}

/// Counters of the timing contract; all are in `status` and the recording.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Counters {
    pub ticks: u64,
    pub missed_commands: u64,
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub rejected_commands: u64,
    pub clamped_commands: u64,
    pub late_commands: u64,
    /// Commands dropped by a scheduled command loss or controller kill.
    pub lost_commands: u64,
    /// Events published (fault start/end, touchdown, lift-off).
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
    pub wall_s: f64,
    pub simulated_s: f64,
    pub realtime: Option<String>,
    pub touched: bool,
}

/// p50/p99/p99.9/max of a histogram (µs).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Percentiles {
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50: h.value_at_quantile(0.5) as f64 / 1e3,
            p99: h.value_at_quantile(0.99) as f64 / 1e3,
            p999: h.value_at_quantile(0.999) as f64 / 1e3,
            max: h.max() as f64 / 1e3,
        }
    }
}

pub(crate) fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds")
}

/// How far (ticks) a lockstep plant may run ahead of a recorder it waits for; well inside
/// the 1024-sample subscriber buffers.
pub const RECORDER_LAG: u64 = 256;

/// Sleep step while awaiting a command after the spin phase (ns).
const POLL_NS: u64 = 10_000;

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

struct Ports {
    zeta: Pub<Zeta>,
    truth: Pub<Truth>,
    status: Pub<Status>,
    events: Pub<Events>,
    u: Sub<U>,
}

/// The running plant.
struct Plant<'a> {
    opts: &'a PlantOptions,
    ports: Ports,
    engine: Box<dyn Engine>,
    trim: [f64; 4],
    ts_ns: u64,
    c: Counters,
    rtt: Histogram<u64>,
    lateness: Histogram<u64>,
    step: Histogram<u64>,
    rtt_all: Histogram<u64>,
    lateness_all: Histogram<u64>,
    step_all: Histogram<u64>,
    touched: bool,
}

enum Await {
    Got(ActuatorCommand, u64),
    Missed,
}

impl Plant<'_> {
    fn truth(&self, seq: u64, out: &PlantOutput, u: &[f64; 4], flags: u32) -> TruthSample {
        TruthSample {
            seq,
            t_ns: seq * self.ts_ns,
            q: out.q,
            q_dot: out.q_dot,
            electrode_amplitude_v: out.electrode_amplitude_v,
            pair_force_n: out.pair_force_n,
            u_applied_v: *u,
            flags,
        }
    }

    /// Wait for the command answering `seq` until `deadline_ns` (monotonic).
    fn await_command(
        &mut self,
        seq: u64,
        deadline_ns: u64,
        stop: &AtomicBool,
    ) -> Result<Await, PlantError> {
        let spin_end = now_ns() + self.opts.command_spin_us * 1000;
        loop {
            while let Some(cmd) = self.ports.u.try_recv()? {
                if cmd.seq == seq {
                    return Ok(Await::Got(cmd, now_ns()));
                }
                // an answer to an earlier tick that missed its deadline, or garbage
                if cmd.seq < seq {
                    self.c.late_commands += 1;
                } else {
                    self.c.rejected_commands += 1;
                }
            }
            let now = now_ns();
            if now >= deadline_ns || stop.load(Ordering::Relaxed) {
                return Ok(Await::Missed);
            }
            if now < spin_end {
                std::hint::spin_loop();
                continue;
            }
            let remaining = deadline_ns - now;
            if remaining > 2_000_000 {
                // long waits (lockstep): block on the event until the controller notifies
                self.ports
                    .u
                    .wait(Duration::from_nanos(remaining.min(50_000_000)))?;
            } else {
                // short waits: iceoryx2's timed wait is too coarse for a 200 µs period;
                // sleep in small absolute steps instead (no spinning)
                crate::ipc::clock::sleep_until_ns(deadline_ns.min(now + POLL_NS));
            }
        }
    }

    fn publish_status(&mut self, seq: u64, flags: u32) -> Result<(), PlantError> {
        let p = |h: &Histogram<u64>, q: f64| {
            if h.is_empty() {
                0
            } else {
                h.value_at_quantile(q)
            }
        };
        let st = PlantStatus {
            tick: self.c.ticks,
            t_ns: seq * self.ts_ns,
            engine: self.opts.engine.code(),
            lockstep: u32::from(self.opts.lockstep),
            missed_commands: self.c.missed_commands,
            overruns: self.c.overruns,
            skipped_ticks: self.c.skipped_ticks,
            rejected_commands: self.c.rejected_commands + self.c.late_commands,
            rtt_p50_ns: p(&self.rtt, 0.5),
            rtt_p99_ns: p(&self.rtt, 0.99),
            rtt_p999_ns: p(&self.rtt, 0.999),
            rtt_max_ns: self.rtt.max(),
            lateness_p99_ns: p(&self.lateness, 0.99),
            lateness_max_ns: self.lateness.max(),
            step_p50_ns: p(&self.step, 0.5),
            step_max_ns: self.step.max(),
            flags,
        };
        self.ports.status.send(&st)?;
        self.rtt.reset();
        self.lateness.reset();
        self.step.reset();
        Ok(())
    }

    fn record(h: &mut Histogram<u64>, all: &mut Histogram<u64>, v: u64) {
        let v = v.max(1);
        let _ = h.record(v);
        let _ = all.record(v);
    }
}

/// Run the plant until the duration is over or `stop` is set.
pub fn run_plant(
    opts: &PlantOptions,
    params: &Params,
    stop: &AtomicBool,
) -> Result<PlantSummary, PlantError> {
    let sys = CoupledSystem::new(params)?;
    let ipc = Ipc::new(&opts.instance, "levsim-plant")?;
    let cleaned = ipc.cleanup_stale()?;
    let say = |m: String| {
        if !opts.quiet {
            eprintln!("levsim-plant: {m}");
        }
    };
    if cleaned > 0 {
        say(format!(
            "removed the resources of {cleaned} dead iceoryx2 node(s)"
        ));
    }
    let ports = Ports {
        zeta: ipc.publisher::<Zeta>()?,
        truth: ipc.publisher::<Truth>()?,
        status: ipc.publisher::<Status>()?,
        events: ipc.publisher::<Events>()?,
        u: ipc.subscriber::<U>()?,
    };
    if opts.initial.rest && opts.engine == EngineKind::Sampled {
        return Err(PlantError::RestNeedsNonlinear);
    }
    let engine = engine::realism::build(opts.engine, &sys, &opts.initial);
    let mut injector = Injector::new(&params.faults, sys.ts, params.realism.seed);
    if !params.realism.is_off() {
        say("sensor/actuator realism on (see [realism])".into());
    }
    if !params.faults.is_empty() {
        say(format!("{} scheduled fault(s)", params.faults.len()));
    }
    let realtime = (!opts.lockstep).then(|| {
        setup_realtime(RtRequest {
            mlockall: true,
            ..opts.rt
        })
    });
    if let Some(rep) = &realtime {
        say(format!("real-time setup: {rep}"));
    }
    let stopped = || stop.load(Ordering::Relaxed);
    let wait_s = if opts.lockstep {
        opts.liveness_timeout_s
    } else {
        opts.wait_controller_s
    };
    say(format!(
        "engine {}, {} mode, waiting for a controller on levsim/{}/u",
        opts.engine.name(),
        if opts.lockstep {
            "lockstep"
        } else {
            "real-time"
        },
        opts.instance
    ));
    let connected = ports
        .u
        .wait_for_publishers(1, Duration::from_secs_f64(wait_s), stopped)?;
    if !connected && opts.lockstep && !stopped() {
        return Err(PlantError::NoController {
            instance: opts.instance.clone(),
            seconds: wait_s,
        });
    }
    if !connected && !stopped() {
        say(format!(
            "no controller after {wait_s} s; starting anyway (commands will be missing)"
        ));
    }
    ports.zeta.wait_for_subscribers(
        opts.min_subscribers,
        Duration::from_secs_f64(wait_s),
        stopped,
    )?;
    ports.zeta.update_connections()?;
    let mut plant = Plant {
        opts,
        ports,
        engine,
        trim: sys.trim_command(),
        ts_ns: (sys.ts * 1e9).round() as u64,
        c: Counters::default(),
        rtt: histogram(),
        lateness: histogram(),
        step: histogram(),
        rtt_all: histogram(),
        lateness_all: histogram(),
        step_all: histogram(),
        touched: false,
    };
    let n_ticks = opts.duration_s.map(|d| (d / sys.ts).round() as u64);
    let ts_ns = plant.ts_ns;
    let status_every = ((0.1 / sys.ts).round() as u64).max(1);
    let mut u_hold = plant.trim;
    let mut held = false;
    let mut clamped = false;
    let mut overrun_flag = false;
    let wall_start = std::time::Instant::now();
    let t0 = now_ns() + 1_000_000;
    let mut slot: u64 = 0;
    let mut seq: u64 = 0;
    let mut last_flags = 0;
    let progress: Option<Sub<Progress>> = if opts.lockstep && opts.wait_recorder {
        Some(ipc.subscriber::<Progress>()?)
    } else {
        None
    };
    let mut acked: Option<u64> = None;
    let mut was_touching = false;
    while n_ticks.is_none_or(|n| seq < n) && !stopped() {
        let tick_ns = t0 + slot * ts_ns;
        if !opts.lockstep {
            let late = wait_until_ns(tick_ns, opts.spin_us * 1000);
            Plant::record(&mut plant.lateness, &mut plant.lateness_all, late);
        }
        if let Some(p) = &progress {
            let since = std::time::Instant::now();
            while acked.is_none_or(|a| seq > a + RECORDER_LAG) && seq >= RECORDER_LAG {
                p.drain(|m| acked = Some(m.seq))?;
                if acked.is_some_and(|a| seq <= a + RECORDER_LAG) || stopped() {
                    break;
                }
                if since.elapsed().as_secs_f64() > opts.liveness_timeout_s {
                    return Err(PlantError::RecorderSilent {
                        seq,
                        seconds: opts.liveness_timeout_s,
                    });
                }
                p.wait(Duration::from_millis(20))?;
            }
        }
        let mut out = plant.engine.output();
        if !out.q.iter().chain(&out.zeta).all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite(seq));
        }
        if out.touchdown != was_touching {
            let kind = if out.touchdown {
                EVENT_TOUCHDOWN
            } else {
                EVENT_LIFTOFF
            };
            injector.event(seq, kind, 0, [out.q[2], 0.0]);
            was_touching = out.touchdown;
        }
        plant.touched |= out.touchdown;
        injector.tick(seq);
        for ev in injector.take_events() {
            plant.ports.events.send(&ev)?;
            plant.c.events_published += 1;
        }
        injector.apply_zeta(&mut out.zeta);
        let last = n_ticks.is_some_and(|n| seq + 1 == n);
        let mut flags = 0;
        if out.touchdown {
            flags |= FLAG_TOUCHDOWN;
        }
        if held {
            flags |= FLAG_COMMAND_HELD;
            if opts.on_missing == MissingPolicy::Trim {
                flags |= FLAG_TRIM_FALLBACK;
            }
        }
        if clamped {
            flags |= FLAG_COMMAND_CLAMPED;
        }
        if overrun_flag {
            flags |= FLAG_OVERRUN;
        }
        if last {
            flags |= FLAG_END_OF_RUN;
        }
        if opts.lockstep {
            flags |= FLAG_LOCKSTEP;
        }
        last_flags = flags;
        plant.ports.zeta.send(&SensorSample {
            seq,
            t_ns: seq * ts_ns,
            zeta: out.zeta,
            flags,
        })?;
        let sent = now_ns();
        let deadline = if opts.lockstep {
            sent + (opts.liveness_timeout_s * 1e9) as u64
        } else {
            tick_ns + opts.command_deadline_us * 1000
        };
        match plant.await_command(seq, deadline, stop)? {
            Await::Got(_, at) if injector.commands_lost() => {
                Plant::record(&mut plant.rtt, &mut plant.rtt_all, at - sent);
                plant.c.lost_commands += 1;
                held = true;
                clamped = false;
                if opts.on_missing == MissingPolicy::Trim {
                    u_hold = plant.trim;
                }
            }
            Await::Got(cmd, at) => {
                Plant::record(&mut plant.rtt, &mut plant.rtt_all, at - sent);
                let (ok, was_clamped) = sanitize(&cmd.u);
                clamped = was_clamped;
                if was_clamped {
                    plant.c.clamped_commands += 1;
                }
                match ok {
                    Some(u) => {
                        u_hold = u;
                        held = false;
                    }
                    None => {
                        plant.c.rejected_commands += 1;
                        held = true;
                    }
                }
            }
            Await::Missed => {
                if stopped() {
                    break;
                }
                if opts.lockstep && !injector.commands_lost() {
                    return Err(PlantError::ControllerSilent {
                        seq,
                        seconds: opts.liveness_timeout_s,
                    });
                }
                plant.c.missed_commands += 1;
                held = true;
                if opts.on_missing == MissingPolicy::Trim {
                    u_hold = plant.trim;
                }
            }
        }
        let u_apply = injector.delay_command(u_hold);
        plant
            .ports
            .truth
            .send(&plant.truth(seq, &out, &u_apply, flags))?;
        let s0 = now_ns();
        plant.engine.step(&u_apply);
        let s1 = now_ns();
        Plant::record(&mut plant.step, &mut plant.step_all, s1 - s0);
        plant.c.ticks += 1;
        seq += 1;
        slot += 1;
        overrun_flag = false;
        if !opts.lockstep && s1 > t0 + slot * ts_ns {
            plant.c.overruns += 1;
            overrun_flag = true;
            if opts.overrun == OverrunPolicy::Skip {
                let next = (s1 - t0).div_ceil(ts_ns);
                plant.c.skipped_ticks += next - slot;
                slot = next;
            }
        }
        if seq.is_multiple_of(status_every) {
            plant.publish_status(seq, flags)?;
        }
    }
    plant.publish_status(seq, last_flags)?;
    Ok(PlantSummary {
        engine: opts.engine.name(),
        lockstep: opts.lockstep,
        counters: plant.c,
        rtt_us: Percentiles::of(&plant.rtt_all),
        lateness_us: Percentiles::of(&plant.lateness_all),
        step_us: Percentiles::of(&plant.step_all),
        wall_s: wall_start.elapsed().as_secs_f64(),
        simulated_s: plant.engine.time_s(),
        realtime: realtime.map(|r: RtReport| r.to_string()),
        touched: plant.touched,
    })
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
