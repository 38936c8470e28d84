//! The controller's UDP transport (`levsim-controller --udp ADDR`): ζ arrive as
//! [`SensorDatagram`]s on a bound socket, commands go back as [`CommandDatagram`]s to the
//! sender (or to a fixed peer). Plugs into [`levsim_runtime::controller::serve`] in place of
//! the iceoryx2 ports.
use super::auth::{Key, TAG_LEN};
use super::datagram::{CommandDatagram, SensorDatagram, COMMAND_LEN, SENSOR_LEN};
use super::session::{self, ControllerSession, ZetaVerdict, SESSION_LEN};
use levsim_ipc::services::IpcError;
use levsim_record::messages::{ActuatorCommand, SensorSample, FLAG_END_OF_RUN};
use levsim_runtime::controller::{Arrival, CommandSink, Picked, SampleSource};
use std::cell::{Cell, RefCell};
use std::net::{SocketAddr, UdpSocket};
use std::rc::Rc;
use std::time::Duration;

/// Receives ζ datagrams from one bridge only: the `--udp-peer` if given, otherwise the
/// first valid sender, then only that one. Malformed datagrams and datagrams from any
/// other source are skipped and counted. Without a key that is all: the network is trusted
/// (whoever sends first is the bridge). With a key (which requires the peer), a ζ is used
/// only if its tag checks and it belongs to the session of this controller's latest hello,
/// with a seq that does not go back (super::session): a recorded ζ, end-of-run or new run
/// replayed later is counted as `stale`, never obeyed.
pub struct UdpSource {
    socket: UdpSocket,
    /// The bridge (the sink answers there).
    sender: Rc<Cell<Option<SocketAddr>>>,
    /// Datagrams that were not a valid [`SensorDatagram`].
    pub malformed: u64,
    /// Datagrams from a source other than the bridge, or (with a key) whose tag does not
    /// check.
    pub foreign: u64,
    /// With a key: authentic ζ not of this controller's session, or with a lower seq.
    pub stale: u64,
    key: Option<Key>,
    session: Rc<RefCell<ControllerSession>>,
    timeout: Option<Duration>,
}

/// Sends command datagrams to the fixed peer or, without one, to the sender of the last ζ.
pub struct UdpSink {
    socket: UdpSocket,
    sender: Rc<Cell<Option<SocketAddr>>>,
    peer: Option<SocketAddr>,
    key: Option<Key>,
    session: Rc<RefCell<ControllerSession>>,
}

fn io_error(addr: &str, op: &'static str, e: std::io::Error) -> IpcError {
    IpcError::Transfer {
        service: format!("udp {addr}"),
        op,
        cause: e.to_string(),
    }
}

/// Binds `bind` and returns the two halves of the transport; with `key`, datagrams both
/// ways carry the session and a tag (super::session) and the peer must be given.
pub fn udp_transport(
    bind: SocketAddr,
    peer: Option<SocketAddr>,
    key: Option<Key>,
) -> Result<(UdpSource, UdpSink), IpcError> {
    let name = bind.to_string();
    if key.is_some() && peer.is_none() {
        return Err(IpcError::Transfer {
            service: format!("udp {name}"),
            op: "configure",
            cause:
                "a key needs the bridge's address (--udp-peer): a keyed link has an explicit peer"
                    .into(),
        });
    }
    let session = Rc::new(RefCell::new(ControllerSession::default()));
    let socket = UdpSocket::bind(bind).map_err(|e| io_error(&name, "bind", e))?;
    let tx = socket
        .try_clone()
        .map_err(|e| io_error(&name, "clone", e))?;
    let sender = Rc::new(Cell::new(peer));
    Ok((
        UdpSource {
            socket,
            sender: sender.clone(),
            malformed: 0,
            foreign: 0,
            stale: 0,
            key: key.clone(),
            session: session.clone(),
            timeout: None,
        },
        UdpSink {
            socket: tx,
            sender,
            peer,
            key,
            session,
        },
    ))
}

/// What became of one datagram from the bridge.
enum Taken {
    Sample(SensorDatagram),
    Skipped,
}

impl UdpSource {
    /// One datagram from the bridge's address: decoded, and (with a key) authenticated and
    /// judged by the session; every refusal counted, a due hello sent.
    fn take(&mut self, d: &[u8]) -> Result<Taken, IpcError> {
        let Some(k) = self.key.clone() else {
            return Ok(match SensorDatagram::decode(d) {
                Ok(s) => Taken::Sample(s),
                Err(_) => {
                    self.malformed += 1;
                    Taken::Skipped
                }
            });
        };
        let Some((plain, ids)) = session::open(&k, d, SENSOR_LEN) else {
            self.foreign += 1;
            return Ok(Taken::Skipped);
        };
        let Ok(s) = SensorDatagram::decode(plain) else {
            self.malformed += 1;
            return Ok(Taken::Skipped);
        };
        let mut drawn = Ok(0);
        let verdict = self.session.borrow_mut().on_zeta(
            ids,
            s.seq,
            s.flags & FLAG_END_OF_RUN != 0,
            levsim_rt::clock::now_ns(),
            || {
                drawn = session::fresh_nonce();
                *drawn.as_ref().unwrap_or(&0)
            },
        );
        let drawn = drawn.map_err(|e| io_error(&self.describe(), "draw a session nonce", e))?;
        match verdict {
            ZetaVerdict::Accept | ZetaVerdict::AcceptNew => return Ok(Taken::Sample(s)),
            ZetaVerdict::Stale | ZetaVerdict::Other { hello: None } => self.stale += 1,
            ZetaVerdict::Other { hello: Some(h) } => {
                self.stale += 1;
                debug_assert_eq!(h.controller, drawn);
                if let Some(peer) = self.sender.get() {
                    let _ = self.socket.send_to(&session::hello(&k, h), peer);
                }
            }
        }
        Ok(Taken::Skipped)
    }
}

impl SampleSource for UdpSource {
    /// Blocks in `recv_from` (the kernel wakes us); the schedule hints are not needed.
    fn next(
        &mut self,
        _expect_ns: Option<u64>,
        _spin_ns: u64,
        block: Duration,
    ) -> Result<Option<Picked>, IpcError> {
        let block = block.max(Duration::from_millis(1));
        if self.timeout != Some(block) {
            self.socket
                .set_read_timeout(Some(block))
                .map_err(|e| io_error(&self.describe(), "set_read_timeout", e))?;
            self.timeout = Some(block);
        }
        let mut buf = [0u8; 2048];
        loop {
            match self.socket.recv_from(&mut buf) {
                Ok((_, from)) if self.sender.get().is_some_and(|b| b != from) => {
                    self.foreign += 1;
                }
                Ok((n, from)) => {
                    // skip what is not usable and keep waiting for a valid one
                    if let Taken::Sample(d) = self.take(&buf[..n])? {
                        self.sender.set(Some(from));
                        return Ok(Some(Picked {
                            sample: SensorSample::from(&d),
                            how: Arrival::Blocked,
                            sleep_late_ns: None,
                        }));
                    }
                }
                Err(e) if super::is_receive_timeout(&e) => return Ok(None),
                // e.g. ICMP port unreachable from an earlier send: not fatal
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => return Ok(None),
                Err(e) => return Err(io_error(&self.describe(), "recv", e)),
            }
        }
    }

    fn dropped(&self) -> (u64, u64) {
        // (the trait's order: malformed, foreign)
        (self.malformed, self.foreign)
    }

    fn stale(&self) -> u64 {
        self.stale
    }

    fn describe(&self) -> String {
        match self.socket.local_addr() {
            Ok(a) => format!("udp {a}"),
            Err(_) => "udp".into(),
        }
    }
}

impl CommandSink for UdpSink {
    fn send(&mut self, cmd: &ActuatorCommand) -> Result<(), IpcError> {
        let Some(to) = self.peer.or(self.sender.get()) else {
            return Ok(());
        };
        let plain = CommandDatagram::from(cmd).encode();
        let mut sealed = [0u8; COMMAND_LEN + SESSION_LEN + TAG_LEN];
        let bytes: &[u8] = match &self.key {
            Some(k) => {
                // (a command answers a ζ of the current session, so there is one)
                let Some(ids) = self.session.borrow().ids() else {
                    return Ok(());
                };
                session::seal(k, ids, &plain, &mut sealed);
                &sealed
            }
            None => &plain,
        };
        match self.socket.send_to(bytes, to) {
            Ok(_) => Ok(()),
            // the bridge went away; the watchdog reports the silence
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(io_error(&to.to_string(), "send", e)),
        }
    }
}
