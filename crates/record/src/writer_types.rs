//! What the writer is told (its options, the attachments) and what it reports (counts per
//! topic, the summary, the final status as metadata).
use std::collections::BTreeMap;
use std::time::Duration;

use super::{RecordError, SeqTracker};
use crate::messages::PlantStatus;

/// The chunks' zstd level (docs/recording.md has the measurement behind it).
pub const DEFAULT_ZSTD_LEVEL: u32 = 3;

/// How the file is written.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Rate of the decimated `/viz/zeta`, `/viz/truth` and `/viz/controller` channels (Hz of
    /// simulated time); `None`: no viz channels.
    pub viz_rate_hz: Option<f64>,
    /// Topics (`truth`, `controller`) kept only on their viz channel, to make small files.
    pub exclude: Vec<String>,
    /// Uncompressed chunk size target (bytes).
    pub chunk_size: u64,
    /// A chunk is closed and the file flushed at least this often (wall time).
    pub flush_interval: Duration,
    /// Message encoding.
    pub encoding: super::Encoding,
    /// zstd level of the chunks.
    pub zstd_level: u32,
}

impl WriterOptions {
    /// Checks the options (a positive viz rate, a non-zero flush interval).
    pub fn validate(&self) -> Result<(), RecordError> {
        if let Some(t) = self
            .exclude
            .iter()
            .find(|t| !matches!(t.as_str(), "truth" | "controller"))
        {
            return Err(RecordError::Invalid(format!(
                "only truth and controller can be excluded, not {t:?}"
            )));
        }
        if let Some(hz) = self.viz_rate_hz {
            if !(hz.is_finite() && hz > 0.0) {
                return Err(RecordError::Invalid(format!(
                    "viz rate must be a positive number of Hz, got {hz}"
                )));
            }
        }
        if !(1..=19).contains(&self.zstd_level) {
            return Err(RecordError::Invalid(format!(
                "zstd level must be 1 to 19, got {}",
                self.zstd_level
            )));
        }
        if self.flush_interval.is_zero() || self.chunk_size == 0 {
            return Err(RecordError::Invalid(
                "flush interval and chunk size must be positive".into(),
            ));
        }
        Ok(())
    }
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            viz_rate_hz: None,
            exclude: Vec::new(),
            chunk_size: 1024 * 1024,
            flush_interval: Duration::from_millis(500),
            encoding: super::Encoding::default(),
            zstd_level: DEFAULT_ZSTD_LEVEL,
        }
    }
}

/// A file attached to the recording (e.g. the plant configuration).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentData {
    /// Attachment name, e.g. `plant-config.toml`.
    pub name: String,
    /// Media type, e.g. `application/toml`.
    pub media_type: String,
    /// Content.
    pub data: Vec<u8>,
}

/// Counts of one recorded topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopicCounts {
    /// Messages written.
    pub messages: u64,
    /// Sequence tracking (gaps = samples missed).
    pub seq: SeqTracker,
}

/// What was written, returned by [`RecordWriter::finish`].
#[derive(Debug, Clone, Default)]
pub struct WriteSummary {
    /// Per channel topic (`/zeta`, …, `/viz/zeta`).
    pub topics: BTreeMap<String, TopicCounts>,
    /// The last status received, if any.
    pub last_status: Option<PlantStatus>,
}

impl WriteSummary {
    /// Sum of gaps over all topics.
    pub fn total_gaps(&self) -> u64 {
        self.topics.values().map(|t| t.seq.gaps).sum()
    }
}

/// The timing counts of a status as `status.<field>` metadata entries.
pub fn status_meta(s: &PlantStatus) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: u64| {
        m.insert(format!("status.{k}"), v.to_string());
    };
    put("tick", s.tick);
    put("t_ns", s.t_ns);
    put("engine", s.engine.into());
    put("lockstep", s.lockstep.into());

    put("answered_commands", s.answered_commands);
    put("missed_commands", s.missed_commands);
    put("late_commands", s.late_commands);
    put("rejected_commands", s.rejected_commands);
    put("clamped_commands", s.clamped_commands);
    put("lost_commands", s.lost_commands);
    put("stray_commands", s.stray_commands);
    put("overruns", s.overruns);
    put("skipped_ticks", s.skipped_ticks);
    put("rtt_p50_ns", s.rtt_p50_ns);
    put("rtt_p99_ns", s.rtt_p99_ns);
    put("rtt_p999_ns", s.rtt_p999_ns);
    put("rtt_max_ns", s.rtt_max_ns);
    put("lateness_p99_ns", s.lateness_p99_ns);
    put("lateness_max_ns", s.lateness_max_ns);
    put("step_max_ns", s.step_max_ns);
    put("wake_margin_ns", s.wake_margin_ns);
    put("flags", s.flags.into());
    let engine = match s.engine {
        0 => "sampled",
        1 => "averaged",
        2 => "carrier",
        _ => "unknown",
    };
    m.insert("status.engine_name".into(), engine.into());
    m
}
