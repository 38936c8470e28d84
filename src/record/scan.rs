//! Streams the records of an MCAP file in file order, tolerating truncation.
//!
//! Uses mcap's sans-io `LinearReader` with `skip_end_magic`, so a file whose writer was killed
//! yields every record up to the last complete chunk; the end (`UnexpectedEoc`/`UnexpectedEof`
//! or an unparseable trailing record) is reported as truncation, not as an error.
use std::collections::HashMap;
use std::fs::File;
use std::io::{ErrorKind, Read};
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::RecordError;

/// Largest single read from the file (bytes).
const MAX_READ: usize = 1 << 20;

/// One item of interest in the file.
pub(crate) enum Item<'a> {
    /// A message on `topic`.
    Message {
        topic: &'a str,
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

/// How the scan ended.
#[derive(Debug, Clone, Default)]
pub(crate) struct ScanEnd {
    /// The data section did not end properly (no DataEnd record).
    pub truncated: bool,
    /// Why reading stopped early, if it did.
    pub cause: Option<String>,
}

/// Calls `f` on every message, metadata and attachment of `path`, in file order.
pub(crate) fn scan(
    path: &Path,
    mut f: impl FnMut(Item<'_>) -> Result<(), RecordError>,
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
            .with_record_length_limit(limit),
    );
    let mut topics: HashMap<u16, String> = HashMap::new();
    let mut records = 0u64;
    let mut saw_data_end = false;
    let mut end = ScanEnd::default();
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(ev) => ev,
            Err(e) => {
                if records == 0 {
                    return Err(RecordError::NotMcap {
                        path: shown,
                        cause: e.to_string(),
                    });
                }
                end.cause = Some(e.to_string());
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n.min(MAX_READ));
                let read = loop {
                    match file.read(buf) {
                        Ok(k) => break k,
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        Err(e) => {
                            return Err(RecordError::Io {
                                path: shown,
                                cause: e.to_string(),
                            })
                        }
                    }
                };
                reader.notify_read(read);
            }
            LinearReadEvent::Record { data, opcode } => {
                records += 1;
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => {
                        end.cause = Some(format!("bad record (opcode {opcode:#x}): {e}"));
                        break;
                    }
                };
                match record {
                    Record::Channel(ch) => {
                        topics.insert(ch.id, ch.topic);
                    }
                    Record::Message { header, data } => {
                        let topic = topics.get(&header.channel_id).map_or("?", String::as_str);
                        f(Item::Message {
                            topic,
                            sequence: header.sequence,
                            log_time: header.log_time,
                            data: &data,
                        })?;
                    }
                    Record::Metadata(m) => f(Item::Metadata {
                        name: m.name,
                        map: m.metadata,
                    })?,
                    Record::Attachment { header, data, .. } => f(Item::Attachment {
                        name: header.name,
                        media_type: header.media_type,
                        data: &data,
                    })?,
                    Record::DataEnd(_) => saw_data_end = true,
                    _ => {}
                }
            }
        }
    }
    if records == 0 {
        return Err(RecordError::NotMcap {
            path: shown,
            cause: "empty, no MCAP header".into(),
        });
    }
    end.truncated = !saw_data_end;
    if end.truncated && end.cause.is_none() {
        end.cause = Some("file ends before the data-end record".into());
    }
    Ok(end)
}
