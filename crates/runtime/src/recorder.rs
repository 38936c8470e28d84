//! The recorder loop: subscribe to every topic of an instance and write MCAP until stopped.
//!
//! The loop blocks in an iceoryx2 `WaitSet` on the listeners of all topics (100 ms timeout),
//! then drains every subscriber. After a wake-up with data it sleeps [`RecorderConfig::batch`]
//! (default 2 ms) so that at 5 kHz it wakes ~500 times a second and writes ~10 samples per
//! topic each time; the 1024-sample buffers (~200 ms) leave ample margin. It stops when `stop`
//! is set (Ctrl-C/SIGTERM in the binary) or, after a ζ with `FLAG_END_OF_RUN`, once no data
//! has arrived for [`RecorderConfig::end_grace`]; either way the file is finished properly.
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
use levsim_record::{rfc3339_utc, unix_now_ns, RecordError};

use crate::LoopError;
use levsim_ipc::services::{
    Controller, Events, Ipc, PlantConfig, Progress, Status, Sub, Truth, Zeta, U,
};
use levsim_record::messages::{ActuatorCommand, RecorderProgress, FLAG_END_OF_RUN};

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
    /// The latest ζ time, for `/u` on the tap.
    zeta_t_ns: u64,
}

impl Outputs<'_> {
    /// One message to the tap and the file.
    fn put(&mut self, m: Drained<'_>) -> Result<(), RecordError> {
        if let Drained::Zeta(z) = m {
            self.zeta_t_ns = z.t_ns;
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
            zeta: ipc.subscriber::<Zeta>()?,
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
        last = Some(z.seq);
        w.put(Drained::Zeta(&z))?;
        n += 1;
    }
    for c in u_buf.iter() {
        let t_ns = w.zeta_t_ns;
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
        zeta_t_ns: 0,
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
    let mut end_seen = false;
    let mut last_data = Instant::now();
    let timeout = Duration::from_millis(100).min(cfg.end_grace.max(Duration::from_millis(1)));
    let reason = loop {
        if stop.load(Ordering::Relaxed) {
            break StopReason::Signal;
        }
        waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| ws_err(&e))?;
        subs.clear_notifications()?;
        let (n, end, last_zeta) = drain_all(&subs, &mut w, &mut u_buf)?;
        end_seen |= end;
        written += n as u64;
        if let Some(seq) = last_zeta {
            progress.send(&RecorderProgress {
                seq,
                messages: written,
            })?;
        }
        if let Some(f) = w.file.as_mut() {
            f.maybe_flush()?;
        }
        if n > 0 {
            last_data = Instant::now();
            std::thread::sleep(cfg.batch);
        } else if end_seen && last_data.elapsed() >= cfg.end_grace {
            break StopReason::EndOfRun;
        }
    };
    drop(guards);
    drain_all(&subs, &mut w, &mut u_buf)?;
    let mut end_meta = BTreeMap::new();
    end_meta.insert("stop_reason".into(), reason.as_str().into());
    end_meta.insert("end_time".into(), rfc3339_utc(unix_now_ns()));
    end_meta.insert(
        "wall_duration_ms".into(),
        started.elapsed().as_millis().to_string(),
    );
    let summary = match w.file {
        Some(f) => f.finish(end_meta)?,
        None => WriteSummary::default(),
    };
    Ok(RecorderReport {
        summary,
        stop_reason: reason,
        wall: started.elapsed(),
    })
}
