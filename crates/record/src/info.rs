//! [`summarize`]: what `levsim info FILE` prints — duration, topics with counts, rates and gaps,
//! the run's metadata and configuration, and a truncation notice. Streams the file; memory
//! does not grow with its length.
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use super::scan::{scan, Item};
use super::{RecordError, META_END, META_PLANT, META_START};

/// One channel's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TopicInfo {
    /// Messages in the file.
    pub messages: u64,
    /// Smallest and largest `log_time` (simulated ns since run start).
    pub first_log_time: u64,
    pub last_log_time: u64,
    /// Samples missing between consecutive MCAP `sequence` numbers (u32, wrap-aware); 0 for
    /// topics that are not contiguous by design (see [`super::gap_checked`]).
    pub gaps: u64,
    /// Times `log_time` went backwards (a plant restarted under a running recorder; see
    /// [`super::timeline::segments`]).
    pub time_restarts: u64,
    last_sequence: Option<u32>,
    previous_log_time: Option<u64>,
}

impl TopicInfo {
    /// Mean message rate over the topic's time span (Hz); `None` with fewer than 2 messages.
    pub fn rate_hz(&self) -> Option<f64> {
        let span = self.last_log_time.saturating_sub(self.first_log_time);
        (self.messages >= 2 && span > 0).then(|| (self.messages - 1) as f64 * 1e9 / span as f64)
    }

    fn observe(&mut self, topic: &str, sequence: u32, log_time: u64) {
        if self.messages == 0 {
            self.first_log_time = log_time;
            self.last_log_time = log_time;
        }
        self.first_log_time = self.first_log_time.min(log_time);
        self.last_log_time = self.last_log_time.max(log_time);
        self.messages += 1;
        if self.previous_log_time.is_some_and(|p| log_time < p) {
            self.time_restarts += 1;
        }
        self.previous_log_time = Some(log_time);
        if let (true, Some(last)) = (super::gap_checked(topic), self.last_sequence) {
            let d = sequence.wrapping_sub(last);
            if (1..1 << 31).contains(&d) {
                self.gaps += u64::from(d - 1);
            }
        }
        self.last_sequence = Some(sequence);
    }
}

/// An attachment's name, media type and size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentInfo {
    pub name: String,
    pub media_type: String,
    /// Size (bytes).
    pub bytes: usize,
    /// Number of `key = value` lines (for TOML configuration), a rough size of the config.
    pub entries: usize,
}

/// Summary of a recording.
#[derive(Debug, Clone, Default)]
pub struct Info {
    /// The file shown.
    pub path: String,
    /// File size (bytes).
    pub file_bytes: u64,
    /// Per channel topic.
    pub topics: BTreeMap<String, TopicInfo>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments.
    pub attachments: Vec<AttachmentInfo>,
    /// The file was cut short (see [`super::reader::Recording::truncated`]).
    pub truncated: bool,
    /// Why reading stopped early.
    pub truncation_cause: Option<String>,
    /// Chunks in the file, damaged ones included.
    pub chunks: u64,
    /// The message encodings of the file's channels (`protobuf`, `json`).
    pub encodings: std::collections::BTreeSet<String>,
    /// Chunks and attachments that failed their size or CRC check (their messages are not
    /// counted above).
    pub damaged: Vec<super::Damage>,
}

impl Info {
    /// Total messages.
    pub fn total_messages(&self) -> u64 {
        self.topics.values().map(|t| t.messages).sum()
    }

    /// Simulated time covered by all messages (s).
    pub fn duration_s(&self) -> Option<f64> {
        let first = self.topics.values().map(|t| t.first_log_time).min()?;
        let last = self.topics.values().map(|t| t.last_log_time).max()?;
        Some(last.saturating_sub(first) as f64 * 1e-9)
    }

    /// Messages lost in damaged chunks.
    pub fn messages_lost(&self) -> u64 {
        self.damaged.iter().map(super::Damage::messages_lost).sum()
    }

    /// Whether the file is whole: not truncated, nothing damaged, no read error.
    pub fn is_complete(&self) -> bool {
        !self.truncated && self.damaged.is_empty() && self.truncation_cause.is_none()
    }

    /// Total gaps over all topics.
    pub fn total_gaps(&self) -> u64 {
        self.topics.values().map(|t| t.gaps).sum()
    }
}

/// Reads `path` and summarizes it. A truncated file is summarized as far as it goes.
pub fn summarize(path: &Path) -> Result<Info, RecordError> {
    let mut info = Info {
        path: path.display().to_string(),
        file_bytes: std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
        ..Info::default()
    };
    let end = scan(path, |item| {
        match item {
            Item::Message {
                topic,
                encoding,
                sequence,
                log_time,
                ..
            } => {
                if !info.encodings.contains(encoding) {
                    info.encodings.insert(encoding.to_string());
                }
                info.topics
                    .entry(topic.to_string())
                    .or_default()
                    .observe(topic, sequence, log_time);
            }
            Item::Metadata { name, map } => {
                info.metadata.insert(name, map);
            }
            Item::Attachment {
                name,
                media_type,
                data,
            } => {
                let entries = std::str::from_utf8(data)
                    .map(|s| {
                        s.lines()
                            .filter(|l| !l.trim_start().starts_with('#') && l.contains('='))
                            .count()
                    })
                    .unwrap_or(0);
                info.attachments.push(AttachmentInfo {
                    name,
                    media_type,
                    bytes: data.len(),
                    entries,
                });
            }
        }
        Ok(())
    })?;
    info.truncated = end.truncated;
    info.truncation_cause = end.cause;
    info.chunks = end.chunks;
    info.damaged = end.damaged;
    Ok(info)
}

impl fmt::Display for Info {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "file:      {} ({} bytes)", self.path, self.file_bytes)?;
        if self.truncated {
            writeln!(
                f,
                "state:     TRUNCATED: recovered {} messages ({})",
                self.total_messages(),
                self.truncation_cause.as_deref().unwrap_or("no data end")
            )?;
        }
        if !self.damaged.is_empty() {
            writeln!(
                f,
                "state:     DAMAGED: {} skipped (of {} chunks in the file), {} messages lost",
                self.damaged.len(),
                self.chunks,
                self.messages_lost()
            )?;
            for d in &self.damaged {
                let lost: Vec<String> = d.lost.iter().map(|(t, n)| format!("{t} {n}")).collect();
                let lost = if lost.is_empty() {
                    String::new()
                } else {
                    format!(" (lost {})", lost.join(", "))
                };
                writeln!(f, "  damaged   {}: {}{lost}", d.what, d.reason)?;
            }
        }
        if !self.truncated && self.truncation_cause.is_some() {
            writeln!(
                f,
                "state:     UNREADABLE after the data end: {}",
                self.truncation_cause.as_deref().unwrap_or_default()
            )?;
        }
        if self.is_complete() {
            writeln!(f, "state:     complete")?;
        }
        match self.duration_s() {
            Some(d) => writeln!(f, "duration:  {d:.3} s (simulated)")?,
            None => writeln!(f, "duration:  - (no messages)")?,
        }
        if !self.encodings.is_empty() {
            let e: Vec<&str> = self.encodings.iter().map(String::as_str).collect();
            writeln!(f, "encoding:  {}", e.join(", "))?;
        }
        writeln!(f, "topics:")?;
        for (topic, t) in &self.topics {
            let rate = t
                .rate_hz()
                .map_or_else(|| "-".to_string(), |r| format!("{r:.1} Hz"));
            writeln!(
                f,
                "  {topic:<14} {:>10} msgs  {rate:>12}  gaps {}",
                t.messages, t.gaps
            )?;
        }
        writeln!(f, "gaps:      {} total", self.total_gaps())?;
        if let Some(z) = self
            .topics
            .get(super::CH_ZETA)
            .filter(|z| z.time_restarts > 0)
        {
            writeln!(
                f,
                "runs:      {} (time goes backwards {} times on /zeta: a plant restarted; levsim-replay replays them one after another)",
                z.time_restarts + 1,
                z.time_restarts
            )?;
        }
        let plant = self.metadata.get(META_PLANT);
        if let Some(m) = self.metadata.get(META_START) {
            let get = |k: &str| {
                plant
                    .and_then(|p| p.get(k))
                    .or_else(|| m.get(k))
                    .map_or("?", String::as_str)
            };
            writeln!(
                f,
                "run:       levsim {}, instance {}, engine {}, started {}",
                get("levsim_version"),
                get("instance"),
                get("engine"),
                get("start_time")
            )?;
            for (k, v) in m {
                if !matches!(
                    k.as_str(),
                    "levsim_version" | "instance" | "engine" | "start_time"
                ) {
                    writeln!(f, "  {k} = {v}")?;
                }
            }
        }
        if let Some(p) = plant {
            let shown: Vec<String> = p.iter().map(|(k, v)| format!("{k}={v}")).collect();
            writeln!(f, "plant:     {}", shown.join(" "))?;
        }
        match self.metadata.get(META_END) {
            Some(m) => {
                let keys = [
                    "stop_reason",
                    "status.answered_commands",
                    "status.missed_commands",
                    "status.late_commands",
                    "status.rejected_commands",
                    "status.clamped_commands",
                    "status.overruns",
                    "status.skipped_ticks",
                    "gaps_total",
                ];
                let shown: Vec<String> = keys
                    .iter()
                    .filter_map(|k| m.get(*k).map(|v| format!("{k}={v}")))
                    .collect();
                writeln!(f, "end:       {}", shown.join(" "))?;
                if let Some(v) = m.get("verdict") {
                    writeln!(f, "{v}")?;
                }
            }
            None => writeln!(f, "end:       no end record (recorder did not finish)")?,
        }
        if self.attachments.is_empty() {
            writeln!(f, "config:    no configuration attached")?;
        }
        for a in &self.attachments {
            writeln!(
                f,
                "config:    {} ({}, {} bytes, {} entries)",
                a.name, a.media_type, a.bytes, a.entries
            )?;
        }
        Ok(())
    }
}
