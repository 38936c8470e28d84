//! The controller's UDP transport (`levsim-controller --udp ADDR`): ζ arrive as
//! [`SensorDatagram`]s on a bound socket, commands go back as [`CommandDatagram`]s to the
//! sender (or to a fixed peer). Plugs into [`levsim_runtime::controller::serve`] in place of
//! the iceoryx2 ports.
use super::auth::{Key, TAG_LEN};
use super::datagram::{CommandDatagram, SensorDatagram, COMMAND_LEN, SENSOR_LEN};
use levsim_ipc::services::IpcError;
use levsim_record::messages::{ActuatorCommand, SensorSample};
use levsim_runtime::controller::{Arrival, CommandSink, Picked, SampleSource};
use std::cell::Cell;
use std::net::{SocketAddr, UdpSocket};
use std::rc::Rc;
use std::time::Duration;

/// Receives ζ datagrams from one bridge only: the `--udp-peer` if given, otherwise the
/// first valid sender, then only that one. Malformed datagrams and datagrams from any
/// other source are skipped and counted (so a forged end-of-run flag from elsewhere is
/// never obeyed, and no stranger's ζ reaches the filters).
pub struct UdpSource {
    socket: UdpSocket,
    /// The bridge (the sink answers there).
    sender: Rc<Cell<Option<SocketAddr>>>,
    /// Datagrams that were not a valid [`SensorDatagram`].
    pub malformed: u64,
    /// Datagrams from a source other than the bridge, or (with a key) whose tag does not
    /// check.
    pub foreign: u64,
    key: Option<Key>,
    timeout: Option<Duration>,
}

/// Sends command datagrams to the fixed peer or, without one, to the sender of the last ζ.
pub struct UdpSink {
    socket: UdpSocket,
    sender: Rc<Cell<Option<SocketAddr>>>,
    peer: Option<SocketAddr>,
    key: Option<Key>,
}

fn io_error(addr: &str, op: &'static str, e: std::io::Error) -> IpcError {
    IpcError::Transfer {
        service: format!("udp {addr}"),
        op,
        cause: e.to_string(),
    }
}

/// Binds `bind` and returns the two halves of the transport; with `key`, datagrams both
/// ways carry a tag (super::auth) and untagged or badly tagged ζ are dropped.
pub fn udp_transport(
    bind: SocketAddr,
    peer: Option<SocketAddr>,
    key: Option<Key>,
) -> Result<(UdpSource, UdpSink), IpcError> {
    let name = bind.to_string();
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
            key: key.clone(),
            timeout: None,
        },
        UdpSink {
            socket: tx,
            sender,
            peer,
            key,
        },
    ))
}

impl UdpSource {
    /// The plain datagram: as received, or (with a key) if its tag checks.
    fn plain<'a>(&self, d: &'a [u8]) -> Option<&'a [u8]> {
        match &self.key {
            None => Some(d),
            Some(k) => k.open(d, SENSOR_LEN),
        }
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
                Ok((n, from)) => match self.plain(&buf[..n]).map(SensorDatagram::decode) {
                    None => self.foreign += 1,
                    Some(d) => match d {
                        Ok(d) => {
                            self.sender.set(Some(from));
                            return Ok(Some(Picked {
                                sample: SensorSample::from(&d),
                                how: Arrival::Blocked,
                                sleep_late_ns: None,
                            }));
                        }
                        // skip it and keep waiting for a valid one
                        Err(_) => self.malformed += 1,
                    },
                },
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
        let mut sealed = [0u8; COMMAND_LEN + TAG_LEN];
        let bytes: &[u8] = match &self.key {
            Some(k) => {
                k.seal(&plain, &mut sealed);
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
