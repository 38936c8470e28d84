//! The simulated time of the recent ζ samples, by seq. A command (`/u`) has no time of its
//! own: the file writer and the live view time it by the ζ it answers, so it lands on the
//! same tick as that ζ (the same `log_time`, the same decimation slot).

/// ζ samples remembered: more than the plant runs ahead of a lockstep recorder and more than
/// a subscriber's buffer holds, so a command's ζ is always still known.
pub const U_TIME_RING: usize = 4096;

/// The last [`U_TIME_RING`] ζ times by seq, and the latest one.
#[derive(Debug, Clone)]
pub struct ZetaTimes {
    ring: Vec<(u64, u64)>,
    latest_t_ns: u64,
}

impl Default for ZetaTimes {
    fn default() -> Self {
        ZetaTimes {
            ring: vec![(u64::MAX, 0); U_TIME_RING],
            latest_t_ns: 0,
        }
    }
}

impl ZetaTimes {
    /// A ζ `seq` at `t_ns` (simulated ns since the run started).
    pub fn observe(&mut self, seq: u64, t_ns: u64) {
        self.ring[(seq % U_TIME_RING as u64) as usize] = (seq, t_ns);
        self.latest_t_ns = t_ns;
    }

    /// The latest ζ's time.
    pub fn latest_t_ns(&self) -> u64 {
        self.latest_t_ns
    }

    /// The time of the ζ `seq` (a command answering it), else the latest ζ's.
    pub fn time_of(&self, seq: u64) -> u64 {
        match self.ring[(seq % U_TIME_RING as u64) as usize] {
            (s, t) if s == seq => t,
            _ => self.latest_t_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_takes_the_time_of_the_zeta_it_answers() {
        let mut z = ZetaTimes::default();
        for seq in 0..100 {
            z.observe(seq, seq * 200_000);
        }
        assert_eq!(z.time_of(10), 2_000_000, "an old ζ, still in the ring");
        assert_eq!(z.time_of(150), 99 * 200_000, "unknown: the latest");
        for seq in 100..100 + U_TIME_RING as u64 {
            z.observe(seq, seq * 200_000);
        }
        assert_eq!(z.time_of(10), z.latest_t_ns(), "overwritten");
    }
}
