//! [`RecordWriter`]: payloads → MCAP (protobuf or JSON messages with their schemas, zstd
//! chunks).
//!
//! Time convention: `log_time` = `publish_time` = the payload's simulated `t_ns` since the
//! run started (ns) — the run's clock, identical in real-time and lockstep runs, so two
//! lockstep runs give identical messages. `/u` takes the `t_ns` of the ζ with the same `seq`
//! (from a ring of the last [`U_TIME_RING`] ζ samples), else the latest ζ `t_ns`.
//! `sequence` = `seq as u32` (truncated; the full value is in the payload).
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use serde::Serialize;

use super::decimator::Decimator;
use super::proto::ProtoPayload;
use super::schema::{self, PayloadSchema};
pub use super::writer_types::{
    status_meta, AttachmentData, TopicCounts, WriteSummary, WriterOptions, DEFAULT_ZSTD_LEVEL,
};
use super::RecordError;
use super::{
    CH_CONTROLLER, CH_EVENTS, CH_STATUS, CH_TRUTH, CH_U, CH_VIZ_TRUTH, CH_VIZ_ZETA, CH_ZETA,
};
use crate::messages::{
    ActuatorCommand, ControllerTelemetry, EventRecord, PlantStatus, SensorSample, TruthSample,
};

use crate::zeta_times::ZetaTimes;
pub use crate::zeta_times::U_TIME_RING;

struct Channel {
    id: u16,
    topic: &'static str,
    counts: TopicCounts,
}

/// Writes levsim payloads to an MCAP file. Create with [`RecordWriter::create`], write with
/// `write_*`, call [`RecordWriter::maybe_flush`] regularly, end with [`RecordWriter::finish`].
pub struct RecordWriter<W: Write + Seek = BufWriter<File>> {
    pub(super) mcap: Writer<W>,
    pub(super) path: String,
    zeta: Channel,
    u: Channel,
    truth: Channel,
    controller: Channel,
    status: Channel,
    events: Channel,
    viz: Option<(Channel, Channel, Decimator, Decimator)>,
    /// `/viz/controller` and its decimator, with the other viz channels.
    viz_controller: Option<(Channel, Decimator)>,
    /// Topics written only on their viz channel, not at full rate.
    skip_truth: bool,
    skip_controller: bool,
    pub(super) zeta_times: ZetaTimes,
    encoding: super::Encoding,
    last_status: Option<PlantStatus>,
    flush_interval: Duration,
    last_flush: Instant,
    scratch: Vec<u8>,
    /// Names of the attachments written so far.
    pub(super) attached: Vec<String>,
    /// Whether the plant's effective configuration was written.
    pub(super) plant_config_written: bool,
}

impl RecordWriter<BufWriter<File>> {
    /// Creates `path` as a new regular file and writes the header, the `levsim` start
    /// metadata and the attachments. Whatever is at `path` already (a file, or a symbolic
    /// link someone planted there) is removed first, never followed or truncated: the file
    /// is opened with `O_CREAT | O_EXCL`, which refuses to follow a link. Callers decide
    /// whether replacing is allowed (the recorder's `--force`).
    pub fn create(
        path: &Path,
        opts: &WriterOptions,
        start_meta: &BTreeMap<String, String>,
        attachments: &[AttachmentData],
    ) -> Result<Self, RecordError> {
        opts.validate()?;
        let shown = path.display().to_string();
        if std::fs::symlink_metadata(path).is_ok() {
            std::fs::remove_file(path).map_err(|e| RecordError::Io {
                path: shown.clone(),
                cause: format!("cannot replace it: {e}"),
            })?;
        }
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| RecordError::Io {
                path: shown.clone(),
                cause: format!("cannot create: {e}"),
            })?;
        Self::new(BufWriter::new(file), shown, opts, start_meta, attachments)
    }
}

impl<W: Write + Seek> RecordWriter<W> {
    /// Like [`RecordWriter::create`] on any seekable sink; `path` is only used in messages.
    pub fn new(
        sink: W,
        path: String,
        opts: &WriterOptions,
        start_meta: &BTreeMap<String, String>,
        attachments: &[AttachmentData],
    ) -> Result<Self, RecordError> {
        opts.validate()?;
        let err = |source| RecordError::Mcap {
            path: path.clone(),
            source,
        };
        let mut mcap = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_level(opts.zstd_level)
            .chunk_size(Some(opts.chunk_size))
            .compression_threads(0)
            .library(format!("levsim {}", env!("CARGO_PKG_VERSION")))
            .create(sink)
            .map_err(err)?;
        let enc = opts.encoding;
        let mut channel =
            |topic: &'static str, s: &PayloadSchema| -> Result<Channel, RecordError> {
                let sid = mcap
                    .add_schema(s.name, enc.schema_encoding(), &enc.schema_data(s))
                    .map_err(err)?;
                let id = mcap
                    .add_channel(sid, topic, enc.message_encoding(), &BTreeMap::new())
                    .map_err(err)?;
                Ok(Channel {
                    id,
                    topic,
                    counts: TopicCounts::default(),
                })
            };
        let zeta = channel(CH_ZETA, &schema::SENSOR_SAMPLE)?;
        let u = channel(CH_U, &schema::ACTUATOR_COMMAND)?;
        let truth = channel(CH_TRUTH, &schema::TRUTH_SAMPLE)?;
        let controller = channel(CH_CONTROLLER, &schema::CONTROLLER_TELEMETRY)?;
        let status = channel(CH_STATUS, &schema::PLANT_STATUS)?;
        let events = channel(CH_EVENTS, &schema::EVENT_RECORD)?;
        let viz = match opts.viz_rate_hz {
            Some(hz) => Some((
                channel(CH_VIZ_ZETA, &schema::SENSOR_SAMPLE)?,
                channel(CH_VIZ_TRUTH, &schema::TRUTH_SAMPLE)?,
                Decimator::new(hz),
                Decimator::new(hz),
            )),
            None => None,
        };
        let viz_controller = match opts.viz_rate_hz {
            Some(hz) => Some((
                channel(super::CH_VIZ_CONTROLLER, &schema::CONTROLLER_TELEMETRY)?,
                Decimator::new(hz),
            )),
            None => None,
        };
        mcap.write_metadata(&Metadata {
            name: super::META_START.into(),
            metadata: start_meta.clone(),
        })
        .map_err(err)?;
        let now = super::unix_now_ns() as u64;
        for a in attachments {
            mcap.attach(&Attachment {
                log_time: 0,
                create_time: now,
                name: a.name.clone(),
                media_type: a.media_type.clone(),
                data: std::borrow::Cow::Borrowed(&a.data),
            })
            .map_err(err)?;
        }
        mcap.flush().map_err(err)?;
        Ok(RecordWriter {
            mcap,
            path,
            zeta,
            u,
            truth,
            controller,
            status,
            events,
            viz,
            viz_controller,
            skip_truth: opts.exclude.iter().any(|t| t == "truth"),
            skip_controller: opts.exclude.iter().any(|t| t == "controller"),
            zeta_times: ZetaTimes::default(),
            encoding: opts.encoding,
            last_status: None,
            flush_interval: opts.flush_interval,
            last_flush: Instant::now(),
            scratch: Vec::with_capacity(1024),
            attached: attachments.iter().map(|a| a.name.clone()).collect(),
            plant_config_written: false,
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Encodes `payload` and writes it on `ch` (by reference into `self`, with the file's
    /// `path` for the error).
    fn put<P: Serialize + ProtoPayload>(
        mcap: &mut Writer<W>,
        (scratch, encoding, path): (&mut Vec<u8>, super::Encoding, &str),
        ch: &mut Channel,
        seq: u64,
        t_ns: u64,
        payload: &P,
    ) -> Result<(), RecordError> {
        scratch.clear();
        encoding
            .encode(payload, scratch)
            .map_err(|source| RecordError::Encode {
                path: path.into(),
                topic: ch.topic,
                source,
            })?;
        let header = MessageHeader {
            channel_id: ch.id,
            sequence: seq as u32,
            log_time: t_ns,
            publish_time: t_ns,
        };
        mcap.write_to_known_channel(&header, scratch)
            .map_err(|source| RecordError::Write {
                path: path.into(),
                topic: ch.topic,
                source,
            })?;
        ch.counts.messages += 1;
        ch.counts.seq.observe(seq);
        Ok(())
    }

    /// Writes a ζ sample on `/zeta` (and `/viz/zeta` when due).
    pub fn write_zeta(&mut self, s: &SensorSample) -> Result<(), RecordError> {
        self.zeta_times.observe(s.seq, s.t_ns);
        Self::put(
            &mut self.mcap,
            (&mut self.scratch, self.encoding, &self.path),
            &mut self.zeta,
            s.seq,
            s.t_ns,
            s,
        )?;
        if let Some((vz, _, dz, _)) = &mut self.viz {
            if dz.pass(s.t_ns) {
                Self::put(
                    &mut self.mcap,
                    (&mut self.scratch, self.encoding, &self.path),
                    vz,
                    s.seq,
                    s.t_ns,
                    s,
                )?;
            }
        }
        Ok(())
    }

    /// Writes one drained message on its channel (the `write_*` of its kind).
    pub fn write(&mut self, m: super::tap::Drained<'_>) -> Result<(), RecordError> {
        use super::tap::Drained;
        match m {
            Drained::Zeta(s) => self.write_zeta(s),
            Drained::U(c, _) => self.write_u(c),
            Drained::Truth(s) => self.write_truth(s),
            Drained::Controller(s) => self.write_controller(s),
            Drained::Status(s) => self.write_status(s),
            Drained::Event(e) => self.write_event(e),
        }
    }

    /// The `log_time` `/u` gets for a command answering `seq`.
    pub fn u_time(&self, seq: u64) -> u64 {
        self.zeta_times.time_of(seq)
    }

    /// Writes a command on `/u`. Write the ζ it answers first (see the time convention).
    pub fn write_u(&mut self, c: &ActuatorCommand) -> Result<(), RecordError> {
        let t = self.u_time(c.seq);
        Self::put(
            &mut self.mcap,
            (&mut self.scratch, self.encoding, &self.path),
            &mut self.u,
            c.seq,
            t,
            c,
        )
    }

    /// Writes a truth sample on `/truth` (and `/viz/truth` when due).
    pub fn write_truth(&mut self, s: &TruthSample) -> Result<(), RecordError> {
        if !self.skip_truth {
            Self::put(
                &mut self.mcap,
                (&mut self.scratch, self.encoding, &self.path),
                &mut self.truth,
                s.seq,
                s.t_ns,
                s,
            )?;
        }
        if let Some((_, vt, _, dt)) = &mut self.viz {
            if dt.pass(s.t_ns) {
                Self::put(
                    &mut self.mcap,
                    (&mut self.scratch, self.encoding, &self.path),
                    vt,
                    s.seq,
                    s.t_ns,
                    s,
                )?;
            }
        }
        Ok(())
    }

    /// Writes controller telemetry on `/controller`.
    pub fn write_controller(&mut self, s: &ControllerTelemetry) -> Result<(), RecordError> {
        if !self.skip_controller {
            Self::put(
                &mut self.mcap,
                (&mut self.scratch, self.encoding, &self.path),
                &mut self.controller,
                s.seq,
                s.t_ns,
                s,
            )?;
        }
        if let Some((vc, dc)) = &mut self.viz_controller {
            if dc.pass(s.t_ns) {
                Self::put(
                    &mut self.mcap,
                    (&mut self.scratch, self.encoding, &self.path),
                    vc,
                    s.seq,
                    s.t_ns,
                    s,
                )?;
            }
        }
        Ok(())
    }

    /// The latest status written (the plant's final one once its run has ended).
    pub fn last_status(&self) -> Option<&PlantStatus> {
        self.last_status.as_ref()
    }

    /// Writes a status on `/status` (`sequence` = `tick`; not gap-checked, see
    /// [`super::gap_checked`]).
    pub fn write_status(&mut self, s: &PlantStatus) -> Result<(), RecordError> {
        self.last_status = Some(*s);
        Self::put(
            &mut self.mcap,
            (&mut self.scratch, self.encoding, &self.path),
            &mut self.status,
            s.tick,
            s.t_ns,
            s,
        )
    }

    /// Writes an event on `/events`.
    pub fn write_event(&mut self, e: &EventRecord) -> Result<(), RecordError> {
        Self::put(
            &mut self.mcap,
            (&mut self.scratch, self.encoding, &self.path),
            &mut self.events,
            e.seq,
            e.t_ns,
            e,
        )
    }

    /// Closes the current chunk and flushes the file if the flush interval has passed, so a
    /// killed recorder loses at most about one interval. Returns whether it flushed.
    pub fn maybe_flush(&mut self) -> Result<bool, RecordError> {
        if self.last_flush.elapsed() < self.flush_interval {
            return Ok(false);
        }
        self.flush()?;
        Ok(true)
    }

    /// Closes the current chunk and flushes the file now.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.mcap.flush().map_err(|e| self.mcap_err(e))?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// The counts so far.
    pub fn summary(&self) -> WriteSummary {
        let mut topics = BTreeMap::new();
        let mut chans = vec![
            &self.zeta,
            &self.u,
            &self.truth,
            &self.controller,
            &self.status,
            &self.events,
        ];
        if let Some((vz, vt, _, _)) = &self.viz {
            chans.push(vz);
            chans.push(vt);
        }
        if let Some((vc, _)) = &self.viz_controller {
            chans.push(vc);
        }
        for c in chans {
            let mut counts = c.counts;
            if !super::gap_checked(c.topic) {
                counts.seq.gaps = 0; // not contiguous by design
            }
            topics.insert(c.topic.to_string(), counts);
        }
        WriteSummary {
            topics,
            last_status: self.last_status,
        }
    }

    /// Writes the `levsim.end` metadata (`end_meta` plus counts, gaps and the last status'
    /// timing counts), then the summary and footer. Returns the counts.
    pub fn finish(
        mut self,
        mut end_meta: BTreeMap<String, String>,
    ) -> Result<WriteSummary, RecordError> {
        let summary = self.summary();
        for (topic, c) in &summary.topics {
            let key = topic.trim_start_matches('/').replace('/', "_");
            end_meta.insert(format!("{key}.messages"), c.messages.to_string());
            end_meta.insert(format!("{key}.gaps"), c.seq.gaps.to_string());
            if let Some(first) = c.seq.first {
                end_meta.insert(format!("{key}.first_seq"), first.to_string());
            }
        }
        end_meta.insert("gaps_total".into(), summary.total_gaps().to_string());
        if let Some(s) = &summary.last_status {
            end_meta.extend(status_meta(s));
        }
        let md = Metadata {
            name: super::META_END.into(),
            metadata: end_meta,
        };
        self.mcap
            .write_metadata(&md)
            .map_err(|e| self.mcap_err(e))?;
        self.mcap.finish().map_err(|e| self.mcap_err(e))?;
        let mut inner = self.mcap.into_inner();
        inner.flush().map_err(|e| RecordError::Io {
            path: self.path.clone(),
            cause: levsim_base::files::describe_io(&e),
        })?;
        Ok(summary)
    }
}
