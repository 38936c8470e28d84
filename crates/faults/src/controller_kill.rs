//! The controller-kill fault as `levsim run` carries it out in real time: SIGKILL the
//! controller at the window's start, start a new one at its end (with `restart`), and time
//! the outage by what it did — from the kill to the restarted controller's first answer.
use super::{FaultKind, FaultSpec};

/// Where one scheduled kill stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KillPhase {
    Pending,
    /// Killed at this tick.
    Killed {
        at: u64,
    },
    /// A new controller was started at tick `restarted`; killed at `at`.
    Restarted {
        at: u64,
        restarted: u64,
    },
    /// The restarted controller answered tick `answered`.
    Answered {
        at: u64,
        answered: u64,
    },
}

/// What the launcher must do now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KillAction {
    Kill,
    Restart,
}

/// One scheduled controller kill.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControllerKill {
    pub start: u64,
    pub end: u64,
    pub restart: bool,
    pub phase: KillPhase,
}

impl ControllerKill {
    /// The controller kills of a fault schedule, with windows in ticks of `ts_s`.
    pub fn schedule(faults: &[FaultSpec], ts_s: f64) -> Vec<Self> {
        faults
            .iter()
            .filter(|f| f.kind == FaultKind::ControllerKill)
            .map(|f| {
                let (start, end) = f.window(ts_s);
                Self {
                    start,
                    end,
                    restart: f.restart,
                    phase: KillPhase::Pending,
                }
            })
            .collect()
    }

    /// Advances the schedule at plant tick `seq`: what to do now, if anything.
    pub fn due(&mut self, seq: u64) -> Option<KillAction> {
        match self.phase {
            KillPhase::Pending if seq >= self.start => {
                self.phase = KillPhase::Killed { at: seq };
                Some(KillAction::Kill)
            }
            KillPhase::Killed { at } if self.restart && seq >= self.end => {
                self.phase = KillPhase::Restarted { at, restarted: seq };
                Some(KillAction::Restart)
            }
            _ => None,
        }
    }

    /// A command answering `seq` was seen; returns the outage (ticks) when it is the
    /// restarted controller's first answer.
    pub fn answered(&mut self, seq: u64) -> Option<u64> {
        match self.phase {
            KillPhase::Restarted { at, restarted } if seq >= restarted => {
                self.phase = KillPhase::Answered { at, answered: seq };
                Some(seq - at)
            }
            _ => None,
        }
    }

    /// The outage in ticks, once the restarted controller has answered.
    pub fn outage_ticks(&self) -> Option<u64> {
        match self.phase {
            KillPhase::Answered { at, answered } => Some(answered - at),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kill_is_timed_from_the_kill_to_the_first_answer_after_the_restart() {
        let spec = FaultSpec {
            at_s: 0.3,
            duration_s: Some(0.3),
            kind: FaultKind::ControllerKill,
            channel: None,
            value: 0.0,
            hold: false,
            restart: true,
        };
        let mut k = ControllerKill::schedule(&[spec], 200e-6);
        let k = &mut k[0];
        assert_eq!((k.start, k.end), (1500, 3000));
        assert_eq!(k.due(1499), None);
        assert_eq!(k.due(1502), Some(KillAction::Kill));
        assert_eq!(
            k.answered(1600),
            None,
            "the killed controller's late answers"
        );
        assert_eq!(k.due(2999), None);
        assert_eq!(k.due(3001), Some(KillAction::Restart));
        assert_eq!(k.due(3002), None);
        assert_eq!(k.answered(2000), None, "older than the restart");
        assert_eq!(k.answered(6502), Some(5000));
        assert_eq!(k.outage_ticks(), Some(5000));
        assert_eq!(k.answered(6503), None, "only the first answer");
    }
}
