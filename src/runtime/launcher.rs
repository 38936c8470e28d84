//! `levsim run`: launch plant, controller and recorder as separate processes, show a live
//! status line, and summarise the run.
use crate::control::config::ControllerConfig;
use crate::engine::EngineKind;
use crate::ipc::messages::{PlantStatus, TruthSample};
use crate::ipc::services::{Ipc, Status, Sub, Truth};
use crate::model::params::Params;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Options of `levsim run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub instance: String,
    pub engine: EngineKind,
    pub lockstep: bool,
    pub duration_s: f64,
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
}

/// Peak and final deviation and settling time of one coordinate.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Excursion {
    pub peak: f64,
    pub final_abs: f64,
    /// Time after the end of the last disturbance until the coordinate stays within 10 %
    /// of its peak (s); `None` if it never does.
    pub settling_s: Option<f64>,
}

/// The end-of-run summary of `levsim run`.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RunSummary {
    /// z, θ, φ, x, y in µm / µrad.
    pub z_um: Excursion,
    pub theta_urad: Excursion,
    pub phi_urad: Excursion,
    pub x_um: Excursion,
    pub y_um: Excursion,
    pub truth_samples: u64,
    pub truth_gaps: u64,
    pub last_status: Option<StatusView>,
    pub touched: bool,
    /// RMS about the trend of z, θ, φ, x, y (µm, µrad) over `jitter_window_s`, from the
    /// live truth view (see docs/faults.md).
    pub jitter: Option<[f64; 5]>,
    pub jitter_window_s: Option<[f64; 2]>,
    pub record: Option<String>,
}

/// The timing counts of the last status.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct StatusView {
    pub ticks: u64,
    pub missed: u64,
    pub overruns: u64,
    pub skipped: u64,
    pub rejected: u64,
    pub rtt_p99_us: f64,
}

impl From<&PlantStatus> for StatusView {
    fn from(s: &PlantStatus) -> Self {
        Self {
            ticks: s.tick,
            missed: s.missed_commands,
            overruns: s.overruns,
            skipped: s.skipped_ticks,
            rejected: s.rejected_commands,
            rtt_p99_us: s.rtt_p99_ns as f64 / 1e3,
        }
    }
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

/// The config file handed to the children: the user's, or the effective values written to a
/// temporary file (removed when dropped) so the recorder can attach them.
struct ConfigFile {
    path: PathBuf,
    temporary: bool,
}

impl ConfigFile {
    fn new(
        given: &Option<PathBuf>,
        text: String,
        stem: &str,
        instance: &str,
    ) -> std::io::Result<Self> {
        if let Some(p) = given {
            return Ok(Self {
                path: p.clone(),
                temporary: false,
            });
        }
        let path = std::env::temp_dir().join(format!(
            "levsim-{instance}-{}-{stem}.toml",
            std::process::id()
        ));
        std::fs::write(&path, text)?;
        Ok(Self {
            path,
            temporary: true,
        })
    }
}

impl Drop for ConfigFile {
    fn drop(&mut self) {
        if self.temporary {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

struct Children(Vec<(&'static str, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            if let Ok(None) = c.try_wait() {
                // SAFETY: sending SIGINT to a child we spawned.
                unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
            }
        }
        for (_, c) in &mut self.0 {
            let _ = c.wait();
        }
    }
}

/// Tracks the truth stream for the summary.
#[derive(Default)]
struct Tracker {
    peak: [f64; 5],
    last: [f64; 5],
    /// Last time each coordinate exceeded 10 % of its running peak (s).
    last_exceed: [f64; 5],
    samples: u64,
    gaps: u64,
    prev_seq: Option<u64>,
    touched: bool,
    /// Samples inside the jitter window.
    window: Option<[f64; 2]>,
    quiet: Vec<TruthSample>,
}

const ORDER: [usize; 5] = [2, 3, 4, 0, 1]; // z, θ, φ, x, y
const UNIT: f64 = 1e6; // µm, µrad

impl Tracker {
    fn add(&mut self, t: &TruthSample) {
        if let Some([a, b]) = self.window {
            let s = t.t_ns as f64 * 1e-9;
            if s >= a && s < b {
                self.quiet.push(*t);
            }
        }
        if let Some(p) = self.prev_seq {
            if t.seq != p + 1 {
                self.gaps += 1;
            }
        }
        self.prev_seq = Some(t.seq);
        self.samples += 1;
        self.touched |= t.flags & crate::ipc::messages::FLAG_TOUCHDOWN != 0;
        let ts = t.t_ns as f64 * 1e-9;
        for (i, &c) in ORDER.iter().enumerate() {
            let v = t.q[c].abs() * UNIT;
            self.last[i] = t.q[c] * UNIT;
            if v > self.peak[i] {
                self.peak[i] = v;
            }
            // settled: within 10 % of the peak, or below 1 nm / 1 nrad
            if v > (0.1 * self.peak[i]).max(1e-3) {
                self.last_exceed[i] = ts;
            }
        }
    }

    fn excursion(&self, i: usize, quiet_from_s: f64, end_s: f64) -> Excursion {
        let settled = self.last_exceed[i] < end_s - 0.05;
        Excursion {
            peak: self.peak[i],
            final_abs: self.last[i].abs(),
            settling_s: settled.then(|| (self.last_exceed[i] - quiet_from_s).max(0.0)),
        }
    }
}

fn drain(
    truth: &Sub<Truth>,
    status: &Sub<Status>,
    tr: &mut Tracker,
    last: &mut Option<PlantStatus>,
) {
    let _ = truth.drain(|t| tr.add(&t));
    let _ = status.drain(|mut s| {
        // the final status may cover a short, empty interval: keep the last percentiles
        if let Some(l) = last.filter(|_| s.rtt_p99_ns == 0) {
            (s.rtt_p50_ns, s.rtt_p99_ns, s.rtt_p999_ns, s.rtt_max_ns) =
                (l.rtt_p50_ns, l.rtt_p99_ns, l.rtt_p999_ns, l.rtt_max_ns);
        }
        *last = Some(s);
    });
}

/// The first quiet interval of at least 0.5 s: from 1 s after a pulse (or the start) to
/// the next pulse (or the end).
fn quiet_window(d: &crate::control::config::Disturbance, duration_s: f64) -> Option<[f64; 2]> {
    let mut starts: Vec<f64> = d.start_s.clone();
    starts.sort_by(f64::total_cmp);
    let mut from = 1.0;
    for s in starts.iter().copied().chain([duration_s]) {
        if s - from >= 0.5 {
            return Some([from, s]);
        }
        from = from.max(s + d.width_s + 1.0);
    }
    None
}

/// Run plant, controller and (optionally) recorder; returns the summary or the first failure.
pub fn run(opts: &RunOptions, stop: &AtomicBool) -> anyhow::Result<RunSummary> {
    use anyhow::{bail, Context};
    let params = Params::load(opts.plant_config.as_deref())?;
    let ctrl_cfg = ControllerConfig::load(opts.controller_config.as_deref())?;
    let plant_file = ConfigFile::new(
        &opts.plant_config,
        toml::to_string(&params)?,
        "plant",
        &opts.instance,
    )?;
    let ctrl_file = ConfigFile::new(
        &opts.controller_config,
        toml::to_string(&ctrl_cfg)?,
        "controller",
        &opts.instance,
    )?;
    let (plant_cfg, ctrl_path) = (&plant_file.path, &ctrl_file.path);
    let ipc = Ipc::new(&opts.instance, "levsim-run")?;
    ipc.cleanup_stale()?;
    let truth = ipc.subscriber::<Truth>()?;
    let status = ipc.subscriber::<Status>()?;
    let mut kids = Children(Vec::new());
    let quiet = ["--quiet"];
    if let Some(rec) = &opts.record {
        if let Some(dir) = rec.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        let mut c = program("levsim-recorder");
        c.args(["--instance", &opts.instance, "--force", "--output"])
            .arg(rec);
        c.arg("--plant-config")
            .arg(plant_cfg)
            .arg("--controller-config")
            .arg(ctrl_path);
        c.args([
            "--meta",
            &format!("engine={}", opts.engine.name()),
            "--meta",
            &format!("lockstep={}", opts.lockstep),
        ]);
        c.args([
            "--meta",
            &format!("duration_s={}", opts.duration_s),
            "--meta",
            &format!("initial={}", opts.initial),
        ]);
        c.args(&opts.recorder_args).stdout(Stdio::null());
        kids.0.push((
            "recorder",
            c.spawn().context("cannot start levsim-recorder")?,
        ));
    }
    let spawn_controller = || {
        let mut c = program("levsim-controller");
        c.args(["--instance", &opts.instance])
            .arg("--config")
            .arg(ctrl_path)
            .arg("--plant-config")
            .arg(plant_cfg)
            .args(quiet);
        c.spawn().context("cannot start levsim-controller")
    };
    kids.0.push(("controller", spawn_controller()?));
    // scheduled controller kills (real time only: a lockstep plant needs every answer, so
    // there the fault is the plant's command loss alone)
    let mut kills: Vec<(u64, u64, bool, u8)> = if opts.lockstep {
        Vec::new()
    } else {
        params
            .faults
            .iter()
            .filter(|f| f.kind == crate::faults::FaultKind::ControllerKill)
            .map(|f| {
                let (a, b) = f.window(params.ts_s());
                (a, b, f.restart, 0)
            })
            .collect()
    };
    let events = if kills.is_empty() {
        None
    } else {
        Some(ipc.publisher::<crate::ipc::services::Events>()?)
    };
    let mut event_seq = 0u64;
    let mut c = program("levsim-plant");
    c.args([
        "--instance",
        &opts.instance,
        "--engine",
        opts.engine.name(),
        "--duration",
        &opts.duration_s.to_string(),
    ]);
    c.arg("--config")
        .arg(plant_cfg)
        .args(["--initial", &opts.initial]);
    c.args([
        "--min-subscribers",
        &(1 + usize::from(opts.record.is_some())).to_string(),
    ]);
    if opts.lockstep {
        c.arg("--lockstep");
        if opts.record.is_some() {
            c.arg("--wait-recorder");
        }
    }
    c.args(&opts.plant_args).args(quiet);
    kids.0
        .push(("plant", c.spawn().context("cannot start levsim-plant")?));
    let mut tr = Tracker {
        window: quiet_window(&ctrl_cfg.disturbance, opts.duration_s),
        ..Tracker::default()
    };
    let mut last: Option<PlantStatus> = None;
    let started = Instant::now();
    let mut next_print = Instant::now();
    let mut failed: Option<String> = None;
    let mut interrupted = false;
    loop {
        std::thread::sleep(Duration::from_millis(10));
        drain(&truth, &status, &mut tr, &mut last);
        let now_seq = tr.prev_seq.unwrap_or(0);
        for k in &mut kills {
            let (kind, pid) = if k.3 == 0 && now_seq >= k.0 && tr.prev_seq.is_some() {
                k.3 = 1;
                let Some(i) = kids.0.iter().position(|(n, _)| *n == "controller") else {
                    continue;
                };
                let (_, mut c) = kids.0.remove(i);
                let pid = c.id();
                let _ = c.kill();
                let _ = c.wait();
                (crate::faults::EVENT_CONTROLLER_KILLED, pid)
            } else if k.3 == 1 && k.2 && now_seq >= k.1 {
                k.3 = 2;
                let c = spawn_controller()?;
                let pid = c.id();
                kids.0.push(("controller", c));
                (crate::faults::EVENT_CONTROLLER_RESTARTED, pid)
            } else {
                continue;
            };
            if let Some(p) = &events {
                let _ = p.send(&crate::ipc::messages::EventRecord {
                    seq: event_seq,
                    t_ns: (now_seq as f64 * params.ts_s() * 1e9) as u64,
                    kind,
                    channel: 0,
                    value: [pid as f64, 0.0],
                });
                event_seq += 1;
            }
        }
        if stop.load(Ordering::Relaxed) && !interrupted {
            interrupted = true;
            for (_, c) in &kids.0 {
                // SAFETY: forward Ctrl-C to our children.
                unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
            }
        }
        if opts.live && Instant::now() >= next_print {
            next_print = Instant::now() + Duration::from_millis(250);
            if let Some(s) = &last {
                let l = &tr.last;
                eprint!(
                    "\r{:6.1} s  tick {:>8}  missed {:>4}  overruns {:>4}  p99 {:>7.1} µs  z {:>+8.3} µm  θ {:>+8.3} µrad  φ {:>+8.3} µrad  x {:>+8.2} µm  y {:>+8.2} µm ",
                    started.elapsed().as_secs_f64(), s.tick, s.missed_commands, s.overruns, s.rtt_p99_ns as f64 / 1e3, l[0], l[1], l[2], l[3], l[4]
                );
                let _ = std::io::stderr().flush();
            }
        }
        let mut all_done = true;
        for (name, c) in &mut kids.0 {
            match c.try_wait()? {
                Some(st) if !st.success() && failed.is_none() && !interrupted => {
                    failed = Some(format!("{name} exited with {st}"))
                }
                Some(_) => {}
                None => all_done = false,
            }
        }
        if all_done
            || (failed.is_some()
                && kids
                    .0
                    .iter_mut()
                    .all(|(n, c)| *n == "recorder" || c.try_wait().ok().flatten().is_some()))
        {
            break;
        }
    }
    drop(kids);
    drain(&truth, &status, &mut tr, &mut last);
    if opts.live {
        eprintln!();
    }
    if let Some(f) = failed {
        bail!("{f}");
    }
    let d = &ctrl_cfg.disturbance;
    let quiet_from = d.start_s.iter().fold(0.0f64, |a, s| a.max(s + d.width_s));
    let end_s = tr.prev_seq.map_or(0.0, |s| s as f64 * params.ts_s());
    Ok(RunSummary {
        z_um: tr.excursion(0, quiet_from, end_s),
        theta_urad: tr.excursion(1, quiet_from, end_s),
        phi_urad: tr.excursion(2, quiet_from, end_s),
        x_um: tr.excursion(3, quiet_from, end_s),
        y_um: tr.excursion(4, quiet_from, end_s),
        truth_samples: tr.samples,
        truth_gaps: tr.gaps,
        last_status: last.as_ref().map(StatusView::from),
        touched: tr.touched,
        jitter: tr
            .window
            .and_then(|[a, b]| crate::faults::jitter::jitter(&tr.quiet, a, b)),
        jitter_window_s: tr.window,
        record: opts.record.as_ref().map(|p| p.display().to_string()),
    })
}

impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "coordinate      peak       final    settling (after the last pulse)"
        )?;
        for (name, unit, e) in [
            ("z", "µm", &self.z_um),
            ("theta", "µrad", &self.theta_urad),
            ("phi", "µrad", &self.phi_urad),
            ("x", "µm", &self.x_um),
            ("y", "µm", &self.y_um),
        ] {
            let st = e
                .settling_s
                .map_or("not settled".to_string(), |s| format!("{s:.2} s"));
            writeln!(
                f,
                "  {name:<6} {:>9.4} {unit:<4} {:>9.4} {unit:<4} {st}",
                e.peak, e.final_abs
            )?;
        }
        if let Some(s) = &self.last_status {
            writeln!(f, "timing: {} ticks, missed {}, overruns {}, skipped {}, rejected {}, turnaround p99 {:.1} µs (last interval)", s.ticks, s.missed, s.overruns, s.skipped, s.rejected, s.rtt_p99_us)?;
        }
        writeln!(
            f,
            "disk touched an electrode: {}",
            if self.touched { "YES" } else { "no" }
        )?;
        if self.truth_gaps > 0 {
            writeln!(
                f,
                "(the live view missed {} gaps in truth; the recording is complete)",
                self.truth_gaps
            )?;
        }
        if let (Some(j), Some(w)) = (&self.jitter, &self.jitter_window_s) {
            writeln!(
                f,
                "jitter (RMS about the trend, {:.2}–{:.2} s): z {:.4} µm, θ {:.4} µrad, φ {:.4} µrad, x {:.4} µm, y {:.4} µm",
                w[0], w[1], j[0], j[1], j[2], j[3], j[4]
            )?;
        }
        if let Some(r) = &self.record {
            writeln!(f, "recording: {r}")?;
        }
        Ok(())
    }
}
