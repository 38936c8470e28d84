//! [`LiveServer`]: the recorder's drained messages → a Foxglove WebSocket server.
//!
//! - **Channels:** one per recorded topic (`/zeta`, `/u`, `/truth`, `/controller`, `/status`,
//!   `/events`), with the recording's message encoding and schemas ([`Encoding`]).
//! - **Rates:** the 5 kHz topics are decimated by simulated time to [`LiveOptions::rate_hz`]
//!   (the same ticks on every topic); `/status` and `/events` pass at full rate.
//! - **Time:** a message's log time is its simulated `t_ns` since the run started, as in the
//!   recordings, and the server broadcasts that time (the `time` capability, at
//!   [`TIME_BROADCAST_HZ`]), so a viewer's clock is the simulation's.
//! - **Never blocking:** the recorder's thread only pushes a copy of a message into a bounded
//!   ring ([`QUEUE_FRAMES`]); when the ring is full the frame is dropped and counted. A
//!   publisher thread encodes and hands frames to the SDK, whose queue per client
//!   ([`LiveOptions::client_backlog`]) drops the oldest frame when that client falls behind,
//!   so a stalled client costs nothing but its own frames.
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use foxglove::websocket::Capability;
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

use levsim_record::decimator::Decimator;
use levsim_record::messages::{
    ActuatorCommand, ControllerTelemetry, EventRecord, PlantStatus, SensorSample, TruthSample,
};
use levsim_record::schema::{self, PayloadSchema};
use levsim_record::tap::{Drained, Tap};
use levsim_record::{Encoding, CH_CONTROLLER, CH_EVENTS, CH_STATUS, CH_TRUTH, CH_U, CH_ZETA};

/// Where the server listens by default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Rate of the 5 kHz topics in the live view by default (Hz of simulated time).
pub const DEFAULT_RATE_HZ: f64 = 250.0;
/// Frames the ring between the recorder and the publisher holds (about 4 s at the default rate).
pub const QUEUE_FRAMES: usize = 4096;
/// How often the server broadcasts the simulated time (Hz of simulated time). Time messages
/// share a client's control queue, which the SDK does not drop from: a client that stops
/// reading is disconnected when that queue is full, so they are kept rare.
pub const TIME_BROADCAST_HZ: f64 = 20.0;
/// Frames the SDK queues per client by default before it drops that client's oldest.
pub const DEFAULT_CLIENT_BACKLOG: usize = 1024;

/// How the live view is served.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// Listening address (`127.0.0.1:8765`; port 0 picks a free one).
    pub addr: SocketAddr,
    /// Rate of `/zeta`, `/u`, `/truth` and `/controller` (Hz of simulated time).
    pub rate_hz: f64,
    /// Message encoding of the channels.
    pub encoding: Encoding,
    /// Frames queued per client before its oldest is dropped.
    pub client_backlog: usize,
    /// Clients to wait for before [`LiveServer::start`] returns (0: none).
    pub wait_clients: usize,
}

impl Default for LiveOptions {
    fn default() -> Self {
        LiveOptions {
            addr: DEFAULT_ADDR.parse().expect("a valid address"),
            rate_hz: DEFAULT_RATE_HZ,
            encoding: Encoding::default(),
            client_backlog: DEFAULT_CLIENT_BACKLOG,
            wait_clients: 0,
        }
    }
}

/// What the live view did, for the recorder's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveStats {
    /// Frames put into the ring (after decimation).
    pub queued: u64,
    /// Frames dropped because the ring was full.
    pub dropped: u64,
    /// Frames handed to the SDK.
    pub sent: u64,
    /// Most clients connected at once.
    pub max_clients: usize,
}

impl std::fmt::Display for LiveStats {
    /// `N frames sent, M dropped (queue full), at most K clients`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} frames sent, {} dropped (queue full), at most {} clients",
            self.sent, self.dropped, self.max_clients
        )
    }
}

/// A message copied out of the recorder's thread.
#[derive(Debug, Clone, Copy)]
enum Frame {
    Zeta(SensorSample),
    U(ActuatorCommand, u64),
    Truth(TruthSample),
    Controller(ControllerTelemetry),
    Status(PlantStatus),
    Event(EventRecord),
}

/// Counters shared with the publisher thread.
#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    sent: AtomicU64,
    max_clients: AtomicUsize,
}

/// The channels, in [`Frame`] order, and their context (which must outlive them: it routes
/// the clients' subscriptions to them).
struct Channels {
    _ctx: Arc<Context>,
    zeta: Arc<RawChannel>,
    u: Arc<RawChannel>,
    truth: Arc<RawChannel>,
    controller: Arc<RawChannel>,
    status: Arc<RawChannel>,
    events: Arc<RawChannel>,
}

/// The live view's server. Feed it through [`Tap`]; end it with [`LiveServer::finish`].
pub struct LiveServer {
    producer: rtrb::Producer<Frame>,
    decimators: [Decimator; 4],
    queued: u64,
    dropped: u64,
    shared: Arc<Shared>,
    publisher: Option<JoinHandle<foxglove::websocket::ShutdownHandle>>,
    addr: SocketAddr,
    // Dropped last: the server's tasks run on it.
    runtime: Option<tokio::runtime::Runtime>,
}

fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    s: &PayloadSchema,
    enc: Encoding,
) -> Result<Arc<RawChannel>, LiveError> {
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding(enc.message_encoding())
        .schema(Schema::new(
            s.name,
            enc.schema_encoding(),
            enc.schema_data(s),
        ))
        .build_raw()
        .map_err(|source| LiveError::Channel {
            topic: topic.into(),
            source,
        })
}

/// Why the live view could not start, in one line.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("live view rate must be a positive number of Hz, got {0}")]
    Rate(f64),
    #[error("live view: cannot start its runtime: {0}")]
    Runtime(std::io::Error),
    #[error("live view: cannot start its publisher: {0}")]
    Publisher(std::io::Error),
    #[error("live view: cannot listen on {addr}: {source}")]
    Listen {
        addr: SocketAddr,
        source: foxglove::FoxgloveError,
    },
    #[error("live view: channel {topic}: {source}")]
    Channel {
        topic: String,
        source: foxglove::FoxgloveError,
    },
}

impl LiveServer {
    /// Starts the server on `opts.addr` and, with `opts.wait_clients`, waits until that many
    /// clients are connected (or `stop` is set). The error is one line (e.g. the address is in
    /// use).
    pub fn start(opts: &LiveOptions, stop: &AtomicBool) -> Result<LiveServer, LiveError> {
        if !(opts.rate_hz.is_finite() && opts.rate_hz > 0.0) {
            return Err(LiveError::Rate(opts.rate_hz));
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("levsim-live")
            .enable_all()
            .build()
            .map_err(LiveError::Runtime)?;
        let ctx = Context::new();
        let enc = opts.encoding;
        let channels = Channels {
            _ctx: Arc::clone(&ctx),
            zeta: channel(&ctx, CH_ZETA, &schema::SENSOR_SAMPLE, enc)?,
            u: channel(&ctx, CH_U, &schema::ACTUATOR_COMMAND, enc)?,
            truth: channel(&ctx, CH_TRUTH, &schema::TRUTH_SAMPLE, enc)?,
            controller: channel(&ctx, CH_CONTROLLER, &schema::CONTROLLER_TELEMETRY, enc)?,
            status: channel(&ctx, CH_STATUS, &schema::PLANT_STATUS, enc)?,
            events: channel(&ctx, CH_EVENTS, &schema::EVENT_RECORD, enc)?,
        };
        let server = WebSocketServer::new()
            .context(&ctx)
            .name(format!("levsim {}", env!("CARGO_PKG_VERSION")))
            .bind(opts.addr.ip().to_string(), opts.addr.port())
            .capabilities([Capability::Time])
            .message_backlog_size(opts.client_backlog.max(1))
            .tokio_runtime(runtime.handle());
        let handle = runtime
            .block_on(server.start())
            .map_err(|source| LiveError::Listen {
                addr: opts.addr,
                source,
            })?;
        let addr = SocketAddr::new(opts.addr.ip(), handle.port());
        while handle.client_count() < opts.wait_clients && !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let (producer, consumer) = rtrb::RingBuffer::new(QUEUE_FRAMES);
        let shared = Arc::new(Shared::default());
        let publisher = {
            let shared = Arc::clone(&shared);
            let rate_hz = opts.rate_hz;
            std::thread::Builder::new()
                .name("levsim-live-pub".into())
                .spawn(move || publish(consumer, channels, handle, enc, rate_hz, &shared))
                .map_err(LiveError::Publisher)?
        };
        let d = Decimator::new(opts.rate_hz);
        Ok(LiveServer {
            producer,
            decimators: [d; 4],
            queued: 0,
            dropped: 0,
            shared,
            publisher: Some(publisher),
            addr,
            runtime: Some(runtime),
        })
    }

    /// The address the server listens on (with the port it got for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The counters so far.
    pub fn stats(&self) -> LiveStats {
        LiveStats {
            queued: self.queued,
            dropped: self.dropped,
            sent: self.shared.sent.load(Ordering::Relaxed),
            max_clients: self.shared.max_clients.load(Ordering::Relaxed),
        }
    }

    /// Sends what is queued, closes every connection (a client that does not read is given up
    /// to `linger` to take its close), and stops the server.
    pub fn finish(mut self, linger: Duration) -> LiveStats {
        self.shared.stop.store(true, Ordering::Relaxed);
        let shutdown = self.publisher.take().and_then(|p| p.join().ok());
        let stats = self.stats();
        if let Some(rt) = self.runtime.take() {
            if let Some(h) = shutdown {
                // a stalled client never completes its close: the timeout ends the wait
                let _ = rt.block_on(async { tokio::time::timeout(linger, h.wait()).await });
            }
            rt.shutdown_timeout(Duration::from_millis(100));
        }
        stats
    }

    fn push(&mut self, f: Frame) {
        match self.producer.push(f) {
            Ok(()) => self.queued += 1,
            Err(_) => self.dropped += 1,
        }
    }
}

impl Drop for LiveServer {
    /// Without [`LiveServer::finish`] (an error on the way out): stop the publisher and the
    /// server at once.
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(p) = self.publisher.take() {
            let _ = p.join();
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_background();
        }
    }
}

impl Tap for LiveServer {
    fn message(&mut self, m: Drained<'_>) {
        let [dz, du, dt, dc] = &mut self.decimators;
        let frame = match m {
            Drained::Zeta(s) => dz.pass(s.t_ns).then_some(Frame::Zeta(*s)),
            Drained::U(c, t) => du.pass(t).then_some(Frame::U(*c, t)),
            Drained::Truth(s) => dt.pass(s.t_ns).then_some(Frame::Truth(*s)),
            Drained::Controller(s) => dc.pass(s.t_ns).then_some(Frame::Controller(*s)),
            Drained::Status(s) => Some(Frame::Status(*s)),
            Drained::Event(e) => Some(Frame::Event(*e)),
        };
        if let Some(f) = frame {
            self.push(f);
        }
    }
}

/// The publisher thread: encodes each frame, logs it on its channel with its simulated time,
/// and broadcasts the time at the live rate. Ends when `shared.stop` is set and the ring is
/// empty; then it stops the server, which closes every connection.
fn publish(
    mut ring: rtrb::Consumer<Frame>,
    ch: Channels,
    server: foxglove::WebSocketServerHandle,
    enc: Encoding,
    rate_hz: f64,
    shared: &Shared,
) -> foxglove::websocket::ShutdownHandle {
    let mut buf = Vec::with_capacity(1024);
    let mut clock = Decimator::new(rate_hz.min(TIME_BROADCAST_HZ));
    let mut last_check = Instant::now();
    loop {
        let Ok(frame) = ring.pop() else {
            if shared.stop.load(Ordering::Relaxed) {
                break;
            }
            shared
                .max_clients
                .fetch_max(server.client_count(), Ordering::Relaxed);
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        buf.clear();
        let (channel, t_ns, encoded) = match &frame {
            Frame::Zeta(s) => (&ch.zeta, s.t_ns, enc.encode(s, &mut buf)),
            Frame::U(c, t) => (&ch.u, *t, enc.encode(c, &mut buf)),
            Frame::Truth(s) => (&ch.truth, s.t_ns, enc.encode(s, &mut buf)),
            Frame::Controller(s) => (&ch.controller, s.t_ns, enc.encode(s, &mut buf)),
            Frame::Status(s) => (&ch.status, s.t_ns, enc.encode(s, &mut buf)),
            Frame::Event(e) => (&ch.events, e.t_ns, enc.encode(e, &mut buf)),
        };
        if encoded.is_err() {
            continue; // the payloads are plain numbers: encoding cannot fail
        }
        channel.log_with_meta(&buf, PartialMetadata::with_log_time(t_ns));
        shared.sent.fetch_add(1, Ordering::Relaxed);
        if clock.pass(t_ns) {
            server.broadcast_time(t_ns);
        }
        if last_check.elapsed() > Duration::from_millis(50) {
            last_check = Instant::now();
            shared
                .max_clients
                .fetch_max(server.client_count(), Ordering::Relaxed);
        }
    }
    // let the clients take the last frames (the end of the run) before the connections close
    std::thread::sleep(Duration::from_millis(200));
    server.stop()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> LiveOptions {
        LiveOptions {
            addr: "127.0.0.1:0".parse().expect("addr"),
            ..LiveOptions::default()
        }
    }

    #[test]
    fn the_5_khz_topics_are_decimated_and_status_is_not() {
        let stop = AtomicBool::new(false);
        let mut live = LiveServer::start(&opts(), &stop).expect("starts on a free port");
        assert_ne!(live.local_addr().port(), 0);
        for k in 0..5_000u64 {
            let z = SensorSample {
                seq: k,
                t_ns: k * 200_000,
                ..SensorSample::default()
            };
            live.message(Drained::Zeta(&z));
            live.message(Drained::U(&ActuatorCommand::default(), z.t_ns));
            if k % 500 == 0 {
                live.message(Drained::Status(&PlantStatus::default()));
            }
        }
        let s = live.finish(Duration::from_millis(10));
        // 1 s at 250 Hz on two topics, and every status
        assert_eq!(s.queued, 2 * 250 + 10);
        assert_eq!(s.dropped, 0);
        assert_eq!(s.sent, s.queued);
    }

    #[test]
    fn an_address_in_use_is_a_one_line_error() {
        let stop = AtomicBool::new(false);
        let first = LiveServer::start(&opts(), &stop).expect("starts");
        let taken = LiveOptions {
            addr: first.local_addr(),
            ..LiveOptions::default()
        };
        let e = LiveServer::start(&taken, &stop)
            .err()
            .expect("refused")
            .to_string();
        assert!(
            e.starts_with("live view: cannot listen on 127.0.0.1:"),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
        let bad_rate = LiveOptions {
            rate_hz: f64::NAN,
            ..opts()
        };
        assert!(LiveServer::start(&bad_rate, &stop).is_err());
        first.finish(Duration::from_millis(10));
    }
}
