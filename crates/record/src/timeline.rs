//! Recordings whose time goes backwards: a recorder started mid-run keeps recording when the
//! plant is killed and restarted, so `t_ns` and `seq` start again from 0 part-way through the
//! file. [`segments`] cuts such a recording into runs in which time only moves forward, so
//! replay can play them one after the other (README, "Reliability"); [`sleep_until_or_stop`]
//! is the pacing sleep that a stop request always interrupts.
use std::sync::atomic::{AtomicBool, Ordering};

use super::reader::Recording;
use levsim_rt::clock::{now_ns, sleep_until_ns};

/// Longest single sleep of [`sleep_until_or_stop`] before the stop flag is checked again.
const STOP_POLL_NS: u64 = 20_000_000;

/// Cuts `v` (in file order) where `key` decreases.
fn pieces<T: Clone>(v: &[T], key: impl Fn(&T) -> u64) -> Vec<Vec<T>> {
    let mut out: Vec<Vec<T>> = vec![Vec::new()];
    let mut last: Option<u64> = None;
    for x in v {
        let k = key(x);
        if last.is_some_and(|l| k < l) {
            out.push(Vec::new());
        }
        last = Some(k);
        if let Some(cur) = out.last_mut() {
            cur.push(x.clone());
        }
    }
    out
}

/// Puts piece `i` of a topic into segment `i`; a topic with more pieces than `/zeta` has
/// segments puts the extra ones into the last segment.
fn distribute<T: Clone>(
    segs: &mut [Recording],
    parts: Vec<Vec<T>>,
    field: impl Fn(&mut Recording) -> &mut Vec<T>,
) {
    let last = segs.len().saturating_sub(1);
    for (i, p) in parts.into_iter().enumerate() {
        if let Some(s) = segs.get_mut(i.min(last)) {
            field(s).extend(p);
        }
    }
}

/// The runs of `rec`: a new run starts wherever the ζ time goes backwards. The other topics
/// are cut the same way (`/u` by `seq`, which restarts with the plant) and paired in file
/// order; metadata, attachments and damage notes are copied to every run. A recording whose
/// time only moves forward is one run, equal to `rec`.
pub fn segments(rec: &Recording) -> Vec<Recording> {
    let zeta = pieces(&rec.zeta, |z| z.t_ns);
    if zeta.len() <= 1 {
        return vec![rec.clone()];
    }
    let mut segs: Vec<Recording> = zeta
        .into_iter()
        .map(|z| Recording {
            zeta: z,
            metadata: rec.metadata.clone(),
            attachments: rec.attachments.clone(),
            truncated: rec.truncated,
            truncation_cause: rec.truncation_cause.clone(),
            damaged: rec.damaged.clone(),
            ..Recording::default()
        })
        .collect();
    distribute(&mut segs, pieces(&rec.u, |c| c.seq), |s| &mut s.u);
    distribute(&mut segs, pieces(&rec.truth, |t| t.t_ns), |s| &mut s.truth);
    distribute(&mut segs, pieces(&rec.controller, |c| c.t_ns), |s| {
        &mut s.controller
    });
    distribute(&mut segs, pieces(&rec.status, |c| c.t_ns), |s| {
        &mut s.status
    });
    distribute(&mut segs, pieces(&rec.events, |c| c.t_ns), |s| {
        &mut s.events
    });
    for s in &mut segs {
        for (topic, n) in [
            (super::CH_ZETA, s.zeta.len()),
            (super::CH_U, s.u.len()),
            (super::CH_TRUTH, s.truth.len()),
            (super::CH_CONTROLLER, s.controller.len()),
            (super::CH_STATUS, s.status.len()),
            (super::CH_EVENTS, s.events.len()),
        ] {
            if n > 0 {
                s.message_counts.insert(topic.to_string(), n as u64);
            }
        }
    }
    segs
}

/// Sleeps until the monotonic time `t_ns` in slices of at most 20 ms, returning early (and
/// `false`) as soon as `stop` is set; `true` once `t_ns` is reached.
pub fn sleep_until_or_stop(t_ns: u64, stop: &AtomicBool) -> bool {
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let now = now_ns();
        if now >= t_ns {
            return true;
        }
        sleep_until_ns(t_ns.min(now.saturating_add(STOP_POLL_NS)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{ActuatorCommand, SensorSample};

    fn z(seq: u64, t_ns: u64) -> SensorSample {
        SensorSample {
            seq,
            t_ns,
            zeta: [0.0; 6],
            flags: 0,
        }
    }

    #[test]
    fn a_restart_splits_the_recording_into_runs() {
        let rec = Recording {
            zeta: vec![z(7, 700), z(8, 800), z(0, 0), z(1, 100)],
            u: [7, 8, 0, 1]
                .map(|seq| ActuatorCommand { seq, u: [0.0; 4] })
                .to_vec(),
            ..Recording::default()
        };
        let s = segments(&rec);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].zeta.iter().map(|z| z.seq).collect::<Vec<_>>(), [7, 8]);
        assert_eq!(s[1].zeta.iter().map(|z| z.seq).collect::<Vec<_>>(), [0, 1]);
        assert_eq!(s[1].u.iter().map(|c| c.seq).collect::<Vec<_>>(), [0, 1]);
        let forward = Recording {
            zeta: vec![z(0, 0), z(1, 100)],
            ..Recording::default()
        };
        assert_eq!(segments(&forward).len(), 1);
    }

    #[test]
    fn a_stop_request_ends_a_long_sleep() {
        let stop = AtomicBool::new(true);
        let t0 = now_ns();
        assert!(!sleep_until_or_stop(u64::MAX, &stop));
        assert!(now_ns() - t0 < 1_000_000_000);
        let go = AtomicBool::new(false);
        assert!(sleep_until_or_stop(now_ns() + 1_000_000, &go));
    }
}
