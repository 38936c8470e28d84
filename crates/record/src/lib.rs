//! The recording format: the payloads every process exchanges and records ([`messages`], the
//! effective plant configuration [`plant_config`]), MCAP writing ([`writer`], fed through a
//! [`tap`]), reading back ([`reader`]) and summarizing ([`info`]).
//!
//! File layout (see also the README, "Recordings"):
//! - one channel per topic: `/zeta`, `/u`, `/truth`, `/controller`, `/status`, `/events`, and
//!   optionally the decimated `/viz/zeta`, `/viz/truth`;
//! - message encoding `protobuf` with `FileDescriptorSet` schemas ([`proto`]), or `json` with
//!   `jsonschema` schemas ([`schema`]), as [`Encoding`] says;
//! - **time convention:** `log_time` = `publish_time` = the sample's simulated time `t_ns`
//!   since the run started (ns), *not* wall-clock time. `/u` has no `t_ns`; it gets the `t_ns`
//!   of the ζ sample it answers (same `seq`), or the latest ζ time if that is unknown;
//! - `sequence` = the payload's `seq` truncated to u32 (wraps after 2³² ticks ≈ 9.9 days at
//!   5 kHz; the full u64 is in the JSON). `/status` uses `tick`;
//! - metadata `levsim` at the start (version, instance, engine, start time, caller's
//!   `--meta`), metadata `levsim.end` at a clean end (counts, gaps, timing counts);
//! - attachments with the plant and controller configuration given to the recorder.
//!
//! May use: levsim-base, levsim-rt. Feature `zero-copy`: the payloads derive iceoryx2's `ZeroCopySend` with their fixed type names (levsim-ipc turns it on); feature `clap`: [`Encoding`] as a command-line value.
mod chunk;
mod chunk_index;
pub mod columns;
pub mod decimator;
pub mod info;
pub mod jitter;
pub mod messages;
pub mod plant_config;
pub mod reader;
mod scan;
mod scanner;
pub use scan::Damage;
pub mod proto;
pub mod schema;
pub mod tap;
pub mod timeline;
mod topics;
pub mod writer;
mod writer_meta;
mod writer_types;
pub mod zeta_times;

/// How the messages of a recording are encoded (MCAP message and schema encodings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Encoding {
    /// `json` messages with `jsonschema` schemas: readable as text, about twice the size.
    Json,
    /// `protobuf` messages with `FileDescriptorSet` schemas ([`proto`]): the default, chosen by
    /// measurement (docs/recording.md).
    #[default]
    Protobuf,
}

impl Encoding {
    /// The MCAP channel's `message_encoding`.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Encoding::Json => "json",
            Encoding::Protobuf => "protobuf",
        }
    }

    /// The MCAP schema's `encoding`.
    pub fn schema_encoding(self) -> &'static str {
        match self {
            Encoding::Json => "jsonschema",
            Encoding::Protobuf => "protobuf",
        }
    }

    /// The schema record's data for a payload.
    pub fn schema_data(self, s: &schema::PayloadSchema) -> Vec<u8> {
        match self {
            Encoding::Json => s.to_json_bytes(),
            Encoding::Protobuf => proto::descriptor_set(s),
        }
    }

    /// The encoding of a channel whose `message_encoding` is `name`.
    pub fn from_message_encoding(name: &str) -> Option<Encoding> {
        match name {
            "json" => Some(Encoding::Json),
            "protobuf" => Some(Encoding::Protobuf),
            _ => None,
        }
    }

    /// Appends `payload` in this encoding to `buf`.
    pub fn encode<P: serde::Serialize + proto::ProtoPayload>(
        self,
        payload: &P,
        buf: &mut Vec<u8>,
    ) -> Result<(), CodecError> {
        match self {
            Encoding::Json => Ok(serde_json::to_writer(&mut *buf, payload)?),
            Encoding::Protobuf => {
                payload.encode_proto(buf);
                Ok(())
            }
        }
    }

    /// Decodes one message of this encoding.
    pub fn decode<P: serde::de::DeserializeOwned + proto::ProtoPayload>(
        self,
        data: &[u8],
    ) -> Result<P, CodecError> {
        match self {
            Encoding::Json => Ok(serde_json::from_slice(data)?),
            Encoding::Protobuf => Ok(P::decode_proto(data)?),
        }
    }
}

/// Why a payload does not encode or decode in its [`Encoding`].
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Proto(#[from] proto::ProtoError),
}

/// Recorded topic names (MCAP channel topics).
pub const CH_ZETA: &str = "/zeta";
pub const CH_U: &str = "/u";
pub const CH_TRUTH: &str = "/truth";
pub const CH_CONTROLLER: &str = "/controller";
pub const CH_STATUS: &str = "/status";
pub const CH_EVENTS: &str = "/events";
/// Decimated visualization channels (`--viz-rate-hz`).
pub const CH_VIZ_ZETA: &str = "/viz/zeta";
pub const CH_VIZ_TRUTH: &str = "/viz/truth";
/// Decimated controller telemetry for viewers.
pub const CH_VIZ_CONTROLLER: &str = "/viz/controller";

/// Name of the metadata record written at the start.
pub const META_START: &str = "levsim";
/// Name of the metadata record written at a clean end.
pub const META_END: &str = "levsim.end";
/// Metadata record of the plant's effective configuration (engine, mode, initial condition),
/// written when the recorder receives it on `plant_config`.
pub const META_PLANT: &str = "levsim.plant";
/// Attachment name of the plant configuration.
pub const ATTACH_PLANT_CONFIG: &str = "plant-config.toml";
/// Attachment name of the controller configuration.
pub const ATTACH_CONTROLLER_CONFIG: &str = "controller-config.toml";

/// Whether sequence gaps are counted on `topic`: on the per-tick streams `/zeta`, `/u`,
/// `/truth`, `/controller`. Not on `/status` (`tick` advances by the status interval),
/// `/events` (sporadic, several publishers with their own `seq`) or `/viz/*` (decimated).
/// On `/u` a gap can also be a command the controller never sent.
pub fn gap_checked(topic: &str) -> bool {
    matches!(topic, CH_ZETA | CH_U | CH_TRUTH | CH_CONTROLLER)
}

/// The cause of an MCAP error, the I/O error itself for a write that failed (a full disk
/// named as such).
fn mcap_cause(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => format!("writing: {}", levsim_base::files::describe_io(io)),
        other => other.to_string(),
    }
}

/// A recording failure, one line, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {cause}")]
    Io { path: String, cause: String },
    #[error("{path}: MCAP error: {}", mcap_cause(source))]
    Mcap {
        path: String,
        #[source]
        source: mcap::McapError,
    },
    /// Writing a message on `topic` failed.
    #[error("{path}: MCAP error: {topic}: {}", mcap_cause(source))]
    Write {
        path: String,
        topic: &'static str,
        #[source]
        source: mcap::McapError,
    },
    /// A payload does not encode for `topic`.
    #[error("{path}: cannot encode a message for {topic}: {source}")]
    Encode {
        path: String,
        topic: &'static str,
        #[source]
        source: CodecError,
    },
    #[error("{path}: not an MCAP file or unreadable start: {cause}")]
    NotMcap { path: String, cause: String },
    /// Message `index` of `topic` does not decode as its payload.
    #[error("{path}: bad message on {topic} (message {index}): {source}")]
    Decode {
        path: String,
        topic: String,
        index: u64,
        #[source]
        source: CodecError,
    },
    /// Message `index` of `topic` is on a channel whose message encoding levsim cannot read.
    #[error(
        "{path}: bad message on {topic} (message {index}): unknown message encoding {encoding:?}"
    )]
    UnknownEncoding {
        path: String,
        topic: String,
        index: u64,
        encoding: String,
    },
    #[error("{0}")]
    Invalid(String),
}

/// A run entry of the recording's metadata: as the plant published it (`levsim.plant`),
/// else as the recorder was told at its start (`--meta`, older recordings).
pub fn recorded_meta<'a>(rec: &'a reader::Recording, key: &str) -> Option<&'a str> {
    [META_PLANT, META_START]
        .iter()
        .find_map(|name| rec.metadata.get(*name).and_then(|m| m.get(key)))
        .map(String::as_str)
}

/// Per-topic sequence tracking: counts the samples missing between consecutive `seq`s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqTracker {
    /// The last `seq` seen.
    pub last: Option<u64>,
    /// The first `seq` seen.
    pub first: Option<u64>,
    /// Samples missing between consecutive `seq`s (sum of jumps − 1).
    pub gaps: u64,
    /// Times `seq` did not increase (restart, duplicate or reorder).
    pub non_increasing: u64,
}

impl SeqTracker {
    /// Accounts for one sample with sequence number `seq`.
    pub fn observe(&mut self, seq: u64) {
        if let Some(last) = self.last {
            if seq > last {
                self.gaps += seq - last - 1;
            } else {
                self.non_increasing += 1;
            }
        } else {
            self.first = Some(seq);
        }
        self.last = Some(seq);
    }
}

/// Formats a unix time (ns) as RFC 3339 UTC, e.g. `2026-12-13T07:41:37.123Z`.
pub fn rfc3339_utc(unix_ns: u128) -> String {
    let secs = (unix_ns / 1_000_000_000) as i64;
    let millis = (unix_ns / 1_000_000 % 1000) as u32;
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{millis:03}Z",
        sod / 3600,
        sod / 60 % 60,
        sod % 60
    )
}

/// Unix time now (ns).
pub fn unix_now_ns() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_tracker_counts_gaps() {
        let mut t = SeqTracker::default();
        for s in [5, 6, 7, 10, 11, 11, 12] {
            t.observe(s);
        }
        assert_eq!(t.gaps, 2);
        assert_eq!(t.non_increasing, 1);
        assert_eq!(t.first, Some(5));
    }

    #[test]
    fn rfc3339() {
        assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(
            rfc3339_utc(1_700_000_000_123_000_000),
            "2023-11-14T22:13:20.123Z"
        );
    }
}
