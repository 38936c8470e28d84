//! `levsim-serial`: the UDP datagrams of `levsim-bridge` to and from a board's serial line
//! (a TCP byte stream: QEMU's `-serial tcp:…,server=on`, or a serial-over-TCP server for a
//! real UART). Each ζ datagram from the bridge goes down as a ζ frame
//! (super::serial_frames); each command frame comes back as a command datagram for the seq
//! it answers. Re-sent ζ pass as they come (the board answers a repeated seq again without
//! stepping); the run ends after the end-of-run ζ is answered and the board's report of its
//! instruction counts has arrived.
use super::datagram::{CommandDatagram, SensorDatagram};
use super::serial_frames::{widen_seq, zeta_frame, Deframer, Frame, Report, Words};
use levsim_record::messages::FLAG_END_OF_RUN;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Where the link connects.
#[derive(Debug, Clone)]
pub struct SerialOptions {
    /// The UDP address ζ arrives on (the bridge's `--peer`).
    pub bind: SocketAddr,
    /// The bridge's own address (its `--bind`): ζ is taken only from it, commands go there.
    pub bridge: SocketAddr,
    /// host:port of the serial line.
    pub line: String,
    pub words: Words,
    /// How long to keep trying to connect to the line (s).
    pub connect_timeout_s: f64,
    /// Keep running after a run ends.
    pub persist: bool,
    /// QEMU's `-icount shift=S`: one instruction is 2^S ns of virtual time, so the board's
    /// SysTick ticks convert to instructions.
    pub icount_shift: Option<u32>,
}

/// Instructions per step from a report, under `-icount shift=S`.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Instructions {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

/// One run's report from the board.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunReport {
    #[serde(flatten)]
    pub report: Report,
    pub instructions_per_step: Option<Instructions>,
}

/// What the link did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SerialSummary {
    pub zeta_forwarded: u64,
    pub commands_forwarded: u64,
    /// Datagrams from another address than the bridge's, or not a ζ datagram.
    pub foreign: u64,
    pub malformed: u64,
    /// Frames from the board the host could not use, and bytes between frames.
    pub bad_frames: u64,
    pub skipped_bytes: u64,
    pub reports: Vec<RunReport>,
    pub end_of_run: bool,
}

/// Why the link stopped.
#[derive(Debug, thiserror::Error)]
pub enum SerialError {
    #[error("cannot bind {addr}: {cause}")]
    Bind { addr: SocketAddr, cause: String },
    #[error("cannot connect to the serial line at {line} within {seconds} s: {cause}")]
    Connect {
        line: String,
        seconds: f64,
        cause: String,
    },
    #[error("the serial line {line} closed before the run ended")]
    LineClosed { line: String },
    #[error("{op} failed: {cause}")]
    Io { op: &'static str, cause: String },
}

fn io(op: &'static str) -> impl Fn(std::io::Error) -> SerialError {
    move |e| SerialError::Io {
        op,
        cause: e.to_string(),
    }
}

/// State both directions share.
#[derive(Default)]
struct Shared {
    summary: SerialSummary,
    /// The last ζ seq sent down, and the end-of-run seq once sent.
    last_seq: u64,
    end_seq: Option<u64>,
    end_answered: Option<Instant>,
    report_after_end: bool,
    closed: bool,
}

fn lock(m: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn connect(opts: &SerialOptions, stop: &AtomicBool) -> Result<TcpStream, SerialError> {
    let deadline = Instant::now() + Duration::from_secs_f64(opts.connect_timeout_s);
    loop {
        match TcpStream::connect(&opts.line) {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() >= deadline || stop.load(Ordering::Relaxed) => {
                return Err(SerialError::Connect {
                    line: opts.line.clone(),
                    seconds: opts.connect_timeout_s,
                    cause: e.to_string(),
                })
            }
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

impl RunReport {
    fn new(report: Report, shift: Option<u32>) -> Self {
        let per_tick = |s: u32| 1e9 / (report.tick_hz as f64 * 2f64.powi(s as i32));
        let instructions_per_step = shift
            .filter(|_| report.tick_hz > 0 && report.steps > 0)
            .map(|s| {
                let k = per_tick(s);
                Instructions {
                    mean: report.tick_sum as f64 / report.steps as f64 * k,
                    min: report.tick_min as f64 * k,
                    max: report.tick_max as f64 * k,
                }
            });
        Self {
            report,
            instructions_per_step,
        }
    }
}

/// The board's direction: frames from the line, commands to the bridge.
fn upward(
    mut line: TcpStream,
    udp: UdpSocket,
    opts: SerialOptions,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
) {
    let mut d = Deframer::default();
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        let n = match line.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if super::is_receive_timeout(&e) => continue,
            Err(_) => break,
        };
        d.push(&buf[..n]);
        while let Some(f) = d.next_frame() {
            let mut s = lock(&shared);
            match f {
                Frame::Command { seq32, u } => {
                    let seq = widen_seq(seq32, s.last_seq);
                    let c = CommandDatagram { seq, u };
                    if udp.send_to(&c.encode(), opts.bridge).is_ok() {
                        s.summary.commands_forwarded += 1;
                    }
                    if s.end_seq == Some(seq) && s.end_answered.is_none() {
                        s.end_answered = Some(Instant::now());
                    }
                }
                Frame::Report(r) => {
                    s.summary.reports.push(RunReport::new(r, opts.icount_shift));
                    if s.end_answered.is_some() {
                        s.report_after_end = true;
                    }
                }
            }
        }
        let mut s = lock(&shared);
        s.summary.bad_frames = d.bad;
        s.summary.skipped_bytes = d.skipped;
    }
    lock(&shared).closed = true;
}

/// Runs the link until the run ends (the end-of-run ζ answered and the report in, or 1 s
/// after the answer without one), the line closes, or `stop`.
pub fn run_serial(
    opts: &SerialOptions,
    stop: &Arc<AtomicBool>,
) -> Result<SerialSummary, SerialError> {
    let udp = UdpSocket::bind(opts.bind).map_err(|e| SerialError::Bind {
        addr: opts.bind,
        cause: e.to_string(),
    })?;
    udp.set_read_timeout(Some(Duration::from_millis(50)))
        .map_err(io("set_read_timeout"))?;
    let line = connect(opts, stop)?;
    line.set_nodelay(true).map_err(io("set_nodelay"))?;
    line.set_read_timeout(Some(Duration::from_millis(50)))
        .map_err(io("set_read_timeout"))?;
    let shared = Arc::new(Mutex::new(Shared::default()));
    let up = {
        let (line, udp) = (
            line.try_clone().map_err(io("clone the line"))?,
            udp.try_clone().map_err(io("clone the socket"))?,
        );
        let (opts, shared, stop) = (opts.clone(), shared.clone(), stop.clone());
        std::thread::spawn(move || upward(line, udp, opts, shared, stop))
    };
    let result = downward(line, &udp, opts, &shared, stop);
    stop.store(true, Ordering::Relaxed);
    let _ = up.join();
    result?;
    let s = lock(&shared);
    Ok(s.summary.clone())
}

/// The bridge's direction: ζ datagrams to the line, until the run is over.
fn downward(
    mut line: TcpStream,
    udp: &UdpSocket,
    opts: &SerialOptions,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
) -> Result<(), SerialError> {
    let mut buf = [0u8; 2048];
    while !stop.load(Ordering::Relaxed) {
        {
            let mut s = lock(shared);
            if let Some(at) = s.end_answered {
                if s.report_after_end || at.elapsed() > Duration::from_secs(1) {
                    s.summary.end_of_run = true;
                    if !opts.persist {
                        return Ok(());
                    }
                    (s.end_seq, s.end_answered, s.report_after_end) = (None, None, false);
                }
            }
            if s.closed {
                return Err(SerialError::LineClosed {
                    line: opts.line.clone(),
                });
            }
        }
        let (n, from) = match udp.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e) if super::is_receive_timeout(&e) => continue,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
            Err(e) => return Err(io("recv")(e)),
        };
        if from != opts.bridge {
            lock(shared).summary.foreign += 1;
            continue;
        }
        let Ok(z) = SensorDatagram::decode(&buf[..n]) else {
            lock(shared).summary.malformed += 1;
            continue;
        };
        let end = z.flags & FLAG_END_OF_RUN != 0;
        {
            let mut s = lock(shared);
            s.last_seq = z.seq;
            if end {
                s.end_seq = Some(z.seq);
            }
            s.summary.zeta_forwarded += 1;
        }
        line.write_all(&zeta_frame(z.seq, end, &z.zeta, opts.words))
            .map_err(|_| SerialError::LineClosed {
                line: opts.line.clone(),
            })?;
    }
    Ok(())
}
