//! Streams the records of an MCAP file in file order, tolerating truncation and detecting
//! damage.
//!
//! Uses mcap's sans-io `LinearReader` with `skip_end_magic`, so a file whose writer was killed
//! yields every record up to the last complete chunk; the end (`UnexpectedEoc`/`UnexpectedEof`
//! or an unparseable trailing record) is reported as truncation, not as an error. The reader
//! hands over whole chunks (`emit_chunks`), and [`super::chunk`] checks each one (size, CRC,
//! records) before any of its messages is used: a damaged chunk is skipped and reported in
//! [`ScanEnd::damaged`] with the messages it held (counted from the message index records the
//! writer puts after each chunk), and the scan goes on with the next chunk. A record outside
//! the chunks that does not parse (e.g. an attachment whose CRC fails; mcap checks it) is
//! skipped and reported the same way (README, "Reliability").
use std::fs::File;
use std::io::{ErrorKind, Read};
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::chunk;
use super::topics::Topics;
use super::RecordError;

/// Largest single read from the file (bytes).
pub(crate) const MAX_READ: usize = 1 << 20;

/// One item of interest in the file.
pub(crate) enum Item<'a> {
    /// A message on `topic`.
    Message {
        topic: &'a str,
        /// The channel's message encoding (`protobuf`, `json`, or `""` if unknown).
        encoding: &'a str,
        sequence: u32,
        log_time: u64,
        data: &'a [u8],
    },
    /// A metadata record.
    Metadata {
        name: String,
        map: std::collections::BTreeMap<String, String>,
    },
    /// An attachment.
    Attachment {
        name: String,
        media_type: String,
        data: &'a [u8],
    },
}

/// A chunk (or attachment) that failed its check and was skipped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// What was skipped, e.g. `chunk 3 (t 0.400-0.600 s)` or `attachment "plant-config.toml"`.
    pub what: String,
    /// Why, e.g. `CRC mismatch (saved …, calculated …)`.
    pub reason: String,
    /// Messages lost per topic, from the message index records after the chunk (empty when
    /// the file has none, or for an attachment).
    pub lost: std::collections::BTreeMap<String, u64>,
}

impl Damage {
    /// Messages lost in this chunk.
    pub fn messages_lost(&self) -> u64 {
        self.lost.values().sum()
    }
}

/// How the scan ended.
#[derive(Debug, Clone, Default)]
pub(crate) struct ScanEnd {
    /// The data section did not end properly (no DataEnd record).
    pub truncated: bool,
    /// Why reading stopped early, if it did.
    pub cause: Option<String>,
    /// Chunks read, damaged ones included.
    pub chunks: u64,
    /// The chunks and attachments that failed their checks, in file order.
    pub damaged: Vec<Damage>,
}

/// Calls `f` on every message, metadata and attachment of `path`, in file order.
pub(crate) fn scan(
    path: &Path,
    f: impl FnMut(Item<'_>) -> Result<(), RecordError>,
) -> Result<ScanEnd, RecordError> {
    let shown = path.display().to_string();
    let mut file = File::open(path).map_err(|e| RecordError::Io {
        path: shown.clone(),
        cause: format!("cannot open: {e}"),
    })?;
    // A corrupt length field must not make the reader allocate more than the file could
    // hold: records are limited to the file size (at least 256 MiB, for decompressed chunks)
    // and each read to 1 MiB (the read size is only a hint).
    let file_len = file.metadata().map(|m| m.len()).unwrap_or(0);
    let limit = usize::try_from(file_len)
        .unwrap_or(usize::MAX)
        .max(256 << 20);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_emit_chunks(true)
            .with_record_length_limit(limit),
    );
    let mut s = Scanner {
        topics: Topics::new(path, limit),
        limit,
        f,
        records: 0,
        saw_data_end: false,
        end: ScanEnd::default(),
        lost_to: None,
    };
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let read = read_some(&mut file, reader.insert(n.min(MAX_READ)), &shown)?;
                reader.notify_read(read);
            }
            Ok(LinearReadEvent::Record { data, opcode }) => s.record(opcode, data)?,
            Err(e) if s.records == 0 => {
                return Err(RecordError::NotMcap {
                    path: shown,
                    cause: e.to_string(),
                })
            }
            Err(e) => {
                s.end.cause = Some(e.to_string());
                break;
            }
        }
    }
    if s.records == 0 {
        return Err(RecordError::NotMcap {
            path: shown,
            cause: "empty, no MCAP header".into(),
        });
    }
    let mut end = s.end;
    end.truncated = !s.saw_data_end;
    if end.truncated && end.cause.is_none() {
        end.cause = Some("file ends before the data-end record".into());
    }
    Ok(end)
}

/// Reads what the reader asked for into `buf` (retrying an interrupted read).
fn read_some(file: &mut File, buf: &mut [u8], shown: &str) -> Result<usize, RecordError> {
    loop {
        match file.read(buf) {
            Ok(k) => return Ok(k),
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => {
                return Err(RecordError::Io {
                    path: shown.into(),
                    cause: e.to_string(),
                })
            }
        }
    }
}

/// The scan's state between records.
struct Scanner<'p, F> {
    topics: Topics<'p>,
    limit: usize,
    f: F,
    records: u64,
    saw_data_end: bool,
    end: ScanEnd,
    /// The damaged chunk whose message index records may follow.
    lost_to: Option<usize>,
}

impl<F: FnMut(Item<'_>) -> Result<(), RecordError>> Scanner<'_, F> {
    /// One framed record: parsed and delivered, or counted as damaged.
    fn record(&mut self, opcode: u8, data: &[u8]) -> Result<(), RecordError> {
        self.records += 1;
        let record = match mcap::parse_record(opcode, data) {
            Ok(r) => r,
            Err(e) => {
                // The record is framed (its length was read), so the scan can go on after
                // it; an attachment whose CRC fails lands here.
                self.unparsable(opcode, e.to_string());
                return Ok(());
            }
        };
        if !matches!(record, Record::MessageIndex(_)) {
            self.lost_to = None;
        }
        let Some(record) = channel_or_message(record, &mut self.topics, &mut self.f)? else {
            return Ok(());
        };
        match record {
            Record::Chunk { header, data } => self.chunk(&header, &data)?,
            Record::MessageIndex(ix) => self.index_of_lost(&ix),
            Record::Metadata(m) => (self.f)(Item::Metadata {
                name: m.name,
                map: m.metadata,
            })?,
            Record::Attachment { header, data, .. } => (self.f)(Item::Attachment {
                name: header.name,
                media_type: header.media_type,
                data: &data,
            })?,
            Record::DataEnd(_) => self.saw_data_end = true,
            // levsim writes none: a damaged opcode (a chunk whose opcode byte flipped would
            // otherwise vanish without a word)
            Record::Unknown { opcode, .. } => self.end.damaged.push(Damage {
                what: format!("a record with the unknown opcode {opcode:#04x}"),
                reason: "skipped".into(),
                lost: Default::default(),
            }),
            _ => {}
        }
        Ok(())
    }

    /// A record that does not parse: counted as damaged; a chunk's message indexes that
    /// follow count its lost messages.
    fn unparsable(&mut self, opcode: u8, reason: String) {
        self.lost_to = None;
        let what = if opcode == mcap::records::op::ATTACHMENT {
            "an attachment".to_string()
        } else if opcode == mcap::records::op::CHUNK {
            // its header does not parse: its message indexes still count
            self.end.chunks += 1;
            self.lost_to = Some(self.end.damaged.len());
            format!("chunk {}", self.end.chunks)
        } else {
            format!("a record (opcode {opcode:#04x})")
        };
        self.end.damaged.push(Damage {
            what,
            reason,
            lost: Default::default(),
        });
    }

    /// A chunk: its messages delivered if it is sound, else counted as damaged.
    fn chunk(
        &mut self,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
    ) -> Result<(), RecordError> {
        self.end.chunks += 1;
        let what = format!(
            "chunk {} (t {:.3}-{:.3} s)",
            self.end.chunks,
            header.message_start_time as f64 * 1e-9,
            header.message_end_time as f64 * 1e-9
        );
        if let Err(reason) = read_chunk(header, data, self.limit, &mut self.topics, &mut self.f)? {
            self.lost_to = Some(self.end.damaged.len());
            self.end.damaged.push(Damage {
                what,
                reason: reason.to_string(),
                lost: Default::default(),
            });
        }
        Ok(())
    }

    /// A message index after a damaged chunk: the messages it lists were lost.
    fn index_of_lost(&mut self, ix: &mcap::records::MessageIndex) {
        if let Some(d) = self.lost_to.and_then(|i| self.end.damaged.get_mut(i)) {
            let topic = self.topics.get(ix.channel_id).map_or_else(
                || format!("channel {}", ix.channel_id),
                |(t, _)| t.to_string(),
            );
            *d.lost.entry(topic).or_insert(0) += ix.records.len() as u64;
        }
    }
}

/// Checks one chunk and, if it is sound, delivers its messages. `Ok(Err(reason))`: the chunk
/// is damaged and nothing of it was delivered; `Err`: `f` failed.
fn read_chunk(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
    limit: usize,
    topics: &mut Topics<'_>,
    f: &mut impl FnMut(Item<'_>) -> Result<(), RecordError>,
) -> Result<Result<(), chunk::ChunkError>, RecordError> {
    let bytes = match chunk::decompress(header, data, limit) {
        Ok(b) => b,
        Err(reason) => return Ok(Err(reason)),
    };
    let open = match chunk::parse(&bytes) {
        Ok(c) => c,
        Err(reason) => return Ok(Err(reason)),
    };
    for record in open.records {
        // nothing else is delivered from inside a chunk
        let _ = channel_or_message(record, topics, f)?;
    }
    Ok(Ok(()))
}

/// A channel or a message, in a chunk or not: learns the channel's topic, or delivers the
/// message under its topic. Any other record is handed back.
fn channel_or_message<'r>(
    record: Record<'r>,
    topics: &mut Topics<'_>,
    f: &mut impl FnMut(Item<'_>) -> Result<(), RecordError>,
) -> Result<Option<Record<'r>>, RecordError> {
    match record {
        Record::Channel(ch) => topics.insert(ch.id, ch.topic, ch.message_encoding),
        Record::Message { header, data } => {
            let (topic, encoding) = topics.get(header.channel_id).unwrap_or(("?", ""));
            f(Item::Message {
                topic,
                encoding,
                sequence: header.sequence,
                log_time: header.log_time,
                data: &data,
            })?;
        }
        other => return Ok(Some(other)),
    }
    Ok(None)
}
