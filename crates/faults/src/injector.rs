//! Applies the fault schedule tick by tick inside the plant loop.
use super::{kind_code, FaultEvent, FaultKind, FaultSpec};
use levsim_base::rng::Rng;
use std::collections::VecDeque;

struct Scheduled {
    spec: FaultSpec,
    start: u64,
    end: u64,
    active: bool,
    /// Dropout with hold: the value held.
    held: Option<[f64; 6]>,
}

/// The fault state of one plant run.
pub struct Injector {
    faults: Vec<Scheduled>,
    rng: Rng,
    u_hist: VecDeque<[f64; 4]>,
    max_delay: usize,
    events: Vec<FaultEvent>,
    next_event: u64,
}

impl Injector {
    pub fn new(faults: &[FaultSpec], ts: f64, seed: u64) -> Self {
        let max_delay = faults
            .iter()
            .filter(|f| f.kind == FaultKind::CommandDelay)
            .map(|f| f.value as usize)
            .max()
            .unwrap_or(0);
        Self {
            faults: faults
                .iter()
                .map(|f| {
                    let (start, end) = f.window(ts);
                    Scheduled {
                        spec: f.clone(),
                        start,
                        end,
                        active: false,
                        held: None,
                    }
                })
                .collect(),
            // a stream of its own, so adding a burst does not shift the realism noise
            rng: Rng::new(seed ^ 0xFA17_5EED),
            u_hist: VecDeque::new(),
            max_delay,
            events: Vec::new(),
            next_event: 0,
        }
    }

    /// Queue an event (published by the plant).
    pub fn event(&mut self, seq: u64, kind: u32, channel: u32, value: [f64; 2]) {
        self.events.push(FaultEvent {
            index: self.next_event,
            tick: seq,
            kind,
            channel,
            value,
        });
        self.next_event += 1;
    }

    /// Start and end the faults scheduled at tick `seq`.
    pub fn tick(&mut self, seq: u64) {
        let mut ev = Vec::new();
        for f in &mut self.faults {
            let now = seq >= f.start && seq < f.end;
            if now != f.active {
                f.active = now;
                f.held = None;
                let d = f.spec.duration_s.unwrap_or(f64::INFINITY);
                ev.push((
                    kind_code(f.spec.kind, !now),
                    f.spec.channel.unwrap_or(0),
                    [f.spec.value, d],
                ));
            }
        }
        for (k, c, v) in ev {
            self.event(seq, k, c, v);
        }
    }

    /// Events queued since the last call.
    pub fn take_events(&mut self) -> Vec<FaultEvent> {
        std::mem::take(&mut self.events)
    }

    /// Apply the active ζ faults.
    pub fn apply_zeta(&mut self, zeta: &mut [f64; 6]) {
        for f in &mut self.faults {
            if !f.active || !f.spec.kind.on_zeta() {
                continue;
            }
            let chans = match f.spec.channel {
                Some(c) => (c - 1) as usize..c as usize,
                None => 0..6,
            };
            let held = *f.held.get_or_insert(*zeta);
            for k in chans {
                zeta[k] = match f.spec.kind {
                    FaultKind::Dropout if f.spec.hold => held[k],
                    FaultKind::Dropout => 0.0,
                    FaultKind::Stuck => f.spec.value,
                    FaultKind::Bias => zeta[k] + f.spec.value,
                    _ => zeta[k] + f.spec.value * self.rng.normal(),
                };
            }
        }
    }

    /// Commands are lost now (command loss or a dead controller).
    pub fn commands_lost(&self) -> bool {
        self.faults.iter().any(|f| {
            f.active
                && matches!(
                    f.spec.kind,
                    FaultKind::CommandLoss | FaultKind::ControllerKill
                )
        })
    }

    /// The command to apply now given the one the plant holds: delayed while a command
    /// delay is active.
    pub fn delay_command(&mut self, u: [f64; 4]) -> [f64; 4] {
        if self.max_delay == 0 {
            return u;
        }
        self.u_hist.push_back(u);
        while self.u_hist.len() > self.max_delay + 1 {
            self.u_hist.pop_front();
        }
        let d = self
            .faults
            .iter()
            .filter(|f| f.active && f.spec.kind == FaultKind::CommandDelay)
            .map(|f| f.spec.value as usize)
            .max()
            .unwrap_or(0);
        let len = self.u_hist.len();
        self.u_hist[len - 1 - d.min(len - 1)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(kind: FaultKind, at: f64, dur: f64, ch: Option<u32>, value: f64) -> FaultSpec {
        FaultSpec {
            at_s: at,
            duration_s: Some(dur),
            kind,
            channel: ch,
            value,
            hold: false,
            restart: true,
        }
    }

    #[test]
    fn schedule_applies_and_announces_each_fault() {
        let ts = 200e-6;
        let f = vec![
            spec(FaultKind::Dropout, 0.001, 0.001, Some(2), 0.0),
            spec(FaultKind::Stuck, 0.001, 0.001, Some(3), 4.5),
            spec(FaultKind::Bias, 0.002, 0.001, None, 0.1),
            spec(FaultKind::CommandLoss, 0.003, 0.0004, None, 0.0),
            spec(FaultKind::CommandDelay, 0.004, 0.001, None, 2.0),
        ];
        let mut inj = Injector::new(&f, ts, 1);
        let mut log = vec![];
        for seq in 0..40u64 {
            inj.tick(seq);
            let mut z = [1.0; 6];
            inj.apply_zeta(&mut z);
            let u = inj.delay_command([seq as f64; 4]);
            log.push((z, inj.commands_lost(), u));
        }
        let ev = inj.take_events();
        assert_eq!(ev.len(), 10, "{ev:?}");
        assert_eq!((ev[0].kind, ev[0].channel, ev[0].tick), (1, 2, 5));
        assert!(ev.iter().any(|e| e.kind == 0x100 | 3 && e.tick == 15));
        assert!(ev.windows(2).all(|w| w[1].index == w[0].index + 1));
        assert_eq!(log[5].0, [1.0, 0.0, 4.5, 1.0, 1.0, 1.0]);
        assert_eq!(log[4].0, [1.0; 6]);
        assert_eq!(log[10].0, [1.1; 6]);
        assert!(log[15].1 && log[16].1 && !log[17].1 && !log[14].1);
        assert_eq!(log[22].2, [20.0; 4]);
        assert_eq!(log[30].2, [30.0; 4]);
    }
}
