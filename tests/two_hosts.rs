//! Two hosts for real, on one machine (docs/remote.md): the plant, its recorder and the
//! bridge in one network namespace, the controller in another, joined by a veth pair. This
//! kernel has no netem qdisc, so the link's delay (100 µs ± 20 µs asked, each way) and loss
//! (0.1 % each way) come from a userspace relay in the path, on the plant host's side of
//! the veth. The pulse experiment runs over Zenoh (its UDP link) and over the UDP bridge:
//! in lockstep both complete bit for bit the local run; in real time every tick is
//! accounted for and the counts are reported (rates are the machine's, not asserted).
//!
//! Needs root (ip netns, veth); fails, never skips, without it.
mod common;
use common::*;
use levsim::record::reader::Recording;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::process::Child;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn ip(args: &[&str]) {
    let out = std::process::Command::new("ip")
        .args(args)
        .output()
        .expect("ip runs (Debian's iproute2)");
    assert!(
        out.status.success(),
        "ip {}: {} (the two-host test needs root for network namespaces)",
        args.join(" "),
        text(&out.stderr)
    );
}

/// Two network namespaces joined by a veth pair: the plant host at 10.77.K.1, the
/// controller host at 10.77.K.2. Removed on drop.
struct Hosts {
    plant: String,
    controller: String,
    plant_ip: String,
    controller_ip: String,
}

impl Hosts {
    fn new() -> Hosts {
        let id = std::process::id();
        let k = id % 250 + 1;
        let h = Hosts {
            plant: format!("lvp{id}"),
            controller: format!("lvc{id}"),
            plant_ip: format!("10.77.{k}.1"),
            controller_ip: format!("10.77.{k}.2"),
        };
        let (vp, vc) = (format!("vp{id}"), format!("vc{id}"));
        ip(&["netns", "add", &h.plant]);
        ip(&["netns", "add", &h.controller]);
        ip(&["link", "add", &vp, "type", "veth", "peer", "name", &vc]);
        for (ns, dev, addr) in [
            (&h.plant, &vp, &h.plant_ip),
            (&h.controller, &vc, &h.controller_ip),
        ] {
            ip(&["link", "set", dev, "netns", ns]);
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev]);
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        h
    }

    /// One of levsim's binaries started on a host.
    fn spawn(&self, ns: &str, name: &str, args: &[&str]) -> Child {
        std::process::Command::new("ip")
            .args(["netns", "exec", ns])
            .arg(bin_path(name))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn")
    }

    /// A recorder of `inst` on host `ns`, writing `file`.
    fn recorder(&self, ns: &str, inst: &str, file: &std::path::Path) -> Child {
        let file = file.display().to_string();
        self.spawn(
            ns,
            "levsim-recorder",
            &["--instance", inst, "--force", "--output", &file],
        )
    }

    /// Runs `f` on a thread that has entered host `ns`'s network namespace (sockets it
    /// makes live there, and can be used from any thread afterwards).
    fn within<T: Send + 'static>(&self, ns: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
        let path = format!("/run/netns/{ns}");
        std::thread::spawn(move || {
            let file = std::fs::File::open(&path).expect("the namespace exists");
            // SAFETY: setns(2) on an open namespace file, for this thread only.
            let rc = unsafe { libc::setns(file.as_raw_fd(), libc::CLONE_NEWNET) };
            assert_eq!(rc, 0, "setns {path}: {}", std::io::Error::last_os_error());
            f()
        })
        .join()
        .expect("the namespace thread")
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // deleting the namespaces removes the veth pair with them
        for ns in [&self.plant, &self.controller] {
            let _ = std::process::Command::new("ip")
                .args(["netns", "del", ns])
                .output();
        }
    }
}

/// The link's impairments, each way: a delay uniform in [100 − 20, 100 + 20] µs asked of the
/// scheduler (it adds its own lateness; the relay reports the delay it gave) and a loss of
/// one datagram in 1000, both drawn from a seeded generator.
const DELAY_US: (u64, u64) = (80, 120);
const LOSS_PER_MILLE: u64 = 1;

/// The delaying, lossy relay on the plant host: datagrams on `inner` go out of `outer` to
/// the outer peer, datagrams on `outer` go out of `inner` to the inner peer; a peer is fixed
/// or, if not given, the last sender on that side.
struct Relay {
    /// The relay's address on the veth (what the controller host talks to).
    outer: SocketAddr,
    /// The relay's address on the plant host's loopback (what the bridge talks to).
    inner: SocketAddr,
    lost: Arc<AtomicU64>,
    passed: Arc<AtomicU64>,
    delay_ns: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

/// The relay stands for a network: its threads run above the processes' own SCHED_FIFO
/// priority (50), with 1 ns timer slack, so the delay is the link's, not the queue's for a
/// core.
fn link_priority() {
    let param = libc::sched_param { sched_priority: 60 };
    // SAFETY: plain syscalls on the calling thread with valid arguments.
    unsafe {
        assert_eq!(
            libc::sched_setscheduler(0, libc::SCHED_FIFO, &param),
            0,
            "SCHED_FIFO"
        );
        libc::prctl(libc::PR_SET_TIMERSLACK, 1);
    }
}

/// One direction of the relay.
struct Way {
    from: UdpSocket,
    to: UdpSocket,
    /// Fixed destination, or the last sender on the other side.
    dest: Option<SocketAddr>,
    learned: Arc<std::sync::Mutex<Option<SocketAddr>>>,
    learn: Arc<std::sync::Mutex<Option<SocketAddr>>>,
    seed: u64,
}

impl Relay {
    fn new(hosts: &Hosts, inner_peer: Option<SocketAddr>, outer_peer: Option<SocketAddr>) -> Relay {
        let outer_ip = hosts.plant_ip.clone();
        let (a, b) = hosts.within(&hosts.plant, move || {
            let a = UdpSocket::bind("127.0.0.1:0").unwrap();
            let b = UdpSocket::bind(format!("{outer_ip}:0")).unwrap();
            (a, b)
        });
        for s in [&a, &b] {
            s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        }
        let (inner, outer) = (a.local_addr().unwrap(), b.local_addr().unwrap());
        let (lost, passed, delay_ns): (Arc<AtomicU64>, Arc<AtomicU64>, Arc<AtomicU64>) =
            Default::default();
        let stop = Arc::new(AtomicBool::new(false));
        let inner_last = Arc::new(std::sync::Mutex::new(None));
        let outer_last = Arc::new(std::sync::Mutex::new(None));
        let down = Way {
            from: a.try_clone().unwrap(),
            to: b.try_clone().unwrap(),
            dest: outer_peer,
            learned: outer_last.clone(),
            learn: inner_last.clone(),
            seed: 0x9E37_79B9_7F4A_7C15,
        };
        let up = Way {
            from: b,
            to: a,
            dest: inner_peer,
            learned: inner_last,
            learn: outer_last,
            seed: 0xD1B5_4A32_D192_ED03,
        };
        let threads = [down, up]
            .into_iter()
            .map(|w| {
                let (l, p, d, s) = (lost.clone(), passed.clone(), delay_ns.clone(), stop.clone());
                std::thread::spawn(move || w.run(&l, &p, &d, &s))
            })
            .collect();
        Relay {
            outer,
            inner,
            lost,
            passed,
            delay_ns,
            stop,
            threads,
        }
    }

    /// Mean delay the relay gave a datagram (µs).
    fn mean_delay_us(&self) -> f64 {
        let n = self.passed.load(Ordering::Relaxed).max(1);
        self.delay_ns.load(Ordering::Relaxed) as f64 / n as f64 / 1e3
    }
}

impl Way {
    /// Receives, drops or timestamps each datagram, and hands it to a delay line that sends
    /// it when due (in arrival order, as a link does), so the delay never limits the rate.
    fn run(
        mut self,
        lost: &AtomicU64,
        passed: &AtomicU64,
        delay_ns: &AtomicU64,
        stop: &AtomicBool,
    ) {
        let (tx, rx) = std::sync::mpsc::channel::<(Instant, Instant, Vec<u8>, SocketAddr)>();
        let to = self.to.try_clone().unwrap();
        std::thread::scope(|scope| {
            scope.spawn(move || {
                link_priority();
                for (got, due, bytes, dest) in rx {
                    std::thread::sleep(due.saturating_duration_since(Instant::now()));
                    let _ = to.send_to(&bytes, dest);
                    delay_ns.fetch_add(got.elapsed().as_nanos() as u64, Ordering::Relaxed);
                    passed.fetch_add(1, Ordering::Relaxed);
                }
            });
            link_priority();
            let mut buf = [0u8; 65536];
            while !stop.load(Ordering::Relaxed) {
                let Ok((n, from)) = self.from.recv_from(&mut buf) else {
                    continue;
                };
                let got = Instant::now();
                *self.learn.lock().unwrap() = Some(from);
                let r = self.next();
                if r % 1000 < LOSS_PER_MILLE {
                    lost.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let Some(dest) = self.dest.or(*self.learned.lock().unwrap()) else {
                    continue;
                };
                let delay = DELAY_US.0 + (r >> 32) % (DELAY_US.1 - DELAY_US.0 + 1);
                let due = got + Duration::from_micros(delay);
                let _ = tx.send((got, due, buf[..n].to_vec(), dest));
            }
            drop(tx);
        });
    }

    /// SplitMix64.
    fn next(&mut self) -> u64 {
        self.seed = self.seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Which transport crosses the link.
#[derive(Clone, Copy, Debug)]
enum Transport {
    Zenoh,
    Udp,
}

/// What one run across the two hosts gave.
struct Run {
    plant: serde_json::Value,
    bridge: serde_json::Value,
    controller: serde_json::Value,
    /// In lockstep only: in real time a recorder that falls behind drops samples by design.
    recording: Option<Recording>,
    lost: u64,
    delay_us: f64,
}

/// Plant, recorder and bridge on the plant host; the controller on the other; the relay in
/// between.
fn across(hosts: &Hosts, test: &str, transport: Transport, plant_args: &[&str]) -> Run {
    // the plant does not wait for a recorder in real time: with the relay's threads above
    // every process a recorder (SCHED_FIFO 10) can fall behind and drop samples, as
    // designed, so only the lockstep runs are recorded
    let record = plant_args.contains(&"--lockstep");
    let (cpu_before, wall) = (children_cpu_s(), Instant::now());
    let inst = instance(test);
    let rec = TempFile(temp_path(test, "mcap"));
    let ns = &hosts.plant;
    let recorder = record.then(|| hosts.recorder(ns, &inst, &rec.0));
    let port = || free_udp_addr().port();
    let (bridge, ctrl_args, relay) = match transport {
        Transport::Zenoh => {
            let p = port();
            let relay = Relay::new(hosts, Some(format!("127.0.0.1:{p}").parse().unwrap()), None);
            let listen = format!("udp/127.0.0.1:{p}");
            let b = hosts.spawn(
                ns,
                "levsim-zenoh",
                &[
                    "--instance",
                    &inst,
                    "--listen",
                    &listen,
                    "--json",
                    "--report",
                    "0",
                ],
            );
            let c = vec![
                "--zenoh-connect".to_string(),
                format!("udp/{}", relay.outer),
            ];
            (b, c, relay)
        }
        Transport::Udp => {
            let bind: SocketAddr = format!("127.0.0.1:{}", port()).parse().unwrap();
            let ctrl: SocketAddr = format!("{}:{}", hosts.controller_ip, port())
                .parse()
                .unwrap();
            let relay = Relay::new(hosts, Some(bind), Some(ctrl));
            let b = hosts.spawn(
                ns,
                "levsim-bridge",
                &[
                    "--instance",
                    &inst,
                    "--bind",
                    &bind.to_string(),
                    "--peer",
                    &relay.inner.to_string(),
                    "--json",
                    "--report",
                    "0",
                ],
            );
            (b, vec!["--udp".to_string(), ctrl.to_string()], relay)
        }
    };
    // a Zenoh handshake datagram the relay loses costs Zenoh's 10 s open timeout
    let mut extra = vec!["--liveness-timeout", "60"];
    extra.extend_from_slice(plant_args);
    let args = plant_cli(&inst, if record { "2" } else { "1" }, &extra);
    let plant = hosts.spawn(ns, "levsim-plant", &args);
    let mut c_args = vec!["--instance", &inst, "--json", "--quiet"];
    c_args.extend(ctrl_args.iter().map(String::as_str));
    let ctrl = hosts.spawn(&hosts.controller, "levsim-controller", &c_args);
    let p = summary_json(
        &wait_output(plant, Duration::from_secs(240)),
        "levsim-plant",
    );
    let b = summary_json(&wait_output(bridge, Duration::from_secs(20)), "bridge");
    let c = summary_json(
        &wait_output(ctrl, Duration::from_secs(20)),
        "levsim-controller",
    );
    let recording = recorder.map(|r| finish_recording(r, &rec.0));
    // plant, recorder, bridge and controller: all reaped by now
    let cpu = 100.0 * (children_cpu_s() - cpu_before) / wall.elapsed().as_secs_f64();
    println!("{transport:?} plant: {p}\nbridge: {b}\ncontroller: {c}");
    let (lost, delay_us) = (relay.lost.load(Ordering::Relaxed), relay.mean_delay_us());
    println!(
        "{transport:?} across the link: relay lost {lost} of {} datagrams, mean delay {delay_us:.0} µs each way; plant turnaround p50 {} µs p99 {} µs p99.9 {} µs; bridge RTT p50 {} µs p99 {} µs p99.9 {} µs, re-sent {}; CPU of the four processes {cpu:.0} % of one core",
        relay.passed.load(Ordering::Relaxed) + lost,
        p["rtt_us"]["p50"], p["rtt_us"]["p99"], p["rtt_us"]["p999"],
        b["rtt_us"]["p50"], b["rtt_us"]["p99"], b["rtt_us"]["p999"], b["resent"]
    );
    assert_every_tick_accounted(&p);
    Run {
        plant: p,
        bridge: b,
        controller: c,
        recording,
        lost,
        delay_us,
    }
}

/// CPU time (user + system) of this process's reaped children so far (s).
fn children_cpu_s() -> f64 {
    // SAFETY: getrusage fills the rusage it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// The local iceoryx2 run of the same experiment, on the plant host.
fn local(hosts: &Hosts, test: &str, plant_args: &[&str]) -> Recording {
    let inst = instance(test);
    let rec = TempFile(temp_path(test, "mcap"));
    let ns = &hosts.plant;
    let recorder = hosts.recorder(ns, &inst, &rec.0);
    let args = plant_cli(&inst, "2", plant_args);
    let plant = hosts.spawn(ns, "levsim-plant", &args);
    let ctrl = hosts.spawn(ns, "levsim-controller", &["--instance", &inst, "--quiet"]);
    summary_json(
        &wait_output(plant, Duration::from_secs(180)),
        "levsim-plant",
    );
    wait_output(ctrl, Duration::from_secs(20));
    finish_recording(recorder, &rec.0)
}

const LOCKSTEP: &[&str] = &["--lockstep", "--duration", "6"];

#[test]
fn across_two_hosts_in_lockstep_zenoh_and_udp_reproduce_the_local_run_bit_for_bit() {
    let _serial = serial();
    let hosts = Hosts::new();
    let reference = local(&hosts, "hosts_ref", LOCKSTEP);
    assert_eq!(reference.zeta.len(), 30_000);
    for transport in [Transport::Zenoh, Transport::Udp] {
        let r = across(&hosts, &format!("hosts_{transport:?}"), transport, LOCKSTEP);
        let (p, b, c) = (&r.plant, &r.bridge, &r.controller);
        assert_eq!(p["counters"]["ticks"], 30_000, "{transport:?}");
        assert_eq!(p["counters"]["missed_commands"], 0, "{transport:?}");
        assert_eq!(b["published"], 30_000, "{transport:?}");
        assert_eq!(
            c["answered"], 30_000,
            "{transport:?}: stepped once per tick"
        );
        // the link lost datagrams (about 1 in 1000 each way) and the run still completed
        assert!(r.lost > 0, "{transport:?}: the relay lost nothing");
        assert!(
            r.delay_us >= DELAY_US.0 as f64,
            "{transport:?}: delay {} µs",
            r.delay_us
        );
        let recording = r.recording.as_ref().expect("a lockstep run is recorded");
        assert_same_streams(&reference, recording, &format!("{transport:?}"));
    }
}

#[test]
fn across_two_hosts_in_real_time_every_tick_is_accounted_for() {
    let _serial = serial();
    let hosts = Hosts::new();
    for transport in [Transport::Zenoh, Transport::Udp] {
        let r = across(
            &hosts,
            &format!("hosts_rt_{transport:?}"),
            transport,
            &["--duration", "2"],
        );
        let c = &r.plant["counters"];
        println!(
            "{transport:?} in real time across the link: answered {}, late {}, missed {}",
            c["answered_commands"], c["late_commands"], c["missed_commands"]
        );
        assert_eq!(c["ticks"], 10_000, "{transport:?}");
        let n = |v: &serde_json::Value| v.as_u64().unwrap();
        // every command the bridge published reached the plant as answered, late or stray
        assert!(
            n(&r.bridge["published"]) <= n(&r.bridge["forwarded"]),
            "{transport:?}"
        );
        assert_eq!(r.bridge["end_of_run"], true, "{transport:?}");
    }
}
