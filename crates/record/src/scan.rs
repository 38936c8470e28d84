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
//! skipped and reported the same way. A finished file's summary is read first: its chunk
//! index checks every chunk's place and lets the scan resume after a record whose framing
//! broke ([`super::chunk_index`]; README, "Reliability").
use std::collections::HashMap;
use std::fs::File;
use std::io::{ErrorKind, Read, Seek, SeekFrom};
use std::path::Path;

use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::chunk_index::ChunkIndex;
use super::scanner::{Frame, Scanner};
use super::topics::Topics;
use super::RecordError;

/// Bytes of the magic that starts an MCAP file.
const MAGIC_LEN: u64 = 8;
/// Bytes of a record's opcode (u8) and length (u64).
pub(crate) const RECORD_PREFIX: u64 = 9;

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
    let mut file = levsim_base::files::open_regular(path).map_err(|e| RecordError::Io {
        path: shown.clone(),
        cause: format!("cannot open: {e}"),
    })?;
    // A corrupt length field must not make the reader allocate more than the file could
    // hold: records are limited to the file size and each read to 1 MiB (the read size is
    // only a hint); a chunk's decompressed size to [`chunk::MAX_CHUNK_BYTES`], checked before
    // anything is allocated (docs/recording.md, "Limits").
    let file_len = file.metadata().map(|m| m.len()).unwrap_or(0);
    let limit = usize::try_from(file_len)
        .unwrap_or(usize::MAX)
        .max(MAX_READ);
    let mut index = ChunkIndex::read(path, limit);
    let mut s = Scanner {
        topics: Topics::new(std::mem::take(&mut index.channels)),
        index,
        f,
        records: 0,
        saw_data_end: false,
        end: ScanEnd::default(),
        lost_to: None,
        at: MAGIC_LEN,
        suspect_from: None,
        delivered: HashMap::new(),
        last_zeta: None,
        skipped: Vec::new(),
    };
    let mut reader = linear_reader(limit, false);
    while let Some(event) = reader.next_event() {
        let cause = match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let read = read_some(&mut file, reader.insert(n.min(MAX_READ)), &shown)?;
                reader.notify_read(read);
                continue;
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                let start = s.at;
                s.at += RECORD_PREFIX + data.len() as u64;
                match s.record(start, opcode, data)? {
                    Frame::Sound | Frame::Suspect => continue,
                    Frame::Broken(cause) => cause,
                }
            }
            Err(e) if s.records == 0 => {
                return Err(RecordError::NotMcap {
                    path: shown,
                    cause: e.to_string(),
                })
            }
            Err(e) => e.to_string(),
        };
        // the framing is lost: resume at the next chunk the index lists, if there is one
        let Some(next) = s.resume_point(&cause) else {
            s.end.cause = Some(cause);
            break;
        };
        file.seek(SeekFrom::Start(next))
            .map_err(|e| RecordError::Io {
                path: shown.clone(),
                cause: e.to_string(),
            })?;
        reader = linear_reader(limit, true);
    }
    if s.records == 0 {
        return Err(RecordError::NotMcap {
            path: shown,
            cause: "empty, no MCAP header".into(),
        });
    }
    s.account_with_statistics();
    let mut end = s.end;
    end.truncated = !s.saw_data_end;
    if end.truncated && end.cause.is_none() {
        end.cause = Some("file ends before the data-end record".into());
    }
    Ok(end)
}

/// The reader: truncation tolerated, whole chunks handed over, records bounded by `limit`;
/// `resumed`: it starts at a record, not at the file's magic.
fn linear_reader(limit: usize, resumed: bool) -> LinearReader {
    LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(resumed)
            .with_skip_end_magic(true)
            .with_emit_chunks(true)
            .with_record_length_limit(limit),
    )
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
