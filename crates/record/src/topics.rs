//! Channel id → topic and message encoding while scanning. The channel records come inside the chunks (the first
//! chunk that uses a channel defines it), so a damaged early chunk would leave every later
//! message without a topic; the file's summary section lists all channels again and is read,
//! once, for an id the scan has not seen (README, "Reliability").
use std::collections::HashMap;
use std::fs::File;
use std::io::{ErrorKind, Read, Seek};
use std::path::Path;

use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};

use super::scan::MAX_READ;

/// The topics of a file's channels.
pub(crate) struct Topics<'p> {
    path: &'p Path,
    limit: usize,
    seen: HashMap<u16, (String, String)>,
    /// From the summary section, read on the first unknown id (empty if the file has none).
    summary: Option<HashMap<u16, (String, String)>>,
}

impl<'p> Topics<'p> {
    /// `limit`: the largest record the summary reader may load.
    pub(crate) fn new(path: &'p Path, limit: usize) -> Self {
        Self {
            path,
            limit,
            seen: HashMap::new(),
            summary: None,
        }
    }

    /// A channel record read by the scan: its topic and message encoding.
    pub(crate) fn insert(&mut self, id: u16, topic: String, encoding: String) {
        self.seen.insert(id, (topic, encoding));
    }

    /// The topic and message encoding of channel `id`, `None` if neither the scan nor the
    /// summary knows it.
    pub(crate) fn get(&mut self, id: u16) -> Option<(&str, &str)> {
        if self.seen.contains_key(&id) {
            return self.seen.get(&id).map(|(t, e)| (t.as_str(), e.as_str()));
        }
        let (path, limit) = (self.path, self.limit);
        self.summary
            .get_or_insert_with(|| summary_topics(path, limit).unwrap_or_default())
            .get(&id)
            .map(|(t, e)| (t.as_str(), e.as_str()))
    }
}

/// The channels of the summary section of `path`; `None` if it has none or it is unreadable.
fn summary_topics(path: &Path, limit: usize) -> Option<HashMap<u16, (String, String)>> {
    let mut file = File::open(path).ok()?;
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
    let summary = reader.finish()?;
    Some(
        summary
            .channels
            .iter()
            .map(|(id, ch)| (*id, (ch.topic.clone(), ch.message_encoding.clone())))
            .collect(),
    )
}
