//! Wake-up margins that adapt to the machine (docs/design.md, "Timing contract").
//!
//! A thread that must act at t sleeps to t − m and spins the rest. How large m must be
//! depends on the machine: a SCHED_FIFO sleeper wakes about 4 µs late on some VMs and
//! 36 µs late (p50; 145 µs at p99) on others. [`WakeTuner`] measures the sleeper's own
//! lateness online (a histogram of the last few thousand wake-ups) and, every
//! [`RETUNE_EVERY`] wake-ups, sets m to cover its [`WakeTuner::quantile`] — but never so
//! large that the thread's measured CPU time exceeds the budget (a fraction of one core):
//! the spin is the price of the margin, and the budget caps it.
use crate::clock::thread_cpu_ns;

/// Lateness histogram: 1 µs buckets up to this many µs, one overflow bucket above.
const BUCKETS: usize = 512;

/// Wake-ups between two retunings (0.2 s at 5 kHz).
pub const RETUNE_EVERY: u32 = 1000;

/// How a periodic thread chooses its wake-up margin.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum WakeMode {
    /// Tuned online, within a CPU budget (fraction of one core).
    Adaptive { cpu_budget: f64 },
    /// A fixed spin tail (µs).
    Fixed { spin_us: u64 },
}

impl Default for WakeMode {
    fn default() -> Self {
        WakeMode::Adaptive {
            cpu_budget: DEFAULT_CPU_BUDGET,
        }
    }
}

/// The default CPU budget of the plant's and the controller's real-time thread.
pub const DEFAULT_CPU_BUDGET: f64 = 0.20;

/// Adaptive margins start here and stay within [`MIN_MARGIN_NS`, period · `MAX_MARGIN_OF_PERIOD`].
const INITIAL_MARGIN_NS: u64 = 10_000;
const MIN_MARGIN_NS: u64 = 2_000;
const MAX_MARGIN_OF_PERIOD: f64 = 0.5;

impl WakeMode {
    /// The tuner of a thread waking every `period_ns`.
    pub fn tuner(&self, period_ns: u64) -> WakeTuner {
        match *self {
            WakeMode::Adaptive { cpu_budget } => WakeTuner::new(
                period_ns,
                INITIAL_MARGIN_NS,
                MIN_MARGIN_NS,
                (period_ns as f64 * MAX_MARGIN_OF_PERIOD) as u64,
                cpu_budget,
            ),
            WakeMode::Fixed { spin_us } => WakeTuner::fixed(spin_us.saturating_mul(1000)),
        }
    }

    /// From the command line: a fixed spin when given, else adaptive within the budget.
    pub fn from_cli(spin_us: Option<u64>, cpu_budget: f64) -> Self {
        match spin_us {
            Some(spin_us) => WakeMode::Fixed { spin_us },
            None => WakeMode::Adaptive { cpu_budget },
        }
    }
}

/// Parses a CPU budget: a fraction of one core in (0, 1].
pub fn parse_cpu_budget(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number"))?;
    if v.is_finite() && v > 0.0 && v <= 1.0 {
        Ok(v)
    } else {
        Err(format!("{v} is outside (0, 1] (a fraction of one core)"))
    }
}

/// The tuned margin of one sleeper.
#[derive(Debug, Clone)]
pub struct WakeTuner {
    counts: [u32; BUCKETS + 1],
    since_retune: u32,
    margin_ns: u64,
    min_margin_ns: u64,
    max_margin_ns: u64,
    /// CPU budget of the thread (fraction of one core).
    budget: f64,
    /// The lateness quantile the margin should cover.
    pub quantile: f64,
    period_ns: u64,
    cpu_at_retune: Option<(u64, u64)>,
    /// The thread's CPU share over the last retune interval.
    last_cpu: f64,
    /// Lateness quantile seen at the last retune (ns).
    last_quantile_ns: u64,
}

/// What one tuner reports (status, summaries, bench).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WakeReport {
    /// The margin in force (µs).
    pub margin_us: f64,
    /// The sleeper's lateness at the tuned quantile, last interval (µs).
    pub lateness_quantile_us: f64,
    /// The thread's CPU share over the last interval (fraction of a core).
    pub cpu_share: f64,
    pub budget: f64,
}

impl WakeTuner {
    /// A tuner for a thread waking every `period_ns`, starting at `initial_ns`, kept within
    /// [`min_ns`, `max_ns`], with `budget` of a core.
    pub fn new(period_ns: u64, initial_ns: u64, min_ns: u64, max_ns: u64, budget: f64) -> Self {
        Self {
            counts: [0; BUCKETS + 1],
            since_retune: 0,
            margin_ns: initial_ns.clamp(min_ns, max_ns),
            min_margin_ns: min_ns,
            max_margin_ns: max_ns.max(min_ns),
            budget,
            quantile: 0.99,
            period_ns,
            cpu_at_retune: None,
            last_cpu: 0.0,
            last_quantile_ns: 0,
        }
    }

    /// A tuner that never changes its margin (a fixed spin).
    pub fn fixed(margin_ns: u64) -> Self {
        Self::new(1, margin_ns, margin_ns, margin_ns, 1.0)
    }

    /// The margin to sleep short of the next event by (ns).
    pub fn margin_ns(&self) -> u64 {
        self.margin_ns
    }

    /// Notes how late the sleep itself woke (woken − requested wake-up time, ns), and
    /// retunes every [`RETUNE_EVERY`] calls (no allocation; one clock read per retune).
    pub fn observe(&mut self, sleep_late_ns: u64) {
        let b = ((sleep_late_ns / 1000) as usize).min(BUCKETS);
        self.counts[b] = self.counts[b].saturating_add(1);
        self.since_retune += 1;
        if self.since_retune >= RETUNE_EVERY {
            self.retune();
        }
    }

    fn retune(&mut self) {
        let now = crate::clock::now_ns();
        let cpu = thread_cpu_ns();
        let share = match self.cpu_at_retune {
            Some((t0, c0)) if now > t0 => cpu.saturating_sub(c0) as f64 / (now - t0) as f64,
            _ => 0.0,
        };
        self.cpu_at_retune = Some((now, cpu));
        self.last_cpu = share;
        let total: u64 = self.counts.iter().map(|&c| u64::from(c)).sum();
        let want = (self.quantile * total as f64).ceil() as u64;
        let mut acc = 0u64;
        let mut q_us = BUCKETS as u64;
        for (i, &c) in self.counts.iter().enumerate() {
            acc += u64::from(c);
            if acc >= want {
                q_us = i as u64 + 1;
                break;
            }
        }
        self.last_quantile_ns = q_us * 1000;
        // the margin that covers the quantile, grown or shrunk by what the budget allows:
        // each ns of margin costs at most one ns of spin per period
        let slack_ns = (self.budget - share) * self.period_ns as f64;
        let target = self.last_quantile_ns as f64;
        let m = self.margin_ns as f64;
        let next = if slack_ns >= 0.0 {
            target.min(m + slack_ns)
        } else {
            (m + slack_ns).min(target)
        };
        self.margin_ns = (next.max(0.0) as u64).clamp(self.min_margin_ns, self.max_margin_ns);
        // forget slowly: halve the counts (a window of about two intervals)
        for c in &mut self.counts {
            *c /= 2;
        }
        self.since_retune = 0;
    }

    pub fn report(&self) -> WakeReport {
        WakeReport {
            margin_us: self.margin_ns as f64 / 1e3,
            lateness_quantile_us: self.last_quantile_ns as f64 / 1e3,
            cpu_share: self.last_cpu,
            budget: self.budget,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(t: &mut WakeTuner, late_ns: u64, n: u32) {
        for _ in 0..n {
            t.observe(late_ns);
        }
    }

    #[test]
    fn the_margin_grows_to_cover_the_lateness_within_the_budget() {
        // a sleeper that always wakes 36 µs late, a budget large enough
        let mut t = WakeTuner::new(200_000, 10_000, 2_000, 150_000, 100.0);
        feed(&mut t, 36_500, 5 * RETUNE_EVERY);
        assert_eq!(t.margin_ns(), 37_000, "covers the 36.5 µs lateness");
        // the machine calms down: the margin follows
        feed(&mut t, 3_200, 10 * RETUNE_EVERY);
        assert_eq!(t.margin_ns(), 4_000);
    }

    #[test]
    fn the_margin_stays_within_its_bounds() {
        let mut t = WakeTuner::new(200_000, 10_000, 2_000, 50_000, 100.0);
        feed(&mut t, 5_000_000, 5 * RETUNE_EVERY);
        assert_eq!(t.margin_ns(), 50_000);
        feed(&mut t, 0, 20 * RETUNE_EVERY);
        assert_eq!(t.margin_ns(), 2_000);
    }

    #[test]
    fn a_spent_budget_shrinks_the_margin() {
        // a budget of 0: every retune may only shrink the margin (this thread's measured
        // CPU share is > 0 while it runs the loop)
        let mut t = WakeTuner::new(200_000, 100_000, 2_000, 150_000, 0.0);
        let start = t.margin_ns();
        let spin_until = crate::clock::now_ns() + 20_000_000;
        while crate::clock::now_ns() < spin_until {
            t.observe(120_000);
        }
        assert!(t.margin_ns() < start, "margin {} ns", t.margin_ns());
    }

    #[test]
    fn a_fixed_tuner_keeps_its_margin() {
        let mut t = WakeTuner::fixed(10_000);
        feed(&mut t, 90_000, 3 * RETUNE_EVERY);
        assert_eq!(t.margin_ns(), 10_000);
    }
}
