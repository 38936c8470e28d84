//! The HIL runtime as separate processes over iceoryx2 (issue: real-time HIL runtime).
//! Every test uses its own instance.
mod common;
use common::*;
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
    assert_eq!(st["tick"], 30000);
    assert_eq!(st["missed_commands"], 0);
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
    let rec_file = TempFile(temp_path("open_loop", "mcap"));
    let recorder = spawn_recorder(&inst, &rec_file.0);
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
    let out = wait_output(plant, Duration::from_secs(30));
    let r = finish_recording(recorder, &rec_file.0);
    let sum: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // unanswered, z leaves the sampled model's linear range (h/4 = 33.5 µm, e^(6.4 t)·0.1 µm)
    // at about 0.91 s: the run goes on to its end and the plant exits 4, the disk lost
    assert_eq!(out.status.code(), Some(4), "{} {sum}", text(&out.stderr));
    let lost_at = sum["levitation_lost_at_s"].as_f64().expect("lost");
    assert!((0.85..0.95).contains(&lost_at), "lost at {lost_at} s");
    assert_eq!(sum["counters"]["ticks"], 6000);
    assert_eq!(
        sum["counters"]["missed_commands"], 6000,
        "nobody answered, every command missed"
    );
    assert_every_tick_accounted(&sum);
    assert_eq!(r.truth.len(), 6000);
    // the plant held ū throughout
    assert!(r
        .truth
        .iter()
        .all(|t| t.u_applied_v == [1.7700046008360137; 4]));
    let at = |t: f64| {
        r.truth
            .iter()
            .find(|s| s.t_ns as f64 * 1e-9 >= t)
            .map(|s| s.q[2])
            .expect("sample")
    };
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
    let mut plant = spawn(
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
    let mut first = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    // the first controller is connected and answering: the lockstep plant ticks only on
    // its answers
    let mut watch = StatusWatch::open(&inst);
    watch.wait_for(&mut plant, "the plant", "answered commands", |s| {
        s.answered_commands > 0
    });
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
    // the first controller kept its place and still serves the plant
    assert_running(&mut first, "the first controller", "the refusal");
    let before = watch.poll().expect("a status").answered_commands;
    watch.wait_for(
        &mut plant,
        "the plant",
        "more answers after the refusal",
        |s| s.answered_commands > before,
    );
    drop(watch);
    signal(&plant, libc::SIGINT);
    signal(&first, libc::SIGINT);
    let p = wait_output(plant, Duration::from_secs(10));
    let _ = wait_output(first, Duration::from_secs(10));
    assert_eq!(
        p.status.code(),
        Some(130),
        "plant stopped mid-run: {}",
        text(&p.stderr)
    );
}

#[test]
fn a_killed_controller_is_counted_and_a_restarted_one_resumes_control() {
    let _serial = serial();
    let inst = instance("restart");
    let rec_file = TempFile(temp_path("restart", "mcap"));
    let recorder = spawn_recorder(&inst, &rec_file.0);
    let ctrl = spawn(
        "levsim-controller",
        &["--instance", &inst, "--quiet", "--persist"],
    );
    let mut plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "5",
            "--initial",
            "z=1e-6",
            "--min-subscribers",
            "2",
            "--json",
            "--quiet",
        ],
    );
    // the first controller is in control, and has had 1 s to take the disk from z = 1 µm to
    // equilibrium, before it is killed: then the outage, however long a loaded machine takes
    // to start the second controller, starts from a disk at rest (the unstable z mode grows
    // e^{6.4 t}; from 1 µm a 1 s outage alone would reach the plates)
    let mut watch = StatusWatch::open(&inst);
    let at_kill = watch.wait_for(&mut plant, "the plant", "1 s of answered commands", |s| {
        s.answered_commands > 5000
    });
    signal(&ctrl, libc::SIGKILL);
    let killed = wait_output(ctrl, Duration::from_secs(5));
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&killed.status),
        Some(libc::SIGKILL),
        "the first controller died of the SIGKILL"
    );
    // the plant sees the outage (commands missed since the kill) before the new controller
    // starts
    watch.wait_for(
        &mut plant,
        "the plant",
        "commands missed after the kill",
        |s| s.missed_commands > at_kill.missed_commands,
    );
    drop(watch);
    let ctrl2 = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    let out = wait_output(plant, Duration::from_secs(30));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let c2 = wait_output(ctrl2, Duration::from_secs(10));
    assert!(c2.status.success(), "{}", text(&c2.stderr));
    let r = finish_recording(recorder, &rec_file.0);
    let sum: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let c = &sum["counters"];
    println!("plant counters: {c}");
    assert_eq!(c["ticks"], 25000, "the plant keeps its clock");
    assert_every_tick_accounted(&sum);
    assert!(
        c["missed_commands"].as_u64().unwrap() > 0,
        "the outage is counted"
    );
    // in the recording: a run of held commands (the outage), then answers again
    let held = |t: &&levsim::ipc::messages::TruthSample| {
        t.flags & levsim::ipc::messages::FLAG_COMMAND_HELD != 0
    };
    let outage_start = r.truth.iter().position(|t| held(&t)).expect("an outage");
    let resumed = r.truth[outage_start..]
        .iter()
        .position(|t| !held(&t))
        .expect("control resumed");
    println!("outage from seq {outage_start}, {resumed} ticks");
    // the kill's outage: the longest run of held commands, answered ticks (the first
    // controller) before it and answered ticks (the restarted one) after it
    let (mut longest, mut run) = ((0, 0), (0, 0));
    for (i, t) in r.truth.iter().enumerate() {
        if held(&t) {
            run = if run.1 == 0 {
                (i, 1)
            } else {
                (run.0, run.1 + 1)
            };
            if run.1 > longest.1 {
                longest = run;
            }
        } else {
            run = (0, 0);
        }
    }
    let (kill_start, kill_len) = longest;
    println!("the kill's outage: from seq {kill_start}, {kill_len} ticks");
    assert!(
        kill_len >= 250,
        "the outage lasted at least 50 ms: {kill_len} ticks"
    );
    assert!(
        r.truth[..kill_start].iter().any(|t| !held(&t)),
        "the first controller answered before the kill"
    );
    assert!(
        r.truth[kill_start + kill_len..].iter().any(|t| !held(&t)),
        "the restarted controller answered after the outage"
    );
    // control resumed: the disk is back at equilibrium
    let last = r.truth.last().unwrap();
    assert_eq!(last.seq, 24999);
    assert!(last.q[2].abs() < 0.05e-6, "z at the end {} m", last.q[2]);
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

/// `levsim run` with a time limit: (exit code, stdout, stderr, seconds it took).
fn levsim_run(args: &[&str], limit: Duration) -> (Option<i32>, String, String, f64) {
    let t = std::time::Instant::now();
    let child = bin("levsim")
        .arg("run")
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_output(child, limit);
    (
        out.status.code(),
        text(&out.stdout),
        text(&out.stderr),
        t.elapsed().as_secs_f64(),
    )
}

#[test]
fn a_plant_that_fails_at_start_up_ends_the_run_with_its_cause() {
    let _serial = serial();
    for (name, extra) in [
        (
            "fail_rest",
            vec!["--engine", "sampled", "--initial", "rest"],
        ),
        ("fail_arg", vec!["--", "--deadline-us", "abc"]),
    ] {
        for lockstep in [true, false] {
            let inst = instance(name);
            let mut args = vec!["--instance", &inst, "--no-record", "--no-machine-check"];
            if lockstep {
                args.push("--lockstep");
            }
            args.extend(&extra);
            let (code, _, err, secs) = levsim_run(&args, Duration::from_secs(60));
            println!("{name} (lockstep {lockstep}): exit {code:?} after {secs:.1} s: {err}");
            assert_eq!(code, Some(1), "{err}");
            let last = err.lines().last().unwrap_or_default();
            assert!(last.starts_with("levsim: the plant failed"), "{err}");
            assert!(
                last.contains("--initial rest needs a nonlinear engine")
                    || last.contains("invalid value 'abc' for '--deadline-us"),
                "the cause is named: {last}"
            );
            assert!(!err.contains("panicked"), "{err}");
            // no child left behind: nobody holds the instance's controller port
            let ipc = levsim::ipc::services::Ipc::new(&inst, "test").unwrap();
            assert!(
                ipc.publisher::<levsim::ipc::services::U>().is_ok(),
                "the controller of the failed run is gone"
            );
        }
    }
}

#[test]
fn a_diverging_sampled_run_fails_with_levitation_lost() {
    let _serial = serial();
    let inst = instance("diverge");
    // 1 mm: far outside the 134 µm gap, refused before any process starts
    let (code, out, err, _) = levsim_run(
        &[
            "--instance",
            &inst,
            "--no-record",
            "--lockstep",
            "--initial",
            "z=1e-3",
        ],
        Duration::from_secs(60),
    );
    println!("{out}\n{err}");
    assert_eq!(code, Some(1));
    assert_eq!(
        err.trim_end(),
        "levsim: --initial z=1e-3: the disk would start 1000.0 µm from the mid-plane (at its centroids or rim), beyond the 134.0 µm gap"
    );
    // a disk inside the gap that the run itself loses at t = 0: a tilt past the sampled
    // model's linear range (h/4 at the rim)
    let inst = instance("diverge_lost");
    let (code, out, err, _) = levsim_run(
        &[
            "--instance",
            &inst,
            "--no-record",
            "--lockstep",
            "--initial",
            "phi=9e-4",
        ],
        Duration::from_secs(60),
    );
    println!("{out}\n{err}");
    assert_eq!(code, Some(1));
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("levsim: levitation lost at t = 0.0000 s: ")
            && last.contains("linear range"),
        "{last}"
    );
    // a tilt past the sampled model's linear range (h/4 at the rim), found by the check,
    // not by a NaN: with --allow-loss the run completes and reports the loss
    let inst = instance("diverge_allowed");
    let (code, out, err, _) = levsim_run(
        &[
            "--instance",
            &inst,
            "--no-record",
            "--lockstep",
            "--duration",
            "1",
            "--initial",
            "phi=9e-4",
            "--allow-loss",
            "--json",
        ],
        Duration::from_secs(60),
    );
    assert_eq!(code, Some(0), "{err}");
    let s: serde_json::Value = serde_json::from_str(&out).unwrap();
    println!("{s}");
    let t = s["levitation_lost_at_s"].as_f64().expect("lost");
    assert!(t < 0.5, "lost at {t} s");
    assert!(s["levitation_lost_cause"]
        .as_str()
        .unwrap()
        .contains("linear range"));
    // the plant ended its run with exit code 4 (not a failure to the launcher) and the
    // verdict says the disk was lost
    assert_eq!(s["verdict"]["levitation_held"], false, "{s}");
    assert!(!err.contains("failed"), "{err}");
}

#[test]
fn the_summary_without_a_recording_is_computed_from_every_sample() {
    let _serial = serial();
    let rec = TempFile(temp_path("summary_rec", "mcap"));
    let with = run_lockstep("summary_rec", "sampled", &rec);
    let inst = instance("summary_live");
    let (code, out, err, _) = levsim_run(
        &["--instance", &inst, "--lockstep", "--no-record", "--json"],
        Duration::from_secs(120),
    );
    assert_eq!(code, Some(0), "{err}");
    let live: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(with["source"], "recording");
    assert_eq!(live["source"], "live");
    assert_eq!(live["truth_samples"], 30000);
    assert_eq!(live["truth_gaps"], 0);
    for c in ["z_um", "theta_urad", "phi_urad", "x_um", "y_um"] {
        assert_eq!(live[c]["peak"], with[c]["peak"], "{c}: the same figures");
    }
}

#[test]
fn a_recording_is_never_written_through_a_planted_symlink() {
    let _serial = serial();
    let victim = TempFile(temp_path("symlink_victim", "txt"));
    std::fs::write(&victim.0, b"precious").unwrap();
    let link = TempFile(temp_path("symlink_link", "mcap"));
    std::os::unix::fs::symlink(&victim.0, &link.0).unwrap();
    let inst = instance("symlink");
    let (code, _, err, _) = levsim_run(
        &[
            "--instance",
            &inst,
            "--lockstep",
            "--duration",
            "0.2",
            "--record",
            link.0.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        std::fs::read(&victim.0).unwrap(),
        b"precious",
        "the link's target is untouched"
    );
    let meta = std::fs::symlink_metadata(&link.0).unwrap();
    assert!(
        meta.file_type().is_file(),
        "the recording is a new regular file"
    );
    assert_eq!(read_recording(&link.0).unwrap().zeta.len(), 1000);
}

#[test]
fn ctrl_c_during_a_long_setup_ends_the_plant_and_the_controller_at_once() {
    let _serial = serial();
    // the largest Magnus step count: seconds of linearization before anything runs
    let cfg = TempFile(temp_path("slow_setup", "toml"));
    std::fs::write(&cfg.0, "[numerics]\nmagnus_steps_per_carrier = 4096\n").unwrap();
    for program in ["levsim-plant", "levsim-controller"] {
        let inst = instance("slow_setup");
        let flag = if program == "levsim-plant" {
            "--config"
        } else {
            "--plant-config"
        };
        let mut child = spawn(
            program,
            &["--instance", &inst, flag, cfg.0.to_str().unwrap()],
        );
        // the program handles SIGINT (its handler is installed first thing, before the
        // setup); "interrupted during setup" below says the signal landed in the setup
        wait_for_signal_handler(&mut child, program, libc::SIGINT);
        signal(&child, libc::SIGINT);
        let t = std::time::Instant::now();
        let out = wait_output(child, Duration::from_secs(20));
        let err = text(&out.stderr);
        println!(
            "{program}: {:.2} s after SIGINT: {err}",
            t.elapsed().as_secs_f64()
        );
        assert!(err.contains("interrupted during setup"), "{program}: {err}");
        assert_eq!(out.status.code(), Some(130));
        assert!(
            t.elapsed() < Duration::from_millis(500),
            "{program} stopped at once"
        );
    }
}

/// A hand-started plant whose disk is lost runs on to its end, as asked, and then says so
/// in its exit code (4), not 0.
#[test]
fn a_standalone_plant_that_lost_its_disk_exits_4() {
    let _serial = serial();
    let inst = instance("plant_lost");
    let ctrl = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    let plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--lockstep",
            "--duration",
            "0.2",
            "--initial",
            "phi=9e-4",
        ],
    );
    let out = wait_output(plant, Duration::from_secs(60));
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(err.contains("levitation lost at t = 0.0000 s"), "{err}");
    assert!(err.contains("1000 ticks"), "it ran to its end: {err}");
    let c = wait_output(ctrl, Duration::from_secs(10));
    assert!(c.status.success(), "{}", text(&c.stderr));
}
