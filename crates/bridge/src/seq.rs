//! The bridge's bookkeeping of seqs and drops: which ζ were forwarded recently, which
//! command seq may still be published, and the datagrams dropped by cause.
use std::collections::VecDeque;

/// How many forwarded ζ a command may answer (≈ 13 ms at 5 kHz); older answers are dropped.
pub const RECENT: usize = 64;

/// Datagrams dropped, by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Dropped {
    pub wrong_size: u64,
    pub wrong_magic: u64,
    pub non_finite: u64,
    /// seq ≤ the last published seq (a duplicate or an answer overtaken by a newer one).
    pub stale_seq: u64,
    /// seq answers no ζ forwarded among the last [`RECENT`].
    pub unknown_seq: u64,
    /// Sent from an address other than the peer's.
    pub foreign_source: u64,
    /// With a key: no tag, or a tag that does not check.
    pub unauthenticated: u64,
    /// With a key: authentic, but bound to another session (a command or hello recorded in
    /// an earlier run, or sent before the controller's hello was adopted).
    pub stale_session: u64,
}

impl Dropped {
    pub fn total(&self) -> u64 {
        self.wrong_size
            + self.wrong_magic
            + self.non_finite
            + self.stale_seq
            + self.unknown_seq
            + self.foreign_source
            + self.unauthenticated
            + self.stale_session
    }
}

/// Why a well-formed command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqRefusal {
    Stale,
    Unknown,
}

/// Which ζ were forwarded recently and which seq was published last.
#[derive(Debug, Clone, Default)]
pub struct ForwardLog {
    /// (seq, forward time ns), oldest first.
    recent: VecDeque<(u64, u64)>,
    last_published: Option<u64>,
    last_forwarded: Option<u64>,
}

impl ForwardLog {
    /// Notes a forwarded ζ. A seq that does not increase means the plant started a new run:
    /// the history is forgotten (and `true` returned; with a key, the bridge starts a new
    /// session then, so the window never restarts within one).
    pub fn forwarded(&mut self, seq: u64, at_ns: u64) -> bool {
        let new_run = self.last_forwarded.is_some_and(|l| seq <= l);
        if new_run {
            self.recent.clear();
            self.last_published = None;
        }
        self.last_forwarded = Some(seq);
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back((seq, at_ns));
        new_run
    }

    /// Whether a command answering `seq` was published already.
    pub fn answered(&self, seq: u64) -> bool {
        self.last_published.is_some_and(|l| l >= seq)
    }

    /// Accepts a command answering `seq`: returns when its ζ was forwarded.
    pub fn accept(&mut self, seq: u64) -> Result<u64, SeqRefusal> {
        if self.last_published.is_some_and(|l| seq <= l) {
            return Err(SeqRefusal::Stale);
        }
        let at = self
            .recent
            .iter()
            .rev()
            .find(|(s, _)| *s == seq)
            .map(|(_, t)| *t)
            .ok_or(SeqRefusal::Unknown)?;
        self.last_published = Some(seq);
        Ok(at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracker_accepts_each_forwarded_seq_once_and_in_order() {
        let mut t = ForwardLog::default();
        for s in 0..5 {
            t.forwarded(s, 100 + s);
        }
        assert_eq!(t.accept(2), Ok(102));
        assert_eq!(t.accept(2), Err(SeqRefusal::Stale), "duplicate");
        assert_eq!(t.accept(1), Err(SeqRefusal::Stale), "older than published");
        assert_eq!(t.accept(9), Err(SeqRefusal::Unknown), "never forwarded");
        assert_eq!(t.accept(4), Ok(104));
    }

    #[test]
    fn tracker_forgets_answers_older_than_the_window() {
        let mut t = ForwardLog::default();
        for s in 0..(RECENT as u64 + 10) {
            t.forwarded(s, s);
        }
        assert_eq!(t.accept(3), Err(SeqRefusal::Unknown));
        assert_eq!(t.accept(RECENT as u64 + 9), Ok(RECENT as u64 + 9));
    }

    #[test]
    fn tracker_restarts_with_a_new_run() {
        let mut t = ForwardLog::default();
        t.forwarded(10, 1);
        assert_eq!(t.accept(10), Ok(1));
        t.forwarded(0, 2);
        assert_eq!(t.accept(0), Ok(2));
    }
}
