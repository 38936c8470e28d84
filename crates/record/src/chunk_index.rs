//! The summary section as a check on the data section. A file that was finished has a
//! chunk index (where every chunk starts, how long it is, which times it holds) and
//! statistics (messages per channel). The scan checks every chunk it meets against the index,
//! so a chunk that moved, was duplicated or was swapped with another is damaged, not read as
//! a plant restart; after a record whose framing is broken (a corrupted length field) it
//! resumes at the next chunk the index lists, so one bad byte does not hide the rest of the
//! file; and the statistics count what the damage lost (docs/recording.md, "Integrity").
use std::collections::{BTreeMap, HashMap};
use std::io::{ErrorKind, Read, Seek};
use std::path::Path;

use mcap::records::ChunkHeader;
use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};

use super::scan::MAX_READ;

/// One chunk as the index lists it.
#[derive(Debug, Clone, Copy)]
struct Entry {
    offset: u64,
    /// The chunk record's length, opcode and length prefix included (bytes).
    length: u64,
    start_ns: u64,
    end_ns: u64,
    seen: bool,
}

/// What the summary section says about the data section (empty for a file without one).
#[derive(Debug, Default)]
pub(crate) struct ChunkIndex {
    /// In file order.
    entries: Vec<Entry>,
    /// The position in `entries` of the last chunk accepted.
    last: Option<usize>,
    /// Messages per channel id, from the statistics record.
    pub counts: Option<BTreeMap<u16, u64>>,
    /// Channel id → (topic, message encoding).
    pub channels: HashMap<u16, (String, String)>,
}

impl ChunkIndex {
    /// The summary of `path`; empty if it has none (a truncated file) or it is unreadable.
    pub fn read(path: &Path, limit: usize) -> Self {
        let Some(summary) = read_summary(path, limit) else {
            return Self::default();
        };
        let mut entries: Vec<Entry> = summary
            .chunk_indexes
            .iter()
            .map(|c| Entry {
                offset: c.chunk_start_offset,
                length: c.chunk_length,
                start_ns: c.message_start_time,
                end_ns: c.message_end_time,
                seen: false,
            })
            .collect();
        entries.sort_by_key(|e| e.offset);
        Self {
            entries,
            last: None,
            counts: summary.stats.map(|s| s.channel_message_counts),
            channels: summary
                .channels
                .iter()
                .map(|(id, ch)| (*id, (ch.topic.clone(), ch.message_encoding.clone())))
                .collect(),
        }
    }

    /// Whether the file has a chunk index to check against.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Checks the chunk record of `record_len` bytes (prefix included) at `offset` against
    /// the index: it must be a chunk the index lists (by its times and length; at its offset,
    /// or shifted by bytes inserted before it), read once, and after the chunks read before
    /// it. `Err(reason)`: a copy, a chunk moved out of order, or one the index does not know.
    pub fn check(&mut self, offset: u64, record_len: u64, h: &ChunkHeader) -> Result<(), String> {
        if self.is_empty() {
            return Ok(());
        }
        let same = |e: &Entry| {
            e.length == record_len
                && e.start_ns == h.message_start_time
                && e.end_ns == h.message_end_time
        };
        let at = self
            .entries
            .binary_search_by_key(&offset, |e| e.offset)
            .ok();
        let Some(i) = at
            .filter(|&i| same(&self.entries[i]))
            .or_else(|| self.entries.iter().position(same))
        else {
            return Err(format!(
                "the chunk index lists no such chunk (at byte {offset}: a chunk damaged, or not of this file)"
            ));
        };
        if self.entries[i].seen {
            return Err(format!(
                "a second copy of the chunk the index lists at byte {}",
                self.entries[i].offset
            ));
        }
        self.entries[i].seen = true;
        if self.last.is_some_and(|l| i < l) {
            return Err(format!(
                "out of order: the index lists it at byte {}, before the chunk read last (chunks moved or swapped)",
                self.entries[i].offset
            ));
        }
        self.last = Some(i);
        Ok(())
    }

    /// The offset of the first indexed chunk after `offset` not read yet, to resume at.
    pub fn next_after(&self, offset: u64) -> Option<u64> {
        self.entries
            .iter()
            .find(|e| e.offset > offset && !e.seen)
            .map(|e| e.offset)
    }
}

/// The summary section of `path`, if it has one that reads.
fn read_summary(path: &Path, limit: usize) -> Option<mcap::Summary> {
    let mut file = levsim_base::files::open_regular(path).ok()?;
    let len = file.metadata().ok()?.len();
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(limit),
    );
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n.min(MAX_READ));
                let read = loop {
                    match file.read(buf) {
                        Ok(k) => break k,
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        Err(_) => return None,
                    }
                };
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let at = file.seek(to).ok()?;
                reader.notify_seeked(at);
            }
        }
    }
    reader.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_recording_has_its_index_read() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../recordings/example-pulse.mcap");
        let ix = ChunkIndex::read(&p, 1 << 24);
        assert_eq!(ix.entries.len(), 16);
        assert!(ix.counts.is_some());
        assert!(!ix.channels.is_empty());
    }
}
