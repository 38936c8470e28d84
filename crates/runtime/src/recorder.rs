//! The recorder loop: subscribe to every topic of an instance and write MCAP until stopped.
//!
//! The loop blocks in an iceoryx2 `WaitSet` on the listeners of all topics (100 ms timeout),
//! then drains every subscriber. After a wake-up with data it sleeps [`RecorderConfig::batch`]
//! (default 2 ms) so that at 5 kHz it wakes ~500 times a second and writes ~10 samples per
//! topic each time; the 1024-sample buffers (~200 ms) leave ample margin. It stops when `stop`
//! is set (Ctrl-C/SIGTERM in the binary) or, after a ζ with `FLAG_END_OF_RUN`, once no data
//! has arrived for [`RecorderConfig::end_grace`]; either way the file is finished properly.
//! Stopped while the plant still runs, it drains for up to [`STOP_DRAIN`] more, until the
//! plant's end-of-run marker (a plant stopped by the same Ctrl-C publishes one), so the
//! `levsim.end` metadata holds the plant's final status and the run's [`Verdict`], judged
//! from it.
//!
//! Besides the file, every drained message can go to a [`Tap`] (the live view, `view::live`);
//! with a tap, the file is optional.
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use levsim_record::tap::{Drained, Tap};
use levsim_record::writer::{AttachmentData, RecordWriter, WriteSummary, WriterOptions};
use levsim_record::zeta_times::ZetaTimes;
use levsim_record::{rfc3339_utc, unix_now_ns, RecordError};

use crate::verdict::{Interruption, Limits, Verdict};
use crate::LoopError;
use levsim_ipc::services::{
    Controller, Events, Ipc, PlantConfig, Progress, Status, Sub, Truth, Zeta, U,
};
use levsim_record::messages::{
    ActuatorCommand, PlantStatus, RecorderProgress, FLAG_END_OF_RUN, FLAG_INTERRUPTED,
    FLAG_LEVITATION_LOST,
};

/// How long a stopped recorder keeps draining while the plant still publishes, waiting for
/// its end-of-run marker (wall time).
pub const STOP_DRAIN: Duration = Duration::from_secs(1);

/// What to record and how.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// The instance whose topics are recorded.
    pub instance: String,
    /// The MCAP file written (created or truncated); `None`: no file (a tap only).
    pub output: Option<PathBuf>,
    /// File options (viz rate, chunk size, flush interval).
    pub writer: WriterOptions,
    /// Extra `key=value` entries for the `levsim` start metadata (e.g. `engine=carrier`).
    pub meta: BTreeMap<String, String>,
    /// Files to attach (plant and controller configuration).
    pub attachments: Vec<AttachmentData>,
    /// iceoryx2 config file; `None`: the default global config.
    pub iceoryx_config: Option<PathBuf>,
    /// After `FLAG_END_OF_RUN`, stop once nothing arrived for this long (wall time).
    pub end_grace: Duration,
    /// Sleep after a wake-up with data, to batch samples (wall time).
    pub batch: Duration,
}

impl RecorderConfig {
    /// Defaults for `instance` writing `output`.
    pub fn new(instance: &str, output: Option<PathBuf>) -> Self {
        RecorderConfig {
            instance: instance.into(),
            output,
            writer: WriterOptions::default(),
            meta: BTreeMap::new(),
            attachments: Vec::new(),
            iceoryx_config: None,
            end_grace: Duration::from_millis(300),
            batch: Duration::from_millis(2),
        }
    }
}

/// Where drained messages go: the file, a tap, or both.
struct Outputs<'t> {
    file: Option<RecordWriter>,
    tap: Option<&'t mut dyn Tap>,
    /// The recent ζ times, for `/u` on the tap.
    zeta_times: ZetaTimes,
}

impl Outputs<'_> {
    /// One message to the tap and the file.
    fn put(&mut self, m: Drained<'_>) -> Result<(), RecordError> {
        if let Drained::Zeta(z) = m {
            self.zeta_times.observe(z.seq, z.t_ns);
        }
        if let Some(t) = self.tap.as_mut() {
            t.message(m);
        }
        self.file.as_mut().map_or(Ok(()), |w| w.write(m))
    }
}

/// Why the recorder stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `stop` was set (signal).
    Signal,
    /// The plant published `FLAG_END_OF_RUN`.
    EndOfRun,
}

impl StopReason {
    fn as_str(self) -> &'static str {
        match self {
            StopReason::Signal => "signal",
            StopReason::EndOfRun => "end-of-run",
        }
    }
}

/// The outcome of a recording.
#[derive(Debug, Clone)]
pub struct RecorderReport {
    /// Counts and gaps per topic.
    pub summary: WriteSummary,
    /// Why it stopped.
    pub stop_reason: StopReason,
    /// Wall time recorded.
    pub wall: Duration,
    /// The run's verdict, from the plant's last status (`None`: no status was recorded).
    pub verdict: Option<Verdict>,
    /// ζ refused because a publisher other than the plant's sent them (not recorded).
    pub foreign_zeta: u64,
}

struct Subs {
    zeta: Sub<Zeta>,
    u: Sub<U>,
    truth: Sub<Truth>,
    controller: Sub<Controller>,
    status: Sub<Status>,
    events: Sub<Events>,
    plant_config: Sub<PlantConfig>,
}

impl Subs {
    /// Subscribes to `zeta` last: a plant waiting for its subscribers (`--min-subscribers`)
    /// starts only when every other topic is subscribed too, so nothing is missed.
    fn open(ipc: &Ipc) -> Result<Self, LoopError> {
        let u = ipc.subscriber::<U>()?;
        let truth = ipc.subscriber::<Truth>()?;
        let controller = ipc.subscriber::<Controller>()?;
        let status = ipc.subscriber::<Status>()?;
        let events = ipc.subscriber::<Events>()?;
        let plant_config = ipc.subscriber::<PlantConfig>()?;
        Ok(Subs {
            zeta: ipc.subscriber::<Zeta>()?.from_one_publisher(|s| s.seq == 0),
            u,
            truth,
            controller,
            status,
            events,
            plant_config,
        })
    }

    fn clear_notifications(&self) -> Result<(), LoopError> {
        self.zeta.clear_notifications()?;
        self.u.clear_notifications()?;
        self.truth.clear_notifications()?;
        self.controller.clear_notifications()?;
        self.status.clear_notifications()?;
        self.events.clear_notifications()?;
        self.plant_config.clear_notifications()?;
        Ok(())
    }
}

/// Drains every subscriber into `w`. `/u` is taken before `/zeta` and written after it, so
/// the ζ a command answers is always written first (see the writer's time convention).
/// Returns (samples drained, whether an end-of-run ζ was seen, the last ζ seq drained).
fn drain_all(
    s: &Subs,
    w: &mut Outputs<'_>,
    u_buf: &mut Vec<ActuatorCommand>,
) -> Result<(usize, bool, Option<u64>), LoopError> {
    u_buf.clear();
    let mut n = s.u.drain_into(u_buf)?;
    let mut end = false;
    let mut last = None;
    while let Some(z) = s.zeta.try_recv()? {
        end |= z.flags & FLAG_END_OF_RUN != 0;
        if z.flags & FLAG_INTERRUPTED != 0 {
            continue; // the end-of-run marker of an interrupted run: no tick of its own
        }
        last = Some(z.seq);
        w.put(Drained::Zeta(&z))?;
        n += 1;
    }
    for c in u_buf.iter() {
        let t_ns = w.zeta_times.time_of(c.seq);
        w.put(Drained::U(c, t_ns))?;
    }
    while let Some(v) = s.truth.try_recv()? {
        w.put(Drained::Truth(&v))?;
        n += 1;
    }
    while let Some(v) = s.controller.try_recv()? {
        w.put(Drained::Controller(&v))?;
        n += 1;
    }
    while let Some(v) = s.status.try_recv()? {
        w.put(Drained::Status(&v))?;
        n += 1;
    }
    while let Some(v) = s.events.try_recv()? {
        w.put(Drained::Event(&v))?;
        n += 1;
    }
    while let Some(v) = s.plant_config.try_recv()? {
        match v.text() {
            Ok(text) => {
                if let Some(f) = w.file.as_mut() {
                    f.write_plant_config(&text)?;
                }
            }
            Err(e) => eprintln!("levsim-recorder: ignoring a malformed plant_config: {e}"),
        }
    }
    Ok((n, end, last))
}

fn start_meta(cfg: &RecorderConfig, start_ns: u128) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("levsim_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("iceoryx2_version".into(), "0.10.0".into());
    m.insert("instance".into(), cfg.instance.clone());
    m.insert("start_time".into(), rfc3339_utc(start_ns));
    m.insert("start_unix_ns".into(), start_ns.to_string());
    m.insert(
        "time_convention".into(),
        "log_time = publish_time = simulated t_ns since run start; /u uses the t_ns of the zeta it answers".into(),
    );
    m.insert(
        "sequence_convention".into(),
        "sequence = seq truncated to u32; /status uses tick".into(),
    );
    if let Some(hz) = cfg.writer.viz_rate_hz {
        m.insert("viz_rate_hz".into(), hz.to_string());
    }
    m.extend(cfg.meta.clone()); // the caller's entries win (e.g. engine=carrier)
    m
}

/// When the recording ends: after the end-of-run ζ once the data has stopped for the grace
/// period; after `stop`, once the plant's end was seen, nothing came for the grace period, or
/// [`STOP_DRAIN`] has passed.
struct Ending {
    end_seen: bool,
    last_data: Instant,
    stopped_at: Option<Instant>,
}

impl Ending {
    fn new() -> Self {
        Ending {
            end_seen: false,
            last_data: Instant::now(),
            stopped_at: None,
        }
    }

    /// A drain of `n` messages, `end` if one was the end-of-run ζ.
    fn observe(&mut self, n: usize, end: bool) {
        self.end_seen |= end;
        if n > 0 {
            self.last_data = Instant::now();
        }
    }

    /// Why to stop now, if it is time.
    fn reason(&mut self, stop: &AtomicBool, grace: Duration) -> Option<StopReason> {
        let quiet = self.last_data.elapsed() >= grace;
        if stop.load(Ordering::Relaxed) {
            let at = *self.stopped_at.get_or_insert_with(Instant::now);
            return (self.end_seen || quiet || at.elapsed() >= STOP_DRAIN)
                .then_some(StopReason::Signal);
        }
        (self.end_seen && quiet).then_some(StopReason::EndOfRun)
    }
}

/// The run's verdict from the plant's last status: real time against the default limits,
/// interrupted when the plant said so or `end_seen` is false (the recorder stopped before
/// the end-of-run ζ), levitation as flagged.
pub fn judge(s: &PlantStatus, end_seen: bool) -> Verdict {
    let ts_s = if s.tick > 0 {
        s.t_ns as f64 * 1e-9 / s.tick as f64
    } else {
        levsim_model::params::Params::default().ts_s()
    };
    let at_s = Some(s.t_ns as f64 * 1e-9);
    let interrupted = if s.flags & FLAG_INTERRUPTED != 0 {
        Some(Interruption {
            at_s,
            by: "SIGINT or SIGTERM to the plant".into(),
        })
    } else if !end_seen {
        Some(Interruption {
            at_s,
            by: "the recorder's stop (the plant's end was not seen)".into(),
        })
    } else {
        None
    };
    Verdict::judge(
        Some(s),
        s.lockstep != 0,
        ts_s,
        interrupted,
        s.flags & FLAG_LEVITATION_LOST == 0,
        Limits::default(),
    )
}

/// The verdict as `levsim.end` entries: the line `levsim run` prints, and its three parts.
fn verdict_meta(v: &Verdict) -> BTreeMap<String, String> {
    let r = &v.real_time;
    let real_time = match (r.asked, r.met) {
        (false, _) => "lockstep",
        (true, true) => "met",
        (true, false) => "not met",
    };
    let ended = match &v.interrupted {
        None => "ran to its end".to_string(),
        Some(i) => format!(
            "interrupted at t = {:.3} s by {}",
            i.at_s.unwrap_or(0.0),
            i.by
        ),
    };
    let lev = if v.levitation_held { "held" } else { "lost" };
    BTreeMap::from([
        ("verdict".into(), v.to_string().trim_end().to_string()),
        ("verdict.real_time".into(), real_time.into()),
        ("verdict.run".into(), ended),
        ("verdict.levitation".into(), lev.into()),
    ])
}

/// Records `cfg.instance` into `cfg.output` (and `tap`) until `stop` is set or the run ends.
pub fn run(
    cfg: &RecorderConfig,
    stop: &AtomicBool,
    tap: Option<&mut dyn Tap>,
) -> Result<RecorderReport, LoopError> {
    if cfg.output.is_none() && tap.is_none() {
        return Err(LoopError::Invalid(
            "nothing to do: no output file and no live view".into(),
        ));
    }
    let ipc = Ipc::with_config(
        &cfg.instance,
        "levsim-recorder",
        cfg.iceoryx_config.as_deref(),
    )?;
    let subs = Subs::open(&ipc)?;
    let progress = ipc.publisher::<Progress>()?;
    let mut written: u64 = 0;
    let start_ns = unix_now_ns();
    let started = Instant::now();
    let file = match &cfg.output {
        Some(path) => Some(RecordWriter::create(
            path,
            &cfg.writer,
            &start_meta(cfg, start_ns),
            &cfg.attachments,
        )?),
        None => None,
    };
    let mut w = Outputs {
        file,
        tap,
        zeta_times: ZetaTimes::default(),
    };
    let ws_err = |e: &dyn std::fmt::Display| {
        LoopError::Invalid(format!(
            "cannot wait on the services of instance {}: {e}",
            cfg.instance
        ))
    };
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ws_err(&e))?;
    let listeners = [
        subs.zeta.listener(),
        subs.u.listener(),
        subs.truth.listener(),
        subs.controller.listener(),
        subs.status.listener(),
        subs.events.listener(),
    ];
    let mut guards = Vec::with_capacity(listeners.len());
    for l in listeners {
        guards.push(waitset.attach_notification(l).map_err(|e| ws_err(&e))?);
    }
    let mut u_buf = Vec::new();
    let drain = |w: &mut Outputs<'_>, u_buf: &mut Vec<ActuatorCommand>, written: &mut u64| {
        let (n, end, last_zeta) = drain_all(&subs, w, u_buf)?;
        *written += n as u64;
        if let Some(seq) = last_zeta {
            progress.send(&RecorderProgress {
                seq,
                messages: *written,
            })?;
        }
        if let Some(f) = w.file.as_mut() {
            f.maybe_flush()?;
        }
        Ok::<_, LoopError>((n, end))
    };
    let mut ending = Ending::new();
    let timeout = Duration::from_millis(100).min(cfg.end_grace.max(Duration::from_millis(1)));
    let reason = loop {
        if let Some(reason) = ending.reason(stop, cfg.end_grace) {
            break reason;
        }
        waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| ws_err(&e))?;
        subs.clear_notifications()?;
        let (n, end) = drain(&mut w, &mut u_buf, &mut written)?;
        ending.observe(n, end);
        if n > 0 {
            std::thread::sleep(cfg.batch);
        }
    };
    drop(guards);
    drain(&mut w, &mut u_buf, &mut written)?;
    let verdict = w
        .file
        .as_ref()
        .and_then(|f| f.last_status())
        .map(|s| judge(s, ending.end_seen));
    let mut end_meta = BTreeMap::new();
    end_meta.insert("stop_reason".into(), reason.as_str().into());
    end_meta.insert("end_time".into(), rfc3339_utc(unix_now_ns()));
    end_meta.insert(
        "wall_duration_ms".into(),
        started.elapsed().as_millis().to_string(),
    );
    if let Some(v) = &verdict {
        end_meta.extend(verdict_meta(v));
    }
    let foreign_zeta = subs.zeta.refused();
    if foreign_zeta > 0 {
        end_meta.insert("foreign_zeta_refused".into(), foreign_zeta.to_string());
    }
    let summary = match w.file {
        Some(f) => f.finish(end_meta)?,
        None => WriteSummary::default(),
    };
    Ok(RecorderReport {
        summary,
        stop_reason: reason,
        wall: started.elapsed(),
        verdict,
        foreign_zeta,
    })
}
