//! Playing a recording back: republish it as a plant would, drive a live controller with the
//! recorded ζ and compare its commands, or re-run the plant engine on the recorded commands.
use levsim_record::reader::Recording;
use levsim_record::tap::{Drained, Tap};
use levsim_record::{ATTACH_PLANT_CONFIG, META_PLANT, META_START};

use crate::plant::RECORDER_LAG;
use crate::LoopError;
use levsim_engine::{self as engine, EngineKind, Initial};
use levsim_ipc::services::{Controller, Events, Ipc, Progress, Status, Truth, Zeta, U};
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_record::messages::{FLAG_END_OF_RUN, FLAG_LOCKSTEP};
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
    /// `Fast`: samples a live controller answered before the next was sent.
    pub answered: u64,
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
    mut tap: Option<&mut dyn Tap>,
) -> Result<PublishReport, LoopError> {
    let (pace, commands) = (opts.pace, opts.commands);
    let ipc = Ipc::new(instance, "levsim-replay")?;
    let zeta = ipc.publisher::<Zeta>()?;
    let truth = ipc.publisher::<Truth>()?;
    let status = ipc.publisher::<Status>()?;
    let events = ipc.publisher::<Events>()?;
    let (u, tel) = if commands {
        (
            Some(ipc.publisher::<U>()?),
            Some(ipc.publisher::<Controller>()?),
        )
    } else {
        (None, None)
    };
    let by_seq_truth: HashMap<u64, usize> = rec
        .truth
        .iter()
        .enumerate()
        .map(|(i, t)| (t.seq, i))
        .collect();
    let by_seq_u: HashMap<u64, usize> = rec.u.iter().enumerate().map(|(i, t)| (t.seq, i)).collect();
    let by_seq_c: HashMap<u64, usize> = rec
        .controller
        .iter()
        .enumerate()
        .map(|(i, t)| (t.seq, i))
        .collect();
    let mut rep = PublishReport::default();
    let stopped = || stop.load(Ordering::Relaxed);
    zeta.wait_for_subscribers(
        opts.min_subscribers,
        Duration::from_secs_f64(opts.wait_s),
        stopped,
    )?;
    zeta.update_connections()?;
    rep.subscribers = zeta.subscriber_count();
    // the consumers `Fast` paces itself to
    let answers = match (pace, commands) {
        (Pace::Fast, false) => Some(ipc.subscriber::<U>()?),
        _ => None,
    };
    let progress = match pace {
        Pace::Fast => Some(ipc.subscriber::<Progress>()?),
        Pace::Speed(_) => None,
    };
    let mut acked: Option<u64> = None;
    let timeout_ns = (opts.answer_timeout_s * 1e9) as u64;
    let (mut si, mut ei) = (0usize, 0usize);
    let start = now_ns();
    let t_first = rec.zeta.first().map_or(0, |z| z.t_ns);
    for z in &rec.zeta {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if let Pace::Speed(s) = pace {
            // saturating: a recording whose time goes backwards is cut into runs first
            // (levsim_record::timeline::segments); a stop request ends any sleep.
            let due = start.saturating_add((z.t_ns.saturating_sub(t_first) as f64 / s) as u64);
            if !levsim_record::timeline::sleep_until_or_stop(due, stop) {
                break;
            }
        }
        while si < rec.status.len() && rec.status[si].t_ns <= z.t_ns {
            status.send(&rec.status[si])?;
            if let Some(t) = tap.as_mut() {
                t.message(Drained::Status(&rec.status[si]));
            }
            si += 1;
            rep.status += 1;
        }
        while ei < rec.events.len() && rec.events[ei].t_ns <= z.t_ns {
            events.send(&rec.events[ei])?;
            if let Some(t) = tap.as_mut() {
                t.message(Drained::Event(&rec.events[ei]));
            }
            ei += 1;
            rep.events += 1;
        }
        if let Some(p) = &progress {
            let since = now_ns();
            let mut paced = true;
            let ahead = |a: Option<u64>| a.is_none_or(|a| z.seq > a.saturating_add(RECORDER_LAG));
            while p.publisher_count() > 0 && rep.zeta >= RECORDER_LAG && ahead(acked) && !stopped()
            {
                p.drain(|m| acked = Some(m.seq))?;
                if !ahead(acked) {
                    break;
                }
                if now_ns().saturating_sub(since) > timeout_ns {
                    paced = false;
                    break;
                }
                p.wait(Duration::from_millis(5))?;
            }
            rep.unpaced += u64::from(!paced);
        }
        // a controller present when ζ goes out owes its answer (which stays readable even
        // if it exits right after answering the last sample)
        let controller = answers.as_ref().filter(|u| u.publisher_count() > 0);
        zeta.send(z)?;
        if let Some(t) = tap.as_mut() {
            t.message(Drained::Zeta(z));
        }
        rep.zeta += 1;
        if let Some(u) = controller {
            let since = now_ns();
            let mut got = false;
            while !got && !stopped() {
                u.drain(|c| got |= c.seq == z.seq)?;
                if got || now_ns().saturating_sub(since) > timeout_ns {
                    break;
                }
                u.wait(Duration::from_millis(5))?;
            }
            if got {
                rep.answered += 1;
            } else {
                rep.unpaced += 1;
            }
        }
        if let Some(&i) = by_seq_truth.get(&z.seq) {
            truth.send(&rec.truth[i])?;
            if let Some(t) = tap.as_mut() {
                t.message(Drained::Truth(&rec.truth[i]));
            }
            rep.truth += 1;
        }
        if let (Some(u), Some(tel)) = (&u, &tel) {
            if let Some(&i) = by_seq_u.get(&z.seq) {
                u.send(&rec.u[i])?;
                if let Some(t) = tap.as_mut() {
                    t.message(Drained::U(&rec.u[i], z.t_ns));
                }
                rep.commands += 1;
            }
            if let Some(&i) = by_seq_c.get(&z.seq) {
                tel.send(&rec.controller[i])?;
                if let Some(t) = tap.as_mut() {
                    t.message(Drained::Controller(&rec.controller[i]));
                }
            }
        }
    }
    // the status and events after the last ζ (the final status, a levitation-lost event)
    if !stopped() {
        for st in &rec.status[si..] {
            status.send(st)?;
            if let Some(t) = tap.as_mut() {
                t.message(Drained::Status(st));
            }
            rep.status += 1;
        }
        for ev in &rec.events[ei..] {
            events.send(ev)?;
            if let Some(t) = tap.as_mut() {
                t.message(Drained::Event(ev));
            }
            rep.events += 1;
        }
    }
    rep.wall_s = (now_ns() - start) as f64 * 1e-9;
    Ok(rep)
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
    pub samples: u64,
    /// max |ζ_resimulated − ζ_recorded| (V).
    pub max_abs_diff_v: f64,
}

/// A run entry of the recording's metadata: as the plant published it (`levsim.plant`),
/// else as the recorder was told at its start (`--meta`, older recordings).
pub fn recorded_meta<'a>(rec: &'a Recording, key: &str) -> Option<&'a str> {
    [META_PLANT, META_START]
        .iter()
        .find_map(|name| rec.metadata.get(*name).and_then(|m| m.get(key)))
        .map(String::as_str)
}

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
    let engine = match recorded_meta(rec, "engine") {
        Some("sampled") => EngineKind::Sampled,
        Some("averaged") => EngineKind::Averaged,
        Some("carrier") => EngineKind::Carrier,
        other => {
            return Err(LoopError::Invalid(format!(
                "unknown engine in the recording's metadata: {other:?}"
            )))
        }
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
    for (next_seq, z) in (0u64..).zip(&rec.zeta) {
        if z.seq != next_seq {
            return Err(LoopError::Invalid(format!(
                "ζ seq {} follows {}: resimulation needs a gap-free recording",
                z.seq,
                next_seq.saturating_sub(1)
            )));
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
            break;
        };
        eng.step(u);
        rep.samples += 1;
    }
    Ok(rep)
}
