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

/// The arguments of a `levsim-plant` on instance `inst` that prints its JSON summary and
/// waits for `min_subscribers` ζ subscribers, followed by `extra`.
pub fn plant_cli<'a>(inst: &'a str, min_subscribers: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "--instance",
        inst,
        "--json",
        "--quiet",
        "--min-subscribers",
        min_subscribers,
    ];
    args.extend_from_slice(extra);
    args
}

/// A path in the system temp dir unique to this test.
pub fn temp_path(test: &str, ext: &str) -> PathBuf {
    std::env::temp_dir().join(format!("levsim-test-{}-{test}.{ext}", std::process::id()))
}

pub fn bin(name: &str) -> Command {
    Command::new(bin_path(name))
}

/// The path of one of levsim's binaries.
pub fn bin_path(name: &str) -> PathBuf {
    PathBuf::from(match name {
        "levsim" => env!("CARGO_BIN_EXE_levsim"),
        "levsim-plant" => env!("CARGO_BIN_EXE_levsim-plant"),
        "levsim-controller" => env!("CARGO_BIN_EXE_levsim-controller"),
        "levsim-recorder" => env!("CARGO_BIN_EXE_levsim-recorder"),
        "levsim-replay" => env!("CARGO_BIN_EXE_levsim-replay"),
        "levsim-bridge" => env!("CARGO_BIN_EXE_levsim-bridge"),
        "levsim-serial" => env!("CARGO_BIN_EXE_levsim-serial"),
        "levsim-zenoh" => env!("CARGO_BIN_EXE_levsim-zenoh"),
        other => panic!("unknown binary {other}"),
    })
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

/// How long a test waits for a condition (a status, a line, a file) before it fails: the
/// processes share 2 cores with the rest of the suite, and CI machines can be many times
/// slower than a developer's.
pub const CONDITION_TIMEOUT: Duration = Duration::from_secs(60);

/// Polls `cond` every 20 ms until it returns `Some`; panics naming `what` after `timeout`.
pub fn wait_until<T>(what: &str, timeout: Duration, mut cond: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = cond() {
            return v;
        }
        if start.elapsed() > timeout {
            panic!("timed out after {timeout:?} waiting for {what}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Panics (naming `what` it was waiting for) if `child` has exited.
pub fn assert_running(child: &mut Child, name: &str, what: &str) {
    if let Ok(Some(status)) = child.try_wait() {
        panic!("{name} exited ({status}) while the test waited for {what}");
    }
}

/// Whether process `pid` has a handler installed for signal `sig` (the `SigCgt` mask of
/// /proc/<pid>/status): it then reacts to the signal instead of dying of it.
pub fn catches_signal(pid: u32, sig: i32) -> bool {
    let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return false;
    };
    status
        .lines()
        .find_map(|l| l.strip_prefix("SigCgt:"))
        .and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
        .is_some_and(|mask| mask & (1u64 << (sig - 1)) != 0)
}

/// Waits until `child` has a handler installed for `sig` (so a signal sent now reaches the
/// program's own handling rather than the default action).
pub fn wait_for_signal_handler(child: &mut Child, name: &str, sig: i32) {
    let what = format!("{name} to install its handler for signal {sig}");
    wait_until(&what, CONDITION_TIMEOUT, || {
        assert_running(child, name, &what);
        catches_signal(child.id(), sig).then_some(())
    });
}

/// The plant's `status` topic on an instance, read by the test (history 1: the latest status
/// is delivered to a late subscriber). A status reader costs the plant nothing (its buffer
/// overwrites the oldest sample), unlike a ζ subscriber, which `--min-subscribers` counts.
pub struct StatusWatch {
    sub: levsim::ipc::services::Sub<levsim::ipc::services::Status>,
    /// The latest status received.
    pub latest: Option<levsim::ipc::messages::PlantStatus>,
    _ipc: levsim::ipc::services::Ipc,
}

impl StatusWatch {
    pub fn open(inst: &str) -> StatusWatch {
        let ipc = levsim::ipc::services::Ipc::new(inst, "test-status-watch").expect("test node");
        let sub = ipc
            .subscriber::<levsim::ipc::services::Status>()
            .expect("status subscriber");
        StatusWatch {
            sub,
            latest: None,
            _ipc: ipc,
        }
    }

    /// Takes the statuses received since the last call; the latest one, if any.
    pub fn poll(&mut self) -> Option<levsim::ipc::messages::PlantStatus> {
        let latest = &mut self.latest;
        self.sub.drain(|s| *latest = Some(s)).expect("drain status");
        self.latest
    }

    /// Waits (while `child`, named `name`, runs) until a status satisfies `pred`; returns it.
    /// Panics naming `what` after [`CONDITION_TIMEOUT`].
    pub fn wait_for(
        &mut self,
        child: &mut Child,
        name: &str,
        what: &str,
        pred: impl Fn(&levsim::ipc::messages::PlantStatus) -> bool,
    ) -> levsim::ipc::messages::PlantStatus {
        let what = format!("a status of the plant with {what}");
        wait_until(&what, CONDITION_TIMEOUT, || {
            let hit = self.poll().filter(|s| pred(s));
            if hit.is_none() {
                assert_running(child, name, &what);
            }
            hit
        })
    }
}

/// A child whose stderr is read as it comes (by a thread), so the test can wait for a line.
pub struct Watched {
    pub child: Child,
    name: String,
    stderr: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Watched {
    /// Takes over `child`'s piped stderr.
    pub fn new(mut child: Child, name: &str) -> Watched {
        use std::io::Read;
        let mut pipe = child.stderr.take().expect("piped stderr");
        let stderr = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = stderr.clone();
        let reader = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = pipe.read(&mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .extend_from_slice(&buf[..n]);
            }
        });
        Watched {
            child,
            name: name.into(),
            stderr,
            reader: Some(reader),
        }
    }

    /// The stderr so far.
    pub fn stderr(&self) -> String {
        text(&self.stderr.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Waits until the stderr contains `needle`; panics after [`CONDITION_TIMEOUT`] or if the
    /// child ends without printing it.
    pub fn wait_for_stderr(&mut self, needle: &str) {
        let what = format!("{} to print {needle:?} on stderr", self.name);
        wait_until(&what, CONDITION_TIMEOUT, || {
            if self.stderr().contains(needle) {
                return Some(());
            }
            if let Ok(Some(status)) = self.child.try_wait() {
                // the reader may still hold the last bytes
                if let Some(r) = self.reader.take() {
                    let _ = r.join();
                }
                if self.stderr().contains(needle) {
                    return Some(());
                }
                panic!(
                    "{} exited ({status}) while the test waited for {needle:?}; stderr: {}",
                    self.name,
                    self.stderr()
                );
            }
            None
        });
    }

    /// Like [`wait_output`]: the child's output once it exits (stderr as read so far and to
    /// the end); kills it and panics after `timeout`.
    pub fn finish(mut self, timeout: Duration) -> Output {
        let end = Instant::now() + timeout;
        loop {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            if Instant::now() > end {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!("{} timed out; stderr: {}", self.name, self.stderr());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let mut out = self.child.wait_with_output().expect("output");
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        out.stderr = self
            .stderr
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        out
    }
}

/// How many iceoryx2 services of levsim instance `inst` exist as files: iceoryx2 0.10 keeps
/// each service's static configuration in a file under /tmp/iceoryx2/services that names the
/// service (`levsim/<instance>/<topic>`).
pub fn iceoryx2_files(inst: &str) -> usize {
    let needle = format!("levsim/{inst}/");
    let Ok(dir) = std::fs::read_dir("/tmp/iceoryx2/services") else {
        return 0;
    };
    dir.filter_map(Result::ok)
        .filter(|e| {
            std::fs::read(e.path()).is_ok_and(|b| String::from_utf8_lossy(&b).contains(&needle))
        })
        .count()
}

/// What a finished child cost: its exit code, peak resident memory (bytes) and wall time.
#[allow(dead_code)]
pub struct Cost {
    pub code: Option<i32>,
    pub max_rss_bytes: u64,
    pub elapsed: Duration,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `cmd` to its end and measures its peak memory. Python's `subprocess` starts it, so the
/// figure is the program's (and at most a small Python's before `exec`), not this test
/// process's: a child's peak resident size counts the memory it was started from.
#[allow(dead_code)]
pub fn run_measured(program: &std::path::Path, args: &[&std::ffi::OsStr]) -> Cost {
    const SCRIPT: &str = "import resource, subprocess, sys\n\
r = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.PIPE)\n\
sys.stdout.buffer.write(r.stdout)\n\
sys.stderr.buffer.write(r.stderr)\n\
sys.stderr.write('\\nrc=%d maxrss_kb=%d\\n' % (r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))\n";
    let started = Instant::now();
    let out = Command::new("python3")
        .arg("-c")
        .arg(SCRIPT)
        .arg(program)
        .args(args)
        .output()
        .expect("python3 runs");
    let elapsed = started.elapsed();
    let stderr = text(&out.stderr);
    let (stderr, last) = stderr.rsplit_once("\nrc=").expect("the measurement line");
    let (rc, kb) = last
        .trim()
        .split_once(" maxrss_kb=")
        .expect("rc and maxrss");
    let rc: i32 = rc.parse().expect("rc");
    Cost {
        code: (rc >= 0).then_some(rc),
        max_rss_bytes: kb.parse::<u64>().expect("maxrss") * 1024,
        elapsed,
        stdout: text(&out.stdout),
        stderr: stderr.to_string(),
    }
}

/// A loopback UDP address with a port that was free a moment ago.
#[allow(dead_code)]
pub fn free_udp_addr() -> std::net::SocketAddr {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("local address")
}

/// A loopback TCP port that was free a moment ago.
#[allow(dead_code)]
pub fn free_tcp_port() -> u16 {
    let s = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    s.local_addr().expect("local address").port()
}

/// A program's summary: the last line of its stdout as JSON, after checking it succeeded.
#[allow(dead_code)]
pub fn summary_json(out: &Output, what: &str) -> serde_json::Value {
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

/// The two recordings carry the same ζ, u and truth streams, bit for bit.
#[allow(dead_code)]
pub fn assert_same_streams(
    a: &levsim::record::reader::Recording,
    b: &levsim::record::reader::Recording,
    what: &str,
) {
    assert_eq!(a.zeta.len(), b.zeta.len(), "{what}");
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (x, y) in a.zeta.iter().zip(&b.zeta) {
        assert_eq!((x.seq, x.t_ns, x.flags), (y.seq, y.t_ns, y.flags), "{what}");
        assert_eq!(
            bits(&x.zeta),
            bits(&y.zeta),
            "{what}: ζ differs at seq {}",
            x.seq
        );
    }
    assert_eq!(a.u, b.u, "{what}");
    assert_eq!(a.truth, b.truth, "{what}");
}

/// `levsim model --export`: the model JSON the Python controller builds itself from.
#[allow(dead_code)]
pub fn export_model(test: &str) -> TempFile {
    let model = TempFile(temp_path(&format!("{test}-model"), "json"));
    let out = bin("levsim")
        .args(["model", "--export"])
        .arg(&model.0)
        .output()
        .expect("levsim model --export runs");
    assert!(out.status.success(), "{}", text(&out.stderr));
    model
}

/// `scripts/python_controller.py --model MODEL ARGS…`, its output piped.
#[allow(dead_code)]
pub fn spawn_python_controller(model: &std::path::Path, args: &[&str]) -> Child {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/python_controller.py");
    Command::new("python3")
        .arg(script)
        .arg("--model")
        .arg(model)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs")
}
