//! The scan's handling of each record ([`Scanner`]): a chunk checked (its place against the
//! chunk index, its size, CRC and records, its order) before any message is delivered, a
//! damaged one counted with the messages its message indexes list, and the messages
//! delivered under their channel's topic.
use std::collections::HashMap;

use mcap::records::Record;

use super::chunk;
use super::chunk_index::ChunkIndex;
use super::scan::{Damage, Item, ScanEnd, RECORD_PREFIX};
use super::topics::Topics;
use super::{RecordError, CH_ZETA};

/// Whether the scan can go on with the next record.
pub(crate) enum Frame {
    Sound,
    /// Go on, but this record may have been misframed (a chunk not where the index puts it):
    /// if the next record is not sound, the scan resumes from this one.
    Suspect,
    /// The record boundaries are lost (why): the scan must resume elsewhere.
    Broken(String),
}

/// The scan's state between records.
pub(crate) struct Scanner<F> {
    pub topics: Topics,
    pub index: ChunkIndex,
    pub f: F,
    pub records: u64,
    pub saw_data_end: bool,
    pub end: ScanEnd,
    /// The damaged chunk whose message index records may follow.
    pub lost_to: Option<usize>,
    /// Offset of the next record (bytes).
    pub at: u64,
    /// Offset of the last record that did not parse, while no sound one followed: where
    /// the framing may have been lost.
    pub suspect_from: Option<u64>,
    /// Messages delivered per channel id.
    pub delivered: HashMap<u16, u64>,
    /// The MCAP sequence of the last /zeta message delivered.
    pub last_zeta: Option<u32>,
    /// The damage entries of bytes skipped to resume (their losses come from the statistics).
    pub skipped: Vec<usize>,
}

impl<F: FnMut(Item<'_>) -> Result<(), RecordError>> Scanner<F> {
    /// One framed record at `offset`: parsed and delivered, or counted as damaged.
    pub fn record(&mut self, offset: u64, opcode: u8, data: &[u8]) -> Result<Frame, RecordError> {
        self.records += 1;
        let record = match mcap::parse_record(opcode, data) {
            Ok(r) => r,
            Err(e) => {
                // The record is framed (its length was read), so the scan can go on after
                // it; an attachment whose CRC fails lands here. If its length was what broke,
                // the next record tells.
                self.unparsable(opcode, e.to_string());
                self.suspect_from.get_or_insert(offset);
                return Ok(Frame::Sound);
            }
        };
        if !matches!(record, Record::MessageIndex(_)) {
            self.lost_to = None;
        }
        let mut to = Deliver {
            topics: &mut self.topics,
            f: &mut self.f,
            delivered: &mut self.delivered,
        };
        let Some(record) = to.channel_or_message(record)? else {
            self.suspect_from = None;
            return Ok(Frame::Sound);
        };
        let frame = match record {
            Record::Chunk { header, data } => {
                let len = RECORD_PREFIX + data_len(&header, &data);
                self.chunk(offset, len, &header, &data)?
            }
            Record::MessageIndex(ix) => {
                self.index_of_lost(&ix);
                Frame::Sound
            }
            Record::Metadata(m) => {
                (self.f)(Item::Metadata {
                    name: m.name,
                    map: m.metadata,
                })?;
                Frame::Sound
            }
            Record::Attachment { header, data, .. } => {
                (self.f)(Item::Attachment {
                    name: header.name,
                    media_type: header.media_type,
                    data: &data,
                })?;
                Frame::Sound
            }
            Record::DataEnd(_) => {
                self.saw_data_end = true;
                Frame::Sound
            }
            // levsim writes none: a damaged opcode (a chunk whose opcode byte flipped would
            // otherwise vanish without a word), or bytes that are not a record at all
            Record::Unknown { opcode, .. } => {
                self.end.damaged.push(Damage {
                    what: format!("a record with the unknown opcode {opcode:#04x}"),
                    reason: "skipped".into(),
                    lost: Default::default(),
                });
                self.suspect_from.get_or_insert(offset);
                if self.index.is_empty() {
                    Frame::Sound
                } else {
                    Frame::Broken(format!("a record with the unknown opcode {opcode:#04x}"))
                }
            }
            _ => Frame::Sound,
        };
        if matches!(frame, Frame::Sound) {
            self.suspect_from = None;
        }
        Ok(frame)
    }

    /// Where to resume after the framing broke (`cause`), from the chunk index: the first
    /// indexed chunk after the last record that may have been misframed; the bytes skipped
    /// are counted as damaged. `None` without an index (or past its last chunk).
    pub fn resume_point(&mut self, cause: &str) -> Option<u64> {
        let from = self.suspect_from.take().unwrap_or(self.at).min(self.at);
        let next = self.index.next_after(from)?;
        self.skipped.push(self.end.damaged.len());
        self.end.damaged.push(Damage {
            what: format!("bytes {from}-{next}"),
            reason: format!("{cause}; resumed at the next chunk the chunk index lists"),
            lost: Default::default(),
        });
        self.lost_to = None;
        self.at = next;
        Some(next)
    }

    /// After the scan: messages the statistics count that no damage accounts for are put on
    /// the first stretch of skipped bytes, and more messages than counted is damage (a copy).
    pub fn account_with_statistics(&mut self) {
        let Some(counts) = self.index.counts.clone() else {
            return;
        };
        for (id, expected) in counts {
            let topic = self
                .topics
                .get(id)
                .map_or_else(|| format!("channel {id}"), |(t, _)| t.to_string());
            let got = self.delivered.get(&id).copied().unwrap_or(0);
            let lost: u64 = self
                .end
                .damaged
                .iter()
                .filter_map(|d| d.lost.get(&topic))
                .sum();
            if got > expected {
                self.end.damaged.push(Damage {
                    what: topic,
                    reason: format!(
                        "{got} messages read, the file's statistics count {expected}: messages duplicated"
                    ),
                    lost: Default::default(),
                });
            } else if got + lost < expected {
                if let Some(d) = self
                    .skipped
                    .first()
                    .and_then(|&i| self.end.damaged.get_mut(i))
                {
                    *d.lost.entry(topic).or_insert(0) += expected - got - lost;
                }
            }
        }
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

    /// A chunk of `record_len` bytes at `offset`: its messages delivered if it is sound and
    /// in its place, else counted as damaged.
    fn chunk(
        &mut self,
        offset: u64,
        record_len: u64,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
    ) -> Result<Frame, RecordError> {
        self.end.chunks += 1;
        let what = format!(
            "chunk {} (t {:.3}-{:.3} s)",
            self.end.chunks,
            header.message_start_time as f64 * 1e-9,
            header.message_end_time as f64 * 1e-9
        );
        let mut frame = Frame::Sound;
        let result = match self.index.check(offset, record_len, header) {
            Err(reason) => {
                self.suspect_from = Some(offset);
                frame = Frame::Suspect;
                Err(reason)
            }
            Ok(()) => {
                let order = self.index.is_empty().then_some(&mut self.last_zeta);
                let mut to = Deliver {
                    topics: &mut self.topics,
                    f: &mut self.f,
                    delivered: &mut self.delivered,
                };
                to.chunk(header, data, order)?.map_err(|e| e.to_string())
            }
        };
        if let Err(reason) = result {
            self.lost_to = Some(self.end.damaged.len());
            self.end.damaged.push(Damage {
                what,
                reason,
                lost: Default::default(),
            });
        }
        Ok(frame)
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

/// The chunk record's body length: its header's fields and its records (bytes).
fn data_len(header: &mcap::records::ChunkHeader, data: &[u8]) -> u64 {
    // start, end, uncompressed size (u64 each), CRC (u32), compression string (u32 + bytes),
    // records length (u64), records
    8 * 3 + 4 + 4 + header.compression.len() as u64 + 8 + data.len() as u64
}

/// Where messages go: their topic known, `f` called, the count per channel kept.
struct Deliver<'a, F> {
    topics: &'a mut Topics,
    f: &'a mut F,
    delivered: &'a mut HashMap<u16, u64>,
}

impl<F: FnMut(Item<'_>) -> Result<(), RecordError>> Deliver<'_, F> {
    /// Checks one chunk and, if it is sound, delivers its messages. `Ok(Err(reason))`: the
    /// chunk is damaged and nothing of it was delivered; `Err`: `f` failed. With `order` (a
    /// file without a chunk index), a chunk whose first /zeta message goes back to a
    /// sequence other than 0 (a new run) is out of order: moved or copied.
    fn chunk(
        &mut self,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
        order: Option<&mut Option<u32>>,
    ) -> Result<Result<(), chunk::ChunkError>, RecordError> {
        let bytes = match chunk::decompress(header, data, chunk::MAX_CHUNK_BYTES) {
            Ok(b) => b,
            Err(reason) => return Ok(Err(reason)),
        };
        let open = match chunk::parse(&bytes) {
            Ok(c) => c,
            Err(reason) => return Ok(Err(reason)),
        };
        if let Some(last) = order {
            let (first, final_seq) = self.zeta_span(&open);
            if let (Some(first), Some(prev)) = (first, *last) {
                if first != 0 && first <= prev {
                    return Ok(Err(chunk::ChunkError::OutOfOrder { first, prev }));
                }
            }
            if final_seq.is_some() {
                *last = final_seq;
            }
        }
        for record in open.records() {
            // nothing else is delivered from inside a chunk
            let _ = self.channel_or_message(record)?;
        }
        Ok(Ok(()))
    }

    /// The first and last MCAP sequence of the chunk's /zeta messages.
    fn zeta_span(&self, open: &chunk::OpenChunk<'_>) -> (Option<u32>, Option<u32>) {
        let mut zeta_ids: Vec<u16> = Vec::new();
        let (mut first, mut last) = (None, None);
        for r in open.records() {
            match r {
                Record::Channel(ch) if ch.topic == CH_ZETA => zeta_ids.push(ch.id),
                Record::Message { header, .. }
                    if zeta_ids.contains(&header.channel_id)
                        || self
                            .topics
                            .get(header.channel_id)
                            .is_some_and(|(t, _)| t == CH_ZETA) =>
                {
                    first.get_or_insert(header.sequence);
                    last = Some(header.sequence);
                }
                _ => {}
            }
        }
        (first, last)
    }

    /// A channel or a message, in a chunk or not: learns the channel's topic, or delivers
    /// the message under its topic. Any other record is handed back.
    fn channel_or_message<'r>(
        &mut self,
        record: Record<'r>,
    ) -> Result<Option<Record<'r>>, RecordError> {
        match record {
            Record::Channel(ch) => self.topics.insert(ch.id, ch.topic, ch.message_encoding),
            Record::Message { header, data } => {
                *self.delivered.entry(header.channel_id).or_insert(0) += 1;
                let (topic, encoding) = self.topics.get(header.channel_id).unwrap_or(("?", ""));
                (self.f)(Item::Message {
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
}
