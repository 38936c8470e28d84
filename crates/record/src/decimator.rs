//! Decimation by simulated time, for the `/viz/*` channels (and any view that wants a
//! lower rate than the 5 kHz stream).

/// Decimates a stream by simulated time: passes the first sample at or after each multiple of
/// the period.
#[derive(Debug, Clone, Copy)]
pub struct Decimator {
    period_ns: u64,
    next_ns: u64,
}

impl Decimator {
    /// Passes at most `rate_hz` samples per second of simulated time.
    pub fn new(rate_hz: f64) -> Self {
        let period_ns = (1e9 / rate_hz).round().max(1.0) as u64;
        Decimator {
            period_ns,
            next_ns: 0,
        }
    }

    /// Whether the sample at simulated time `t_ns` passes.
    pub fn pass(&mut self, t_ns: u64) -> bool {
        if t_ns < self.next_ns {
            return false;
        }
        self.next_ns = (t_ns / self.period_ns + 1) * self.period_ns;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimator_passes_one_per_period() {
        let mut d = Decimator::new(250.0); // 4 ms
        let passed = (0..1000u64).filter(|k| d.pass(k * 200_000)).count(); // 5 kHz for 0.2 s
        assert_eq!(passed, 50);
    }
}
