//! The HIL runtime as separate processes over iceoryx2 (issue: real-time HIL runtime).
//! Every test uses its own instance.
mod common;
use common::*;
use levsim::ipc::services::{Ipc, Truth};
use levsim::record::reader::read_recording;
use std::time::Duration;

fn run_lockstep(test: &str, engine: &str, rec: &TempFile) -> serde_json::Value {
    let inst = instance(test);
    let out = bin("levsim")
        .args([
            "run",
            "--lockstep",
            "--engine",
            engine,
            "--instance",
            &inst,
            "--json",
            "--record",
        ])
        .arg(&rec.0)
        .output()
        .expect("levsim run");
    assert!(
        out.status.success(),
        "levsim run failed: {}",
        text(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("summary JSON")
}

fn assert_pulse_experiment_stable(s: &serde_json::Value, rec: &TempFile) {
    let peak = |c: &str| s[c]["peak"].as_f64().unwrap();
    let fin = |c: &str| s[c]["final_abs"].as_f64().unwrap();
    println!("summary: {}", serde_json::to_string_pretty(s).unwrap());
    // the pulses move the disk visibly, and it stays far from the plates (134 µm)
    assert!(
        peak("z_um") > 0.1 && peak("z_um") < 5.0,
        "z peak {}",
        peak("z_um")
    );
    for c in ["theta_urad", "phi_urad"] {
        assert!(peak(c) > 5.0 && peak(c) < 200.0, "{c} peak {}", peak(c));
    }
    // z and the tilts return to equilibrium within the run
    assert!(fin("z_um") < 0.05 * peak("z_um"), "z final {}", fin("z_um"));
    assert!(s["z_um"]["settling_s"].as_f64().is_some());
    // the lateral loop is slow (0.2 Hz modes); bounded here, decay checked in-process
    for c in ["x_um", "y_um"] {
        assert!(peak(c) < 60.0, "{c} peak {}", peak(c));
    }
    assert_eq!(s["touched"], false);
    let st = &s["last_status"];
    assert_eq!(st["ticks"], 30000);
    assert_eq!(st["missed"], 0);
    let r = read_recording(&rec.0).expect("recording");
    assert!(!r.truncated);
    assert_eq!(r.zeta.len(), 30000);
    assert_eq!(r.u.len(), 30000);
    assert_eq!(r.truth.len(), 30000);
    assert!(r.zeta.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    assert!(r.u.iter().zip(&r.zeta).all(|(u, z)| u.seq == z.seq));
}

#[test]
fn lockstep_pulse_experiment_is_stable_on_the_sampled_engine() {
    let _serial = serial();
    let rec = TempFile(temp_path("pulse_sampled", "mcap"));
    let s = run_lockstep("pulse_sampled", "sampled", &rec);
    assert_pulse_experiment_stable(&s, &rec);
}

#[test]
fn lockstep_pulse_experiment_is_stable_on_the_carrier_engine() {
    let _serial = serial();
    let rec = TempFile(temp_path("pulse_carrier", "mcap"));
    let s = run_lockstep("pulse_carrier", "carrier", &rec);
    assert_pulse_experiment_stable(&s, &rec);
}

#[test]
fn two_lockstep_runs_give_bit_identical_streams() {
    let _serial = serial();
    let (a, b) = (
        TempFile(temp_path("det_a", "mcap")),
        TempFile(temp_path("det_b", "mcap")),
    );
    run_lockstep("det_a", "sampled", &a);
    run_lockstep("det_b", "sampled", &b);
    let (ra, rb) = (read_recording(&a.0).unwrap(), read_recording(&b.0).unwrap());
    assert_eq!(ra.zeta.len(), 30000);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (x, y) in ra.zeta.iter().zip(&rb.zeta) {
        assert_eq!((x.seq, x.t_ns, x.flags), (y.seq, y.t_ns, y.flags));
        assert_eq!(bits(&x.zeta), bits(&y.zeta), "ζ differs at seq {}", x.seq);
    }
    assert_eq!(ra.u, rb.u);
    assert_eq!(ra.truth, rb.truth);
    assert_eq!(ra.controller, rb.controller);
}

#[test]
fn open_loop_diverges_at_the_z_eigenvalue() {
    let _serial = serial();
    let inst = instance("open_loop");
    let ipc = Ipc::new(&inst, "test").unwrap();
    let truth = ipc.subscriber::<Truth>().unwrap();
    let plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "1.2",
            "--wait-controller",
            "0",
            "--initial",
            "z=1e-7",
            "--json",
            "--quiet",
        ],
    );
    let mut z = Vec::new();
    let end = std::time::Instant::now() + Duration::from_secs(20);
    while std::time::Instant::now() < end {
        truth
            .drain(|t| z.push((t.t_ns as f64 * 1e-9, t.q[2], t.u_applied_v)))
            .unwrap();
        if z.last().is_some_and(|l| l.0 >= 1.1998) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = wait_output(plant, Duration::from_secs(20));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let sum: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(sum["counters"]["ticks"], 6000);
    assert_eq!(
        sum["counters"]["missed_commands"], 6000,
        "nobody answered, every command missed"
    );
    // the plant held ū throughout
    assert!(z
        .iter()
        .all(|s| s.2 == [1.7700046008360137; 4] || (s.2[0] - 1.7700046).abs() < 1e-6));
    let at = |t: f64| z.iter().find(|s| s.0 >= t).map(|s| s.1).expect("sample");
    let rate = (at(1.1) / at(0.5)).ln() / 0.6;
    assert!(
        (rate / 6.4005 - 1.0).abs() < 0.01,
        "open-loop growth {rate} rad/s"
    );
}

#[test]
fn a_second_controller_is_refused() {
    let _serial = serial();
    let inst = instance("second_ctrl");
    let plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--lockstep",
            "--duration",
            "1000",
            "--quiet",
        ],
    );
    let first = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    std::thread::sleep(Duration::from_millis(1500));
    let second = bin("levsim-controller")
        .args(["--instance", &inst])
        .output()
        .unwrap();
    assert!(!second.status.success());
    let err = text(&second.stderr);
    assert!(
        err.contains("another controller is already connected"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    signal(&plant, libc::SIGINT);
    signal(&first, libc::SIGINT);
    let p = wait_output(plant, Duration::from_secs(10));
    let _ = wait_output(first, Duration::from_secs(10));
    assert!(p.status.success(), "plant: {}", text(&p.stderr));
}

#[test]
fn a_killed_controller_is_counted_and_a_restarted_one_resumes_control() {
    let _serial = serial();
    let inst = instance("restart");
    let ipc = Ipc::new(&inst, "test").unwrap();
    let truth = ipc.subscriber::<Truth>().unwrap();
    let ctrl = spawn(
        "levsim-controller",
        &["--instance", &inst, "--quiet", "--persist"],
    );
    let plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "5",
            "--initial",
            "z=1e-6",
            "--json",
            "--quiet",
        ],
    );
    let mut samples = Vec::new();
    let mut collect = |d: Duration| {
        let end = std::time::Instant::now() + d;
        while std::time::Instant::now() < end {
            truth.drain(|t| samples.push((t.seq, t.q[2]))).unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    collect(Duration::from_millis(1500));
    signal(&ctrl, libc::SIGKILL);
    let _ = wait_output(ctrl, Duration::from_secs(5));
    collect(Duration::from_millis(400));
    let ctrl2 = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    collect(Duration::from_secs(6));
    let out = wait_output(plant, Duration::from_secs(20));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let c2 = wait_output(ctrl2, Duration::from_secs(10));
    assert!(c2.status.success(), "{}", text(&c2.stderr));
    let sum: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let c = &sum["counters"];
    println!("plant counters: {c}");
    assert_eq!(c["ticks"], 25000, "the plant keeps its clock");
    let missed = c["missed_commands"].as_u64().unwrap();
    assert!(
        (1500..15000).contains(&missed),
        "missed {missed} (outage ≥ 0.4 s)"
    );
    // the seq stream stayed contiguous and control resumed: the disk is back at equilibrium
    assert!(
        samples.windows(2).all(|w| w[1].0 == w[0].0 + 1),
        "truth seq gaps"
    );
    let last = samples.last().unwrap();
    assert_eq!(last.0, 24999);
    assert!(last.1.abs() < 0.05e-6, "z at the end {} m", last.1);
}

#[test]
fn a_ten_second_real_time_run_prints_its_timing_statistics() {
    let _serial = serial();
    let inst = instance("rt10");
    let out = bin("levsim")
        .args([
            "run",
            "--instance",
            &inst,
            "--duration",
            "10",
            "--no-record",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s = text(&out.stdout);
    println!("{s}");
    let line = s
        .lines()
        .find(|l| l.starts_with("timing:"))
        .expect("a timing line");
    assert!(line.contains("50000 ticks"), "{line}");
    assert!(line.contains("missed") && line.contains("overruns") && line.contains("p99"));
}
