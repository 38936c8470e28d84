//! Swapping in a foreign controller: the UDP bridge with malformed datagrams, the
//! reference controller over UDP in lockstep and in real time, and the Python controller.
//! Every test uses its own instance and its own UDP ports.
mod common;
use common::*;
use levsim::bridge::datagram::{CommandDatagram, SensorDatagram, COMMAND_MAGIC};
use levsim::ipc::messages::{SensorSample, FLAG_END_OF_RUN, FLAG_LEVITATION_LOST};
use levsim::ipc::services::{Ipc, Zeta, U};
use levsim::record::reader::Recording;
use std::net::{SocketAddr, UdpSocket};
use std::process::Child;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn json(out: &std::process::Output, what: &str) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{what} failed ({}): {}",
        out.status,
        text(&out.stderr)
    );
    json_line(out, what)
}

/// The last line of a program's stdout, parsed as JSON, whatever its exit status.
fn json_line(out: &std::process::Output, what: &str) -> serde_json::Value {
    let stdout = text(&out.stdout);
    let line = stdout.lines().last().unwrap_or("");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{what} JSON {e}: {stdout:?}"))
}

/// Levitated: every |z| < 5 µm, no NaN, every tick in the recording; and when `settled`,
/// the last |z| < 0.1 µm.
fn assert_levitated(r: &Recording, ticks: u64, settled: bool) {
    let z: Vec<(u64, f64)> = r.truth.iter().map(|t| (t.seq, t.q[2])).collect();
    assert_eq!(z.len() as u64, ticks, "every tick is in the recording");
    assert!(r.truth.iter().all(|t| t.q.iter().all(|v| v.is_finite())));
    let max = z.iter().map(|s| s.1.abs()).fold(0.0, f64::max);
    let last = z.last().unwrap();
    println!(
        "truth: {} samples, max |z| {:.3} µm, final |z| {:.4} µm (seq {})",
        z.len(),
        max * 1e6,
        last.1.abs() * 1e6,
        last.0
    );
    assert_eq!(last.0, ticks - 1, "the last tick was recorded");
    assert!(max < 5e-6, "max |z| = {max} m");
    assert!(
        r.truth.iter().all(|t| t.flags & FLAG_LEVITATION_LOST == 0),
        "levitation held"
    );
    if settled {
        assert!(last.1.abs() < 1e-7, "final |z| = {} m", last.1);
    }
}

fn recv_sensor(sock: &UdpSocket) -> (SensorDatagram, SocketAddr) {
    let mut buf = [0u8; 256];
    let (n, from) = sock
        .recv_from(&mut buf)
        .expect("a ζ datagram from the bridge");
    (SensorDatagram::decode(&buf[..n]).expect("valid"), from)
}

fn command(seq: u64, u: [f64; 4]) -> Vec<u8> {
    CommandDatagram { seq, u }.encode().to_vec()
}

#[test]
fn the_bridge_drops_and_counts_malformed_datagrams_and_keeps_forwarding() {
    let _serial = serial();
    let inst = instance("bridge_malformed");
    let ipc = Ipc::new(&inst, "test").unwrap();
    let zeta = ipc.publisher::<Zeta>().unwrap();
    let u = ipc.subscriber::<U>().unwrap();
    let ctl = UdpSocket::bind("127.0.0.1:0").unwrap();
    ctl.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let peer = ctl.local_addr().unwrap();
    let bind = free_udp_addr();
    let bridge = spawn(
        "levsim-bridge",
        &[
            "--instance",
            &inst,
            "--bind",
            &bind.to_string(),
            "--peer",
            &peer.to_string(),
            "--report",
            "0",
            "--json",
        ],
    );
    assert!(zeta
        .wait_for_subscribers(1, Duration::from_secs(20), || false)
        .unwrap());
    assert!(u
        .wait_for_publishers(1, Duration::from_secs(20), || false)
        .unwrap());
    let sample = |seq: u64, flags: u32| SensorSample {
        seq,
        t_ns: seq * 200_000,
        zeta: [0.1 * seq as f64, 1.0, -2.0, 3.5, 1e-9, -0.0],
        flags,
    };
    for seq in 0..5 {
        zeta.send(&sample(seq, 0)).unwrap();
    }
    for seq in 0..5 {
        let (d, from) = recv_sensor(&ctl);
        assert_eq!(from, bind, "ζ datagrams come from the bind address");
        assert_eq!(SensorSample::from(&d), sample(seq, 0));
    }
    let good = [1.5, 1.6, 1.7, 1.8];
    let mut wrong_magic = command(3, good);
    wrong_magic[0..4].copy_from_slice(&(COMMAND_MAGIC + 1).to_le_bytes());
    let sensor_bytes = SensorDatagram::from(&sample(3, 0)).encode().to_vec();
    let malformed: Vec<(&str, Vec<u8>)> = vec![
        ("empty", vec![]),
        ("43 bytes", command(3, good)[..43].to_vec()),
        ("45 bytes", [command(3, good), vec![0]].concat()),
        ("a ζ datagram", sensor_bytes),
        ("wrong magic", wrong_magic),
        ("NaN", command(3, [1.0, f64::NAN, 1.0, 1.0])),
        ("+Inf", command(3, [1.0, 1.0, 1.0, f64::INFINITY])),
        ("-Inf", command(3, [f64::NEG_INFINITY, 1.0, 1.0, 1.0])),
        ("valid 2", command(2, good)),
        ("duplicate 2", command(2, good)),
        ("stale 1", command(1, good)),
        ("unknown 99", command(99, good)),
        ("valid 4", command(4, good)),
        ("stale 3", command(3, good)),
    ];
    for (_, b) in &malformed {
        ctl.send_to(b, bind).unwrap();
    }
    // a well-formed command from anyone but the peer is never published
    let rogue = UdpSocket::bind("127.0.0.1:0").unwrap();
    rogue
        .send_to(&command(4, [9.5, 9.5, -9.5, -9.5]), bind)
        .unwrap();
    let mut got = Vec::new();
    let end = Instant::now() + Duration::from_secs(5);
    while got.len() < 2 && Instant::now() < end {
        u.wait(Duration::from_millis(50)).unwrap();
        u.drain_into(&mut got).unwrap();
    }
    std::thread::sleep(Duration::from_millis(100));
    u.drain_into(&mut got).unwrap();
    assert_eq!(
        got.iter().map(|c| (c.seq, c.u)).collect::<Vec<_>>(),
        vec![(2, good), (4, good)],
        "only the valid commands are published"
    );
    // still running and forwarding: the end of the run goes through and is answered
    assert!(bridge_alive(&bridge), "the bridge is still running");
    zeta.send(&sample(5, FLAG_END_OF_RUN)).unwrap();
    let (d, _) = recv_sensor(&ctl);
    assert_eq!(d.seq, 5);
    assert_eq!(d.flags, FLAG_END_OF_RUN);
    ctl.send_to(&command(5, good), bind).unwrap();
    let out = wait_output(bridge, Duration::from_secs(10));
    let s = json(&out, "levsim-bridge");
    println!("bridge summary: {s}");
    assert!(!text(&out.stderr).contains("panicked"));
    assert_eq!(s["forwarded"], 6);
    assert_eq!(s["published"], 3);
    let d = &s["dropped"];
    assert_eq!(d["wrong_size"], 4, "{d}");
    assert_eq!(d["wrong_magic"], 1, "{d}");
    assert_eq!(d["non_finite"], 3, "{d}");
    assert_eq!(d["stale_seq"], 3, "{d}");
    assert_eq!(d["unknown_seq"], 1, "{d}");
    assert_eq!(d["foreign_source"], 1, "{d}");
    assert_eq!(s["dropped_total"], 13);
    assert_eq!(s["end_of_run"], true);
    assert_eq!(s["end_unanswered"], false);
}

fn bridge_alive(child: &Child) -> bool {
    // SAFETY: kill(pid, 0) only checks that our child exists.
    unsafe { libc::kill(child.id() as i32, 0) == 0 }
}

/// A UDP relay standing between the bridge and the controller, as a lossy network would:
/// it drops the ζ datagram with seq `drop_seq` the first time it passes.
struct LossyLink {
    /// Where the bridge sends ζ (the bridge's `--peer`).
    addr: SocketAddr,
    dropped: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl LossyLink {
    fn new(bridge: SocketAddr, controller: SocketAddr, drop_seq: u64) -> Self {
        let a = UdpSocket::bind("127.0.0.1:0").unwrap();
        let b = UdpSocket::bind("127.0.0.1:0").unwrap();
        for s in [&a, &b] {
            s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        }
        let addr = a.local_addr().unwrap();
        let (a2, b2) = (a.try_clone().unwrap(), b.try_clone().unwrap());
        let dropped = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, st1, st2) = (dropped.clone(), stop.clone(), stop.clone());
        let down = std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            while !st1.load(Ordering::Relaxed) {
                let Ok((n, _)) = a.recv_from(&mut buf) else {
                    continue;
                };
                let seq = SensorDatagram::decode(&buf[..n]).map(|s| s.seq).ok();
                if seq == Some(drop_seq) && d.load(Ordering::Relaxed) == 0 {
                    d.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let _ = b.send_to(&buf[..n], controller);
            }
        });
        let up = std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            while !st2.load(Ordering::Relaxed) {
                if let Ok((n, _)) = b2.recv_from(&mut buf) {
                    let _ = a2.send_to(&buf[..n], bridge);
                }
            }
        });
        Self {
            addr,
            dropped,
            stop,
            threads: vec![down, up],
        }
    }
}

impl Drop for LossyLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// What one closed loop over UDP gave.
struct UdpRun {
    plant: serde_json::Value,
    bridge: serde_json::Value,
    controller: serde_json::Value,
    recording: Recording,
    dropped_by_link: u64,
}

/// Plant ⇄ bridge ⇄ UDP ⇄ `levsim-controller --udp`, started in the natural order (bridge,
/// plant, then the controller, as a DSP that boots last), recorded by a levsim-recorder.
/// With `drop_seq`, a lossy link between bridge and controller drops that ζ once.
fn closed_loop_over_udp(
    test: &str,
    plant_args: &[&str],
    drop_seq: Option<u64>,
    key_file: Option<&str>,
) -> UdpRun {
    let inst = instance(test);
    let rec_file = TempFile(temp_path(test, "mcap"));
    let (bind, ctrl_addr) = (free_udp_addr(), free_udp_addr());
    let link = drop_seq.map(|k| LossyLink::new(bind, ctrl_addr, k));
    let peer = link.as_ref().map_or(ctrl_addr, |l| l.addr);
    let (bind_s, peer_s, ctrl_s) = (bind.to_string(), peer.to_string(), ctrl_addr.to_string());
    let recorder = spawn_recorder(&inst, &rec_file.0);
    let key_args: Vec<&str> = key_file.map_or(vec![], |k| vec!["--key-file", k]);
    let mut bridge_args = vec![
        "--instance",
        &inst,
        "--bind",
        &bind_s,
        "--peer",
        &peer_s,
        "--json",
    ];
    bridge_args.extend(&key_args);
    let bridge = spawn("levsim-bridge", &bridge_args);
    let args = plant_cli(&inst, "2", plant_args);
    let plant = spawn("levsim-plant", &args);
    let mut ctrl_args = vec!["--instance", &inst, "--udp", &ctrl_s, "--json", "--quiet"];
    ctrl_args.extend(&key_args);
    // a keyed link names its peer: the bridge
    if key_file.is_some() {
        assert!(link.is_none(), "a keyed run goes straight to the bridge");
        ctrl_args.extend(["--udp-peer", &bind_s]);
    }
    let ctrl = spawn("levsim-controller", &ctrl_args);
    let p = json(
        &wait_output(plant, Duration::from_secs(180)),
        "levsim-plant",
    );
    let b_out = wait_output(bridge, Duration::from_secs(20));
    let b = json(&b_out, "levsim-bridge");
    let c = json(
        &wait_output(ctrl, Duration::from_secs(20)),
        "levsim-controller",
    );
    let recording = finish_recording(recorder, &rec_file.0);
    println!("plant: {p}\nbridge: {b}\ncontroller: {c}");
    println!("bridge stderr: {}", text(&b_out.stderr));
    assert_every_tick_accounted(&p);
    assert_eq!(p["touched"], false);
    assert_eq!(p["levitation_lost_at_s"], serde_json::Value::Null);
    let n = |v: &serde_json::Value| v.as_u64().unwrap();
    // nothing is dropped but duplicate answers: a re-sent ζ (a stall longer than the
    // re-send interval, or a lost datagram) is answered again, and the second answer is
    // stale
    let d = &b["dropped"];
    assert_eq!(n(&b["dropped_total"]), n(&d["stale_seq"]), "{d}");
    assert!(n(&d["stale_seq"]) <= n(&b["resent"]), "{b}");
    assert_eq!(b["end_of_run"], true);
    // the controller steps once per ζ it gets, and answers re-sends without stepping
    assert!(n(&c["answered"]) <= n(&b["forwarded"]));
    assert!(n(&b["published"]) <= n(&c["answered"]) + n(&c["repeated"]));
    UdpRun {
        plant: p,
        bridge: b,
        controller: c,
        recording,
        dropped_by_link: link.map_or(0, |l| l.dropped.load(Ordering::Relaxed)),
    }
}

#[test]
fn the_reference_controller_over_udp_is_stable_in_lockstep_and_starts_after_the_bridge() {
    let _serial = serial();
    let r = closed_loop_over_udp(
        "udp_lockstep",
        &["--lockstep", "--duration", "6"],
        None,
        None,
    );
    let (p, b, c) = (&r.plant, &r.bridge, &r.controller);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert_eq!(p["counters"]["ticks"], 30_000);
    assert_eq!(b["forwarded"], 30_000);
    assert_eq!(b["published"], 30_000);
    assert_eq!(c["answered"], 30_000, "stepped exactly once per tick");
    assert_eq!(b["end_unanswered"], false);
    println!(
        "UDP RTT (lockstep): p50 {} µs, p99 {} µs, max {} µs; re-sent {}",
        b["rtt_us"]["p50"], b["rtt_us"]["p99"], b["rtt_us"]["max"], b["resent"]
    );
    assert_levitated(&r.recording, 30_000, true);
}

#[test]
fn a_zeta_datagram_lost_in_lockstep_is_re_sent_and_the_run_completes() {
    let _serial = serial();
    let r = closed_loop_over_udp(
        "udp_loss",
        &["--lockstep", "--duration", "2"],
        Some(5000),
        None,
    );
    let (p, b, c) = (&r.plant, &r.bridge, &r.controller);
    assert_eq!(r.dropped_by_link, 1, "the link dropped one datagram");
    assert_eq!(p["counters"]["ticks"], 10_000);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert!(b["resent"].as_u64().unwrap() >= 1, "re-sent: {b}");
    assert_eq!(b["published"], 10_000);
    assert_eq!(c["answered"], 10_000, "the controller never stepped twice");
    assert_levitated(&r.recording, 10_000, false);
}

#[test]
fn the_reference_controller_over_udp_in_real_time_accounts_for_every_tick() {
    let _serial = serial();
    let r = closed_loop_over_udp("udp_realtime", &["--duration", "3"], None, None);
    let c = &r.plant["counters"];
    println!(
        "real time over UDP: answered {}, missed {}, late {}, overruns {}; plant turnaround p50 {} µs p99 {} µs; UDP RTT p50 {} µs p99 {} µs max {} µs",
        c["answered_commands"], c["missed_commands"], c["late_commands"], c["overruns"],
        r.plant["rtt_us"]["p50"], r.plant["rtt_us"]["p99"],
        r.bridge["rtt_us"]["p50"], r.bridge["rtt_us"]["p99"], r.bridge["rtt_us"]["max"]
    );
    // how many commands make the deadline depends on the machine (a `levsim bench`
    // figure); what must hold anywhere: every tick accounted, every sample recorded, the
    // disk levitated under the hold policy
    assert_eq!(c["ticks"], 15_000);
    assert_levitated(&r.recording, 15_000, false);
}

fn python_has_iceoryx2() -> bool {
    std::process::Command::new("python3")
        .args(["-c", "import iceoryx2"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn the_python_controller_keeps_the_disk_levitated_through_the_pulse_experiment() {
    if !python_has_iceoryx2() {
        oracle_missing(
            "the Python iceoryx2 package",
            "python3 -m pip install iceoryx2==0.10.0",
        );
        return;
    }
    let _serial = serial();
    let inst = instance("python_ctrl");
    let model = export_model("python_ctrl");
    let rec_file = TempFile(temp_path("python_ctrl", "mcap"));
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
            "6",
            "--liveness-timeout",
            "30",
            "--json",
            "--quiet",
        ],
    );
    let py = spawn_python_controller(&model.0, &["--instance", &inst]);
    let p = json(
        &wait_output(plant, Duration::from_secs(300)),
        "levsim-plant",
    );
    let r = finish_recording(recorder, &rec_file.0);
    let py = wait_output(py, Duration::from_secs(30));
    println!("plant: {p}\npython: {}", text(&py.stderr));
    assert!(py.status.success(), "python: {}", text(&py.stderr));
    assert_eq!(p["counters"]["ticks"], 30_000);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert_eq!(p["counters"]["rejected_commands"], 0);
    assert_eq!(p["touched"], false);
    // the pulses moved the disk visibly
    let peak = r.truth.iter().map(|t| t.q[2].abs()).fold(0.0, f64::max);
    assert!(peak > 1e-7, "the z pulse shows: peak {peak}");
    assert_levitated(&r, 30_000, true);
}

#[test]
fn the_bridge_is_refused_when_a_controller_is_already_connected() {
    let _serial = serial();
    let inst = instance("bridge_second");
    let ipc = Ipc::new(&inst, "test").unwrap();
    let _first_controller = ipc.publisher::<U>().unwrap();
    let out = bin("levsim-bridge")
        .args(["--instance", &inst, "--bind", "127.0.0.1:0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains("another controller is already connected"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// A `levsim-controller --udp` on a free port, its address, and a socket that plays its
/// bridge.
fn udp_controller(test: &str, extra: &[&str]) -> (Child, SocketAddr, UdpSocket) {
    let addr = free_udp_addr();
    let addr_s = addr.to_string();
    let inst = instance(test);
    let mut args = vec!["--instance", &inst, "--udp", &addr_s, "--quiet"];
    args.extend_from_slice(extra);
    let ctrl = spawn("levsim-controller", &args);
    (ctrl, addr, UdpSocket::bind("127.0.0.1:0").unwrap())
}

#[test]
fn a_forged_end_of_run_from_another_source_is_ignored_by_the_udp_controller() {
    let _serial = serial();
    let (ctrl, addr, bridge) = udp_controller("udp_forged", &["--json"]);
    bridge
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let zeta = |seq: u64, flags: u32| {
        SensorDatagram::from(&SensorSample {
            seq,
            t_ns: seq * 200_000,
            zeta: [-0.2; 6],
            flags,
        })
        .encode()
    };
    let answer = || {
        let mut buf = [0u8; 256];
        let (n, _) = bridge.recv_from(&mut buf).expect("an answer");
        CommandDatagram::decode(&buf[..n]).expect("a command datagram")
    };
    // the controller binds after start-up: repeat the first sample until it answers
    let end = Instant::now() + Duration::from_secs(60);
    bridge
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    loop {
        bridge.send_to(&zeta(0, 0), addr).unwrap();
        let mut buf = [0u8; 256];
        if bridge.recv_from(&mut buf).is_ok() {
            break;
        }
        assert!(Instant::now() < end, "the controller never answered");
    }
    bridge
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    bridge.send_to(&zeta(1, 0), addr).unwrap();
    assert_eq!(answer().seq, 1);
    // a stranger forges the end of the run, and a sample
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    stranger.send_to(&zeta(2, FLAG_END_OF_RUN), addr).unwrap();
    stranger.send_to(&zeta(7, 0), addr).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    // the genuine bridge goes on: its sample 2 is answered, the controller is still there
    bridge.send_to(&zeta(2, 0), addr).unwrap();
    assert_eq!(answer().seq, 2);
    // and a re-sent sample gets the same answer again, without a second step
    bridge.send_to(&zeta(2, 0), addr).unwrap();
    assert_eq!(answer().seq, 2);
    bridge.send_to(&zeta(3, FLAG_END_OF_RUN), addr).unwrap();
    assert_eq!(answer().seq, 3);
    let c = json(
        &wait_output(ctrl, Duration::from_secs(20)),
        "levsim-controller",
    );
    println!("controller: {c}");
    assert_eq!(c["foreign"], 2, "both forged datagrams dropped");
    assert_eq!(c["answered"], 4, "samples 0–3, each stepped once");
    assert!(c["repeated"].as_u64().unwrap() >= 1);
}

#[test]
fn with_a_shared_key_the_loop_runs_and_untagged_or_mis_tagged_datagrams_are_dropped() {
    let _serial = serial();
    let key = TempFile(temp_path("udp_key", "hex"));
    std::fs::write(&key.0, format!("{}\n", "3c".repeat(32))).unwrap();
    let key_s = key.0.to_str().unwrap();
    let r = closed_loop_over_udp(
        "udp_keyed",
        &["--lockstep", "--duration", "1"],
        None,
        Some(key_s),
    );
    assert_eq!(r.plant["counters"]["missed_commands"], 0);
    assert_eq!(r.bridge["published"], 5000);
    assert_eq!(r.controller["answered"], 5000);
    assert_levitated(&r.recording, 5000, false);
    // (the keyed bridge's refusals and replays: tests/trust.rs)
}

#[test]
fn a_persistent_udp_controller_starts_each_run_from_its_initial_state() {
    let _serial = serial();
    let (ctrl, addr, bridge) = udp_controller("udp_persist", &["--persist"]);
    bridge
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let zeta = |seq: u64| {
        SensorDatagram::from(&SensorSample {
            seq,
            t_ns: seq * 200_000,
            zeta: [-0.2 + 1e-3 * seq as f64; 6],
            flags: 0,
        })
        .encode()
    };
    let ask = |seq: u64| -> Option<[f64; 4]> {
        bridge.send_to(&zeta(seq), addr).unwrap();
        let mut buf = [0u8; 256];
        let (n, _) = bridge.recv_from(&mut buf).ok()?;
        let c = CommandDatagram::decode(&buf[..n]).unwrap();
        (c.seq == seq).then_some(c.u)
    };
    let end = Instant::now() + Duration::from_secs(60);
    let first = loop {
        if let Some(u) = ask(0) {
            break u;
        }
        assert!(Instant::now() < end, "the controller never answered");
    };
    for seq in 1..200 {
        assert!(ask(seq).is_some(), "seq {seq}");
    }
    // a new run (seq back to 0), the same ζ: the same answer, bit for bit
    let again = ask(0).expect("answered");
    let bits = |u: [f64; 4]| u.map(f64::to_bits);
    assert_eq!(bits(again), bits(first), "the filters were reset");
    signal(&ctrl, libc::SIGINT);
    let out = wait_output(ctrl, Duration::from_secs(10));
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// A plant that goes away mid-run (here the test's ζ publisher, dropped after three samples
/// without an end-of-run) ends the bridge's run not as planned: it says so and exits 1.
#[test]
fn the_bridge_exits_1_when_the_plant_goes_away_before_the_end_of_the_run() {
    let _serial = serial();
    let inst = instance("bridge_plant_gone");
    let ipc = Ipc::new(&inst, "test").unwrap();
    let zeta = ipc.publisher::<Zeta>().unwrap();
    let ctl = UdpSocket::bind("127.0.0.1:0").unwrap();
    ctl.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let peer = ctl.local_addr().unwrap().to_string();
    let bind = free_udp_addr().to_string();
    let bridge = spawn(
        "levsim-bridge",
        &[
            "--instance",
            &inst,
            "--bind",
            &bind,
            "--peer",
            &peer,
            "--report",
            "0",
            "--json",
        ],
    );
    assert!(zeta
        .wait_for_subscribers(1, Duration::from_secs(20), || false)
        .unwrap());
    for seq in 0..3 {
        let s = SensorSample {
            seq,
            t_ns: seq * 200_000,
            zeta: [0.0; 6],
            flags: 0,
        };
        zeta.send(&s).unwrap();
        assert_eq!(recv_sensor(&ctl).0.seq, seq, "forwarded");
    }
    drop(zeta);
    let out = wait_output(bridge, Duration::from_secs(20));
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("the plant went away before the end of the run"),
        "{err}"
    );
    assert_eq!(json_line(&out, "levsim-bridge")["plant_gone"], true);
}
