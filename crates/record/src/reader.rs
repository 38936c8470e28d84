//! [`read_recording`]: an MCAP recording back into typed payloads, also from a truncated file.
use std::collections::BTreeMap;
use std::path::Path;

use serde::de::DeserializeOwned;

use super::proto::ProtoPayload;

use super::scan::{scan, Item};
use super::writer::AttachmentData;
use super::{
    RecordError, CH_CONTROLLER, CH_EVENTS, CH_STATUS, CH_TRUTH, CH_U, CH_VIZ_CONTROLLER,
    CH_VIZ_TRUTH, CH_ZETA,
};
use crate::messages::{
    ActuatorCommand, ControllerTelemetry, EventRecord, PlantStatus, SensorSample, TruthSample,
};

/// A recording read into memory. Viz channels are counted but not decoded.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// `/zeta`, in file order.
    pub zeta: Vec<SensorSample>,
    /// `/u`, in file order.
    pub u: Vec<ActuatorCommand>,
    /// `/truth`, in file order.
    pub truth: Vec<TruthSample>,
    /// `/controller`, in file order.
    pub controller: Vec<ControllerTelemetry>,
    /// `/status`, in file order.
    pub status: Vec<PlantStatus>,
    /// `/events`, in file order.
    pub events: Vec<EventRecord>,
    /// `/viz/truth` and `/viz/controller` (decimated), in file order.
    pub viz_truth: Vec<TruthSample>,
    pub viz_controller: Vec<ControllerTelemetry>,
    /// Messages per channel topic, all channels included.
    pub message_counts: BTreeMap<String, u64>,
    /// Metadata records by name (`levsim`, `levsim.end`, …).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments (plant and controller configuration, …).
    pub attachments: Vec<AttachmentData>,
    /// The file was cut short (recorder killed); everything up to the last complete chunk is
    /// here.
    pub truncated: bool,
    /// Why reading stopped early, if it did.
    pub truncation_cause: Option<String>,
    /// Chunks and attachments that failed their size or CRC check and were skipped.
    pub damaged: Vec<super::Damage>,
}

impl Recording {
    /// The attachment called `name`.
    pub fn attachment(&self, name: &str) -> Option<&AttachmentData> {
        self.attachments.iter().find(|a| a.name == name)
    }

    /// The attachment called `name` as UTF-8 text.
    pub fn attachment_text(&self, name: &str) -> Option<&str> {
        self.attachment(name)
            .and_then(|a| std::str::from_utf8(&a.data).ok())
    }

    /// Total messages in the file.
    pub fn total_messages(&self) -> u64 {
        self.message_counts.values().sum()
    }

    /// Messages lost in damaged chunks (as far as the file's message indexes tell).
    pub fn messages_lost(&self) -> u64 {
        self.damaged.iter().map(super::Damage::messages_lost).sum()
    }

    /// One line for a file with damaged chunks, e.g. `skipped 1 damaged chunk (974 messages
    /// lost): chunk 3 (t 0.400-0.600 s): CRC mismatch (…)`, else `None`.
    pub fn damage_notice(&self) -> Option<String> {
        damage_notice(&self.damaged)
    }

    /// A damaged recording is refused (the one-line cause names the damage and the flag
    /// that accepts it) unless `allow_damaged`; then the notice says what is used, e.g.
    /// `using the intact 29515 of 31000 /zeta messages (skipped 1 damaged chunk …)`.
    /// `Ok(None)` for an undamaged recording.
    pub fn check_intact(&self, allow_damaged: bool) -> Result<Option<String>, String> {
        let Some(notice) = self.damage_notice() else {
            return Ok(None);
        };
        if !allow_damaged {
            return Err(format!(
                "damaged: {notice}; pass --allow-damaged to use what is intact"
            ));
        }
        let lost: u64 = self
            .damaged
            .iter()
            .filter_map(|d| d.lost.get(super::CH_ZETA))
            .sum();
        let got = self.zeta.len() as u64;
        Ok(Some(format!(
            "using the intact {got} of {} /zeta messages ({notice})",
            got + lost
        )))
    }

    /// `"truncated: recovered N messages"` for a truncated file, else `None`.
    pub fn truncation_notice(&self) -> Option<String> {
        self.truncated
            .then(|| format!("truncated: recovered {} messages", self.total_messages()))
    }
}

/// Where a message is: the file, its topic and encoding, its index on the topic.
struct At<'a> {
    path: &'a Path,
    topic: &'a str,
    encoding: &'a str,
    index: u64,
}

fn decode<T: DeserializeOwned + ProtoPayload>(
    at: &At<'_>,
    data: &[u8],
    out: &mut Vec<T>,
) -> Result<(), RecordError> {
    let path = || at.path.display().to_string();
    let encoding = super::Encoding::from_message_encoding(at.encoding).ok_or_else(|| {
        RecordError::UnknownEncoding {
            path: path(),
            topic: at.topic.into(),
            index: at.index,
            encoding: at.encoding.into(),
        }
    })?;
    let payload = encoding
        .decode(data)
        .map_err(|source| RecordError::Decode {
            path: path(),
            topic: at.topic.into(),
            index: at.index,
            source,
        })?;
    out.push(payload);
    Ok(())
}

/// Reads a recording made by `levsim-recorder`. A truncated file is not an error: the result
/// has `truncated = true` and every message of the complete chunks. A file that is not MCAP,
/// or a message that does not decode as its payload, is an error.
pub fn read_recording(path: &Path) -> Result<Recording, RecordError> {
    let mut rec = Recording::default();
    let end = scan(path, |item| {
        match item {
            Item::Message {
                topic,
                encoding,
                data,
                ..
            } => {
                let count = rec.message_counts.entry(topic.to_string()).or_insert(0);
                let at = At {
                    path,
                    topic,
                    encoding,
                    index: *count,
                };
                *count += 1;
                match topic {
                    CH_ZETA => decode(&at, data, &mut rec.zeta)?,
                    CH_U => decode(&at, data, &mut rec.u)?,
                    CH_TRUTH => decode(&at, data, &mut rec.truth)?,
                    CH_CONTROLLER => decode(&at, data, &mut rec.controller)?,
                    CH_STATUS => decode(&at, data, &mut rec.status)?,
                    CH_EVENTS => decode(&at, data, &mut rec.events)?,
                    CH_VIZ_TRUTH => decode(&at, data, &mut rec.viz_truth)?,
                    CH_VIZ_CONTROLLER => decode(&at, data, &mut rec.viz_controller)?,
                    _ => {}
                }
            }
            Item::Metadata { name, map } => {
                rec.metadata.insert(name, map);
            }
            Item::Attachment {
                name,
                media_type,
                data,
            } => rec.attachments.push(AttachmentData {
                name,
                media_type,
                data: data.to_vec(),
            }),
        }
        Ok(())
    })?;
    rec.truncated = end.truncated;
    rec.truncation_cause = end.cause;
    rec.damaged = end.damaged;
    Ok(rec)
}

/// The one-line notice for `damaged` (see [`Recording::damage_notice`]), `None` if empty.
pub fn damage_notice(damaged: &[super::Damage]) -> Option<String> {
    let first = damaged.first()?;
    let lost: u64 = damaged.iter().map(super::Damage::messages_lost).sum();
    let n = damaged.len();
    Some(format!(
        "skipped {n} damaged chunk{} ({lost} messages lost); first: {}: {}",
        if n == 1 { "" } else { "s" },
        first.what,
        first.reason
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{FieldProblem, ProtoError};
    use crate::CodecError;

    #[test]
    fn a_bad_message_is_an_error_naming_file_topic_index_and_field() {
        let path = std::env::temp_dir().join(format!("levsim-bad-msg-{}.mcap", std::process::id()));
        let mut good = Vec::new();
        ActuatorCommand {
            seq: 1,
            u: [1.0; 4],
        }
        .encode_proto(&mut good);
        let cut = good[..good.len() - 3].to_vec();
        {
            let file = std::io::BufWriter::new(std::fs::File::create(&path).expect("create"));
            let mut w = mcap::Writer::new(file).expect("writer");
            let ch = w
                .add_channel(0, CH_U, "protobuf", &BTreeMap::new())
                .expect("channel");
            for (seq, data) in [(0, &good), (1, &cut)] {
                let header = mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: seq,
                    log_time: 0,
                    publish_time: 0,
                };
                w.write_to_known_channel(&header, data).expect("message");
            }
            w.finish().expect("finish");
        }
        let e = read_recording(&path).expect_err("a bad message");
        let _ = std::fs::remove_file(&path);
        let shown = path.display().to_string();
        assert!(
            matches!(
                &e,
                RecordError::Decode {
                    path,
                    topic,
                    index: 1,
                    source: CodecError::Proto(ProtoError::Field {
                        field: "u",
                        problem: FieldProblem::PackedLength { .. }
                    }),
                } if *path == shown && topic == CH_U
            ),
            "{e:?}"
        );
        assert_eq!(
            e.to_string(),
            format!("{shown}: bad message on /u (message 1): field u: packed doubles of 32 bytes")
        );
        assert!(std::error::Error::source(&e).is_some());
    }
}
