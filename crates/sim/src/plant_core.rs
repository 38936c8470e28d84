//! The plant's per-tick logic with no IPC in it (docs/design.md, "Timing contract"): the
//! sample and its checks, the flags, the accounting of each answer (answered, missed, late
//! or lost; clamped or rejected; held or trim) and the integration (the tick schedule is
//! `runtime/schedule.rs`). `runtime/plant.rs` wires it to the ports and the clock; the tests
//! below drive it by hand.
use levsim_engine::levitation::LevitationMonitor;
use levsim_engine::{Engine, EngineKind, PlantOutput};
use levsim_faults::injector::Injector;
use levsim_faults::{EVENT_LEVITATION_LOST, EVENT_LIFTOFF, EVENT_TOUCHDOWN};
use levsim_record::messages::*;
use levsim_rt::clock::now_ns;

use super::policy::NONE;
use super::policy::{sanitize, Counters, MissingPolicy, TickError};

/// What the plant does with the commands it gets (or does not get).
#[derive(Debug, Clone, Copy)]
pub struct CommandPolicy {
    pub engine: EngineKind,
    pub lockstep: bool,
    pub on_missing: MissingPolicy,
    /// Lockstep: a missed answer is this long a silence (s), reported as an error.
    pub liveness_timeout_s: f64,
}

/// The answer to a tick, as the command port delivered it.
#[derive(Debug, Clone, Copy)]
pub enum Answer {
    /// The command with the tick's seq, and when it arrived (monotonic ns).
    Got(ActuatorCommand, u64),
    /// None by the deadline.
    Missed,
}

/// The plant between two IPC calls: the engine, faults, levitation check, counters and
/// the command it holds.
pub struct PlantCore {
    pub engine: Box<dyn Engine>,
    pub injector: Injector,
    pub levitation: LevitationMonitor,
    pub policy: CommandPolicy,
    pub c: Counters,
    /// Events published (fault start/end, touchdown, lift-off, levitation lost).
    pub events_published: u64,
    /// Whether the disk touched a plate at any time of the run.
    pub touched: bool,
    trim: [f64; 4],
    ts_ns: u64,
    was_touching: bool,
    /// The command held over the next interval, and how it came about.
    u_hold: [f64; 4],
    held: bool,
    clamped: bool,
}

impl PlantCore {
    /// A plant holding the trim command `trim` until the first answer.
    pub fn new(
        engine: Box<dyn Engine>,
        injector: Injector,
        levitation: LevitationMonitor,
        policy: CommandPolicy,
        trim: [f64; 4],
        ts_ns: u64,
    ) -> Self {
        Self {
            engine,
            injector,
            levitation,
            policy,
            c: Counters::default(),
            events_published: 0,
            touched: false,
            trim,
            ts_ns,
            was_touching: false,
            u_hold: trim,
            held: false,
            clamped: false,
        }
    }

    /// The sample of tick `seq`: check the disk, start/end faults, apply the sensor faults.
    /// Events are queued for [`PlantCore::take_events`] (also when the state is not finite,
    /// which is an error).
    pub fn sample(&mut self, seq: u64) -> Result<PlantOutput, TickError> {
        let mut out = self.engine.output();
        if let Some(cause) = self.levitation.check(seq, &out.q, out.touchdown) {
            self.injector.event(
                seq,
                EVENT_LEVITATION_LOST,
                cause.code(),
                [self.levitation.max_height_m(&out.q), 0.0],
            );
        }
        if !out.q.iter().chain(&out.zeta).all(|v| v.is_finite()) {
            return Err(TickError::NonFinite(seq));
        }
        if out.touchdown != self.was_touching {
            let kind = if out.touchdown {
                EVENT_TOUCHDOWN
            } else {
                EVENT_LIFTOFF
            };
            self.injector.event(seq, kind, 0, [out.q[2], 0.0]);
            self.was_touching = out.touchdown;
        }
        self.touched |= out.touchdown;
        self.injector.tick(seq);
        self.injector.apply_zeta(&mut out.zeta);
        Ok(out)
    }

    /// The ζ of tick `seq` as published.
    pub fn sensor_sample(&self, seq: u64, out: &PlantOutput, flags: u32) -> SensorSample {
        SensorSample {
            seq,
            t_ns: seq.saturating_mul(self.ts_ns),
            zeta: out.zeta,
            flags,
        }
    }

    /// The events queued since the last call as `events` payloads, counted as published.
    pub fn take_events(&mut self) -> Vec<EventRecord> {
        let ts_ns = self.ts_ns;
        let ev: Vec<EventRecord> = self
            .injector
            .take_events()
            .into_iter()
            .map(|e| EventRecord {
                seq: e.index,
                t_ns: e.tick.saturating_mul(ts_ns),
                kind: e.kind,
                channel: e.channel,
                value: e.value,
            })
            .collect();
        self.events_published += ev.len() as u64;
        ev
    }

    /// The flags of the sample about to be published.
    pub fn flags(&self, out: &PlantOutput, overrun: bool, last: bool) -> u32 {
        let mut flags = 0;
        let mut set = |on: bool, bit: u32| {
            if on {
                flags |= bit;
            }
        };
        set(out.touchdown, FLAG_TOUCHDOWN);
        set(self.held, FLAG_COMMAND_HELD);
        set(
            self.held && self.policy.on_missing == MissingPolicy::Trim,
            FLAG_TRIM_FALLBACK,
        );
        set(self.clamped, FLAG_COMMAND_CLAMPED);
        set(overrun, FLAG_OVERRUN);
        set(last, FLAG_END_OF_RUN);
        set(self.policy.lockstep, FLAG_LOCKSTEP);
        set(self.levitation.lost().is_some(), FLAG_LEVITATION_LOST);
        flags
    }

    /// Accounts for the answer (or its absence) to tick `seq` published at `sent_ns`;
    /// returns the round trip (ns, or [`NONE`]).
    pub fn take_answer(
        &mut self,
        answer: Answer,
        seq: u64,
        sent_ns: u64,
    ) -> Result<u64, TickError> {
        match answer {
            Answer::Got(_, at) if self.injector.commands_lost() => {
                self.c.answered_commands += 1;
                self.c.lost_commands += 1;
                self.miss_hold();
                Ok(at.saturating_sub(sent_ns))
            }
            Answer::Got(cmd, at) => {
                self.c.answered_commands += 1;
                let (ok, was_clamped) = sanitize(&cmd.u);
                self.clamped = was_clamped;
                if was_clamped {
                    self.c.clamped_commands += 1;
                }
                match ok {
                    Some(u) => {
                        self.u_hold = u;
                        self.held = false;
                    }
                    None => {
                        self.c.rejected_commands += 1;
                        self.held = true;
                    }
                }
                Ok(at.saturating_sub(sent_ns))
            }
            Answer::Missed => {
                if self.policy.lockstep && !self.injector.commands_lost() {
                    return Err(TickError::ControllerSilent {
                        seq,
                        seconds: self.policy.liveness_timeout_s,
                    });
                }
                self.c.missed_commands += 1;
                self.miss_hold();
                Ok(NONE)
            }
        }
    }

    fn miss_hold(&mut self) {
        self.held = true;
        self.clamped = false;
        if self.policy.on_missing == MissingPolicy::Trim {
            self.u_hold = self.trim;
        }
    }

    /// The command applied over [t_k, t_{k+1}] (the held one, through the command-delay
    /// fault) and the truth of tick `seq` with it.
    pub fn apply(&mut self, seq: u64, out: &PlantOutput, flags: u32) -> ([f64; 4], TruthSample) {
        let u = self.injector.delay_command(self.u_hold);
        let truth = TruthSample {
            seq,
            t_ns: seq.saturating_mul(self.ts_ns),
            q: out.q,
            q_dot: out.q_dot,
            electrode_amplitude_v: out.electrode_amplitude_v,
            pair_force_n: out.pair_force_n,
            u_applied_v: u,
            flags,
        };
        (u, truth)
    }

    /// Integrates one period with `u` held (eq. (11)'s zero-order hold); counts the tick and
    /// returns how long the step took (ns).
    pub fn integrate(&mut self, u: &[f64; 4]) -> u64 {
        let s0 = now_ns();
        self.engine.step(u);
        self.c.ticks += 1;
        now_ns() - s0
    }

    /// The status counters now (the statistics thread adds the percentiles).
    pub fn status(
        &self,
        seq: u64,
        flags: u32,
        wake_margin_ns: u64,
        stats_dropped: u64,
    ) -> PlantStatus {
        PlantStatus {
            t_ns: seq.saturating_mul(self.ts_ns),
            engine: self.policy.engine.code(),
            lockstep: u32::from(self.policy.lockstep),
            wake_margin_ns,
            stats_dropped,
            flags,
            ..PlantStatus::default()
        }
        .with_counters(&self.c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::DAC_LIMIT_V;
    use levsim_model::geometry::Geometry;
    use levsim_model::params::Params;

    /// An engine whose output the test sets; it remembers the commands it integrated.
    struct Scripted {
        out: PlantOutput,
        applied: std::sync::Arc<std::sync::Mutex<Vec<[f64; 4]>>>,
    }

    impl Engine for Scripted {
        fn kind(&self) -> EngineKind {
            EngineKind::Sampled
        }
        fn step(&mut self, u: &[f64; 4]) {
            self.applied.lock().unwrap().push(*u);
        }
        fn output(&self) -> PlantOutput {
            self.out
        }
        fn time_s(&self) -> f64 {
            0.0
        }
    }

    const TRIM: [f64; 4] = [1.77; 4];

    fn core(
        on_missing: MissingPolicy,
        lockstep: bool,
        from_rest: bool,
    ) -> (PlantCore, std::sync::Arc<std::sync::Mutex<Vec<[f64; 4]>>>) {
        let applied = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let engine = Scripted {
            out: PlantOutput::default(),
            applied: applied.clone(),
        };
        let policy = CommandPolicy {
            engine: EngineKind::Sampled,
            lockstep,
            on_missing,
            liveness_timeout_s: 10.0,
        };
        let p = Params::default();
        let core = PlantCore::new(
            Box::new(engine),
            Injector::new(&[], 200e-6, 1),
            LevitationMonitor::new(Geometry::new(&p), false, from_rest),
            policy,
            TRIM,
            200_000,
        );
        (core, applied)
    }

    fn got(seq: u64, u: [f64; 4]) -> Answer {
        Answer::Got(ActuatorCommand { seq, u }, 1_000)
    }

    /// One tick as the plant runs it; returns the flags published and the command applied.
    fn tick(c: &mut PlantCore, seq: u64, answer: Answer) -> Result<(u32, [f64; 4]), TickError> {
        let out = c.sample(seq)?;
        let flags = c.flags(&out, false, false);
        c.take_answer(answer, seq, 0)?;
        let (u, truth) = c.apply(seq, &out, flags);
        assert_eq!(truth.u_applied_v, u);
        c.integrate(&u);
        Ok((flags, u))
    }

    #[test]
    fn a_missed_command_holds_the_last_one_or_falls_back_to_trim() {
        for policy in [MissingPolicy::Hold, MissingPolicy::Trim] {
            let (mut c, applied) = core(policy, false, false);
            let u1 = [2.0, 1.5, 1.0, 0.5];
            assert_eq!(tick(&mut c, 0, got(0, u1)).unwrap().1, u1);
            let (_, u) = tick(&mut c, 1, Answer::Missed).unwrap();
            let want = if policy == MissingPolicy::Hold {
                u1
            } else {
                TRIM
            };
            assert_eq!(u, want, "{policy:?}");
            // the next sample says so
            let (flags, _) = tick(&mut c, 2, got(2, u1)).unwrap();
            assert_ne!(flags & FLAG_COMMAND_HELD, 0);
            assert_eq!(
                flags & FLAG_TRIM_FALLBACK != 0,
                policy == MissingPolicy::Trim,
                "{policy:?}"
            );
            let (flags, _) = tick(&mut c, 3, got(3, u1)).unwrap();
            assert_eq!(flags & (FLAG_COMMAND_HELD | FLAG_TRIM_FALLBACK), 0);
            assert_eq!(c.c.ticks, 4);
            assert_eq!(c.c.answered_commands + c.c.missed_commands, c.c.ticks);
            assert_eq!(c.c.missed_commands, 1);
            assert_eq!(applied.lock().unwrap().len(), 4);
        }
    }

    #[test]
    fn a_non_finite_command_is_rejected_and_an_out_of_range_one_clamped() {
        let (mut c, _) = core(MissingPolicy::Hold, false, false);
        let u1 = [2.0; 4];
        tick(&mut c, 0, got(0, u1)).unwrap();
        let (_, u) = tick(&mut c, 1, got(1, [f64::NAN, 1.0, 1.0, 1.0])).unwrap();
        assert_eq!(u, u1, "the previous command is held");
        assert_eq!(c.c.rejected_commands, 1);
        let (flags, _) = tick(&mut c, 2, got(2, [50.0, -50.0, 1.0, 1.0])).unwrap();
        assert_ne!(flags & FLAG_COMMAND_HELD, 0, "after the rejected one");
        let (flags, u) = tick(&mut c, 3, got(3, u1)).unwrap();
        assert_eq!(u, u1);
        assert_ne!(flags & FLAG_COMMAND_CLAMPED, 0, "after the clamped one");
        assert_eq!(c.c.clamped_commands, 1);
        // what was applied at tick 2 was the clamped command
        let (mut c2, applied) = core(MissingPolicy::Hold, false, false);
        tick(&mut c2, 0, got(0, [50.0, -50.0, 1.0, 1.0])).unwrap();
        assert_eq!(
            applied.lock().unwrap()[0],
            [DAC_LIMIT_V, -DAC_LIMIT_V, 1.0, 1.0]
        );
        assert_eq!(
            c.c.answered_commands, 4,
            "rejected and clamped ones were answered"
        );
    }

    #[test]
    fn in_lockstep_a_missed_answer_is_a_silent_controller() {
        let (mut c, _) = core(MissingPolicy::Hold, true, false);
        let (flags, _) = tick(&mut c, 0, got(0, TRIM)).unwrap();
        assert_ne!(flags & FLAG_LOCKSTEP, 0);
        let e = tick(&mut c, 1, Answer::Missed).unwrap_err();
        assert!(
            matches!(e, TickError::ControllerSilent { seq: 1, .. }),
            "{e}"
        );
    }

    #[test]
    fn a_non_finite_state_is_an_error_naming_the_tick() {
        let applied = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (mut c, _) = core(MissingPolicy::Hold, false, false);
        let mut out = PlantOutput::default();
        out.q[2] = f64::NAN;
        c.engine = Box::new(Scripted { out, applied });
        assert!(matches!(c.sample(7), Err(TickError::NonFinite(7))));
        // it left the gap first: that event is still there to publish
        let ev = c.take_events();
        assert_eq!(ev.len(), 1);
        assert_eq!(ev[0].kind, EVENT_LEVITATION_LOST);
        assert_eq!(c.events_published, 1);
    }

    #[test]
    fn touchdown_and_lift_off_are_events_and_a_later_touchdown_loses_levitation() {
        let applied = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (mut c, _) = core(MissingPolicy::Hold, false, true);
        let set = |c: &mut PlantCore, touchdown: bool| {
            let out = PlantOutput {
                touchdown,
                ..Default::default()
            };
            c.engine = Box::new(Scripted {
                out,
                applied: applied.clone(),
            });
        };
        set(&mut c, true); // resting on the stops at the start: not a loss
        let out = c.sample(0).unwrap();
        assert_eq!(c.flags(&out, false, false) & FLAG_LEVITATION_LOST, 0);
        set(&mut c, false);
        c.sample(1).unwrap();
        set(&mut c, true);
        let out = c.sample(2).unwrap();
        assert_ne!(c.flags(&out, false, false) & FLAG_LEVITATION_LOST, 0);
        let kinds: Vec<u32> = c.take_events().iter().map(|e| e.kind).collect();
        assert_eq!(
            kinds,
            [
                EVENT_TOUCHDOWN,
                EVENT_LIFTOFF,
                EVENT_LEVITATION_LOST,
                EVENT_TOUCHDOWN
            ]
        );
        assert!(c.touched);
    }
}
