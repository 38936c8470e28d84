//! Swapping in a foreign controller (issue 5): the UDP bridge with malformed datagrams, the
//! reference controller over UDP in lockstep and in real time, and the Python controller.
//! Every test uses its own instance and its own UDP ports.
mod common;
use common::*;
use levsim::bridge::datagram::{CommandDatagram, SensorDatagram, COMMAND_MAGIC};
use levsim::ipc::messages::{SensorSample, FLAG_END_OF_RUN};
use levsim::ipc::services::{Ipc, Sub, Truth, Zeta, U};
use std::net::{SocketAddr, UdpSocket};
use std::process::Child;
use std::time::{Duration, Instant};

/// A loopback address with a port that was free a moment ago.
fn free_port() -> SocketAddr {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap()
}

/// Wait until some process has bound `addr` (our own bind attempt fails).
fn wait_bound(addr: SocketAddr, child: &mut Child) {
    let end = Instant::now() + Duration::from_secs(60);
    while UdpSocket::bind(addr).is_ok() {
        if let Ok(Some(st)) = child.try_wait() {
            panic!("the process ended ({st}) before binding {addr}");
        }
        assert!(Instant::now() < end, "nobody bound {addr}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn json(out: &std::process::Output, what: &str) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{what} failed ({}): {}",
        out.status,
        text(&out.stderr)
    );
    let stdout = text(&out.stdout);
    let line = stdout.lines().last().unwrap_or("");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{what} JSON {e}: {stdout:?}"))
}

/// z (m) of every truth sample seen while `plant` runs: (seq, z).
fn collect_z(truth: &Sub<Truth>, plant: &mut Child, timeout: Duration) -> Vec<(u64, f64)> {
    let mut z = Vec::new();
    let end = Instant::now() + timeout;
    loop {
        truth.drain(|t| z.push((t.seq, t.q[2]))).unwrap();
        if let Ok(Some(_)) = plant.try_wait() {
            truth.drain(|t| z.push((t.seq, t.q[2]))).unwrap();
            return z;
        }
        assert!(Instant::now() < end, "the plant did not finish in time");
        std::thread::sleep(Duration::from_millis(3));
    }
}

/// Levitated: every seen |z| < 5 µm; and when `settled`, the last |z| < 0.1 µm.
fn assert_levitated(z: &[(u64, f64)], ticks: u64, settled: bool) {
    assert!(!z.is_empty(), "no truth samples");
    let max = z.iter().map(|s| s.1.abs()).fold(0.0, f64::max);
    let last = z.last().unwrap();
    println!(
        "truth: {} samples seen, max |z| {:.3} µm, final |z| {:.4} µm (seq {})",
        z.len(),
        max * 1e6,
        last.1.abs() * 1e6,
        last.0
    );
    assert_eq!(last.0, ticks - 1, "the last tick was seen");
    assert!(
        z.len() as u64 > ticks * 8 / 10,
        "too few truth samples seen: {}",
        z.len()
    );
    assert!(max < 5e-6, "max |z| = {max} m");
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
    let bind = free_port();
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
    assert_eq!(s["dropped_total"], 12);
    assert_eq!(s["end_of_run"], true);
    assert_eq!(s["end_unanswered"], false);
}

fn bridge_alive(child: &Child) -> bool {
    // SAFETY: kill(pid, 0) only checks that our child exists.
    unsafe { libc::kill(child.id() as i32, 0) == 0 }
}

/// Plant ⇄ bridge ⇄ UDP ⇄ `levsim-controller --udp`; returns (plant, bridge) summaries and z.
fn closed_loop_over_udp(
    test: &str,
    plant_args: &[&str],
    ticks: u64,
) -> (serde_json::Value, serde_json::Value, Vec<(u64, f64)>) {
    let inst = instance(test);
    let ipc = Ipc::new(&inst, "test").unwrap();
    let truth = ipc.subscriber::<Truth>().unwrap();
    let (bind, peer) = (free_port(), free_port());
    let (bind_s, peer_s) = (bind.to_string(), peer.to_string());
    let mut ctrl = spawn(
        "levsim-controller",
        &["--instance", &inst, "--udp", &peer_s, "--json", "--quiet"],
    );
    // in lockstep a ζ sent before the controller listens would be lost
    wait_bound(peer, &mut ctrl);
    let bridge = spawn(
        "levsim-bridge",
        &[
            "--instance",
            &inst,
            "--bind",
            &bind_s,
            "--peer",
            &peer_s,
            "--json",
        ],
    );
    let mut args = vec!["--instance", &inst, "--json", "--quiet"];
    args.extend_from_slice(plant_args);
    let mut plant = spawn("levsim-plant", &args);
    let z = collect_z(&truth, &mut plant, Duration::from_secs(120));
    let p = json(&wait_output(plant, Duration::from_secs(10)), "levsim-plant");
    let b_out = wait_output(bridge, Duration::from_secs(10));
    let b = json(&b_out, "levsim-bridge");
    let c = json(
        &wait_output(ctrl, Duration::from_secs(10)),
        "levsim-controller",
    );
    println!("plant: {p}\nbridge: {b}\ncontroller: {c}");
    println!("bridge stderr: {}", text(&b_out.stderr));
    assert_eq!(p["counters"]["ticks"], ticks);
    assert_eq!(p["touched"], false);
    assert_eq!(b["dropped_total"], 0);
    assert_eq!(b["end_of_run"], true);
    assert_eq!(c["answered"], b["forwarded"]);
    (p, b, z)
}

#[test]
fn the_reference_controller_over_udp_is_stable_in_lockstep() {
    let _serial = serial();
    let (p, b, z) =
        closed_loop_over_udp("udp_lockstep", &["--lockstep", "--duration", "6"], 30_000);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert_eq!(b["forwarded"], 30_000);
    assert_eq!(b["published"], 30_000);
    assert_eq!(b["end_unanswered"], false);
    println!(
        "UDP RTT (lockstep): p50 {} µs, p99 {} µs, max {} µs",
        b["rtt_us"]["p50"], b["rtt_us"]["p99"], b["rtt_us"]["max"]
    );
    assert_levitated(&z, 30_000, true);
}

#[test]
fn the_reference_controller_over_udp_is_stable_in_real_time() {
    let _serial = serial();
    let (p, b, z) = closed_loop_over_udp("udp_realtime", &["--duration", "3"], 15_000);
    let c = &p["counters"];
    println!(
        "real time over UDP: missed {}, overruns {}, late {}; plant turnaround p50 {} µs p99 {} µs; UDP RTT p50 {} µs p99 {} µs max {} µs",
        c["missed_commands"], c["overruns"], c["late_commands"], p["rtt_us"]["p50"], p["rtt_us"]["p99"],
        b["rtt_us"]["p50"], b["rtt_us"]["p99"], b["rtt_us"]["max"]
    );
    // most commands make the 150 µs deadline; on a loaded, shared 2-core machine several %
    // miss (counted, the previous command held), so only a gross failure is asserted here
    assert!(
        c["missed_commands"].as_u64().unwrap() < 15_000 / 2,
        "missed {}",
        c["missed_commands"]
    );
    assert_levitated(&z, 15_000, false);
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
        println!(
            "SKIPPED: python3 cannot import iceoryx2 (python3 -m pip install iceoryx2==0.10.0)"
        );
        return;
    }
    let _serial = serial();
    let inst = instance("python_ctrl");
    let model = TempFile(temp_path("python_model", "json"));
    let out = bin("levsim")
        .args(["model", "--export"])
        .arg(&model.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let ipc = Ipc::new(&inst, "test").unwrap();
    let truth = ipc.subscriber::<Truth>().unwrap();
    let mut plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--lockstep",
            "--duration",
            "6",
            "--liveness-timeout",
            "30",
            "--json",
            "--quiet",
        ],
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/python_controller.py");
    let py = std::process::Command::new("python3")
        .arg(script)
        .args(["--instance", &inst, "--model"])
        .arg(&model.0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let z = collect_z(&truth, &mut plant, Duration::from_secs(300));
    let p = json(&wait_output(plant, Duration::from_secs(10)), "levsim-plant");
    let py = wait_output(py, Duration::from_secs(30));
    println!("plant: {p}\npython: {}", text(&py.stderr));
    assert!(py.status.success(), "python: {}", text(&py.stderr));
    assert_eq!(p["counters"]["ticks"], 30_000);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert_eq!(p["counters"]["rejected_commands"], 0);
    assert_eq!(p["touched"], false);
    // the pulses moved the disk visibly
    let peak = z.iter().map(|s| s.1.abs()).fold(0.0, f64::max);
    assert!(peak > 1e-7, "the z pulse shows: peak {peak}");
    assert_levitated(&z, 30_000, true);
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
