//! Channel id → topic and message encoding while scanning. The channel records come inside the chunks (the first
//! chunk that uses a channel defines it), so a damaged early chunk would leave every later
//! message without a topic; the file's summary section lists all channels again (the scan
//! reads it once) and answers for an id the scan has not seen (README, "Reliability").
use std::collections::HashMap;

/// The topics of a file's channels.
pub(crate) struct Topics {
    seen: HashMap<u16, (String, String)>,
    /// From the summary section (empty if the file has none).
    summary: HashMap<u16, (String, String)>,
}

impl Topics {
    /// `summary`: the channels the summary section lists.
    pub(crate) fn new(summary: HashMap<u16, (String, String)>) -> Self {
        Self {
            seen: HashMap::new(),
            summary,
        }
    }

    /// A channel record read by the scan: its topic and message encoding.
    pub(crate) fn insert(&mut self, id: u16, topic: String, encoding: String) {
        self.seen.insert(id, (topic, encoding));
    }

    /// The topic and message encoding of channel `id`, `None` if neither the scan nor the
    /// summary knows it.
    pub(crate) fn get(&self, id: u16) -> Option<(&str, &str)> {
        self.seen
            .get(&id)
            .or_else(|| self.summary.get(&id))
            .map(|(t, e)| (t.as_str(), e.as_str()))
    }
}
