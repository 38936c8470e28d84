//! Generated C in the loop (docs/deploying.md): `levsim codegen` writes the controller, the
//! host's gcc builds the hosted UDP peer, and the plant flies the pulse experiment in
//! lockstep through `levsim-bridge` with the generated code as the "DSP board": in f64 it
//! matches the Rust controller, in f32 it is the executor's prediction bit for bit, the
//! direct form loses the disk as the analysis says, and in real time every tick is
//! accounted for. The bare-metal PIL run is in tests/pil.rs.
mod codegen_util;
mod common;

use codegen_util::*;
use common::*;
use levsim::codegen::check::{fly, Experiment, PEAK_AXES};
use levsim::codegen::realization::Realization;
use levsim::control::config::ControllerConfig;
use levsim::engine::EngineKind;
use levsim::model::{params::Params, system::CoupledSystem};
use levsim::sim::in_process::default_controller;
use levsim::sim::plant_sim::PlantSim;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

struct Flown {
    plant: serde_json::Value,
    peer: serde_json::Value,
    recording: levsim::record::reader::Recording,
}

/// Plant ⇄ bridge ⇄ UDP ⇄ the generated controller's hosted peer, recorded.
fn fly_hosted(test: &str, dir: &Path, plant_args: &[&str]) -> Flown {
    let run = BridgedPlant::start(test, plant_args);
    let board = Command::new(dir.join("levsim_udp_peer"))
        .args([
            "--bind",
            &run.peer.to_string(),
            "--peer",
            &run.bind.to_string(),
            "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the hosted peer starts");
    let landed = run.land(Duration::from_secs(300));
    let peer = json_of(
        &wait_output(board, Duration::from_secs(20)),
        "levsim_udp_peer",
    );
    println!("peer: {peer}");
    Flown {
        plant: landed.plant,
        peer,
        recording: landed.recording,
    }
}

/// The Rust reference controller on the lockstep plant in this process (bit for bit the
/// lockstep run of levsim-controller).
fn rust_commands(engine: EngineKind, ticks: u64) -> Vec<[f64; 4]> {
    let params = Params::default();
    let sys = CoupledSystem::new(&params).unwrap();
    let mut ctrl = default_controller(&sys, &ControllerConfig::default()).unwrap();
    let mut sim = PlantSim::new(&params, engine, &Default::default(), None).unwrap();
    (0..ticks)
        .map(|_| {
            let s = sim.sample().unwrap();
            let (u, _) = ctrl.step(s.seq, &s.zeta);
            sim.step(u).unwrap();
            u
        })
        .collect()
}

fn max_abs(v: &[[f64; 4]]) -> f64 {
    v.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()))
}

#[test]
fn the_generated_f64_controller_flies_as_the_rust_controller() {
    let _serial = serial();
    let dir = generate(
        "cg_f64",
        &["--precision", "f64", "--realization", "delta"],
        "host",
    );
    let r = fly_hosted("cg_f64", &dir, &["--lockstep", "--duration", "6"]);
    assert_eq!(r.plant["counters"]["answered_commands"], 30_000);
    assert_eq!(r.plant["levitation_lost_at_s"], serde_json::Value::Null);
    assert_eq!(r.peer["precision"], "f64");
    assert_eq!(r.peer["answered"], 30_000, "stepped once per tick");
    let got = commands(&r.recording, 30_000);
    let want = rust_commands(EngineKind::Sampled, 30_000);
    let dev = got
        .iter()
        .flatten()
        .zip(want.iter().flatten())
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    let rel = dev / max_abs(&want);
    println!("generated f64 (delta) against the Rust controller: max |Δu| {dev:.3e} V, {rel:.3e} relative");
    assert!(rel <= 1e-12, "relative deviation {rel:e}");
}

#[test]
fn the_generated_f32_controller_flies_the_carrier_engine_as_predicted() {
    let _serial = serial();
    let dir = generate(
        "cg_f32",
        &["--precision", "f32", "--realization", "delta"],
        "host",
    );
    let r = fly_hosted(
        "cg_f32",
        &dir,
        &["--lockstep", "--duration", "6", "--engine", "carrier"],
    );
    assert_eq!(r.plant["levitation_lost_at_s"], serde_json::Value::Null);
    assert_eq!(r.plant["touched"], false);
    assert_eq!(r.peer["precision"], "f32");
    let got = commands(&r.recording, 30_000);
    let params = Params::default();
    let e = Experiment {
        params: &params,
        engine: EngineKind::Carrier,
        duration_s: 6.0,
    };
    let p = plan(Realization::Delta);
    let (f32_flight, predicted) = fly::<f32>(&e, &p).unwrap();
    let (f64_flight, _) = fly::<f64>(&e, &p).unwrap();
    // the board computed what the executor predicted, to the bit
    let differing = differing_ticks(&got, &predicted);
    assert_eq!(
        differing, 0,
        "ticks whose f32 command differs from the prediction"
    );
    let mut peaks = [0.0f64; 5];
    for t in &r.recording.truth {
        for (p, i) in peaks.iter_mut().zip(PEAK_AXES) {
            *p = p.max(t.q[i].abs());
        }
    }
    assert_eq!(
        peaks, f32_flight.peaks,
        "the recorded peaks are the predicted ones"
    );
    let change = (0..5)
        .map(|i| (peaks[i] / f64_flight.peaks[i] - 1.0).abs())
        .fold(0.0, f64::max);
    println!(
        "f32 delta on the carrier engine: peaks {:?} (f64 {:?}), largest change {change:.2e}",
        peaks, f64_flight.peaks
    );
    assert!(change < 0.01, "peaks within 1 % of f64: {change}");
}

#[test]
fn the_direct_form_in_f32_loses_the_disk_as_the_analysis_says() {
    let _serial = serial();
    let dir = generate(
        "cg_direct",
        &["--precision", "f32", "--realization", "direct"],
        "host",
    );
    // (a second later its states overflow and it answers NaN, which the bridge drops: the
    // run ends before)
    let r = fly_hosted("cg_direct", &dir, &["--lockstep", "--duration", "1"]);
    let lost = r.plant["levitation_lost_at_s"].as_f64();
    println!("direct f32: levitation lost at {lost:?} s");
    assert!(lost.is_some_and(|t| t < 1.0), "{}", r.plant);
    let params = Params::default();
    let e = Experiment {
        params: &params,
        engine: EngineKind::Sampled,
        duration_s: 1.0,
    };
    let (predicted, _) = fly::<f32>(&e, &plan(Realization::Direct)).unwrap();
    assert_eq!(
        predicted.lost_at_s, lost,
        "lost when the executor predicted"
    );
}

#[test]
fn the_hosted_peer_in_real_time_accounts_for_every_tick() {
    let _serial = serial();
    let dir = generate("cg_rt", &["--realization", "delta"], "host");
    let r = fly_hosted("cg_rt", &dir, &["--duration", "3"]);
    let c = &r.plant["counters"];
    println!(
        "hosted f32 in real time: answered {}, missed {}, late {}; turnaround p50 {} µs p99 {} µs",
        c["answered_commands"],
        c["missed_commands"],
        c["late_commands"],
        r.plant["rtt_us"]["p50"],
        r.plant["rtt_us"]["p99"]
    );
    assert_eq!(c["ticks"], 15_000);
    // how many make the deadline is a property of the machine; what holds anywhere: every
    // tick accounted (asserted by fly_hosted) and the disk levitated under the hold policy
    assert_eq!(r.plant["levitation_lost_at_s"], serde_json::Value::Null);
    let answered = r.peer["answered"].as_u64().unwrap();
    assert!(answered <= 15_000 && answered > 0, "{}", r.peer);
}

#[test]
fn the_word_length_analysis_chooses_a_realization_that_keeps_f32_margins() {
    let _serial = serial();
    let out = bin("levsim")
        .args(["codegen", "--check", "--json", "--duration", "1"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let c: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let row = |r: &str, p: &str| {
        c["rounding"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["realization"] == r && x["precision"] == p)
            .unwrap_or_else(|| panic!("{r} {p}"))
            .clone()
    };
    let chosen = c["default_realization"].as_str().unwrap();
    let f = row(chosen, "f32");
    assert!(f["margin_change"].as_f64().unwrap() <= 0.01, "{f}");
    assert!(f["closed_loop_radius"].as_f64().unwrap() < 1.0);
    // the direct form's f32 closed loop is unstable, its coefficients rounded
    let d = row("direct", "f32");
    assert!(d["closed_loop_radius"].as_f64().unwrap() > 1.0, "{d}");
    assert!(d["input_margin"].is_null());
    // every f64 realization implements the same law
    for r in ["sos", "delta", "ss"] {
        let x = row(r, "f64");
        assert!(x["margin_change"].as_f64().unwrap() < 1e-6, "{x}");
    }
    println!("default realization {chosen}: {f}");
}

#[test]
fn what_cannot_be_generated_is_one_line_and_writes_nothing() {
    let dir = temp_path("cg_refused", "c");
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = TempFile(temp_path("cg_refused", "toml"));
    std::fs::write(&cfg.0, "[liftoff]\nenabled = true\n").unwrap();
    let lqg = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/controller-lqg.toml");
    let lqg = lqg.to_str().unwrap();
    let cfg_s = cfg.0.to_str().unwrap();
    let dir_s = dir.to_str().unwrap();
    for (args, want) in [
        (
            vec![
                "codegen",
                "--controller-config",
                cfg_s,
                "--realization",
                "sos",
                "-o",
                dir_s,
            ],
            "liftoff.enabled",
        ),
        (
            vec![
                "codegen",
                "--controller-config",
                lqg,
                "--realization",
                "sos",
                "-o",
                dir_s,
            ],
            "`ss` or `delta`",
        ),
        (vec!["codegen"], "nothing to do"),
        (
            vec!["codegen", "--realization", "biquad", "-o", dir_s],
            "unknown realization",
        ),
    ] {
        let out = bin("levsim").args(&args).output().unwrap();
        let err = text(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
        assert!(!dir.exists(), "nothing written for {args:?}");
    }
}

#[test]
fn a_serial_line_that_is_not_there_is_one_line() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let line = format!("127.0.0.1:{port}");
    let (bind, bridge) = (free_udp_addr().to_string(), free_udp_addr().to_string());
    let out = bin("levsim-serial")
        .args([
            "--bind",
            &bind,
            "--bridge",
            &bridge,
            "--line",
            &line,
            "--connect-timeout",
            "0.3",
        ])
        .output()
        .unwrap();
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cannot connect to the serial line at {line}")),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// The hosted peer against `fake_bridge.py --udp` (the harness's own driver): a malformed and
/// a foreign datagram counted, a late answer's ζ re-sent and answered again.
#[test]
fn the_hosted_peer_counts_malformed_and_foreign_datagrams() {
    let dir = generate("cg_udp_driver", &["--realization", "delta"], "host");
    let port = free_udp_addr().port().to_string();
    let mut peer = Command::new(dir.join("levsim_udp_peer"))
        .args([
            "--bind",
            &format!("127.0.0.1:{port}"),
            "--json",
            "--no-fifo",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the hosted peer starts");
    // the driver's first datagram is the malformed one: wait until the peer has bound
    let mut listening = String::new();
    use std::io::BufRead;
    std::io::BufReader::new(peer.stderr.take().expect("stderr"))
        .read_line(&mut listening)
        .unwrap();
    assert!(listening.contains("listening on"), "{listening}");
    let out = Command::new("python3")
        .arg(dir.join("pil/fake_bridge.py"))
        .args(["--udp", "--port", &port, "-n", "300"])
        .output()
        .expect("python3 runs");
    // SIGTERM: the peer prints its counts and exits 0
    signal(&peer, libc::SIGTERM);
    let counts = json_of(
        &wait_output(peer, Duration::from_secs(10)),
        "levsim_udp_peer",
    );
    println!("{}{}\npeer: {counts}", text(&out.stdout), text(&out.stderr));
    assert!(
        out.status.success(),
        "fake_bridge.py --udp against the hosted peer failed"
    );
    assert_eq!(counts["malformed"], 1, "{counts}");
    assert_eq!(counts["foreign"], 1, "{counts}");
    assert_eq!(counts["answered"], 300, "stepped once per seq: {counts}");
}
