//! The live view, checked with a Foxglove client no one here wrote: the official
//! `@foxglove/ws-protocol` client (npm), run with Node (`tests/foxglove_client/client.mjs`,
//! installed by `.ci/run` with `npm ci`). It subscribes, decodes every message with the schema
//! the server advertised (protobufjs for protobuf, JSON for json) and prints a summary.
mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{bin, serial, signal, temp_path, text, wait_output, TempFile};
use serde_json::Value;

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/foxglove_client")
}

/// Whether Node and the client's packages are there (under CI=true their absence fails).
fn have_client() -> bool {
    let node = Command::new("node")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    let modules = client_dir()
        .join("node_modules/@foxglove/ws-protocol")
        .is_dir();
    if node && modules {
        return true;
    }
    common::oracle_missing(
        "the Foxglove WebSocket client (Node and @foxglove/ws-protocol)",
        "cd tests/foxglove_client && npm ci",
    );
    false
}

/// A free TCP port on the loopback interface.
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

struct Client {
    child: Child,
    out: TempFile,
}

/// Starts the client on `port`; it retries until the server is up.
fn client(test: &str, port: u16, topics: &str, stall: bool) -> Client {
    client_for(test, port, topics, stall, 120.0)
}

/// [`client`] that gives up (and disconnects) after `timeout_s`.
fn client_for(test: &str, port: u16, topics: &str, stall: bool, timeout_s: f64) -> Client {
    let out = TempFile(temp_path(test, "json"));
    let mut c = Command::new("node");
    c.arg(client_dir().join("client.mjs"))
        .arg(format!("--url=ws://127.0.0.1:{port}"))
        .arg(format!("--timeout-s={timeout_s}"))
        .arg("--out")
        .arg(&out.0);
    if stall {
        c.arg("--stall");
    } else {
        c.arg(format!("--topics={topics}"));
    }
    let child = c
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn node");
    Client { child, out }
}

impl Client {
    /// Waits for the client to end by itself (the server closed the connection).
    fn summary(self) -> Value {
        let out = wait_output(self.child, Duration::from_secs(60));
        assert!(out.status.success(), "client: {}", text(&out.stderr));
        read_json(&self.out.0)
    }

    /// Ends a client that does not end by itself (it never reads, so never sees the close).
    fn stop(self) -> Value {
        signal(&self.child, libc::SIGTERM);
        let out = wait_output(self.child, Duration::from_secs(30));
        assert!(out.status.success(), "client: {}", text(&out.stderr));
        read_json(&self.out.0)
    }
}

fn read_json(p: &Path) -> Value {
    let s = std::fs::read_to_string(p).expect("the client wrote its summary");
    serde_json::from_str(&s).expect("the summary is JSON")
}

/// `levsim run` with `args`, its JSON summary, and how long it took.
fn run(inst: &str, args: &[&str]) -> (Value, Duration) {
    let t0 = Instant::now();
    let live = args.iter().any(|a| a.starts_with("--live="));
    let out = run_end(start_run(inst, args), live);
    (out, t0.elapsed())
}

/// `levsim run` with `args`, started.
fn start_run(inst: &str, args: &[&str]) -> Child {
    bin("levsim")
        .args(["run", "--instance", inst, "--json", "--no-machine-check"])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn levsim run")
}

/// The JSON summary of a started `levsim run`, once it ended (successfully) and, when `live`,
/// said what its live view sent.
fn run_end(child: Child, live: bool) -> Value {
    let out = wait_output(child, Duration::from_secs(180));
    let err = text(&out.stderr);
    assert!(out.status.success(), "levsim run: {err}");
    assert!(
        !live || (err.contains("levsim-recorder: live view: ") && err.contains(" frames sent, ")),
        "the live view's counts: {err}"
    );
    serde_json::from_slice(&out.stdout).expect("summary JSON")
}

fn topic<'a>(s: &'a Value, t: &str) -> &'a Value {
    &s["topics"][t]
}

fn n(v: &Value, k: &str) -> u64 {
    v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"))
}

/// What every reading client must have seen: a connection the server closed at the end,
/// schema-decoded messages with increasing seq, and the run's last samples.
fn assert_saw_the_run(s: &Value, last_truth_seq: u64, last_tick: u64, max_truth: u64) {
    assert_saw_the_run_in(s, "protobuf", last_truth_seq, last_tick, max_truth);
}

fn assert_saw_the_run_in(
    s: &Value,
    encoding: &str,
    last_truth_seq: u64,
    last_tick: u64,
    max_truth: u64,
) {
    assert_eq!(s["connected"], true, "{s}");
    assert_eq!(
        s["closed"], true,
        "the server closed the connection at the end: {s}"
    );
    assert!(
        s["server_info"]["capabilities"]
            .as_array()
            .is_some_and(|c| c.iter().any(|x| x == "time")),
        "the server broadcasts time: {}",
        s["server_info"]
    );
    let truth = topic(s, "/truth");
    assert_eq!(truth["encoding"], encoding);
    assert_eq!(truth["schema_name"], "levsim.TruthSample");
    assert_eq!(n(truth, "decode_failures"), 0, "{truth}");
    assert_eq!(n(truth, "non_increasing"), 0, "seq increases: {truth}");
    let count = n(truth, "count");
    assert!(count > 0 && count <= max_truth, "{count} /truth messages");
    assert_eq!(
        n(truth, "last_seq"),
        last_truth_seq,
        "the run's last tick: {truth}"
    );
    let q = &truth["first_message"]["q"];
    assert_eq!(q.as_array().map(Vec::len), Some(5), "decoded q: {q}");
    let status = topic(s, "/status");
    assert_eq!(n(status, "decode_failures"), 0, "{status}");
    assert!(n(status, "count") > 0);
    assert_eq!(
        n(status, "non_increasing"),
        0,
        "each status once (the last tick's is the final one): {status}"
    );
    assert_eq!(
        n(status, "last_seq"),
        last_tick,
        "the final status: {status}"
    );
    // the time is the simulation's, broadcast by the server
    assert_eq!(s["time"]["last_ns"].as_u64(), Some(last_tick * 200_000));
}

/// Lockstep: a client connects before the plant starts (`--live-wait-clients`) and sees the
/// whole run at 250 Hz, decoded to the same bits as the recording.
#[test]
fn a_foxglove_client_watches_a_lockstep_run() {
    watch_a_lockstep_run("protobuf");
}

/// The same with JSON messages and JSON Schemas.
#[test]
fn a_foxglove_client_watches_a_lockstep_run_in_json() {
    watch_a_lockstep_run("json");
}

fn watch_a_lockstep_run(encoding: &str) {
    let _g = serial();
    if !have_client() {
        return;
    }
    let port = free_port();
    let name = format!("live_lockstep_{encoding}");
    let rec = TempFile(temp_path(&name, "mcap"));
    let c = client(&name, port, "/zeta,/u,/truth,/controller,/status", false);
    let live = format!("--live=127.0.0.1:{port}");
    let (sum, _) = run(
        &common::instance(&name),
        &[
            "--lockstep",
            &live,
            "--encoding",
            encoding,
            "--recorder-arg=--live-wait-clients=1",
            "--record",
            rec.0.to_str().expect("utf-8 path"),
        ],
    );
    let s = c.summary();
    let ticks = n(&sum["last_status"], "tick");
    assert_eq!(ticks, 30_000);
    // 6 s at 250 Hz: ticks 0, 20, …, 29 980
    assert_saw_the_run_in(&s, encoding, 29_980, ticks, 1_500);
    if encoding == "json" {
        assert_eq!(topic(&s, "/truth")["schema_encoding"], "jsonschema");
        assert_eq!(n(topic(&s, "/truth"), "required_violations"), 0);
    }
    // the same ticks pass on every decimated topic, /u (timed by the ζ it answers) too
    for t in ["/zeta", "/u", "/truth", "/controller"] {
        let c = topic(&s, t);
        assert!(
            n(c, "count") >= 1_350,
            "a reading client loses little: {t} {c}"
        );
        assert_eq!(
            (n(c, "first_seq"), n(c, "last_seq")),
            (0, 29_980),
            "{t} {c}"
        );
    }
    // the first live sample, decoded by protobufjs with the advertised schema, is the
    // recording's, bit for bit (JSON numbers print the shortest round-trip form)
    let first = &topic(&s, "/truth")["first_message"];
    let seq = first["seq"].as_u64().expect("seq");
    let r = levsim::record::reader::read_recording(&rec.0).expect("recording");
    let t = r.truth.iter().find(|t| t.seq == seq).expect("same seq");
    let live_q: Vec<f64> = first["q"]
        .as_array()
        .expect("q")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    let amp: Vec<f64> = first["electrode_amplitude_v"]
        .as_array()
        .expect("amplitudes")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect();
    assert_eq!(live_q, t.q.to_vec());
    assert_eq!(amp, t.electrode_amplitude_v.to_vec());
}

/// A client that subscribes to everything at the full 5 kHz and never reads: the lockstep
/// plant, which waits for the recorder, finishes; the recording is identical to a run with no
/// client at all; a reading client still sees the end.
#[test]
fn a_client_that_never_reads_stalls_nothing_in_lockstep() {
    let _g = serial();
    if !have_client() {
        return;
    }
    let quiet_rec = TempFile(temp_path("live_quiet", "mcap"));
    let (_, quiet_wall) = run(
        &common::instance("live_quiet"),
        &[
            "--lockstep",
            &format!("--live=127.0.0.1:{}", free_port()),
            "--record",
            quiet_rec.0.to_str().expect("utf-8 path"),
        ],
    );
    let port = free_port();
    let rec = TempFile(temp_path("live_stalled", "mcap"));
    let stalled = client("live_stalled_x", port, "", true);
    let reader = client("live_stalled_r", port, "/truth,/status", false);
    let (sum, wall) = run(
        &common::instance("live_stalled"),
        &[
            "--lockstep",
            &format!("--live=127.0.0.1:{port}"),
            "--live-rate-hz=5000",
            "--recorder-arg=--live-backlog=256",
            "--recorder-arg=--live-wait-clients=2",
            "--record",
            rec.0.to_str().expect("utf-8 path"),
        ],
    );
    let s = reader.summary();
    let x = stalled.stop();
    println!(
        "lockstep wall: {:.2} s without clients, {:.2} s with a stalled and a reading client",
        quiet_wall.as_secs_f64(),
        wall.as_secs_f64()
    );
    assert_eq!(x["stalled"], true, "the second client stopped reading: {x}");
    assert!(
        n(topic(&x, "/truth"), "count") < 30_000,
        "it did not take the whole run: {}",
        topic(&x, "/truth")
    );
    assert_saw_the_run(&s, 29_999, n(&sum["last_status"], "tick"), 30_000);
    let a = levsim::record::reader::read_recording(&quiet_rec.0).expect("recording");
    let b = levsim::record::reader::read_recording(&rec.0).expect("recording");
    assert_eq!(
        b.truth.len(),
        30_000,
        "no sample lost with the stalled client"
    );
    assert!(
        a.truth == b.truth && a.zeta == b.zeta && a.u == b.u,
        "the run is the same bit for bit with the stalled client"
    );
}

/// Real time: the same 3 s run with a reading client, then with a second client that never
/// reads. The plant's missed count must not grow with it beyond the run-to-run spread of the
/// machine (this VM's hypervisor takes vCPUs away in bursts of up to 100 ms). In the first run
/// clients also come and go: one, connected from the start, leaves 2 s into the run (10 000
/// ticks); one joins once the run is going (the plant's first status).
#[test]
fn a_client_that_never_reads_does_not_cost_real_time_ticks() {
    let _g = serial();
    if !have_client() {
        return;
    }
    let go = |name: &str, stall: bool| -> (Value, Value) {
        let port = free_port();
        let inst = common::instance(name);
        let reader = client(&format!("{name}_r"), port, "/truth,/status", false);
        let stalled = stall.then(|| client(&format!("{name}_x"), port, "", true));
        let leaver = (!stall).then(|| client(&format!("{name}_l"), port, "/truth", false));
        let mut watch = common::StatusWatch::open(&inst);
        let mut run = start_run(
            &inst,
            &[
                "--duration=3",
                "--no-record",
                &format!("--live=127.0.0.1:{port}"),
                // the reader and the leaver (or the stalled client) are there from the start
                "--recorder-arg=--live-wait-clients=2",
            ],
        );
        let mut late = None;
        if let Some(l) = leaver {
            // the run is going: the plant published its first status
            let first = watch.wait_for(&mut run, "levsim run", "ticks > 0", |s| s.tick > 0);
            assert!(
                first.tick < 15_000,
                "the run is not over yet: {}",
                first.tick
            );
            late = Some(client(&format!("{name}_j"), port, "/truth,/status", false));
            // 2 s into the run the leaver leaves
            watch.wait_for(&mut run, "levsim run", "ticks >= 10000 (2 s)", |s| {
                s.tick >= 10_000
            });
            let l = l.stop();
            let now = watch.poll().expect("a status");
            assert_eq!(
                now.flags & levsim::ipc::messages::FLAG_END_OF_RUN,
                0,
                "the run was still going when the leaver left (tick {})",
                now.tick
            );
            println!("the leaver left at tick {}", now.tick);
            assert_eq!(l["connected"], true, "{l}");
            assert_eq!(l["closed"], false, "it left before the end: {l}");
            let truth = topic(&l, "/truth");
            println!(
                "a client that left 2 s into the run took {} /truth",
                truth["count"]
            );
            assert!(
                n(truth, "count") > 0,
                "it watched the run before it left: {truth}"
            );
            assert!(
                n(truth, "last_seq") < 14_980,
                "its last /truth is before the run's last: {truth}"
            );
        }
        drop(watch);
        let sum = run_end(run, true);
        let s = reader.summary();
        if let Some(x) = stalled {
            let x = x.stop();
            assert_eq!(x["stalled"], true, "{x}");
        }
        if let Some(j) = late {
            let j = j.summary();
            let truth = topic(&j, "/truth");
            println!(
                "a client that joined late: /truth from seq {}",
                truth["first_seq"]
            );
            assert!(
                n(truth, "first_seq") > 0,
                "it joined during the run: {truth}"
            );
            assert!(
                n(truth, "first_seq") < 14_980 && n(truth, "count") > 1,
                "it joined before the end: {truth}"
            );
            assert_saw_the_run(&j, 14_980, 15_000, 750);
        }
        (sum, s)
    };
    let (base, s1) = go("live_rt_base", false);
    let (with, s2) = go("live_rt_stalled", true);
    let ticks = n(&base["last_status"], "tick");
    assert_eq!(ticks, 15_000);
    for s in [&s1, &s2] {
        assert_saw_the_run(s, 14_980, ticks, 750);
    }
    let (m0, m1) = (
        n(&base["last_status"], "missed_commands"),
        n(&with["last_status"], "missed_commands"),
    );
    println!(
        "missed commands in {ticks} ticks: {m0} with a reading client, {m1} with a stalled one too"
    );
    assert!(
        m1 <= 2 * m0 + ticks / 50,
        "a stalled client cost real-time ticks: {m1} missed against {m0}"
    );
}

/// A recording played back with `levsim-replay --publish --live`: the same view as the run's,
/// here as fast as the replay goes.
#[test]
fn a_foxglove_client_watches_a_replay() {
    let _g = serial();
    if !have_client() {
        return;
    }
    let rec = TempFile(temp_path("live_replay", "mcap"));
    run(
        &common::instance("live_replay_rec"),
        &[
            "--lockstep",
            "--duration=2",
            "--record",
            rec.0.to_str().expect("utf-8 path"),
        ],
    );
    let port = free_port();
    let c = client("live_replay", port, "/truth,/status", false);
    let replay = bin("levsim-replay")
        .arg(&rec.0)
        .args([
            "--publish",
            "--fast",
            "--with-commands",
            "--min-subscribers=0",
        ])
        .args(["--instance", &common::instance("live_replay")])
        .arg(format!("--live=127.0.0.1:{port}"))
        .arg("--live-wait-clients=1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn levsim-replay");
    let out = wait_output(replay, Duration::from_secs(60));
    assert!(out.status.success(), "replay: {}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("live view: "),
        "{}",
        text(&out.stdout)
    );
    let s = c.summary();
    // 2 s at 250 Hz: ticks 0, 20, …, 9 980; the last status is tick 10 000
    assert_saw_the_run(&s, 9_980, 10_000, 500);
}

/// The status line of the server's answer to a WebSocket upgrade offering `subprotocols`.
fn handshake_status(port: u16, subprotocols: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: {subprotocols}\r\n\r\n"
    )
    .unwrap();
    let mut buf = [0u8; 512];
    let n = s.read(&mut buf).expect("an answer");
    let answer = String::from_utf8_lossy(&buf[..n]).into_owned();
    answer.lines().next().unwrap_or_default().to_string()
}

/// The subprotocols docs/live-view.md names: `foxglove.sdk.v1` is accepted, alone or offered
/// beside the old name; the old name `foxglove.websocket.v1` alone gets HTTP 400.
#[test]
fn the_live_view_serves_the_sdk_subprotocol_and_refuses_the_old_name_alone() {
    let _g = serial();
    let port = free_port();
    let mut rec = bin("levsim-recorder")
        .args(["--instance", &common::instance("live_subprotocol")])
        .arg(format!("--live=127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn levsim-recorder");
    common::wait_until("the live view listening", Duration::from_secs(30), || {
        common::assert_running(&mut rec, "levsim-recorder", "the live view");
        std::net::TcpStream::connect(("127.0.0.1", port)).ok()
    });
    let sdk = handshake_status(port, "foxglove.sdk.v1");
    let both = handshake_status(port, "foxglove.sdk.v1, foxglove.websocket.v1");
    let old = handshake_status(port, "foxglove.websocket.v1");
    signal(&rec, libc::SIGINT);
    let _ = wait_output(rec, Duration::from_secs(10));
    assert!(sdk.starts_with("HTTP/1.1 101"), "{sdk}");
    assert!(both.starts_with("HTTP/1.1 101"), "{both}");
    assert!(old.starts_with("HTTP/1.1 400"), "{old}");
}
