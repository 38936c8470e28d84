//! `levsim run`: launch plant, controller and recorder as separate processes, show a live
//! status line, and summarise the run truthfully.
//!
//! - Any process that fails, at start-up or later, ends the run: the others are stopped
//!   (SIGINT, then SIGKILL) and the error names the process and its last line.
//! - Levitation lost (the plant's `events`) ends the run with an error unless
//!   `allow_loss`.
//! - The motion summary comes from every truth sample: read back from the recording when
//!   there is one; in lockstep without one, the launcher holds the plant back as a recorder
//!   does; in real time without one, it says how much it saw.
use super::children::{Kid, Kids, GRACE};
use super::config_files::ConfigFiles;
use super::run_summary::{
    quiet_window, Experiment, MachineCheck, RunSummary, SummarySource, Tracker,
};
use super::verdict::{Interruption, Limits, Verdict};
use crate::{Doing, LaunchError};
use levsim_control::config::ControllerConfig;
use levsim_engine::levitation::LossCause;
use levsim_engine::EngineKind;
use levsim_faults::controller_kill::{ControllerKill, KillAction};
use levsim_faults::{
    EVENT_CONTROLLER_ANSWERED, EVENT_CONTROLLER_KILLED, EVENT_CONTROLLER_RESTARTED,
    EVENT_LEVITATION_LOST,
};
use levsim_ipc::services::{Events, Ipc, Progress, Pub, Status, Sub, Truth, U};
use levsim_model::params::Params;
use levsim_record::messages::{EventRecord, PlantStatus, RecorderProgress, FLAG_INTERRUPTED};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Options of `levsim run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub instance: String,
    pub engine: EngineKind,
    pub lockstep: bool,
    /// Simulated seconds; None: to the end of the controller's excitation plus 0.1 s, or the
    /// paper's 6 s.
    pub duration_s: Option<f64>,
    /// `None`: do not record.
    pub record: Option<PathBuf>,
    pub plant_config: Option<PathBuf>,
    pub controller_config: Option<PathBuf>,
    pub initial: String,
    /// Extra arguments for the plant (e.g. `--on-missing trim`).
    pub plant_args: Vec<String>,
    /// Print the live status line.
    pub live: bool,
    /// Extra arguments for the recorder (e.g. `--viz-rate-hz 250`).
    pub recorder_args: Vec<String>,
    /// The recording's message encoding.
    pub encoding: levsim_record::Encoding,
    /// Serve the live view on this address (docs/live-view.md), at `live_rate_hz`.
    pub live_view: Option<std::net::SocketAddr>,
    /// Rate of the 5 kHz topics in the live view (Hz of simulated time).
    pub live_rate_hz: f64,
    /// A lost levitation does not fail the run.
    pub allow_loss: bool,
    /// Real time: skip the one-second machine check.
    pub skip_machine_check: bool,
    /// The limits that turn the verdict into the exit code.
    pub limits: Limits,
}

/// A command that runs the levsim program `name` (`levsim-plant`, …): the sibling executable
/// if it was built, otherwise the running `levsim` with the hidden `__plant`-style subcommand.
pub fn program(name: &str) -> Command {
    let path = sibling(name);
    if path.exists() {
        return Command::new(path);
    }
    let mut c = Command::new(std::env::current_exe().unwrap_or_else(|_| PathBuf::from("levsim")));
    c.arg(format!("__{}", name.trim_start_matches("levsim-")));
    c
}

/// The sibling executable `name` next to the running one.
pub fn sibling(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from(name));
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    // integration tests run from target/<profile>/deps
    let cand = dir.join(name);
    if cand.exists() {
        return cand;
    }
    dir.parent().map(|p| p.join(name)).unwrap_or(cand)
}

/// The machine check before a real-time run: a bare SCHED_FIFO sleeper for one second.
fn machine_check(deadline_us: u64) -> Result<MachineCheck, LaunchError> {
    let b = super::bench::baseline(5000, deadline_us)?;
    let out_of_reach = b.later_than_deadline as f64 > 0.01 * b.ticks as f64;
    Ok(MachineCheck {
        ticks: b.ticks,
        lateness_p50_us: b.lateness_us.p50,
        lateness_p99_us: b.lateness_us.p99,
        lateness_max_us: b.lateness_us.max,
        later_than_deadline: b.later_than_deadline,
        deadline_us: deadline_us as f64,
        deadline_out_of_reach: out_of_reach,
    })
}

/// The command deadline the plant will keep (µs): its `--deadline-us` among the arguments
/// passed to it, or its default. An unparsable value is the plant's to refuse.
fn plant_deadline_us(plant_args: &[String]) -> u64 {
    let mut given = None;
    for (i, a) in plant_args.iter().enumerate() {
        if let Some(v) = a.strip_prefix("--deadline-us=") {
            given = v.parse().ok();
        } else if a == "--deadline-us" {
            given = plant_args.get(i + 1).and_then(|v| v.parse().ok());
        }
    }
    given.unwrap_or(levsim_runtime::plant_types::DEFAULT_DEADLINE_US)
}

/// The live ports of the launcher.
struct Watch {
    truth: Sub<Truth>,
    status: Sub<Status>,
    events: Sub<Events>,
    /// Commands, to time the restarted controller's first answer (only with kills).
    u: Option<Sub<U>>,
    /// Lockstep without a recorder: the launcher acknowledges truth like a recorder.
    progress: Option<Pub<Progress>>,
    /// The launcher's own events (controller kills).
    publish: Option<Pub<Events>>,
}

/// What the loop learnt so far.
struct Seen {
    tracker: Tracker,
    last_status: Option<PlantStatus>,
    lost: Option<(f64, String)>,
    event_seq: u64,
}

impl Watch {
    /// The launcher's ports: truth, status and events always; commands and its own events
    /// when controller kills are scheduled; progress when it holds a lockstep plant back.
    fn open(ipc: &Ipc, kills: bool, hold_plant: bool) -> Result<Self, LaunchError> {
        Ok(Watch {
            truth: ipc.subscriber::<Truth>()?,
            status: ipc.subscriber::<Status>()?,
            events: ipc.subscriber::<Events>()?,
            u: if kills {
                Some(ipc.subscriber::<U>()?)
            } else {
                None
            },
            progress: if hold_plant {
                Some(
                    ipc.publisher::<Progress>()
                        .map_err(LaunchError::ProgressTaken)?,
                )
            } else {
                None
            },
            publish: if kills {
                Some(ipc.publisher::<Events>()?)
            } else {
                None
            },
        })
    }

    fn drain(&self, seen: &mut Seen) {
        let _ = self.truth.drain(|t| seen.tracker.add(&t));
        if let (Some(p), Some(seq)) = (&self.progress, seen.tracker.prev_seq) {
            let _ = p.send(&RecorderProgress {
                seq,
                messages: seen.tracker.samples,
            });
        }
        let _ = self.status.drain(|s| seen.last_status = Some(s));
        let _ = self.events.drain(|e| {
            if e.kind == EVENT_LEVITATION_LOST && seen.lost.is_none() {
                let cause = LossCause::from_code(e.channel)
                    .map_or("levitation lost (unknown cause)", LossCause::describe);
                seen.lost = Some((
                    e.t_ns as f64 * 1e-9,
                    format!("{cause} (largest |height| {:.1} µm)", e.value[0] * 1e6),
                ));
            }
        });
    }

    fn announce(&self, seen: &mut Seen, kind: u32, t_s: f64, value: f64) {
        if let Some(p) = &self.publish {
            let _ = p.send(&EventRecord {
                seq: seen.event_seq,
                t_ns: (t_s * 1e9) as u64,
                kind,
                channel: 0,
                value: [value, 0.0],
            });
            seen.event_seq += 1;
        }
    }
}

/// The run's length when none is given: the controller's excitation to its end (and 0.1 s),
/// else the paper's 6 s pulse experiment.
pub fn default_duration_s(ctrl: &ControllerConfig, ts_s: f64) -> f64 {
    if ctrl.excitation.enabled {
        let plan = levsim_control::excitation::ExcitationPlan::new(&ctrl.excitation, ts_s);
        plan.end_sample() as f64 * ts_s + 0.1
    } else {
        6.0
    }
}

/// Run plant, controller and (optionally) recorder; returns the summary or the first failure.
pub fn run(opts: &RunOptions, stop: &AtomicBool) -> Result<RunSummary, LaunchError> {
    let params = Params::load(opts.plant_config.as_deref())?;
    check_initial(&params, &opts.initial)?;
    let ctrl_cfg = ControllerConfig::load(opts.controller_config.as_deref())?;
    let files = ConfigFiles::new(opts, &params, &ctrl_cfg)?;
    let ts_s = params.ts_s();
    let duration_s = opts
        .duration_s
        .unwrap_or_else(|| default_duration_s(&ctrl_cfg, ts_s));
    let mut summary = RunSummary::default();
    if !opts.lockstep && !opts.skip_machine_check {
        summary.machine_check = Some(check_machine(&opts.plant_args)?);
    }
    if stop.load(Ordering::Relaxed) {
        // Ctrl-C before any process started: nothing ran, and nothing failed
        summary.verdict = Verdict::judge(
            None,
            opts.lockstep,
            ts_s,
            Some(by_signal(None)),
            true,
            opts.limits,
        );
        return Ok(summary);
    }
    let ipc = Ipc::new(&opts.instance, "levsim-run")?;
    ipc.cleanup_stale()?;
    let kills = if opts.lockstep {
        // a lockstep plant needs every answer: there the fault is the plant's command loss
        Vec::new()
    } else {
        ControllerKill::schedule(&params.faults, ts_s)
    };
    // the recorder runs for a file, a live view, or both
    let recorder_on = opts.record.is_some() || opts.live_view.is_some();
    let watch = Watch::open(&ipc, !kills.is_empty(), opts.lockstep && !recorder_on)?;
    let mut kids = Kids::default();
    if recorder_on {
        kids.0.push(spawn_recorder(opts, &files)?);
    }
    kids.0.push(spawn_controller(opts, &files)?);
    let mut plant = plant_command(opts, &files, duration_s, recorder_on);
    kids.0
        .push(Kid::spawn("plant", &mut plant, false).doing("cannot start levsim-plant")?);
    let mut sup = Supervision {
        opts,
        files: &files,
        ts_s,
        watch,
        kids,
        kills,
        seen: Seen {
            tracker: Tracker::new(quiet_window(&ctrl_cfg.disturbance, duration_s)),
            last_status: None,
            lost: None,
            event_seq: 0,
        },
        interrupted: false,
        signalled: None,
        failure: None,
    };
    sup.supervise(stop)?;
    let signalled = sup.signalled.clone();
    let (seen, kills) = sup.finish()?;
    summarize(opts, &ctrl_cfg, ts_s, seen, &kills, signalled, summary)
}

/// The plant's `--initial` (its text), checked against the gap before anything starts.
fn check_initial(params: &Params, initial: &str) -> Result<(), LaunchError> {
    let init: levsim_engine::Initial = initial.parse().map_err(LaunchError::Invalid)?;
    let geo = levsim_model::geometry::Geometry::new(params);
    levsim_engine::levitation::LevitationMonitor::new(geo, false, false)
        .check_initial(&init)
        .map_err(LaunchError::Invalid)
}

/// An interruption by Ctrl-C or a termination request, at the last sample seen.
fn by_signal(at_s: Option<f64>) -> Interruption {
    Interruption {
        at_s,
        by: "SIGINT or SIGTERM (Ctrl-C)".into(),
    }
}

/// The machine check before a real-time run, said in one line when the plant's deadline is
/// out of the machine's reach.
fn check_machine(plant_args: &[String]) -> Result<MachineCheck, LaunchError> {
    let deadline_us = plant_deadline_us(plant_args);
    let m = machine_check(deadline_us)?;
    if m.deadline_out_of_reach {
        eprintln!(
            "levsim run: on this machine a real-time sleeper wakes up to {:.0} µs late (p99 {:.0} µs; {} of {} wake-ups missed the {deadline_us} µs command deadline): expect missed commands; --lockstep runs deterministically instead",
            m.lateness_max_us, m.lateness_p99_us, m.later_than_deadline, m.ticks
        );
    }
    Ok(m)
}

/// `levsim-recorder` for the run's file and live view, with the controller's configuration
/// (the plant's reaches the recording on `plant_config`).
fn spawn_recorder(opts: &RunOptions, files: &ConfigFiles) -> Result<Kid, LaunchError> {
    let mut c = program("levsim-recorder");
    c.args(["--instance", &opts.instance, "--force"]);
    if let Some(rec) = &opts.record {
        if let Some(dir) = rec.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).doing(format!("cannot create {}", dir.display()))?;
        }
        c.arg("--output").arg(rec);
    }
    if let Some(addr) = opts.live_view {
        c.arg(format!("--live={addr}"))
            .arg(format!("--live-rate-hz={}", opts.live_rate_hz));
    }
    // the configuration is attached from the run's private copy, but the recording names
    // the user's file (the copy is gone after the run)
    let named = |p: &Option<PathBuf>| {
        p.as_ref()
            .map_or("(built-in defaults)".into(), |p| p.display().to_string())
    };
    c.arg(format!(
        "--meta=controller_config_path={}",
        named(&opts.controller_config)
    ));
    c.arg(format!(
        "--meta=plant_config_path={}",
        named(&opts.plant_config)
    ));
    c.arg(format!("--encoding={}", opts.encoding.message_encoding()))
        .arg("--controller-config")
        .arg(&files.controller)
        .args(&opts.recorder_args)
        .stdout(Stdio::null());
    Kid::spawn("recorder", &mut c, false).doing("cannot start levsim-recorder")
}

/// `levsim-controller` with the run's configurations (also its restart after a kill).
fn spawn_controller(opts: &RunOptions, files: &ConfigFiles) -> Result<Kid, LaunchError> {
    let mut c = program("levsim-controller");
    c.args(["--instance", &opts.instance])
        .arg("--config")
        .arg(&files.controller)
        .arg("--plant-config")
        .arg(&files.plant)
        .arg("--setup-cache")
        .arg(&files.setup_cache)
        .arg("--quiet")
        .stdout(Stdio::null());
    Kid::spawn("controller", &mut c, false).doing("cannot start levsim-controller")
}

/// `levsim-plant` for the run: engine, duration, configuration, initial condition, the
/// subscribers it waits for, lockstep, and the arguments passed through.
fn plant_command(
    opts: &RunOptions,
    files: &ConfigFiles,
    duration_s: f64,
    recorder_on: bool,
) -> Command {
    let mut c = program("levsim-plant");
    c.args(["--instance", &opts.instance, "--engine", opts.engine.name()])
        .args(["--duration", &duration_s.to_string()])
        .arg("--config")
        .arg(&files.plant)
        .args(["--initial", &opts.initial])
        .args([
            "--min-subscribers",
            &(1 + usize::from(recorder_on)).to_string(),
        ]);
    if opts.lockstep {
        c.arg("--lockstep").arg("--wait-recorder");
    }
    c.args(&opts.plant_args)
        .arg("--quiet")
        .stdout(Stdio::null());
    c
}
/// The running processes and what the launcher has seen of them.
struct Supervision<'a> {
    opts: &'a RunOptions,
    files: &'a ConfigFiles,
    ts_s: f64,
    watch: Watch,
    kids: Kids,
    kills: Vec<ControllerKill>,
    seen: Seen,
    /// The children were asked to stop (Ctrl-C, levitation lost, or a failure).
    interrupted: bool,
    /// Ctrl-C or SIGTERM stopped the run, at the last sample seen.
    signalled: Option<Interruption>,
    /// The first child that failed, as one line.
    failure: Option<String>,
}

impl Supervision<'_> {
    /// Watches the run until the plant is done or every child has exited: drains the topics,
    /// times and carries out controller kills, stops the children on Ctrl-C, a lost disk or
    /// a failure, and keeps the status line.
    fn supervise(&mut self, stop: &AtomicBool) -> Result<(), LaunchError> {
        let started = Instant::now();
        let mut next_print = Instant::now();
        loop {
            let _ = self.watch.truth.wait(Duration::from_millis(10));
            self.watch.drain(&mut self.seen);
            self.time_answers();
            if self.seen.tracker.prev_seq.is_some() {
                self.apply_kills()?;
            }
            let lost = self.seen.lost.is_some() && !self.opts.allow_loss;
            let signalled = stop.load(Ordering::Relaxed);
            if signalled && self.signalled.is_none() {
                let at_s = self.seen.tracker.prev_seq.map(|k| k as f64 * self.ts_s);
                self.signalled = Some(by_signal(at_s));
            }
            if (signalled || lost) && !self.interrupted {
                self.interrupted = true;
                self.kids.interrupt();
            }
            if self.opts.live && Instant::now() >= next_print {
                next_print = Instant::now() + Duration::from_millis(250);
                self.print_status_line();
            }
            if !self.interrupted {
                let failed = self.kids.failed().map(|k| k.was_interrupted());
                if let Some(was_interrupted) = failed {
                    if was_interrupted && self.plant_interrupted() {
                        // SIGINT/SIGTERM to the plant alone: the others end on its marker
                        let at_s = self.seen.tracker.prev_seq.map(|k| k as f64 * self.ts_s);
                        self.signalled = Some(Interruption {
                            at_s,
                            by: "SIGINT or SIGTERM to the plant".into(),
                        });
                    } else {
                        self.failure = self.kids.failed().map(|k| k.failure());
                        self.kids.stop_all(GRACE);
                    }
                    self.interrupted = true;
                }
            }
            let plant_done = self.kids.get("plant").is_none_or(|k| k.poll().is_some());
            if self.kids.all_exited()
                || (plant_done && started.elapsed() > Duration::from_millis(100))
            {
                return Ok(());
            }
        }
    }

    /// The plant was stopped before the end of its run: it exited with [`EXIT_INTERRUPTED`],
    /// or its final status (drained now) says so.
    fn plant_interrupted(&mut self) -> bool {
        self.watch.drain(&mut self.seen);
        let by_status = self
            .seen
            .last_status
            .is_some_and(|s| s.flags & FLAG_INTERRUPTED != 0);
        by_status || self.kids.get("plant").is_some_and(|k| k.was_interrupted())
    }

    /// A restarted controller's first answer ends its outage.
    fn time_answers(&mut self) {
        let Some(u) = &self.watch.u else {
            return;
        };
        let (kills, watch, seen, ts_s) = (&mut self.kills, &self.watch, &mut self.seen, self.ts_s);
        let _ = u.drain(|cmd| {
            for k in kills.iter_mut() {
                if let Some(ticks) = k.answered(cmd.seq) {
                    watch.announce(
                        seen,
                        EVENT_CONTROLLER_ANSWERED,
                        cmd.seq as f64 * ts_s,
                        ticks as f64 * ts_s,
                    );
                }
            }
        });
    }

    /// Kills and restarts the controller as the fault schedule says, announcing each.
    fn apply_kills(&mut self) -> Result<(), LaunchError> {
        let now_seq = self.seen.tracker.prev_seq.unwrap_or(0);
        let t_s = now_seq as f64 * self.ts_s;
        for i in 0..self.kills.len() {
            match self.kills[i].due(now_seq) {
                Some(KillAction::Kill) => {
                    let pid = self.kids.take("controller").map(|mut k| {
                        k.kill();
                        k.child.id()
                    });
                    let pid = pid.unwrap_or(0) as f64;
                    self.watch
                        .announce(&mut self.seen, EVENT_CONTROLLER_KILLED, t_s, pid);
                }
                Some(KillAction::Restart) => {
                    let k = spawn_controller(self.opts, self.files)?;
                    let pid = k.child.id() as f64;
                    self.kids.0.push(k);
                    self.watch
                        .announce(&mut self.seen, EVENT_CONTROLLER_RESTARTED, t_s, pid);
                }
                None => {}
            }
        }
        Ok(())
    }

    /// The live status line, rewritten in place with `\r`.
    fn print_status_line(&self) {
        let Some(s) = &self.seen.last_status else {
            return;
        };
        let now_s = self.seen.tracker.prev_seq.unwrap_or(0) as f64 * self.ts_s;
        let l = self.seen.tracker.latest();
        eprint!(
            "\rt {:6.1} s (sim)  tick {:>8}  missed {:>4}  late {:>4}  overruns {:>4}  z {:>+8.3} µm  θ {:>+8.3} µrad  φ {:>+8.3} µrad  x {:>+8.2} µm  y {:>+8.2} µm ",
            now_s, s.tick, s.missed_commands, s.late_commands, s.overruns, l[0], l[1], l[2], l[3], l[4]
        );
        let _ = std::io::stderr().flush();
    }

    /// Ends the run: the controller and recorder end by themselves after the end-of-run
    /// sample, within the grace period, else they are stopped. Fails with the first failure
    /// that was not caused by the launcher's own stop (a lost disk is reported by the
    /// summary instead); returns what was seen and the kills.
    fn finish(mut self) -> Result<(Seen, Vec<ControllerKill>), LaunchError> {
        if self.opts.live {
            eprintln!(); // ends the status line before the children's last lines
        }
        self.kids.finish(GRACE);
        let mut failure = self.failure.take();
        if failure.is_none() && !self.interrupted {
            failure = self.kids.failed().map(|k| k.failure());
        }
        if failure.is_none() {
            failure = self
                .kids
                .get("plant")
                .filter(|k| k.has_failed())
                .map(|k| k.failure());
        }
        self.watch.drain(&mut self.seen);
        if let Some(f) = failure {
            // a child that ended on the launcher's own Ctrl-C (a plant still in its set-up
            // exits 130) did not fail: the verdict says the run was interrupted
            if self.signalled.is_none() && (self.seen.lost.is_none() || self.opts.allow_loss) {
                return Err(LaunchError::Failed(f));
            }
        }
        Ok((self.seen, self.kills))
    }
}

/// The run's summary, from every truth sample of the recording when it can be read back,
/// else from what the launcher saw; fails after printing it when levitation was lost.
fn summarize(
    opts: &RunOptions,
    ctrl_cfg: &ControllerConfig,
    ts_s: f64,
    seen: Seen,
    kills: &[ControllerKill],
    signalled: Option<Interruption>,
    mut summary: RunSummary,
) -> Result<RunSummary, LaunchError> {
    let d = &ctrl_cfg.disturbance;
    let quiet_from = d.start_s.iter().fold(0.0f64, |a, s| a.max(s + d.width_s));
    let expected = seen.last_status.map_or(0, |s| s.tick);
    summary.truth_expected = expected;
    summary.source = SummarySource::Live;
    let mut tracker = seen.tracker;
    if let Some(rec) = &opts.record {
        match levsim_record::reader::read_recording(rec) {
            Ok(r) if !r.truth.is_empty() => {
                let mut t = Tracker::new(tracker.window);
                for s in &r.truth {
                    t.add(s);
                }
                tracker = t;
                summary.source = SummarySource::Recording;
            }
            Ok(_) => {}
            Err(e) => eprintln!("levsim run: cannot read the recording back ({e}); the summary is from the live view"),
        }
    }
    if summary.source == SummarySource::Live && (tracker.samples < expected || tracker.gaps > 0) {
        summary.source = SummarySource::LivePartial;
    }
    tracker.fill(&mut summary, quiet_from, ts_s);
    summary.experiment = Experiment::of(ctrl_cfg, ts_s);
    if matches!(summary.experiment, Experiment::Excitation { .. }) {
        // the motion is the excitation's: no settling, no jitter to speak of
        summary.jitter = None;
        summary.jitter_window_s = None;
        for e in [
            &mut summary.z_um,
            &mut summary.theta_urad,
            &mut summary.phi_urad,
            &mut summary.x_um,
            &mut summary.y_um,
        ] {
            e.settling_s = None;
        }
    }
    summary.last_status = seen.last_status;
    summary.controller_outages_s = kills
        .iter()
        .filter(|k| k.restart)
        .map(|k| k.outage_ticks().map(|t| t as f64 * ts_s))
        .collect();
    summary.record = opts.record.as_ref().map(|p| p.display().to_string());
    summary.verdict = Verdict::judge(
        seen.last_status.as_ref(),
        opts.lockstep,
        ts_s,
        signalled,
        seen.lost.is_none(),
        opts.limits,
    );
    if let Some((t, cause)) = seen.lost {
        summary.levitation_lost_at_s = Some(t);
        summary.levitation_lost_cause = Some(cause.clone());
        if !opts.allow_loss {
            // the summary still goes to stderr, so the run can be understood
            eprint!("{summary}");
            return Err(LaunchError::LevitationLost { t_s: t, cause });
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_machine_check_holds_the_plant_to_its_own_deadline() {
        let args = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(plant_deadline_us(&args(&[])), 150);
        assert_eq!(plant_deadline_us(&args(&["--deadline-us", "90"])), 90);
        assert_eq!(
            plant_deadline_us(&args(&["--on-missing", "trim", "--deadline-us=120"])),
            120
        );
        // the last one counts, as for clap
        assert_eq!(
            plant_deadline_us(&args(&["--deadline-us=120", "--deadline-us", "60"])),
            60
        );
    }
}
