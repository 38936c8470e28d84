//! The recorder binary against a synthetic publisher: clean stop (SIGINT), end-of-run, SIGKILL.
//! Files are checked by levsim's reader and, if installed, by the official Python mcap reader
//! (`scripts/check_mcap.py`).
mod common;
use common::oracle_missing;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use levsim::ipc::messages::*;
use levsim::ipc::services::{Controller, Events, Ipc, Progress, Pub, Status, Sub, Truth, Zeta, U};
use levsim::record::info::summarize;
use levsim::record::reader::read_recording;
use levsim::record::{ATTACH_PLANT_CONFIG, META_END, META_START};

fn instance(test: &str) -> String {
    format!("r{}_{test}", std::process::id())
}

fn out_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("levsim-rec-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

struct Synth {
    /// The recorder's progress (the last ζ seq it wrote), as the lockstep plant reads it.
    progress: Sub<Progress>,
    zeta: Pub<Zeta>,
    u: Pub<U>,
    truth: Pub<Truth>,
    controller: Pub<Controller>,
    status: Pub<Status>,
    events: Pub<Events>,
    _ipc: Ipc,
}

impl Synth {
    fn new(inst: &str) -> Synth {
        let ipc = Ipc::new(inst, "t_synth").expect("node");
        Synth {
            progress: ipc.subscriber::<Progress>().expect("progress"),
            zeta: ipc.publisher::<Zeta>().expect("zeta"),
            u: ipc.publisher::<U>().expect("u"),
            truth: ipc.publisher::<Truth>().expect("truth"),
            controller: ipc.publisher::<Controller>().expect("controller"),
            status: ipc.publisher::<Status>().expect("status"),
            events: ipc.publisher::<Events>().expect("events"),
            _ipc: ipc,
        }
    }

    /// Waits until the recorder subscribed to every topic.
    fn wait_for_recorder(&self) {
        let t = Duration::from_secs(20);
        let never = || false;
        assert!(self.zeta.wait_for_subscribers(1, t, never).expect("zeta"));
        assert!(self.u.wait_for_subscribers(1, t, never).expect("u"));
        assert!(self.truth.wait_for_subscribers(1, t, never).expect("truth"));
        assert!(self
            .controller
            .wait_for_subscribers(1, t, never)
            .expect("c"));
        assert!(self.status.wait_for_subscribers(1, t, never).expect("s"));
        assert!(self.events.wait_for_subscribers(1, t, never).expect("e"));
    }

    /// Waits until the recorder has written every ζ up to `seq` (its progress says so); the
    /// rest of those ticks' messages are in its queues, which it drains once more at the stop.
    fn wait_for_written(&self, rec: &mut Child, seq: u64) {
        let what = format!("the recorder to write ζ {seq}");
        let mut last = None;
        common::wait_until(&what, common::CONDITION_TIMEOUT, || {
            common::assert_running(rec, "the recorder", &what);
            self.progress
                .drain(|p| last = Some(p.seq))
                .expect("drain progress");
            last.is_some_and(|l| l >= seq).then_some(())
        });
    }

    /// Publishes tick `k` on the per-tick topics (+ status every 500 ticks, an event every
    /// 2500). `last` marks the end of the run.
    fn tick(&self, k: u64, last: bool) -> (u64, u64) {
        let t_ns = k * 200_000;
        let flags = if last { FLAG_END_OF_RUN } else { 0 };
        let x = k as f64 * 1e-3;
        self.zeta
            .send(&SensorSample {
                seq: k,
                t_ns,
                zeta: [x, -x, 0.5, 1.0, 2.0, 3.0],
                flags,
            })
            .expect("send zeta");
        self.u
            .send(&ActuatorCommand {
                seq: k,
                u: [x, 1.0, 2.0, 3.0],
            })
            .expect("send u");
        self.truth
            .send(&TruthSample {
                seq: k,
                t_ns,
                q: [x; 5],
                flags,
                ..TruthSample::default()
            })
            .expect("send truth");
        self.controller
            .send(&ControllerTelemetry {
                seq: k,
                t_ns,
                u_v: [x; 4],
                ..ControllerTelemetry::default()
            })
            .expect("send controller");
        let (mut st, mut ev) = (0, 0);
        if k.is_multiple_of(500) {
            self.status
                .send(&PlantStatus {
                    tick: k,
                    t_ns,
                    engine: 2,
                    missed_commands: k / 1000,
                    ..PlantStatus::default()
                })
                .expect("send status");
            st = 1;
        }
        if k.is_multiple_of(2500) {
            self.events
                .send(&EventRecord {
                    seq: k / 2500,
                    t_ns,
                    kind: 7,
                    channel: 1,
                    value: [x, f64::NAN],
                })
                .expect("send event");
            ev = 1;
        }
        (st, ev)
    }

    /// Publishes ticks `0..n` at about 4 kHz (batches of 20 every 5 ms). Returns the number of
    /// (status, event) messages sent.
    fn run(&self, n: u64, end_of_run: bool) -> (u64, u64) {
        let (mut st, mut ev) = (0, 0);
        let start = Instant::now();
        for k in 0..n {
            let (s, e) = self.tick(k, end_of_run && k + 1 == n);
            st += s;
            ev += e;
            if k % 20 == 19 {
                let due = start + Duration::from_micros(250 * (k + 1));
                if let Some(d) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
        }
        (st, ev)
    }
}

fn spawn_recorder(inst: &str, output: &Path, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_levsim-recorder"))
        .args(["--instance", inst, "--output"])
        .arg(output)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn levsim-recorder")
}

fn signal(child: &Child, sig: i32) {
    let pid = i32::try_from(child.id()).expect("pid");
    // SAFETY: kill(2) on our own child's pid has no memory-safety preconditions.
    let rc = unsafe { libc::kill(pid, sig) };
    assert_eq!(rc, 0, "kill failed");
}

/// utime + stime of a child from /proc (s), assuming 100 clock ticks per second.
fn cpu_seconds(child: &Child) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{}/stat", child.id())).ok()?;
    let after_comm = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after_comm.split_whitespace().collect();
    let ticks: u64 = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / 100.0)
}

fn wait_exit(mut child: Child, limit: Duration) -> std::process::Output {
    let end = Instant::now() + limit;
    while child.try_wait().expect("try_wait").is_none() {
        if Instant::now() > end {
            let _ = child.kill();
            panic!("recorder did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// Per-topic counts from the official Python reader, or `None` (with a message) if the
/// `mcap` Python package is missing.
fn python_check(path: &Path) -> Option<serde_json::Value> {
    let has_mcap = Command::new("python3")
        .args(["-c", "import mcap, mcap_protobuf"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !has_mcap {
        oracle_missing(
            "the Python mcap and mcap-protobuf-support packages",
            "python3 -m pip install mcap==1.6.0 mcap-protobuf-support==0.6.0",
        );
        return None;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check_mcap.py");
    let out = Command::new("python3")
        .arg(script)
        .arg(path)
        .output()
        .expect("run check_mcap.py");
    assert!(
        out.status.success(),
        "check_mcap.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).expect("check_mcap.py prints JSON"))
}

fn py_count(v: &serde_json::Value, topic: &str) -> u64 {
    v["counts"][topic].as_u64().unwrap_or(0)
}

#[test]
fn sigint_finishes_a_valid_file_with_all_messages() {
    sigint_finishes_a_valid_file("protobuf", "protobuf");
}

#[test]
fn sigint_finishes_a_valid_json_file_with_all_messages() {
    sigint_finishes_a_valid_file("json", "jsonschema");
}

/// The recorder with `--encoding encoding`: every message back, the official reader agrees,
/// and the schemas have `schema_encoding`.
fn sigint_finishes_a_valid_file(encoding: &str, schema_encoding: &str) {
    let _serial = common::serial();
    const N: u64 = 10_000;
    let inst = instance(&format!("sigint_{encoding}"));
    let dir = out_dir(&format!("sigint_{encoding}"));
    let path = dir.join("run.mcap");
    let plant_cfg = dir.join("plant.toml");
    std::fs::write(&plant_cfg, "engine = \"carrier\"\nts_us = 200\n").expect("config");
    let synth = Synth::new(&inst);
    let mut rec = spawn_recorder(
        &inst,
        &path,
        &[
            "--viz-rate-hz",
            "250",
            "--plant-config",
            plant_cfg.to_str().expect("utf8"),
            "--meta",
            "engine=carrier",
            "--encoding",
            encoding,
        ],
    );
    synth.wait_for_recorder();
    let (n_status, n_events) = synth.run(N, false);
    synth.wait_for_written(&mut rec, N - 1); // the recorder has caught up
    if let Some(cpu) = cpu_seconds(&rec) {
        eprintln!("recorder CPU time for 2.5 s of 4 kHz x 4 topics: {cpu:.2} s");
    }
    signal(&rec, libc::SIGINT);
    let out = wait_exit(rec, Duration::from_secs(10));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(130),
        "stopped before the end of the run: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("INTERRUPTED"), "{stdout}");
    assert!(stdout.contains("total gaps: 0"), "{stdout}");

    let r = read_recording(&path).expect("read");
    assert!(!r.truncated, "{:?}", r.truncation_cause);
    assert_eq!(r.zeta.len() as u64, N);
    assert_eq!(r.u.len() as u64, N);
    assert_eq!(r.truth.len() as u64, N);
    assert_eq!(r.controller.len() as u64, N);
    assert_eq!(r.status.len() as u64, n_status);
    assert_eq!(r.events.len() as u64, n_events);
    assert!(r.zeta.iter().enumerate().all(|(i, z)| z.seq == i as u64));
    assert_eq!(r.zeta[1234].t_ns, 1234 * 200_000);
    assert_eq!(r.zeta[1234].zeta[1], -1.234);
    assert!(r.events[0].value[1].is_nan(), "NaN survives as null → NaN");
    assert_eq!(r.message_counts["/viz/zeta"], N / 20); // 5 kHz → 250 Hz
    let start = &r.metadata[META_START];
    assert_eq!(start["engine"], "carrier");
    assert_eq!(start["instance"], inst);
    let end = &r.metadata[META_END];
    assert_eq!(end["gaps_total"], "0");
    assert_eq!(end["stop_reason"], "signal");
    assert_eq!(end["zeta.messages"], N.to_string());
    assert!(end.contains_key("status.missed_commands"));
    assert!(r
        .attachment_text(ATTACH_PLANT_CONFIG)
        .is_some_and(|t| t.contains("ts_us = 200")));

    let info = summarize(&path).expect("info");
    assert!(!info.truncated);
    assert_eq!(info.total_gaps(), 0);
    assert_eq!(info.topics["/zeta"].messages, N);
    let rate = info.topics["/zeta"].rate_hz().expect("rate");
    assert!((rate - 5000.0).abs() < 1.0, "{rate}");
    let text = info.to_string();
    eprintln!("{text}");
    assert!(
        text.contains("complete") && text.contains("plant-config.toml"),
        "{text}"
    );
    assert!(text.contains(&format!("encoding:  {encoding}\n")), "{text}");

    if let Some(py) = python_check(&path) {
        eprintln!("python: {py}");
        assert_eq!(py["truncated"], false, "{py}");
        assert_eq!(py["bad_messages"], 0, "{py}");
        for (topic, n) in &r.message_counts {
            assert_eq!(py_count(&py, topic), *n, "{topic}: {py}");
            assert_eq!(
                py["summary_counts"][topic].as_u64(),
                Some(*n),
                "{topic}: {py}"
            );
            assert_eq!(py["schemas"][topic], schema_encoding);
            assert_eq!(py["encodings"][topic], encoding);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn end_of_run_flag_stops_the_recorder() {
    let _serial = common::serial();
    const N: u64 = 2_000;
    let inst = instance("eor");
    let dir = out_dir("eor");
    let path = dir.join("run.mcap");
    let synth = Synth::new(&inst);
    let rec = spawn_recorder(&inst, &path, &[]);
    synth.wait_for_recorder();
    synth.run(N, true);
    let out = wait_exit(rec, Duration::from_secs(10));
    assert!(out.status.success());
    let r = read_recording(&path).expect("read");
    assert!(!r.truncated);
    assert_eq!(r.zeta.len() as u64, N);
    assert_eq!(r.u.len() as u64, N);
    assert!(r
        .zeta
        .last()
        .is_some_and(|z| z.flags & FLAG_END_OF_RUN != 0));
    assert_eq!(r.metadata[META_END]["stop_reason"], "end-of-run");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigkill_leaves_complete_chunks_readable() {
    let _serial = common::serial();
    let inst = instance("sigkill");
    let dir = out_dir("sigkill");
    let path = dir.join("run.mcap");
    let synth = Synth::new(&inst);
    let mut rec = spawn_recorder(&inst, &path, &["--flush-ms", "100"]);
    synth.wait_for_recorder();
    synth.run(8_000, false); // 2 s
    synth.wait_for_written(&mut rec, 7_999);
    // the recorder has flushed complete chunks to the file before it is killed: a reader
    // finds more than 1000 ζ in it
    let flushed = common::wait_until(
        "the recorder to flush more than 1000 ζ to its file",
        common::CONDITION_TIMEOUT,
        || {
            common::assert_running(&mut rec, "the recorder", "its flushed chunks");
            let n = read_recording(&path).map_or(0, |r| r.zeta.len());
            (n > 1000).then_some(n)
        },
    );
    eprintln!("{flushed} ζ on disk before the kill");
    rec.kill().expect("SIGKILL");
    let status = rec.wait().expect("reap");
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status),
        Some(libc::SIGKILL),
        "the recorder died of the SIGKILL"
    );
    synth.run(10, false); // the plant keeps going; the recorder is gone

    let r = read_recording(&path).expect("a truncated file is not an error");
    assert!(r.truncated);
    assert!(
        r.zeta.len() >= flushed,
        "what was flushed before the kill is still there: {} < {flushed} ζ",
        r.zeta.len()
    );
    let notice = r.truncation_notice().expect("notice");
    assert!(notice.starts_with("truncated: recovered"), "{notice}");
    assert!(r.zeta.len() > 1000, "recovered only {} zeta", r.zeta.len());
    assert!(r.zeta.iter().enumerate().all(|(i, z)| z.seq == i as u64));
    assert!(r.metadata.contains_key(META_START));
    assert!(!r.metadata.contains_key(META_END));
    let info = summarize(&path).expect("info");
    assert!(info.truncated);
    eprintln!("{info}");
    assert!(info.to_string().contains("TRUNCATED: recovered"));

    if let Some(py) = python_check(&path) {
        eprintln!("python: {py}");
        for (topic, n) in &r.message_counts {
            assert_eq!(py_count(&py, topic), *n, "{topic}: {py}");
        }
    }
    let cleaned = Ipc::new(&inst, "t_cleanup")
        .and_then(|ipc| ipc.cleanup_stale())
        .expect("cleanup");
    eprintln!("cleaned {cleaned} dead node(s)");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_finishes_a_valid_file() {
    let _serial = common::serial();
    let inst = instance("sigterm");
    let dir = out_dir("sigterm");
    let path = dir.join("run.mcap");
    let synth = Synth::new(&inst);
    let mut rec = spawn_recorder(&inst, &path, &[]);
    synth.wait_for_recorder();
    synth.run(1_000, false);
    synth.wait_for_written(&mut rec, 999);
    signal(&rec, libc::SIGTERM);
    let out = wait_exit(rec, Duration::from_secs(10));
    assert_eq!(
        out.status.code(),
        Some(130),
        "stopped before any end of run"
    );
    let r = read_recording(&path).expect("read");
    assert!(!r.truncated);
    assert_eq!(r.zeta.len(), 1_000);
    assert_eq!(r.metadata[META_END]["stop_reason"], "signal");
    if let Some(py) = python_check(&path) {
        assert_eq!(py["truncated"], false, "{py}");
        assert_eq!(py_count(&py, "/zeta"), 1_000, "{py}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs the recorder with bad arguments; it must exit non-zero with one `error:` line.
fn assert_refused(args: &[&str], expect: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_levsim-recorder"))
        .args(args)
        .output()
        .expect("run levsim-recorder");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} accepted");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(errors.len(), 1, "{args:?}: {stderr}");
    assert!(errors[0].contains(expect), "{args:?}: {stderr}");
}

#[test]
fn bad_input_is_refused_with_one_line() {
    let _serial = common::serial();
    let dir = out_dir("badinput");
    let out = dir.join("x.mcap");
    let out_s = out.to_str().expect("utf8");
    assert_refused(
        &[
            "--output",
            out_s,
            "--plant-config",
            "/nonexistent/plant.toml",
        ],
        "/nonexistent/plant.toml",
    );
    assert_refused(
        &["--output", out_s, "--instance", "a/b"],
        "invalid instance",
    );
    assert_refused(&["--output", out_s, "--meta", "novalue"], "KEY=VALUE");
    assert_refused(&["--output", out_s, "--viz-rate-hz=-5"], "viz rate");
    std::fs::write(&out, b"keep me").expect("write");
    assert_refused(&["--output", out_s], "--force");
    assert_eq!(std::fs::read(&out).expect("read"), b"keep me");
    let _ = std::fs::remove_dir_all(&dir);
}
