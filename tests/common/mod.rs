//! Helpers shared by the process-level tests: unique instances, spawning the binaries,
//! signals, temporary files.
#![allow(dead_code)]
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The process-level tests are timing-sensitive and share 2 cores: each test binary runs
/// them one at a time by holding this guard.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A unique iceoryx2 instance name for one test.
pub fn instance(test: &str) -> String {
    format!("t{}_{}", std::process::id(), test)
}

/// A path in the system temp dir unique to this test.
pub fn temp_path(test: &str, ext: &str) -> PathBuf {
    std::env::temp_dir().join(format!("levsim-test-{}-{test}.{ext}", std::process::id()))
}

pub fn bin(name: &str) -> Command {
    let path = match name {
        "levsim" => env!("CARGO_BIN_EXE_levsim"),
        "levsim-plant" => env!("CARGO_BIN_EXE_levsim-plant"),
        "levsim-controller" => env!("CARGO_BIN_EXE_levsim-controller"),
        "levsim-recorder" => env!("CARGO_BIN_EXE_levsim-recorder"),
        "levsim-replay" => env!("CARGO_BIN_EXE_levsim-replay"),
        "levsim-bridge" => env!("CARGO_BIN_EXE_levsim-bridge"),
        other => panic!("unknown binary {other}"),
    };
    Command::new(path)
}

pub fn spawn(name: &str, args: &[&str]) -> Child {
    bin(name)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn")
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, sig) };
}

/// Wait for a child with a timeout; kill it if it overstays.
pub fn wait_output(mut child: Child, timeout: Duration) -> Output {
    let end = Instant::now() + timeout;
    loop {
        if let Ok(Some(_)) = child.try_wait() {
            return child.wait_with_output().expect("output");
        }
        if Instant::now() > end {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "process timed out; stderr: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Remove a file when dropped.
pub struct TempFile(pub PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A `levsim-recorder` on `inst` writing `file`; the plant counts it among its subscribers
/// (`--min-subscribers`). Real-time tests read what happened from its MCAP file, never by
/// polling shared memory with sleeps (a poller that is descheduled loses samples).
pub fn spawn_recorder(inst: &str, file: &std::path::Path) -> Child {
    bin("levsim-recorder")
        .args(["--instance", inst, "--force", "--output"])
        .arg(file)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn levsim-recorder")
}

/// Waits for the recorder to finish (it stops after the end-of-run sample) and reads the
/// recording; asserts it is complete and gap-free.
pub fn finish_recording(rec: Child, file: &std::path::Path) -> levsim::record::reader::Recording {
    let out = wait_output(rec, Duration::from_secs(30));
    assert!(out.status.success(), "recorder: {}", text(&out.stderr));
    let r = levsim::record::reader::read_recording(file).expect("the recording reads");
    assert!(!r.truncated, "the recording is complete");
    let breaks = |seqs: Vec<u64>| -> Vec<(u64, u64)> {
        seqs.windows(2)
            .filter(|w| w[1] != w[0] + 1)
            .map(|w| (w[0], w[1]))
            .collect()
    };
    let t = breaks(r.truth.iter().map(|s| s.seq).collect());
    assert!(
        t.is_empty(),
        "truth is gap-free in the recording: {} breaks (seq before → after), first {:?}; {} ζ",
        t.len(),
        &t[..t.len().min(5)],
        r.zeta.len()
    );
    let z = breaks(r.zeta.iter().map(|s| s.seq).collect());
    assert!(
        z.is_empty(),
        "ζ is gap-free in the recording: {} breaks, first {:?}",
        z.len(),
        &z[..z.len().min(5)]
    );
    r
}

/// The oracle `what` (a Python package, a Node client) is missing: under CI=true that is a
/// failure (CI installs it), elsewhere the test says SKIP and returns.
pub fn oracle_missing(what: &str, install: &str) {
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("the test oracle {what} is missing under CI=true ({install})");
    }
    println!("SKIP: {what} is not installed ({install})");
}

/// The timing invariants of a plant summary: every tick answered or counted as missed.
pub fn assert_every_tick_accounted(sum: &serde_json::Value) {
    let c = &sum["counters"];
    let n = |k: &str| {
        c[k].as_u64()
            .unwrap_or_else(|| panic!("counter {k} in {c}"))
    };
    assert_eq!(
        n("answered_commands") + n("missed_commands"),
        n("ticks"),
        "answered + missed = ticks: {c}"
    );
    assert!(n("rejected_commands") <= n("answered_commands"));
}
