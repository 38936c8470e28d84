//! The plant process (docs/design.md, "Timing contract"): publish ζ[k] at t_k = t_0 + k·ts,
//! wait for the u answering k until the command deadline, integrate [t_k, t_{k+1}] with
//! that command held, count everything that goes wrong, publish `status` at 10 Hz.
use crate::tick_stats::{TickStats, TickTiming};
use levsim_engine::levitation::LevitationMonitor;
use levsim_engine::{self as engine, EngineKind};
use levsim_faults::injector::Injector;
use levsim_ipc::services::{Events, Ipc, Progress, Pub, Sub, Truth, Zeta, U};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_record::messages::*;
use levsim_rt::clock::{now_ns, setup_realtime, wait_until_ns, RtReport, RtRequest};
use levsim_rt::wake::WakeTuner;

use levsim_sim::plant_core::{Answer, CommandPolicy, PlantCore};
use levsim_sim::schedule::Schedule;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub use super::plant_types::*;

/// How far (ticks) a lockstep plant, or replay `--fast`, may run ahead of a recorder it
/// waits for; well inside
/// the 1024-sample subscriber buffers.
pub const RECORDER_LAG: u64 = 256;

/// Sleep step while awaiting a command after the spin phase (ns).
const POLL_NS: u64 = 10_000;

struct Ports {
    zeta: Pub<Zeta>,
    truth: Pub<Truth>,
    events: Pub<Events>,
    u: Sub<U>,
}

/// The running plant: [`PlantCore`]'s per-tick logic wired to the ports and the clock.
struct Plant<'a> {
    opts: &'a PlantOptions,
    ports: Ports,
    core: PlantCore,
    stats: TickStats,
    tuner: WakeTuner,
    /// The last ζ published (repeated by the end-of-run marker of an interrupted run).
    last_zeta: [f64; 6],
}

/// What one tick is: its seq, its slot on the grid and how late it woke, and what its
/// sample's flags must say.
struct TickPlan {
    seq: u64,
    /// The tick's time on the grid (monotonic ns).
    tick_ns: u64,
    /// How late the plant woke for it (ns; `NONE` in lockstep).
    lateness_ns: u64,
    /// An overrun happened before this tick.
    overrun: bool,
    /// The last tick of the run.
    last: bool,
}

/// How the tick ended.
enum Tick {
    Stepped,
    Stopped,
}

impl Plant<'_> {
    /// Wait for the command answering `seq` until `deadline_ns` (monotonic).
    fn await_command(
        &mut self,
        seq: u64,
        deadline_ns: u64,
        stop: &AtomicBool,
    ) -> Result<Answer, PlantError> {
        let spin_end = now_ns() + self.opts.command_spin_us * 1000;
        loop {
            while let Some(cmd) = self.ports.u.try_recv()? {
                if cmd.seq == seq {
                    return Ok(Answer::Got(cmd, now_ns()));
                }
                // an answer to an earlier tick that missed its deadline, or a seq from
                // the future
                if cmd.seq < seq {
                    self.core.c.late_commands += 1;
                } else {
                    self.core.c.stray_commands += 1;
                }
            }
            let now = now_ns();
            if now >= deadline_ns || stop.load(Ordering::Relaxed) {
                return Ok(Answer::Missed);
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
                levsim_rt::clock::sleep_until_ns(deadline_ns.min(now + POLL_NS));
            }
        }
    }

    /// The status counters now (the statistics thread adds the percentiles).
    fn status(&self, seq: u64, flags: u32) -> PlantStatus {
        let margin = if self.opts.lockstep {
            0
        } else {
            self.tuner.margin_ns()
        };
        self.core.status(seq, flags, margin, self.stats.dropped())
    }

    fn publish_events(&mut self) -> Result<(), PlantError> {
        for ev in self.core.take_events() {
            self.ports.events.send(&ev)?;
        }
        Ok(())
    }

    /// One tick: sample, publish, await the answer, integrate.
    fn tick(&mut self, t: &TickPlan, stop: &AtomicBool) -> Result<(Tick, u32), PlantError> {
        let (seq, tick_ns, lateness_ns) = (t.seq, t.tick_ns, t.lateness_ns);
        let sampled = self.core.sample(seq);
        self.publish_events()?;
        let out = sampled?;
        let flags = self.core.flags(&out, t.overrun, t.last);
        let sample = self.core.sensor_sample(seq, &out, flags);
        self.ports.zeta.send(&sample)?;
        self.last_zeta = sample.zeta;
        let sent = now_ns();
        let deadline = if self.opts.lockstep {
            sent.saturating_add((self.opts.liveness_timeout_s * 1e9) as u64)
        } else {
            tick_ns.saturating_add(self.opts.command_deadline_us.saturating_mul(1000))
        };
        let answer = self.await_command(seq, deadline, stop)?;
        if matches!(answer, Answer::Missed) && stop.load(Ordering::Relaxed) {
            return Ok((Tick::Stopped, flags));
        }
        let rtt_ns = self.core.take_answer(answer, seq, sent)?;
        let (u_apply, truth) = self.core.apply(seq, &out, flags);
        self.ports.truth.send(&truth)?;
        let step_ns = self.core.integrate(&u_apply);
        self.stats.tick(TickTiming {
            rtt_ns,
            lateness_ns,
            step_ns,
        });
        Ok((Tick::Stepped, flags))
    }

    /// Lockstep with a recorder: never run more than [`RECORDER_LAG`] ticks ahead of it.
    fn wait_for_recorder(
        &self,
        progress: &Sub<Progress>,
        acked: &mut Option<u64>,
        seq: u64,
        stop: &AtomicBool,
    ) -> Result<(), PlantError> {
        let since = std::time::Instant::now();
        while acked.is_none_or(|a| seq > a + RECORDER_LAG) && seq >= RECORDER_LAG {
            progress.drain(|m| *acked = Some(m.seq))?;
            if acked.is_some_and(|a| seq <= a + RECORDER_LAG) || stop.load(Ordering::Relaxed) {
                break;
            }
            if since.elapsed().as_secs_f64() > self.opts.liveness_timeout_s {
                return Err(PlantError::RecorderSilent {
                    seq,
                    seconds: self.opts.liveness_timeout_s,
                });
            }
            progress.wait(Duration::from_millis(20))?;
        }
        Ok(())
    }
}

/// Run the plant until the duration is over or `stop` is set.
pub fn run_plant(
    opts: &PlantOptions,
    params: &Params,
    stop: &AtomicBool,
) -> Result<PlantSummary, PlantError> {
    let (sys, engine) = build_model(opts, params, stop)?;
    let ipc = Ipc::new(&opts.instance, "levsim-plant")?;
    let cleaned = ipc.cleanup_stale()?;
    if cleaned > 0 {
        say(
            opts,
            format!("removed the resources of {cleaned} dead iceoryx2 node(s)"),
        );
    }
    let ports = Ports::open(&ipc)?;
    // started before the real-time setup, so it keeps the default scheduling policy
    let stats = TickStats::start(&opts.instance, opts.effective_config(params)?)?;
    if !params.realism.is_off() {
        say(opts, "sensor/actuator realism on (see [realism])".into());
    }
    if !params.faults.is_empty() {
        say(opts, format!("{} scheduled fault(s)", params.faults.len()));
    }
    let realtime = (!opts.lockstep).then(|| {
        setup_realtime(RtRequest {
            mlockall: true,
            ..opts.rt
        })
    });
    if let Some(rep) = &realtime {
        say(opts, format!("real-time setup: {rep}"));
    }
    await_peers(opts, &ports, stop)?;
    let progress: Option<Sub<Progress>> = if opts.lockstep && opts.wait_recorder {
        Some(ipc.subscriber::<Progress>()?)
    } else {
        None
    };
    let ts_ns = (sys.ts * 1e9).round() as u64;
    let mut plant = Plant {
        opts,
        ports,
        core: plant_core(opts, params, &sys, engine, ts_ns),
        stats,
        tuner: opts.wake.tuner(ts_ns),
        last_zeta: [0.0; 6],
    };
    let wall_start = std::time::Instant::now();
    let (seq, last_flags) = plant.run_ticks(sys.ts, progress.as_ref(), stop)?;
    let interrupted = opts
        .duration_s
        .is_none_or(|d| seq < (d / sys.ts).round() as u64);
    let mut summary = plant.finish(seq, last_flags, sys.ts, interrupted)?;
    summary.wall_s = wall_start.elapsed().as_secs_f64();
    summary.realtime = realtime.map(|r: RtReport| r.to_string());
    Ok(summary)
}

/// "levsim-plant: …" on stderr, unless quiet.
fn say(opts: &PlantOptions, m: String) {
    if !opts.quiet {
        eprintln!("levsim-plant: {m}");
    }
}

/// The model and the engine: seconds of pure computation that Ctrl-C/SIGTERM interrupts
/// at once (nothing is open yet).
fn build_model(
    opts: &PlantOptions,
    params: &Params,
    stop: &AtomicBool,
) -> Result<(CoupledSystem, Box<dyn levsim_engine::Engine>), PlantError> {
    if opts.initial.rest && opts.engine == EngineKind::Sampled {
        return Err(PlantError::RestNeedsNonlinear);
    }
    let (kind, initial, setup_params) = (opts.engine, opts.initial, params.clone());
    let probe = !opts.lockstep;
    let (sys, engine, step) = super::during_setup(stop, move || {
        CoupledSystem::new(&setup_params).map(|sys| {
            let step = probe.then(|| probe_step(kind, &sys, &initial));
            let engine = engine::build(kind, &sys, &initial);
            (sys, engine, step)
        })
    })
    .ok_or(PlantError::Interrupted)?
    .map_err(PlantError::from)?;
    if let Some(step) = step {
        warn_if_too_slow(opts, &step, sys.ts);
    }
    Ok((sys, engine))
}

/// The engine's step cost on this machine, measured before the run on a second engine.
struct StepProbe {
    p50_us: f64,
    steps: usize,
}

/// Steps a probe engine at the trim command for up to 200 ticks or 100 ms.
fn probe_step(kind: EngineKind, sys: &CoupledSystem, initial: &engine::Initial) -> StepProbe {
    let mut probe = engine::build(kind, sys, initial);
    let u = sys.trim_command();
    let started = std::time::Instant::now();
    let mut costs_us = Vec::with_capacity(200);
    while costs_us.len() < 200 && started.elapsed() < Duration::from_millis(100) {
        let t = std::time::Instant::now();
        probe.step(&u);
        costs_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    costs_us.sort_by(f64::total_cmp);
    StepProbe {
        p50_us: costs_us[costs_us.len() / 2],
        steps: costs_us.len(),
    }
}

/// Real time is out of reach when one engine step takes most of the period: said at
/// start-up, even when quiet (the run's verdict says it again from the measured ticks).
fn warn_if_too_slow(opts: &PlantOptions, step: &StepProbe, ts_s: f64) {
    let period_us = ts_s * 1e6;
    let m = format!(
        "the {} engine steps in {:.1} µs (p50 of {} probe steps) of the {:.0} µs period",
        opts.engine.name(),
        step.p50_us,
        step.steps,
        period_us
    );
    if step.p50_us > STEP_SHARE_MAX * period_us {
        eprintln!("levsim-plant: warning: {m}: this run cannot keep real time (expect overruns and skipped ticks); --lockstep runs it deterministically");
    } else {
        say(opts, m);
    }
}

/// The share of the period an engine step may take and real time still be in reach (the
/// rest is the command's round trip and the wake-up).
const STEP_SHARE_MAX: f64 = 0.75;

impl Ports {
    fn open(ipc: &Ipc) -> Result<Self, PlantError> {
        Ok(Ports {
            zeta: ipc.publisher::<Zeta>()?,
            truth: ipc.publisher::<Truth>()?,
            events: ipc.publisher::<Events>()?,
            u: ipc.subscriber::<U>()?,
        })
    }
}

/// Waits for a controller (lockstep: fails without one; real time: starts anyway after the
/// wait) and for the ζ subscribers the run asks for.
fn await_peers(opts: &PlantOptions, ports: &Ports, stop: &AtomicBool) -> Result<(), PlantError> {
    let stopped = || stop.load(Ordering::Relaxed);
    let wait_s = if opts.lockstep {
        opts.liveness_timeout_s
    } else {
        opts.wait_controller_s
    };
    say(
        opts,
        format!(
            "engine {}, {} mode, waiting for a controller on levsim/{}/u",
            opts.engine.name(),
            if opts.lockstep {
                "lockstep"
            } else {
                "real-time"
            },
            opts.instance
        ),
    );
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
        say(
            opts,
            format!("no controller after {wait_s} s; starting anyway (commands will be missing)"),
        );
    }
    ports.zeta.wait_for_subscribers(
        opts.min_subscribers,
        Duration::from_secs_f64(wait_s),
        stopped,
    )?;
    ports.zeta.update_connections()?;
    Ok(())
}

/// The IPC-free core of the run: the engine, the fault injector, the levitation check and
/// the command policy of `opts`.
fn plant_core(
    opts: &PlantOptions,
    params: &Params,
    sys: &CoupledSystem,
    engine: Box<dyn levsim_engine::Engine>,
    ts_ns: u64,
) -> PlantCore {
    PlantCore::new(
        engine,
        Injector::new(&params.faults, sys.ts, params.realism.seed),
        LevitationMonitor::new(
            sys.geo,
            opts.engine == EngineKind::Sampled,
            opts.initial.rest,
        ),
        CommandPolicy {
            engine: opts.engine,
            lockstep: opts.lockstep,
            on_missing: opts.on_missing,
            liveness_timeout_s: opts.liveness_timeout_s,
        },
        sys.trim_command(),
        ts_ns,
    )
}

impl Plant<'_> {
    /// The ticks of the run on the grid (real time: waking by the tuned margin; lockstep:
    /// held back by the recorder when asked), a status every 0.1 s; the last seq and the
    /// flags of its sample.
    fn run_ticks(
        &mut self,
        ts_s: f64,
        progress: Option<&Sub<Progress>>,
        stop: &AtomicBool,
    ) -> Result<(u64, u32), PlantError> {
        let opts = self.opts;
        let n_ticks = opts.duration_s.map(|d| (d / ts_s).round() as u64);
        let status_every = ((0.1 / ts_s).round() as u64).max(1);
        let mut schedule = Schedule {
            t0_ns: now_ns() + 1_000_000,
            ts_ns: (ts_s * 1e9).round() as u64,
            slot: 0,
            policy: opts.overrun,
        };
        let (mut seq, mut last_flags, mut overrun) = (0u64, 0u32, false);
        let mut acked: Option<u64> = None;
        while n_ticks.is_none_or(|n| seq < n) && !stop.load(Ordering::Relaxed) {
            let tick_ns = schedule.tick_ns();
            let mut lateness_ns = crate::tick_stats::NONE;
            if !opts.lockstep {
                let w = wait_until_ns(tick_ns, self.tuner.margin_ns());
                if w.slept {
                    self.tuner.observe(w.sleep_late_ns);
                }
                lateness_ns = w.late_ns;
            }
            if let Some(p) = progress {
                self.wait_for_recorder(p, &mut acked, seq, stop)?;
            }
            let plan = TickPlan {
                seq,
                tick_ns,
                lateness_ns,
                overrun,
                last: n_ticks.is_some_and(|n| seq + 1 == n),
            };
            let (done, flags) = self.tick(&plan, stop)?;
            last_flags = flags;
            if matches!(done, Tick::Stopped) {
                break;
            }
            seq += 1;
            overrun = if opts.lockstep {
                schedule.slot += 1;
                false
            } else {
                schedule.advance(now_ns(), &mut self.core.c)
            };
            // the last tick's status is the final one (`finish`), published once
            if seq.is_multiple_of(status_every) && !plan.last {
                let st = self.status(seq, flags);
                self.stats.status(st);
            }
        }
        Ok((seq, last_flags))
    }

    /// The end of the run: the final status (the statistics thread's whole-run
    /// percentiles), after an interrupted run the end-of-run marker, and the summary (its
    /// wall time and real-time setup are the caller's).
    fn finish(
        self,
        seq: u64,
        last_flags: u32,
        ts_s: f64,
        interrupted: bool,
    ) -> Result<PlantSummary, PlantError> {
        let end = if interrupted {
            FLAG_END_OF_RUN | FLAG_INTERRUPTED
        } else {
            FLAG_END_OF_RUN
        };
        let last_status = self.status(seq, last_flags | end);
        let wake = (!self.opts.lockstep).then(|| self.tuner.report());
        let stats_dropped = self.stats.dropped();
        let lost = self.core.levitation.lost();
        let Plant {
            stats,
            core,
            opts,
            ports,
            last_zeta,
            ..
        } = self;
        let PlantCore {
            c, touched, engine, ..
        } = core;
        let timings = stats.finish(last_status)?;
        if interrupted {
            // after the final status, so whoever ends on the marker has the final counts
            ports.zeta.send(&SensorSample {
                seq,
                t_ns: seq * (ts_s * 1e9).round() as u64,
                zeta: last_zeta,
                flags: (last_flags & !FLAG_END_OF_RUN) | end,
            })?;
        }
        Ok(PlantSummary {
            engine: opts.engine.name(),
            lockstep: opts.lockstep,
            counters: c,
            rtt_us: timings.rtt_us,
            lateness_us: timings.lateness_us,
            step_us: timings.step_us,
            wake,
            stats_dropped,
            wall_s: 0.0,
            simulated_s: engine.time_s(),
            realtime: None,
            touched,
            levitation_lost_at_s: lost.map(|(k, _)| k as f64 * ts_s),
            levitation_lost_cause: lost.map(|(_, c)| c.describe()),
            interrupted,
        })
    }
}
