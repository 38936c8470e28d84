//! The real-time tick grid t_k = t_0 + k·ts (docs/design.md, "Timing contract") and what an
//! overrun does to it.
use super::policy::{Counters, OverrunPolicy};

/// The real-time tick grid t_k = t_0 + slot·ts and what an overrun does to it.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    pub t0_ns: u64,
    pub ts_ns: u64,
    pub slot: u64,
    pub policy: OverrunPolicy,
}

impl Schedule {
    /// The wall time of the current slot (monotonic ns).
    pub fn tick_ns(&self) -> u64 {
        self.t0_ns
            .saturating_add(self.slot.saturating_mul(self.ts_ns))
    }

    /// Moves to the next slot after a tick that ended at `end_ns`; returns whether it
    /// overran the next boundary (counted, and under [`OverrunPolicy::Skip`] the slots it
    /// covered are skipped and counted).
    pub fn advance(&mut self, end_ns: u64, c: &mut Counters) -> bool {
        self.slot += 1;
        if end_ns <= self.tick_ns() {
            return false;
        }
        c.overruns += 1;
        if self.policy == OverrunPolicy::Skip {
            let next = (end_ns - self.t0_ns).div_ceil(self.ts_ns);
            c.skipped_ticks += next - self.slot;
            self.slot = next;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_overrun_skips_to_the_next_boundary_or_catches_up() {
        let mut c = Counters::default();
        let mut s = Schedule {
            t0_ns: 1_000,
            ts_ns: 200,
            slot: 0,
            policy: OverrunPolicy::Skip,
        };
        assert!(!s.advance(1_150, &mut c), "within the period");
        assert_eq!(s.tick_ns(), 1_200);
        // tick 1 ends at 1 850, past the boundaries at 1 400, 1 600 and 1 800: resume at 2 000
        assert!(s.advance(1_850, &mut c));
        assert_eq!((s.slot, s.tick_ns()), (5, 2_000));
        assert_eq!((c.overruns, c.skipped_ticks), (1, 3));
        let mut c = Counters::default();
        let mut s = Schedule {
            policy: OverrunPolicy::CatchUp,
            slot: 1,
            ..s
        };
        assert!(s.advance(1_850, &mut c));
        assert_eq!((s.slot, c.overruns, c.skipped_ticks), (2, 1, 0));
    }
}
