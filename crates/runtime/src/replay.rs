//! Playing a recording back: republish it as a plant would, drive a live controller with the
//! recorded ζ and compare its commands, or re-run the plant engine on the recorded commands.
use levsim_record::reader::Recording;
use levsim_record::tap::{Drained, Tap};
use levsim_record::ATTACH_PLANT_CONFIG;

use crate::plant::RECORDER_LAG;
use crate::LoopError;
use levsim_engine::{self as engine, EngineKind, Initial};
use levsim_ipc::services::{
    Controller, Events, Ipc, PlantConfig as PlantConfigTopic, Progress, Pub, Status, Sub, Truth,
    Zeta, U,
};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_record::messages::{SensorSample, FLAG_END_OF_RUN, FLAG_LOCKSTEP};
use levsim_record::plant_config::{PlantConfig, PlantConfigText};
use levsim_rt::clock::now_ns;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How fast `--publish` plays.
#[derive(Debug, Clone, Copy)]
pub enum Pace {
    /// Recorded pace divided by this factor (1 = real time).
    Speed(f64),
    /// As fast as possible.
    Fast,
}

/// How `--publish` plays.
#[derive(Debug, Clone, Copy)]
pub struct PublishOptions {
    pub pace: Pace,
    /// Also republish the recorded `u` and `controller` (for viewers; not with a live
    /// controller).
    pub commands: bool,
    /// Wait for this many ζ subscribers before the first sample (as the plant does).
    pub min_subscribers: usize,
    /// How long to wait for them (s); then start anyway.
    pub wait_s: f64,
    /// `Fast`: how long to wait for a controller's answer or a recorder's progress before
    /// moving on (counted).
    pub answer_timeout_s: f64,
}

impl Default for PublishOptions {
    fn default() -> Self {
        Self {
            pace: Pace::Speed(1.0),
            commands: false,
            min_subscribers: 1,
            wait_s: 10.0,
            answer_timeout_s: 1.0,
        }
    }
}

/// What `--publish` did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PublishReport {
    pub zeta: u64,
    pub truth: u64,
    pub status: u64,
    pub events: u64,
    pub commands: u64,
    pub wall_s: f64,
    /// ζ subscribers connected when the playback started.
    pub subscribers: usize,
    /// Samples a live controller answered (`Fast`: before the next was sent; at a speed:
    /// counted as the answers come, and for the last one up to the answer timeout).
    pub answered: u64,
    /// The recording's plant configuration was republished on `plant_config` (so a
    /// recording of the replay can be resimulated); false when the recording has none.
    pub plant_config: bool,
    /// `Fast`: samples sent on after the answer timeout (a controller or recorder fell
    /// behind by more than its buffer could hold, so it may have lost them).
    pub unpaced: u64,
}

/// Republish the plant-side topics (ζ, truth, status, events) on `instance`.
///
/// It waits for `min_subscribers` ζ subscribers. At `Pace::Fast` it paces itself to the
/// slowest consumer it can see instead of overrunning it: a live controller (it waits for
/// the `u` answering each ζ) and a recorder (it stays within [`RECORDER_LAG`] samples of
/// the recorder's progress). A consumer that stays silent past the answer timeout is
/// passed, and each sample sent on that way is counted in `unpaced`.
///
/// A `tap` (the live view) sees every message as it is published.
pub fn publish(
    rec: &Recording,
    instance: &str,
    opts: &PublishOptions,
    stop: &AtomicBool,
    tap: Option<&mut dyn Tap>,
) -> Result<PublishReport, LoopError> {
    let ipc = Ipc::new(instance, "levsim-replay")?;
    let mut r = Republisher::open(&ipc, rec, opts, tap)?;
    let stopped = || stop.load(Ordering::Relaxed);
    r.zeta.wait_for_subscribers(
        opts.min_subscribers,
        Duration::from_secs_f64(opts.wait_s),
        stopped,
    )?;
    r.zeta.update_connections()?;
    r.rep.subscribers = r.zeta.subscriber_count();
    r.republish_plant_config()?;
    let start = now_ns();
    let t_first = rec.zeta.first().map_or(0, |z| z.t_ns);
    for z in &rec.zeta {
        if stopped() {
            break;
        }
        if let Pace::Speed(s) = opts.pace {
            // saturating: a recording whose time goes backwards is cut into runs first
            // (levsim_record::timeline::segments); a stop request ends any sleep.
            let due = start.saturating_add((z.t_ns.saturating_sub(t_first) as f64 / s) as u64);
            if !levsim_record::timeline::sleep_until_or_stop(due, stop) {
                break;
            }
        }
        r.status_and_events(Some(z.t_ns))?;
        r.pace_to_recorder(z.seq, stop)?;
        r.sample(z, stop)?;
    }
    // the status and events after the last ζ (the final status, a levitation-lost event)
    if !stopped() {
        r.status_and_events(None)?;
        r.last_answer(stop)?;
    }
    r.rep.wall_s = (now_ns() - start) as f64 * 1e-9;
    Ok(r.rep)
}

/// The republishing of one recording: its ports, its indexes by seq, the consumers `Fast`
/// paces itself to, the tap, how far the status and events have gone, and the counts.
struct Republisher<'r, 't> {
    rec: &'r Recording,
    zeta: Pub<Zeta>,
    truth: Pub<Truth>,
    status: Pub<Status>,
    events: Pub<Events>,
    /// The recorded commands and telemetry, with `commands`.
    commands: Option<(Pub<U>, Pub<Controller>)>,
    /// A live controller's answers (without `commands`), and (`Fast`) a recorder's progress.
    answers: Option<Sub<U>>,
    fast: bool,
    /// The recording's plant configuration, republished to whoever subscribes.
    plant_config: Option<(Pub<PlantConfigTopic>, Box<PlantConfig>)>,
    progress: Option<Sub<Progress>>,
    acked: Option<u64>,
    timeout_ns: u64,
    truth_at: HashMap<u64, usize>,
    u_at: HashMap<u64, usize>,
    controller_at: HashMap<u64, usize>,
    /// The next status and event to publish.
    next_status: usize,
    next_event: usize,
    tap: Option<&'t mut dyn Tap>,
    rep: PublishReport,
}

/// Index of each message by its `seq`.
fn by_seq<T>(msgs: &[T], seq: impl Fn(&T) -> u64) -> HashMap<u64, usize> {
    msgs.iter().enumerate().map(|(i, m)| (seq(m), i)).collect()
}

impl<'r, 't> Republisher<'r, 't> {
    fn open(
        ipc: &Ipc,
        rec: &'r Recording,
        opts: &PublishOptions,
        tap: Option<&'t mut dyn Tap>,
    ) -> Result<Self, LoopError> {
        let fast = matches!(opts.pace, Pace::Fast);
        Ok(Republisher {
            rec,
            zeta: ipc.publisher::<Zeta>()?,
            truth: ipc.publisher::<Truth>()?,
            status: ipc.publisher::<Status>()?,
            events: ipc.publisher::<Events>()?,
            commands: if opts.commands {
                Some((ipc.publisher::<U>()?, ipc.publisher::<Controller>()?))
            } else {
                None
            },
            answers: if opts.commands {
                None
            } else {
                Some(ipc.subscriber::<U>()?)
            },
            fast,
            plant_config: match recorded_plant_config(rec) {
                Some(c) => Some((ipc.publisher::<PlantConfigTopic>()?, c)),
                None => None,
            },
            progress: if fast {
                Some(ipc.subscriber::<Progress>()?)
            } else {
                None
            },
            acked: None,
            timeout_ns: (opts.answer_timeout_s * 1e9) as u64,
            truth_at: by_seq(&rec.truth, |t| t.seq),
            u_at: by_seq(&rec.u, |u| u.seq),
            controller_at: by_seq(&rec.controller, |c| c.seq),
            next_status: 0,
            next_event: 0,
            tap,
            rep: PublishReport::default(),
        })
    }

    /// The recording's plant configuration on `plant_config` (history 1: a subscriber that
    /// connects later gets it too, see [`Self::status_and_events`]).
    fn republish_plant_config(&mut self) -> Result<(), LoopError> {
        if let Some((p, c)) = &self.plant_config {
            p.send(c)?;
            self.rep.plant_config = true;
        }
        Ok(())
    }

    /// At a speed: the answers that have come, counted without waiting.
    fn count_answers(&mut self) -> Result<(), LoopError> {
        if let Some(u) = &self.answers {
            let mut n = 0;
            u.drain(|_| n += 1)?;
            self.rep.answered += n;
        }
        Ok(())
    }

    /// At a speed, after the last ζ: its answer, waited for up to the answer timeout if a
    /// controller is there.
    fn last_answer(&mut self, stop: &AtomicBool) -> Result<(), LoopError> {
        if self.fast || self.rep.zeta == 0 {
            return Ok(());
        }
        let since = now_ns();
        let controller = |r: &Self| r.answers.as_ref().is_some_and(|u| u.publisher_count() > 0);
        while self.rep.answered < self.rep.zeta
            && controller(self)
            && now_ns().saturating_sub(since) < self.timeout_ns
            && !stop.load(Ordering::Relaxed)
        {
            self.count_answers()?;
            if let Some(u) = &self.answers {
                u.wait(Duration::from_millis(5))?;
            }
        }
        self.count_answers()
    }

    /// One message to the tap.
    fn tap(&mut self, m: Drained<'_>) {
        if let Some(t) = self.tap.as_mut() {
            t.message(m);
        }
    }

    /// The status and events up to `t_ns` (all the rest with `None`).
    fn status_and_events(&mut self, t_ns: Option<u64>) -> Result<(), LoopError> {
        let rec = self.rec;
        let due = |t: u64| t_ns.is_none_or(|until| t <= until);
        while let Some(st) = rec.status.get(self.next_status).filter(|s| due(s.t_ns)) {
            if let Some((p, _)) = &self.plant_config {
                p.update_connections()?; // late subscribers get the configuration too
            }
            self.status.send(st)?;
            self.tap(Drained::Status(st));
            self.next_status += 1;
            self.rep.status += 1;
        }
        while let Some(ev) = rec.events.get(self.next_event).filter(|e| due(e.t_ns)) {
            self.events.send(ev)?;
            self.tap(Drained::Event(ev));
            self.next_event += 1;
            self.rep.events += 1;
        }
        Ok(())
    }

    /// `Fast` with a recorder: stay within [`RECORDER_LAG`] samples of its progress, unless
    /// it is silent past the answer timeout (then the sample goes out unpaced).
    fn pace_to_recorder(&mut self, seq: u64, stop: &AtomicBool) -> Result<(), LoopError> {
        let Some(p) = &self.progress else {
            return Ok(());
        };
        let since = now_ns();
        let mut paced = true;
        let ahead = |a: Option<u64>| a.is_none_or(|a| seq > a.saturating_add(RECORDER_LAG));
        while p.publisher_count() > 0
            && self.rep.zeta >= RECORDER_LAG
            && ahead(self.acked)
            && !stop.load(Ordering::Relaxed)
        {
            p.drain(|m| self.acked = Some(m.seq))?;
            if !ahead(self.acked) {
                break;
            }
            if now_ns().saturating_sub(since) > self.timeout_ns {
                paced = false;
                break;
            }
            p.wait(Duration::from_millis(5))?;
        }
        self.rep.unpaced += u64::from(!paced);
        Ok(())
    }

    /// ζ, the live controller's answer to it (`Fast`), and the truth, commands and
    /// telemetry recorded with its seq.
    fn sample(&mut self, z: &SensorSample, stop: &AtomicBool) -> Result<(), LoopError> {
        // a controller present when ζ goes out owes its answer (which stays readable even
        // if it exits right after answering the last sample)
        let owes = self.fast
            && self
                .answers
                .as_ref()
                .is_some_and(|u| u.publisher_count() > 0);
        self.zeta.send(z)?;
        self.tap(Drained::Zeta(z));
        self.rep.zeta += 1;
        if owes {
            self.await_answer(z.seq, stop)?;
        } else if !self.fast {
            self.count_answers()?;
        }
        let rec = self.rec;
        if let Some(&i) = self.truth_at.get(&z.seq) {
            self.truth.send(&rec.truth[i])?;
            self.tap(Drained::Truth(&rec.truth[i]));
            self.rep.truth += 1;
        }
        if let Some((u, tel)) = &self.commands {
            let cmd = self.u_at.get(&z.seq).map(|&i| &rec.u[i]);
            let t = self.controller_at.get(&z.seq).map(|&i| &rec.controller[i]);
            if let Some(c) = cmd {
                u.send(c)?;
            }
            if let Some(t) = t {
                tel.send(t)?;
            }
            if let Some(c) = cmd {
                self.tap(Drained::U(c, z.t_ns));
                self.rep.commands += 1;
            }
            if let Some(t) = t {
                self.tap(Drained::Controller(t));
            }
        }
        Ok(())
    }

    /// Waits up to the answer timeout for the live controller's answer to `seq`.
    fn await_answer(&mut self, seq: u64, stop: &AtomicBool) -> Result<(), LoopError> {
        let Some(u) = &self.answers else {
            return Ok(());
        };
        let since = now_ns();
        let mut got = false;
        while !got && !stop.load(Ordering::Relaxed) {
            u.drain(|c| got |= c.seq == seq)?;
            if got || now_ns().saturating_sub(since) > self.timeout_ns {
                break;
            }
            u.wait(Duration::from_millis(5))?;
        }
        if got {
            self.rep.answered += 1;
        } else {
            self.rep.unpaced += 1;
        }
        Ok(())
    }
}

/// The plant configuration a recording was made with, as the plant published it: engine,
/// mode, duration and initial condition from the metadata, the TOML from the attachment.
/// `None` without a recorded engine.
fn recorded_plant_config(rec: &Recording) -> Option<Box<PlantConfig>> {
    let engine = recorded_meta(rec, "engine")?.to_string();
    let text = PlantConfigText {
        engine,
        lockstep: recorded_meta(rec, "lockstep") == Some("true"),
        duration_s: recorded_meta(rec, "duration_s").and_then(|d| d.parse().ok()),
        initial: recorded_meta(rec, "initial")
            .unwrap_or_default()
            .to_string(),
        toml: rec.attachment_text(ATTACH_PLANT_CONFIG).map(str::to_string),
    };
    PlantConfig::new(&text).ok()
}

/// What `--drive-controller` found.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct DriveReport {
    pub samples: u64,
    /// max |u_live − u_recorded| over all samples and channels (V).
    pub max_abs_diff_v: f64,
    /// First seq where the difference exceeded the tolerance.
    pub first_mismatch_seq: Option<u64>,
}

/// Feed the recorded ζ to a live controller on `instance` in lockstep and compare its u
/// with the recorded u.
pub fn drive_controller(
    rec: &Recording,
    instance: &str,
    tolerance_v: f64,
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<DriveReport, LoopError> {
    if rec.zeta.is_empty() || rec.u.is_empty() {
        return Err(LoopError::Invalid(
            "the recording has no /zeta or no /u to compare".into(),
        ));
    }
    let ipc = Ipc::new(instance, "levsim-replay")?;
    let zeta = ipc.publisher::<Zeta>()?;
    let u = ipc.subscriber::<U>()?;
    let stopped = || stop.load(Ordering::Relaxed);
    if !u.wait_for_publishers(1, timeout, stopped)? {
        return Err(LoopError::Invalid(format!(
            "no controller connected to levsim/{instance}/u within {:.0} s",
            timeout.as_secs_f64()
        )));
    }
    zeta.wait_for_subscribers(1, timeout, stopped)?;
    zeta.update_connections()?;
    let recorded: HashMap<u64, [f64; 4]> = rec.u.iter().map(|c| (c.seq, c.u)).collect();
    let mut rep = DriveReport::default();
    let last = rec.zeta.len() - 1;
    for (i, z) in rec.zeta.iter().enumerate() {
        if stopped() {
            break;
        }
        let mut s = *z;
        s.flags |= FLAG_LOCKSTEP;
        if i == last {
            s.flags |= FLAG_END_OF_RUN;
        } else {
            s.flags &= !FLAG_END_OF_RUN;
        }
        zeta.send(&s)?;
        let deadline = now_ns() + timeout.as_nanos() as u64;
        let live = loop {
            if let Some(c) = u.try_recv()? {
                if c.seq == z.seq {
                    break c.u;
                }
                continue;
            }
            if now_ns() > deadline || stopped() {
                return Err(LoopError::Invalid(format!(
                    "the controller did not answer seq {} within {:.0} s",
                    z.seq,
                    timeout.as_secs_f64()
                )));
            }
            u.wait(Duration::from_millis(20))?;
        };
        if let Some(want) = recorded.get(&z.seq) {
            let d = live
                .iter()
                .zip(want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let d = if d.is_nan() { f64::INFINITY } else { d };
            rep.max_abs_diff_v = rep.max_abs_diff_v.max(d);
            if d > tolerance_v && rep.first_mismatch_seq.is_none() {
                rep.first_mismatch_seq = Some(z.seq);
            }
        }
        rep.samples += 1;
    }
    Ok(rep)
}

/// What `--resimulate` found.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ResimReport {
    pub engine: String,
    /// Samples compared (each stepped on its recorded command).
    pub samples: u64,
    /// ζ samples in the recording.
    pub recorded: u64,
    /// Why the comparison stopped before the last recorded ζ, if it did (a gap in ζ, or a
    /// sample without its command: a damaged or cut recording).
    pub stopped: Option<String>,
    /// max |ζ_resimulated − ζ_recorded| (V).
    pub max_abs_diff_v: f64,
}

use levsim_record::recorded_meta;

/// The plant parameters, engine and initial condition a recording was made with.
pub fn recorded_plant(rec: &Recording) -> Result<(Params, EngineKind, Initial), LoopError> {
    let params = match rec.attachment_text(ATTACH_PLANT_CONFIG) {
        Some(text) => Params::from_toml_str(text, ATTACH_PLANT_CONFIG)
            .map_err(|e| LoopError::Invalid(e.to_string()))?,
        None => {
            return Err(LoopError::Invalid(format!(
                "the recording has no {ATTACH_PLANT_CONFIG} attachment"
            )))
        }
    };
    let named = recorded_meta(rec, "engine");
    let Some(engine) = named.and_then(EngineKind::from_name) else {
        return Err(LoopError::Invalid(format!(
            "unknown engine in the recording's metadata: {named:?}"
        )));
    };
    let initial = recorded_meta(rec, "initial")
        .map_or(Ok(Initial::default()), |s| s.parse())
        .map_err(LoopError::Invalid)?;
    Ok((params, engine, initial))
}

/// Re-run the recorded engine, with the recorded realism, on the recorded commands (the
/// applied ones from `/truth` when present) and compare ζ.
pub fn resimulate(rec: &Recording) -> Result<ResimReport, LoopError> {
    let (params, kind, initial) = recorded_plant(rec)?;
    let sys = CoupledSystem::new(&params).map_err(|e| LoopError::Invalid(e.to_string()))?;
    let mut eng = engine::build(kind, &sys, &initial);
    let applied: HashMap<u64, [f64; 4]> = if rec.truth.is_empty() {
        rec.u.iter().map(|c| (c.seq, c.u)).collect()
    } else {
        rec.truth.iter().map(|t| (t.seq, t.u_applied_v)).collect()
    };
    let mut rep = ResimReport {
        engine: kind.name().into(),
        ..Default::default()
    };
    rep.recorded = rec.zeta.len() as u64;
    for (next_seq, z) in (0u64..).zip(&rec.zeta) {
        if z.seq != next_seq {
            rep.stopped = Some(format!(
                "ζ seq {} follows {}: the comparison needs a gap-free recording",
                z.seq,
                next_seq.saturating_sub(1)
            ));
            break;
        }
        let out = eng.output();
        let d = out
            .zeta
            .iter()
            .zip(&z.zeta)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        rep.max_abs_diff_v = rep.max_abs_diff_v.max(d);
        let Some(u) = applied.get(&z.seq) else {
            // the last sample (the end of the run) needs no command
            if next_seq + 1 < rep.recorded {
                rep.stopped = Some(format!("ζ seq {} has no recorded command", z.seq));
            }
            break;
        };
        eng.step(u);
        rep.samples += 1;
    }
    Ok(rep)
}
