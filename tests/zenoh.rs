//! The controller on another host over Zenoh (docs/remote.md): plant ⇄ `levsim-zenoh` ⇄
//! Zenoh ⇄ `levsim-controller --zenoh-connect`, in lockstep bit for bit the local iceoryx2
//! run, and in real time with every tick accounted. Every test has its own instance and
//! its own ports.
mod common;
use common::*;
use levsim::record::reader::Recording;
use std::time::Duration;

/// The plant's arguments of a lockstep run of the pulse experiment.
const LOCKSTEP: &[&str] = &["--lockstep", "--duration", "6"];

/// Plant ⇄ iceoryx2 ⇄ levsim-controller, recorded: the reference.
fn local_run(test: &str, plant_args: &[&str]) -> Recording {
    let inst = instance(test);
    let rec = TempFile(temp_path(test, "mcap"));
    let recorder = spawn_recorder(&inst, &rec.0);
    let mut args = vec!["--instance", &inst, "--json", "--quiet"];
    args.extend_from_slice(plant_args);
    let plant = spawn("levsim-plant", &args);
    let ctrl = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    summary_json(
        &wait_output(plant, Duration::from_secs(180)),
        "levsim-plant",
    );
    wait_output(ctrl, Duration::from_secs(20));
    finish_recording(recorder, &rec.0)
}

/// What one closed loop over Zenoh gave.
struct ZenohRun {
    plant: serde_json::Value,
    bridge: serde_json::Value,
    controller: serde_json::Value,
    recording: Recording,
}

/// The two ends' Zenoh arguments.
struct Ends<'a> {
    bridge: Vec<&'a str>,
    controller: Vec<&'a str>,
}

/// Plant ⇄ levsim-zenoh ⇄ Zenoh ⇄ levsim-controller, recorded; the bridge first, the
/// controller last (it connects to the bridge).
fn zenoh_run(test: &str, plant_args: &[&str], ends: &Ends) -> ZenohRun {
    let inst = instance(test);
    let rec = TempFile(temp_path(test, "mcap"));
    let recorder = spawn_recorder(&inst, &rec.0);
    let mut b_args = vec!["--instance", &inst, "--json", "--report", "0"];
    b_args.extend(&ends.bridge);
    let bridge = spawn("levsim-zenoh", &b_args);
    let args = plant_cli(&inst, "2", plant_args);
    let plant = spawn("levsim-plant", &args);
    let mut c_args = vec!["--instance", &inst, "--json", "--quiet"];
    c_args.extend(&ends.controller);
    let ctrl = spawn("levsim-controller", &c_args);
    let p = summary_json(
        &wait_output(plant, Duration::from_secs(180)),
        "levsim-plant",
    );
    let b_out = wait_output(bridge, Duration::from_secs(20));
    println!("bridge stderr: {}", text(&b_out.stderr));
    let b = summary_json(&b_out, "levsim-zenoh");
    let c = summary_json(
        &wait_output(ctrl, Duration::from_secs(20)),
        "levsim-controller",
    );
    let recording = finish_recording(recorder, &rec.0);
    println!("plant: {p}\nbridge: {b}\ncontroller: {c}");
    assert_every_tick_accounted(&p);
    let n = |v: &serde_json::Value| v.as_u64().unwrap();
    // nothing malformed; in lockstep nothing dropped but the second answers to re-sent ζ
    // (in real time an answer can also come too late for the window of recent ζ)
    let d = &b["dropped"];
    let late = if p["lockstep"] == true {
        0
    } else {
        n(&d["unknown_seq"])
    };
    assert_eq!(n(&b["dropped_total"]), n(&d["stale_seq"]) + late, "{d}");
    if p["lockstep"] == true {
        assert!(n(&d["stale_seq"]) <= n(&b["resent"]), "{b}");
    }
    assert_eq!(b["end_of_run"], true);
    assert!(n(&c["answered"]) <= n(&b["forwarded"]));
    ZenohRun {
        plant: p,
        bridge: b,
        controller: c,
        recording,
    }
}

/// Local endpoints on a fresh port: the bridge listens, the controller connects.
fn tcp_ends(port: u16) -> (String, String) {
    (
        format!("tcp/127.0.0.1:{port}"),
        format!("tcp/127.0.0.1:{port}"),
    )
}

#[test]
fn lockstep_over_zenoh_reproduces_the_iceoryx2_run_bit_for_bit() {
    let _serial = serial();
    let reference = local_run("zenoh_ref", LOCKSTEP);
    let (listen, connect) = tcp_ends(free_tcp_port());
    let ends = Ends {
        bridge: vec!["--listen", &listen],
        controller: vec!["--zenoh-connect", &connect],
    };
    let r = zenoh_run("zenoh_lockstep", LOCKSTEP, &ends);
    let (p, b, c) = (&r.plant, &r.bridge, &r.controller);
    assert_eq!(p["counters"]["ticks"], 30_000);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert_eq!(b["forwarded"], 30_000);
    assert_eq!(b["published"], 30_000);
    assert_eq!(c["answered"], 30_000, "stepped exactly once per tick");
    assert_eq!(p["touched"], false);
    println!(
        "Zenoh RTT (lockstep, TCP loopback): p50 {} µs, p99 {} µs, max {} µs; re-sent {}",
        b["rtt_us"]["p50"], b["rtt_us"]["p99"], b["rtt_us"]["max"], b["resent"]
    );
    assert_same_streams(&reference, &r.recording, "Zenoh");
}

#[test]
fn the_controller_over_zenoh_in_real_time_accounts_for_every_tick() {
    let _serial = serial();
    let (listen, connect) = tcp_ends(free_tcp_port());
    let ends = Ends {
        bridge: vec!["--listen", &listen],
        controller: vec!["--zenoh-connect", &connect],
    };
    let r = zenoh_run("zenoh_realtime", &["--duration", "2"], &ends);
    let c = &r.plant["counters"];
    println!(
        "real time over Zenoh: answered {}, missed {}, late {}; bridge RTT p50 {} µs p99 {} µs",
        c["answered_commands"],
        c["missed_commands"],
        c["late_commands"],
        r.bridge["rtt_us"]["p50"],
        r.bridge["rtt_us"]["p99"]
    );
    // how many commands make the deadline is the machine's (a benchmark figure), and with
    // it whether the held commands keep the disk up; what must hold anywhere: every tick
    // accounted for and recorded
    assert_eq!(c["ticks"], 10_000);
    assert_eq!(r.recording.truth.len(), 10_000);
}

/// A scratch directory with a test CA and certificates made by `openssl`: the bridge's
/// (for `localhost`), the controller's (common name `controller`) and a rogue's (common
/// name `rogue`, signed by the same CA: a host of the lab that is not the controller).
struct Pki {
    dir: std::path::PathBuf,
}

impl Pki {
    fn new(test: &str) -> Pki {
        let dir = temp_path(test, "pki");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let pki = Pki { dir };
        pki.openssl(&[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            "2",
            "-subj",
            "/CN=levsim test CA",
        ]);
        for (name, dns) in [
            ("bridge", "localhost"),
            ("controller", "controller"),
            ("rogue", "rogue"),
        ] {
            pki.openssl(&[
                "req",
                "-newkey",
                "ec",
                "-pkeyopt",
                "ec_paramgen_curve:prime256v1",
                "-nodes",
                "-keyout",
                &format!("{name}.key"),
                "-out",
                &format!("{name}.csr"),
                "-subj",
                &format!("/CN={name}"),
            ]);
            let ext = format!(
                "subjectAltName=DNS:{dns}\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth\n"
            );
            std::fs::write(pki.path(&format!("{name}.ext")), ext).unwrap();
            pki.openssl(&[
                "x509",
                "-req",
                "-in",
                &format!("{name}.csr"),
                "-CA",
                "ca.pem",
                "-CAkey",
                "ca.key",
                "-CAcreateserial",
                "-out",
                &format!("{name}.pem"),
                "-days",
                "2",
                "-extfile",
                &format!("{name}.ext"),
            ]);
        }
        pki
    }

    fn openssl(&self, args: &[&str]) {
        let out = std::process::Command::new("openssl")
            .args(args)
            .current_dir(&self.dir)
            .output()
            .expect("openssl runs (Debian's openssl package)");
        assert!(
            out.status.success(),
            "openssl {args:?}: {}",
            text(&out.stderr)
        );
    }

    fn path(&self, f: &str) -> String {
        self.dir.join(f).display().to_string()
    }

    /// A Zenoh configuration file for one end, written into the directory.
    fn config(&self, name: &str, json5: &str) -> String {
        let p = self.path(&format!("{name}.json5"));
        std::fs::write(&p, json5).unwrap();
        p
    }

    /// A client's configuration: the CA, and with `cert` that certificate and key.
    fn client(&self, name: &str, cert: Option<&str>, timeout_ms: u64) -> String {
        let creds = cert.map_or(String::new(), |c| {
            format!(
                r#"connect_certificate: "{}", connect_private_key: "{}", enable_mtls: true,"#,
                self.path(&format!("{c}.pem")),
                self.path(&format!("{c}.key"))
            )
        });
        self.config(
            name,
            &format!(
                r#"{{ mode: "client", connect: {{ timeout_ms: {timeout_ms} }},
                  transport: {{ link: {{ tls: {{ root_ca_certificate: "{}", {creds} }} }} }} }}"#,
                self.path("ca.pem")
            ),
        )
    }
}

impl Drop for Pki {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The bridge's configuration: TLS only, client certificates required (mutual TLS), and
/// access control: the holder of the `controller` certificate may subscribe to ζ and put
/// commands; anyone else (the `anyone` subject matches every link) is refused the command
/// key, and everything else by default. Anyone may learn that the bridge subscribes to the
/// command key: a Zenoh publisher sends only to known subscribers, so this makes the
/// rogue's library send every put, as an attacker's own code would, and each is refused.
fn bridge_config(pki: &Pki) -> String {
    pki.config(
        "bridge",
        &format!(
            r#"{{
  mode: "peer",
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{ca}", listen_certificate: "{cert}", listen_private_key: "{key}",
    enable_mtls: true,
  }} }} }},
  access_control: {{
    enabled: true,
    default_permission: "deny",
    rules: [
      {{ id: "controller-in", messages: ["put"], flows: ["ingress"], permission: "allow",
         key_exprs: ["levsim/*/u/publish_subscribe"] }},
      {{ id: "controller-subscribes", messages: ["declare_subscriber"], flows: ["ingress"],
         permission: "allow", key_exprs: ["levsim/*/zeta/publish_subscribe"] }},
      {{ id: "controller-out", messages: ["put", "declare_subscriber"], flows: ["egress"],
         permission: "allow", key_exprs: ["levsim/**"] }},
      {{ id: "no-commands", messages: ["put"], flows: ["ingress"], permission: "deny",
         key_exprs: ["levsim/*/u/publish_subscribe"] }},
      {{ id: "see-the-command-subscriber", messages: ["declare_subscriber"], flows: ["egress"],
         permission: "allow", key_exprs: ["levsim/*/u/publish_subscribe"] }},
    ],
    subjects: [
      {{ id: "controller", cert_common_names: ["controller"] }},
      {{ id: "anyone" }},
    ],
    policies: [
      {{ rules: ["controller-in", "controller-subscribes", "controller-out"], subjects: ["controller"] }},
      {{ rules: ["no-commands", "see-the-command-subscriber"], subjects: ["anyone"] }},
    ],
  }},
}}"#,
            ca = pki.path("ca.pem"),
            cert = pki.path("bridge.pem"),
            key = pki.path("bridge.key")
        ),
    )
}

/// A rogue on the command key: a Zenoh client with a valid certificate of the lab's CA
/// that is not the controller's, putting well-formed commands (for a seq no ζ had) every
/// millisecond until stopped. Returns how many it put.
fn rogue(
    config: String,
    endpoint: String,
    inst: String,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    use levsim::bridge::datagram::CommandDatagram;
    use levsim::zenoh::link;
    std::thread::spawn(move || {
        let l = link::ZenohLink {
            config_file: Some(config.into()),
            connect: vec![endpoint],
            ..Default::default()
        };
        let session = l
            .open()
            .expect("the rogue has a valid certificate: it connects");
        let p = link::publisher(&session, &levsim::zenoh::keys::u(&inst)).unwrap();
        let mut n = 0;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            let cmd = CommandDatagram {
                seq: 1 << 40,
                u: [0.0; 4],
            };
            if link::put(&p, &cmd.encode()).is_ok() {
                n += 1;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        n
    })
}

#[test]
fn over_mutual_tls_a_rogue_is_refused_and_counted_and_no_certificate_cannot_connect() {
    let _serial = serial();
    let pki = Pki::new("zenoh_tls");
    let port = free_tcp_port();
    let (listen, connect) = (
        format!("tls/localhost:{port}"),
        format!("tls/localhost:{port}"),
    );
    let bridge_cfg = bridge_config(&pki);
    let ctrl_cfg = pki.client("controller", Some("controller"), 20_000);
    let ends = Ends {
        bridge: vec!["--listen", &listen, "--zenoh-config", &bridge_cfg],
        controller: vec!["--zenoh-connect", &connect, "--zenoh-config", &ctrl_cfg],
    };
    // the rogue puts throughout the run
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let inst = instance("zenoh_tls");
    let runner = {
        let ends_bridge: Vec<String> = ends.bridge.iter().map(|s| s.to_string()).collect();
        let ends_ctrl: Vec<String> = ends.controller.iter().map(|s| s.to_string()).collect();
        std::thread::spawn(move || {
            let e = Ends {
                bridge: ends_bridge.iter().map(String::as_str).collect(),
                controller: ends_ctrl.iter().map(String::as_str).collect(),
            };
            zenoh_run("zenoh_tls", &["--lockstep", "--duration", "2"], &e)
        })
    };
    // (the bridge listens once the plant is up; the rogue waits for it like the controller)
    let rogue_cfg = pki.client("rogue", Some("rogue"), 20_000);
    let rogue = rogue(rogue_cfg, connect.clone(), inst, stop.clone());
    let r = runner.join().expect("the run completes");
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let put = rogue.join().expect("the rogue ran");
    let (p, b, c) = (&r.plant, &r.bridge, &r.controller);
    println!(
        "the rogue put {put} commands; refused by access control: {}",
        b["refused_by_access_control"]
    );
    assert_eq!(p["counters"]["ticks"], 10_000);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert_eq!(b["published"], 10_000);
    assert_eq!(c["answered"], 10_000);
    // not one of the rogue's commands reached the relay (they answer no ζ: unknown seq)
    assert_eq!(b["dropped"]["unknown_seq"], 0, "{b}");
    assert!(put >= 100, "the rogue put {put} commands during the run");
    let refused = b["refused_by_access_control"].as_u64().unwrap();
    // the rogue also put before the bridge subscribed and after it ended; those went
    // nowhere. Throughout the 2 s run it put about one a millisecond, each refused
    assert!(
        refused >= 500 && refused <= put + 2,
        "refused {refused} of {put}"
    );

    // a controller without a client certificate cannot connect: one line, exit 1
    let bridge = spawn(
        "levsim-zenoh",
        &[
            "--instance",
            &instance("zenoh_nocert"),
            "--listen",
            &listen,
            "--zenoh-config",
            &bridge_cfg,
            "--quiet",
        ],
    );
    let anon = pki.client("anonymous", None, 2_000);
    let out = wait_output(
        spawn(
            "levsim-controller",
            &[
                "--instance",
                &instance("zenoh_nocert"),
                "--zenoh-connect",
                &connect,
                "--zenoh-config",
                &anon,
                "--quiet",
            ],
        ),
        Duration::from_secs(30),
    );
    signal(&bridge, libc::SIGINT);
    wait_output(bridge, Duration::from_secs(10));
    let err = text(&out.stderr);
    println!("without a certificate: {err}");
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(err.contains("Zenoh session"), "{err}");
}

#[test]
fn the_python_controller_over_zenoh_keeps_the_disk_levitated() {
    let has_zenoh = std::process::Command::new("python3")
        .args(["-c", "import zenoh"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_zenoh {
        oracle_missing(
            "the Eclipse Zenoh Python bindings",
            "python3 -m pip install eclipse-zenoh==1.10.2",
        );
        return;
    }
    let _serial = serial();
    let inst = instance("zenoh_python");
    let model = export_model("zenoh_python");
    let rec = TempFile(temp_path("zenoh_python", "mcap"));
    let recorder = spawn_recorder(&inst, &rec.0);
    let (listen, connect) = tcp_ends(free_tcp_port());
    let bridge = spawn(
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
    let plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--lockstep",
            "--duration",
            "2",
            "--min-subscribers",
            "2",
            "--liveness-timeout",
            "30",
            "--json",
            "--quiet",
        ],
    );
    let py = spawn_python_controller(&model.0, &["--instance", &inst, "--zenoh", &connect]);
    let p = summary_json(
        &wait_output(plant, Duration::from_secs(300)),
        "levsim-plant",
    );
    let b = summary_json(
        &wait_output(bridge, Duration::from_secs(20)),
        "levsim-zenoh",
    );
    let r = finish_recording(recorder, &rec.0);
    let py = wait_output(py, Duration::from_secs(30));
    println!("plant: {p}\nbridge: {b}\npython: {}", text(&py.stderr));
    assert!(py.status.success(), "python: {}", text(&py.stderr));
    assert_eq!(p["counters"]["ticks"], 10_000);
    assert_eq!(p["counters"]["missed_commands"], 0);
    assert_eq!(b["published"], 10_000);
    assert_eq!(p["touched"], false);
    assert_eq!(p["levitation_lost_at_s"], serde_json::Value::Null);
    // the z pulse at 0.2 s moved the disk visibly, and it came back
    let peak = r.truth.iter().map(|t| t.q[2].abs()).fold(0.0, f64::max);
    assert!((1e-7..5e-6).contains(&peak), "peak |z| {peak} m");
}
