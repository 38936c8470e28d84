//! What levsim defends against (docs/security.md), each tried as an attacker or a careless
//! user would: replayed datagrams on the keyed UDP link, processes that join the shared-memory
//! services, inputs that would make a process hang, allocate or panic, and damage that would
//! pass as success. Every test uses its own instance, ports and files.
mod common;
use common::*;
use levsim::bridge::auth::Key;
use levsim::bridge::datagram::{CommandDatagram, SensorDatagram, COMMAND_LEN, SENSOR_LEN};
use levsim::bridge::session::{self, SessionIds, HELLO_LEN};
use levsim::ipc::messages::{SensorSample, FLAG_END_OF_RUN, FLAG_LOCKSTEP};
use levsim::ipc::services::{Ipc, Zeta};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

fn json(out: &std::process::Output, what: &str) -> serde_json::Value {
    let stdout = text(&out.stdout);
    let line = stdout.lines().rev().find(|l| l.starts_with('{'));
    serde_json::from_str(
        line.unwrap_or_else(|| panic!("{what}: no JSON line: {stdout} / {}", text(&out.stderr))),
    )
    .expect("JSON")
}

const KEY_HEX: &str = "3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c3c";

fn key_file(test: &str) -> TempFile {
    let f = TempFile(temp_path(test, "key"));
    std::fs::write(&f.0, format!("{KEY_HEX}\n")).unwrap();
    f
}

fn key() -> Key {
    Key::parse_hex(KEY_HEX).unwrap()
}

/// A tagged command datagram in session `ids`.
fn sealed_command(seq: u64, ids: SessionIds) -> Vec<u8> {
    let plain = CommandDatagram { seq, u: [1.77; 4] }.encode();
    let mut out = vec![0u8; COMMAND_LEN + session::SESSION_LEN + 16];
    session::seal(&key(), ids, &plain, &mut out);
    out
}

/// A tagged ζ datagram in session `ids`.
fn sealed_zeta(seq: u64, flags: u32, ids: SessionIds) -> Vec<u8> {
    let plain = SensorDatagram {
        seq,
        t_ns: seq * 200_000,
        zeta: [-0.2; 6],
        flags,
    }
    .encode();
    let mut out = vec![0u8; SENSOR_LEN + session::SESSION_LEN + 16];
    session::seal(&key(), ids, &plain, &mut out);
    out
}

/// The next tagged ζ from the bridge: its seq and session.
fn recv_zeta(sock: &UdpSocket) -> (u64, SessionIds) {
    let mut buf = [0u8; 256];
    let (n, _) = sock
        .recv_from(&mut buf)
        .expect("a ζ datagram from the bridge");
    assert_eq!(
        n,
        SENSOR_LEN + session::SESSION_LEN + 16,
        "ζ goes out tagged with its session"
    );
    let (plain, ids) = session::open(&key(), &buf[..n], SENSOR_LEN).expect("tag checks");
    (SensorDatagram::decode(plain).expect("valid").seq, ids)
}

/// One keyed bridge process on `bind`, sending to `peer`, fed by the test's ζ publisher.
fn keyed_bridge(
    inst: &str,
    bind: SocketAddr,
    peer: &UdpSocket,
    key: &TempFile,
) -> std::process::Child {
    let (bind_s, peer_s) = (bind.to_string(), peer.local_addr().unwrap().to_string());
    spawn(
        "levsim-bridge",
        &[
            "--instance",
            inst,
            "--bind",
            &bind_s,
            "--peer",
            &peer_s,
            "--key-file",
            key.0.to_str().unwrap(),
            "--report",
            "0",
            "--json",
        ],
    )
}

fn zeta_sample(seq: u64, end: bool) -> SensorSample {
    SensorSample {
        seq,
        t_ns: seq * 200_000,
        zeta: [0.0; 6],
        flags: FLAG_LOCKSTEP | if end { FLAG_END_OF_RUN } else { 0 },
    }
}

#[test]
fn a_keyed_bridge_publishes_only_commands_of_its_current_session() {
    let key_f = key_file("keyed_bridge");
    let inst = instance("keyed_bridge");
    let ipc = Ipc::new(&inst, "test").unwrap();
    let zeta = ipc.publisher::<Zeta>().unwrap();
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let bind = free_udp_addr();
    const N: u64 = 20;

    // run 1: the peer says hello and answers every ζ; everything it sends is captured
    let bridge = keyed_bridge(&inst, bind, &peer, &key_f);
    assert!(zeta
        .wait_for_subscribers(1, Duration::from_secs(20), || false)
        .unwrap());
    zeta.send(&zeta_sample(0, false)).unwrap();
    let (seq, offered) = recv_zeta(&peer);
    assert_eq!(
        (seq, offered.controller),
        (0, 0),
        "no controller adopted yet"
    );
    let other = Key::parse_hex(&"3d".repeat(32)).unwrap();
    let plain = CommandDatagram {
        seq: 0,
        u: [1.77; 4],
    }
    .encode();
    let mut wrong = vec![0u8; plain.len() + 32];
    session::seal(&other, offered, &plain, &mut wrong);
    peer.send_to(&plain, bind).unwrap(); // untagged
    peer.send_to(&wrong, bind).unwrap(); // another key
    peer.send_to(&sealed_command(0, offered), bind).unwrap(); // before any hello
    std::thread::sleep(Duration::from_millis(100));
    let mine = SessionIds {
        bridge: offered.bridge,
        controller: 77,
    };
    let mut captured = vec![session::hello(&key(), mine).to_vec()];
    peer.send_to(&captured[0], bind).unwrap();
    for k in 0..=N {
        if k > 0 {
            zeta.send(&zeta_sample(k, k == N)).unwrap();
        }
        // (the outstanding ζ 0 is re-sent in the new session as soon as the hello is adopted)
        let (seq, ids) = loop {
            let got = recv_zeta(&peer);
            if got.1 == mine && got.0 == k {
                break got;
            }
        };
        assert_eq!((seq, ids), (k, mine));
        let c = sealed_command(k, mine);
        peer.send_to(&c, bind).unwrap();
        captured.push(c);
    }
    let s = json(
        &wait_output(bridge, Duration::from_secs(10)),
        "levsim-bridge",
    );
    println!("run 1: {s}");
    assert_eq!(s["published"], N + 1, "{s}");
    assert_eq!(s["sessions"], 1);
    assert_eq!(s["dropped"]["unauthenticated"], 2, "{s}");
    assert_eq!(s["dropped"]["stale_session"], 1, "{s}");

    // run 2, a new bridge on the same addresses: the whole capture replayed after every ζ,
    // from the peer's own address, publishes nothing and is counted
    let bridge = keyed_bridge(&inst, bind, &peer, &key_f);
    assert!(zeta
        .wait_for_subscribers(1, Duration::from_secs(20), || false)
        .unwrap());
    for k in 0..=N {
        zeta.send(&zeta_sample(k, k == N)).unwrap();
        let (seq, ids) = recv_zeta(&peer);
        assert_eq!(seq, k);
        assert_ne!(ids.bridge, mine.bridge, "a new run has a new session");
        for c in &captured {
            peer.send_to(c, bind).unwrap();
        }
    }
    let s = json(
        &wait_output(bridge, Duration::from_secs(10)),
        "levsim-bridge",
    );
    println!("run 2: {s}");
    assert_eq!(s["published"], 0, "{s}");
    assert_eq!(
        s["dropped"]["stale_session"],
        (N + 1) * captured.len() as u64,
        "{s}"
    );
    assert_eq!(s["dropped"]["unauthenticated"], 0, "{s}");
    assert_eq!(s["sessions"], 0);
    assert_eq!(s["end_unanswered"], true);
}

#[test]
fn a_keyed_udp_controller_ignores_replayed_samples_ends_and_new_runs() {
    let key_f = key_file("keyed_ctrl");
    let inst = instance("keyed_ctrl");
    let bridge = UdpSocket::bind("127.0.0.1:0").unwrap();
    bridge
        .set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    let addr = free_udp_addr();
    let (addr_s, bridge_s) = (addr.to_string(), bridge.local_addr().unwrap().to_string());
    // without --udp-peer a key is refused: a keyed link names its peer
    let out = bin("levsim-controller")
        .args(["--instance", &inst, "--udp", &addr_s, "--key-file"])
        .arg(&key_f.0)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--udp-peer"),
        "{}",
        text(&out.stderr)
    );
    let ctrl = spawn(
        "levsim-controller",
        &[
            "--instance",
            &inst,
            "--udp",
            &addr_s,
            "--udp-peer",
            &bridge_s,
            "--key-file",
            key_f.0.to_str().unwrap(),
            "--quiet",
            "--json",
        ],
    );
    let mut buf = [0u8; 256];
    // the bridge's ζ, its hello answer, then ζ in the session until a command comes back
    let open_session = |bn: u64| -> SessionIds {
        let mut buf = [0u8; 256];
        let offered = SessionIds {
            bridge: bn,
            controller: 0,
        };
        // (the controller may still be computing its setup: offer again until it answers)
        wait_until("a hello", Duration::from_secs(60), || {
            bridge.send_to(&sealed_zeta(0, 0, offered), addr).unwrap();
            let (n, _) = bridge.recv_from(&mut buf).ok()?;
            let h = session::open_hello(&key(), &buf[..n]).filter(|_| n == HELLO_LEN)?;
            assert_eq!(h.bridge, bn, "the hello names the bridge's nonce");
            Some(h)
        })
    };
    let answer = |seq: u64, ids: SessionIds, buf: &mut [u8]| -> u64 {
        bridge.send_to(&sealed_zeta(seq, 0, ids), addr).unwrap();
        // (a loaded machine may take a while; nothing else is sent meanwhile)
        // (a hello offered for a replayed earlier session, were one sent, is not the answer)
        let (n, _) = wait_until("a command", Duration::from_secs(30), || {
            bridge.recv_from(buf).ok().filter(|(n, _)| *n != HELLO_LEN)
        });
        let (plain, got) = session::open(&key(), &buf[..n], COMMAND_LEN).expect("tagged");
        assert_eq!(got, ids, "the command is bound to the session");
        CommandDatagram::decode(plain).unwrap().seq
    };
    let s1 = open_session(1111);
    let mut replay = Vec::new();
    for k in 0..4 {
        assert_eq!(answer(k, s1, &mut buf), k);
        replay.push(sealed_zeta(k, 0, s1));
    }
    replay.push(sealed_zeta(4, FLAG_END_OF_RUN, s1)); // the end of that run
                                                      // the bridge restarts (a new nonce); after a silence the controller says hello again
    std::thread::sleep(Duration::from_millis(120));
    let s2 = open_session(2222);
    assert_ne!(s2.controller, s1.controller, "a fresh controller nonce");
    assert_eq!(answer(0, s2, &mut buf), 0);
    // the earlier session's samples, its end of run and its seq 0 are not obeyed
    for d in &replay {
        bridge.send_to(d, addr).unwrap();
    }
    assert_eq!(
        answer(1, s2, &mut buf),
        1,
        "still in session 2, not reset, not ended"
    );
    // within session 2, a replayed lower seq is stale too
    bridge.send_to(&sealed_zeta(0, 0, s2), addr).unwrap();
    assert_eq!(answer(2, s2, &mut buf), 2);
    bridge
        .send_to(&sealed_zeta(3, FLAG_END_OF_RUN, s2), addr)
        .unwrap();
    let c = json(
        &wait_output(ctrl, Duration::from_secs(20)),
        "levsim-controller",
    );
    println!("controller: {c}");
    assert_eq!(c["runs"], 2, "two sessions, no replayed new run: {c}");
    assert_eq!(c["answered"], 8, "{c}");
    assert!(c["stale"].as_u64().unwrap() > replay.len() as u64, "{c}");
}

/// A foreign process's iceoryx2 node (signals left to the test).
fn foreign_node() -> iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service> {
    use iceoryx2::prelude::*;
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node")
}

/// The service of topic `T` as a foreign process opens it (or creates it first): levsim's
/// settings except `alter`.
fn foreign_service<T: levsim::ipc::services::Topic>(
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    inst: &str,
    alter: impl Fn(&mut levsim::ipc::services::ServiceSettings),
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    iceoryx2::prelude::ipc::Service,
    T::Payload,
    (),
>
where
    T::Payload: 'static,
{
    use iceoryx2::prelude::*;
    let mut s = T::settings();
    alter(&mut s);
    let name = levsim::ipc::services::service_name(inst, T::NAME);
    node.service_builder(&ServiceName::new(&name).unwrap())
        .publish_subscribe::<T::Payload>()
        .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
        .history_size(s.history_size)
        .max_publishers(s.max_publishers)
        .max_subscribers(s.max_subscribers)
        .max_nodes(s.max_nodes)
        .enable_safe_overflow(true)
        .open_or_create()
        .expect("the foreign process's service")
}

/// The one-line refusal of a levsim process started on a pre-created service.
fn assert_refused(out: &std::process::Output, service: &str, differ: &str) {
    let stderr = text(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "{service} was created by another process with other limits: {differ}"
        )),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn services_created_first_with_other_limits_are_refused() {
    use levsim::ipc::services::{Controller, Events, PlantConfig, Status, Truth, Zeta, U};
    let node = foreign_node();
    let plant = |inst: &str| {
        bin("levsim-plant")
            .args([
                "--instance",
                inst,
                "--lockstep",
                "--duration",
                "0.01",
                "--quiet",
            ])
            .output()
            .unwrap()
    };
    let controller = |inst: &str| {
        bin("levsim-controller")
            .args(["--instance", inst, "--quiet", "--watchdog", "1"])
            .output()
            .unwrap()
    };
    // u with room for two publishers: a second controller (or the foreign one) beside the real one
    let inst = instance("precreated_u");
    let _svc = foreign_service::<U>(&node, &inst, |s| s.max_publishers = 2);
    let u = format!("levsim/{inst}/u");
    assert_refused(&plant(&inst), &u, "max_publishers 2 (levsim: 1)");
    assert_refused(&controller(&inst), &u, "max_publishers 2 (levsim: 1)");
    // every other service of the plant (and the controller's telemetry), one limit changed
    macro_rules! refused {
        ($topic:ty, $alter:expr, $differ:literal) => {{
            let name = <$topic as levsim::ipc::services::Topic>::NAME;
            let inst = instance(&format!("precreated_{name}"));
            let _svc = foreign_service::<$topic>(&node, &inst, $alter);
            let out = if name == "controller" {
                controller(&inst)
            } else {
                plant(&inst)
            };
            assert_refused(&out, &format!("levsim/{inst}/{name}"), $differ);
        }};
    }
    refused!(
        Zeta,
        |s| s.max_subscribers = 9,
        "max_subscribers 9 (levsim: 8)"
    );
    refused!(Truth, |s| s.history_size = 3, "history_size 3 (levsim: 0)");
    refused!(Status, |s| s.max_nodes = 21, "max_nodes 21 (levsim: 20)");
    refused!(
        Events,
        |s| s.subscriber_max_buffer_size = 512,
        "subscriber_max_buffer_size 512 (levsim: 256)"
    );
    refused!(
        Controller,
        |s| s.max_publishers = 3,
        "max_publishers 3 (levsim: 2)"
    );
    refused!(
        PlantConfig,
        |s| s.history_size = 2,
        "history_size 2 (levsim: 1)"
    );
}

#[test]
fn the_controller_takes_zeta_only_from_the_plants_publisher() {
    let inst = instance("foreign_zeta");
    let rec_file = TempFile(temp_path("foreign_zeta", "mcap"));
    let recorder = spawn_recorder(&inst, &rec_file.0);
    let plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--lockstep",
            "--wait-recorder",
            "--min-subscribers",
            "2",
            "--duration",
            "10",
            "--json",
            "--quiet",
        ],
    );
    let ctrl = spawn(
        "levsim-controller",
        &["--instance", &inst, "--json", "--quiet"],
    );
    let mut status = StatusWatch::open(&inst);
    let mut plant = Watched::new(plant, "levsim-plant");
    status.wait_for(&mut plant.child, "levsim-plant", "the loop running", |s| {
        s.tick > 500
    });
    // a foreign process joins zeta (the contract's second publisher slot) and sends 50 new
    // runs and an end of run
    let node = foreign_node();
    let svc = foreign_service::<Zeta>(&node, &inst, |_| {});
    let rogue = svc
        .publisher_builder()
        .create()
        .expect("a second ζ publisher");
    for k in 0..51u64 {
        let end = if k == 50 { FLAG_END_OF_RUN } else { 0 };
        rogue
            .send_copy(SensorSample {
                seq: 0,
                t_ns: 0,
                zeta: [0.0; 6],
                flags: end,
            })
            .expect("send");
        std::thread::sleep(Duration::from_millis(2));
    }
    let p = json(&plant.finish(Duration::from_secs(120)), "levsim-plant");
    let c = json(
        &wait_output(ctrl, Duration::from_secs(30)),
        "levsim-controller",
    );
    println!("plant: {p}\ncontroller: {c}");
    assert_eq!(c["runs"], 1, "no foreign new run: {c}");
    assert_eq!(
        c["stale"], 51,
        "every foreign sample refused and counted: {c}"
    );
    assert_eq!(p["counters"]["missed_commands"], 0, "{p}");
    assert_eq!(p["levitation_lost_at_s"], serde_json::Value::Null, "{p}");
    assert_eq!(p["interrupted"], false, "{p}");
    assert_eq!(
        c["plant_interrupted"], false,
        "the rogue's end of run not obeyed: {c}"
    );
    // the recorder too: only the plant's ζ recorded, the rogue's counted
    let rec = finish_recording(recorder, &rec_file.0);
    assert!(
        rec.zeta.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "the plant's ζ only"
    );
    assert_eq!(
        rec.metadata["levsim.end"]
            .get("foreign_zeta_refused")
            .map(String::as_str),
        Some("51")
    );
}

#[test]
fn a_full_disk_is_named_when_a_recording_is_written() {
    use levsim::record::writer::{RecordWriter, WriterOptions};
    use std::collections::BTreeMap;
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full");
    let write = || -> Result<(), levsim::record::RecordError> {
        let mut w = RecordWriter::new(
            std::io::BufWriter::new(full),
            "rec.mcap".into(),
            &WriterOptions::default(),
            &BTreeMap::new(),
            &[],
        )?;
        for seq in 0..50_000 {
            w.write_zeta(&SensorSample {
                seq,
                t_ns: seq * 200_000,
                zeta: [seq as f64; 6],
                flags: 0,
            })?;
        }
        w.finish(BTreeMap::new()).map(|_| ())
    };
    let e = write()
        .expect_err("nothing fits on a full disk")
        .to_string();
    assert!(e.starts_with("rec.mcap: "), "{e}");
    assert!(
        e.contains("the disk is full (No space left on device"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
}

#[test]
fn fifos_devices_and_oversized_inputs_are_refused_at_once() {
    let fifo = temp_path("fifo", "mcap");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let _fifo = TempFile(fifo.clone());
    let f = fifo.to_str().unwrap();
    let excitation = TempFile(temp_path("huge_excitation", "toml"));
    std::fs::write(
        &excitation.0,
        "[excitation]\nenabled = true\nlines = 100000\nperiod_samples = 3000000\n",
    )
    .unwrap();
    let long_array = TempFile(temp_path("long_array", "toml"));
    std::fs::write(
        &long_array.0,
        "[realism.mismatch]\nu_gain = [0.0, 0.0, 0.0, 0.0, 5.0]\n",
    )
    .unwrap();
    let wide = TempFile(temp_path("wide_uncertainty", "toml"));
    std::fs::write(
        &wide.0,
        "[uncertainty]\ngap = { dist = \"uniform\", width = 1e308 }\n",
    )
    .unwrap();
    let (ex, la, wi) = (
        excitation.0.to_str().unwrap(),
        long_array.0.to_str().unwrap(),
        wide.0.to_str().unwrap(),
    );
    let inst = instance("refused_at_once");
    let cases: [(&str, Vec<&str>, &str); 10] = [
        ("levsim", vec!["info", f], "a FIFO, not a regular file"),
        (
            "levsim",
            vec!["plot", "-o", "/tmp/x.png", f],
            "a FIFO, not a regular file",
        ),
        (
            "levsim-replay",
            vec!["--resimulate", f],
            "a FIFO, not a regular file",
        ),
        (
            "levsim",
            vec!["model", "--config", f],
            "a FIFO, not a regular file",
        ),
        (
            "levsim-bridge",
            vec!["--instance", &inst, "--key-file", f],
            "a FIFO, not a regular file",
        ),
        (
            "levsim-bridge",
            vec!["--instance", &inst, "--key-file", "/dev/zero"],
            "a character device, not a regular file",
        ),
        (
            "levsim-controller",
            vec!["--instance", &inst, "--config", ex],
            "300000000000 cosines",
        ),
        (
            "levsim",
            vec!["model", "--config", la],
            "key realism.mismatch.u_gain: 5 entries, expected 4",
        ),
        (
            "levsim",
            vec!["model", "--config", wi],
            "deviations up to 1e308 are too large",
        ),
        (
            "levsim-plant",
            vec!["--instance", &inst, "--cpu", "9999"],
            "must be a CPU of this machine",
        ),
    ];
    for (program, args, want) in cases {
        let started = std::time::Instant::now();
        let out = bin(program).args(&args).output().unwrap();
        let took = started.elapsed();
        let stderr = text(&out.stderr);
        println!(
            "{program} {args:?}: {:?} in {took:?}: {}",
            out.status.code(),
            stderr.trim()
        );
        assert!(!out.status.success(), "{program} {args:?}");
        assert!(stderr.contains(want), "{program} {args:?}: {stderr}");
        assert_eq!(
            stderr.trim().lines().count(),
            1,
            "{program} {args:?}: one line: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        // (a bound on a hang, not a speed figure: each refusal is immediate)
        assert!(
            took < Duration::from_secs(20),
            "{program} {args:?} took {took:?}"
        );
    }
}
