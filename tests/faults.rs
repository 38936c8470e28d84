//! Faults, sensor realism and contact: robustness guarantees of the plant and
//! the runtime, one test each. Process tests, serialized, each with its own instance.
// Configs are built up field by field, as a user edits a TOML file.
#![allow(clippy::field_reassign_with_default)]
mod common;
use common::*;
use levsim::control::config::{ControllerConfig, Disturbance};
use levsim::engine::realism::Realism;
use levsim::faults::{
    FaultKind, FaultSpec, END, EVENT_CONTROLLER_KILLED, EVENT_CONTROLLER_RESTARTED, EVENT_TOUCHDOWN,
};
use levsim::ipc::messages::*;
use levsim::ipc::services::{Events, Ipc, Truth, Zeta, U};
use levsim::model::params::Params;
use levsim::record::jitter::{jitter, JITTER_NAMES};
use levsim::record::reader::read_recording;
use std::process::Output;
use std::time::{Duration, Instant};

const TRIM: f64 = 1.7700046008360137;

fn write_toml<T: serde::Serialize>(test: &str, stem: &str, v: &T) -> TempFile {
    let f = TempFile(temp_path(&format!("{test}-{stem}"), "toml"));
    std::fs::write(&f.0, toml::to_string(v).unwrap()).unwrap();
    f
}

/// Run a lockstep plant with the test as its controller; `cmd` answers each ζ.
fn drive_lockstep(
    test: &str,
    args: &[&str],
    mut cmd: impl FnMut(u64, &[f64; 6]) -> [f64; 4],
) -> (Output, Vec<TruthSample>, Vec<EventRecord>) {
    let inst = instance(test);
    let ipc = Ipc::new(&inst, "test").unwrap();
    let zeta = ipc.subscriber::<Zeta>().unwrap();
    let truth = ipc.subscriber::<Truth>().unwrap();
    let events = ipc.subscriber::<Events>().unwrap();
    let u = ipc.publisher::<U>().unwrap();
    let mut a = vec!["--instance", &inst, "--lockstep", "--json", "--quiet"];
    a.extend_from_slice(args);
    let plant = spawn("levsim-plant", &a);
    let (mut tr, mut ev) = (Vec::new(), Vec::new());
    let end = Instant::now() + Duration::from_secs(120);
    let end_seq = loop {
        assert!(Instant::now() < end, "lockstep drive timed out");
        truth.drain(|t| tr.push(t)).unwrap();
        events.drain(|e| ev.push(e)).unwrap();
        match zeta.try_recv().unwrap() {
            Some(s) => {
                u.send(&ActuatorCommand {
                    seq: s.seq,
                    u: cmd(s.seq, &s.zeta),
                })
                .unwrap();
                if s.flags & FLAG_END_OF_RUN != 0 {
                    break s.seq;
                }
            }
            None => {
                zeta.wait(Duration::from_millis(10)).unwrap();
            }
        }
    };
    let out = wait_output(plant, Duration::from_secs(20));
    // the truth of the last tick (sent once the plant applied its command) is in
    wait_until(
        &format!("the truth sample of the last tick {end_seq}"),
        CONDITION_TIMEOUT,
        || {
            truth.drain(|t| tr.push(t)).unwrap();
            tr.last().is_some_and(|t| t.seq >= end_seq).then_some(())
        },
    );
    events.drain(|e| ev.push(e)).unwrap();
    (out, tr, ev)
}

fn finite(t: &TruthSample) -> bool {
    t.q.iter()
        .chain(&t.q_dot)
        .chain(&t.u_applied_v)
        .chain(&t.pair_force_n)
        .all(|v| v.is_finite())
}

#[test]
fn nan_inf_and_huge_commands_are_held_or_clamped_and_counted() {
    let _s = serial();
    for engine in ["sampled", "carrier"] {
        let (out, truth, _) = drive_lockstep(
            &format!("badcmd_{engine}"),
            &["--engine", engine, "--duration", "0.2"],
            |seq, _| match seq % 5 {
                1 => [f64::NAN, TRIM, TRIM, TRIM],
                2 => [TRIM, f64::INFINITY, TRIM, TRIM],
                3 => [TRIM, TRIM, f64::NEG_INFINITY, TRIM],
                4 => [1e300, -1e300, TRIM, f64::MAX],
                _ => [TRIM; 4],
            },
        );
        let sum: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        // the ±10 V of the clamped commands throw the disk off (out of the sampled model's
        // linear range at 0.063 s, onto a stop at 0.11 s on the carrier engine): the run
        // goes on to its end, and the exit code says the disk was lost
        println!("{engine}: lost at {}", sum["levitation_lost_at_s"]);
        assert!(sum["levitation_lost_at_s"].as_f64().is_some(), "{sum}");
        assert_eq!(out.status.code(), Some(4), "{}", text(&out.stderr));
        let c = &sum["counters"];
        println!("{engine}: {c}");
        assert_eq!(c["ticks"], 1000);
        assert_eq!(c["rejected_commands"], 600, "NaN, +∞, −∞ rejected");
        assert_eq!(c["clamped_commands"], 200, "huge values clamped");
        assert_eq!(truth.len(), 1000);
        assert!(truth.iter().all(finite), "truth stays finite");
        // truth[k] carries the command applied over tick k, and the flags of what
        // happened to command k − 1
        for t in &truth {
            assert!(t.u_applied_v.iter().all(|u| u.abs() <= 10.0));
            match t.seq % 5 {
                4 => assert_eq!(t.u_applied_v, [10.0, -10.0, TRIM, 10.0]),
                r => assert_eq!(t.u_applied_v, [TRIM; 4], "seq {} ({r})", t.seq),
            }
            if (2..=4).contains(&(t.seq % 5)) {
                assert_ne!(t.flags & FLAG_COMMAND_HELD, 0, "seq {}", t.seq);
            }
            if t.seq % 5 == 0 && t.seq > 0 {
                assert_ne!(t.flags & FLAG_COMMAND_CLAMPED, 0, "seq {}", t.seq);
            }
        }
        // the clamped pulses (1 tick in 5 at ±10 V) move the disk, but not out of range
        assert!(truth.iter().all(|t| t.q[2].abs() < 50e-6));
    }
}

#[test]
fn a_sigkilled_plant_is_noticed_and_a_restarted_plant_runs_without_cleanup() {
    let _s = serial();
    let inst = instance("plant_kill");
    let mut ctrl = Watched::new(
        spawn(
            "levsim-controller",
            &["--instance", &inst, "--persist", "--watchdog", "0.5"],
        ),
        "the controller",
    );
    let mut p1 = spawn(
        "levsim-plant",
        &["--instance", &inst, "--duration", "60", "--quiet"],
    );
    // the controller serves the first plant before it is killed
    let mut watch = StatusWatch::open(&inst);
    watch.wait_for(&mut p1, "the first plant", "answered commands", |s| {
        s.answered_commands > 0
    });
    drop(watch);
    signal(&p1, libc::SIGKILL);
    let killed = wait_output(p1, Duration::from_secs(5));
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&killed.status),
        Some(libc::SIGKILL),
        "the first plant died of the SIGKILL"
    );
    // the controller noticed: its watchdog tripped
    ctrl.wait_for_stderr("watchdog: no ζ from the plant");
    assert!(
        !ctrl.stderr().contains("plant is back"),
        "no plant yet: {}",
        ctrl.stderr()
    );
    let p2 = bin("levsim-plant")
        .args(["--instance", &inst, "--duration", "1", "--json"])
        .output()
        .unwrap();
    let err2 = text(&p2.stderr);
    assert!(p2.status.success(), "restarted plant: {err2}");
    let sum: serde_json::Value = serde_json::from_slice(&p2.stdout).unwrap();
    assert_eq!(sum["counters"]["ticks"], 5000);
    println!("restarted plant: {err2}");
    // the persistent controller serves the new plant (how many of its answers make the
    // 150 µs deadline is the machine's matter, a `levsim bench` figure)
    assert_every_tick_accounted(&sum);
    assert!(
        sum["counters"]["answered_commands"].as_u64().unwrap() > 0,
        "the controller served the new plant: {}",
        sum["counters"]
    );
    // the controller said the new plant is back (it answered it, see above)
    ctrl.wait_for_stderr("plant is back");
    signal(&ctrl.child, libc::SIGINT);
    let c = ctrl.finish(Duration::from_secs(10));
    let err = text(&c.stderr);
    println!("controller: {err}\nplant 2: {err2}");
    assert!(err.contains("watchdog: no ζ from the plant"), "{err}");
    assert!(err.contains("plant is back"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_controller_killed_in_real_time_is_survived_recorded_and_restarted() {
    let _s = serial();
    let test = "ctrl_kill";
    let mut p = Params::default();
    p.faults.push(FaultSpec {
        at_s: 1.0,
        duration_s: Some(0.5),
        kind: FaultKind::ControllerKill,
        channel: None,
        value: 0.0,
        hold: false,
        restart: true,
    });
    let cfg = write_toml(test, "plant", &p);
    let mut cc = ControllerConfig::default();
    cc.disturbance = Disturbance::none();
    let ccfg = write_toml(test, "ctrl", &cc);
    let rec = TempFile(temp_path(test, "mcap"));
    let out = bin("levsim")
        .args([
            "run",
            "--instance",
            &instance(test),
            "--duration",
            "5",
            "--json",
        ])
        .arg("--config")
        .arg(&cfg.0)
        .arg("--controller-config")
        .arg(&ccfg.0)
        .arg("--record")
        .arg(&rec.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{}", serde_json::to_string_pretty(&s).unwrap());
    let r = read_recording(&rec.0).unwrap();
    let kinds: Vec<u32> = r.events.iter().map(|e| e.kind).collect();
    println!("events: {:?}", r.events);
    for k in [
        7,
        END | 7,
        EVENT_CONTROLLER_KILLED,
        EVENT_CONTROLLER_RESTARTED,
    ] {
        assert!(kinds.contains(&k), "event {k} in {kinds:?}");
    }
    // the plant held the last command while the controller was gone: the window alone
    // is 2 500 ticks, and the launcher kills it as the window starts
    let held = r
        .truth
        .iter()
        .filter(|t| t.flags & FLAG_COMMAND_HELD != 0)
        .count();
    assert!(held >= 2400, "held ticks {held}");
    let st = &s["last_status"];
    let n = |k: &str| st[k].as_u64().unwrap();
    assert_eq!(
        n("answered_commands") + n("missed_commands"),
        n("tick"),
        "{st}"
    );
    assert!(n("missed_commands") + n("lost_commands") >= 2499, "{st}");
    assert!(r.truth.iter().all(finite));
    assert_eq!(r.truth.len(), 25_000, "every tick recorded");
    // the outage is timed by what happened: from the kill to the restarted controller's
    // first answer, at least the scheduled window
    let outage = s["controller_outages_s"][0]
        .as_f64()
        .expect("the restarted controller answered");
    println!("controller outage: {outage:.3} s");
    assert!(outage >= 0.5, "outage {outage} s");
    // the restart reused the first controller's model setup (how close the outage comes to
    // the scheduled 0.5 s is the machine's matter: docs/faults.md)
    let err = text(&out.stderr);
    assert_eq!(
        err.matches("levsim-controller: warm start: the model setup from its cache")
            .count(),
        1,
        "the restart, and only it, started warm: {err}"
    );
    let answered = r
        .events
        .iter()
        .find(|e| e.kind == levsim::faults::EVENT_CONTROLLER_ANSWERED)
        .expect("the answer is an event");
    assert!((answered.value[0] - outage).abs() < 1e-9);
    // the restarted controller took over: the disk is back at the centre
    let last = r.truth.last().unwrap();
    assert!(last.t_ns >= 4_900_000_000);
    assert!(last.q[2].abs() < 0.2e-6, "z at the end {}", last.q[2]);
    assert_eq!(s["touched"], false);
    assert_eq!(s["levitation_lost_at_s"], serde_json::Value::Null);
}

#[test]
fn scheduled_faults_are_applied_and_recorded_as_events() {
    let _s = serial();
    let test = "schedule";
    let f = |kind, at_s: f64, dur: f64, channel, value| FaultSpec {
        at_s,
        duration_s: Some(dur),
        kind,
        channel,
        value,
        hold: false,
        restart: true,
    };
    let mut p = Params::default();
    p.faults = vec![
        f(FaultKind::Dropout, 0.5, 0.1, Some(5), 0.0),
        f(FaultKind::Stuck, 0.8, 0.1, Some(6), 0.05),
        f(FaultKind::Bias, 1.1, 0.2, Some(1), 0.01),
        f(FaultKind::NoiseBurst, 1.5, 0.2, None, 0.005),
        f(FaultKind::CommandLoss, 1.9, 0.05, None, 0.0),
        f(FaultKind::CommandDelay, 2.2, 0.2, None, 3.0),
    ];
    let cfg = write_toml(test, "plant", &p);
    let mut cc = ControllerConfig::default();
    cc.disturbance = Disturbance::none();
    let ccfg = write_toml(test, "ctrl", &cc);
    let rec = TempFile(temp_path(test, "mcap"));
    let out = bin("levsim")
        .args([
            "run",
            "--lockstep",
            "--instance",
            &instance(test),
            "--duration",
            "3",
            "--json",
        ])
        .arg("--config")
        .arg(&cfg.0)
        .arg("--controller-config")
        .arg(&ccfg.0)
        .arg("--record")
        .arg(&rec.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = read_recording(&rec.0).unwrap();
    let ev: Vec<(u32, u32, u64)> = r
        .events
        .iter()
        .map(|e| (e.kind, e.channel, e.t_ns))
        .collect();
    println!("events: {ev:?}");
    let expect = [
        (1, 5, 500_000_000),
        (END | 1, 5, 600_000_000),
        (2, 6, 800_000_000),
        (END | 2, 6, 900_000_000),
        (3, 1, 1_100_000_000),
        (END | 3, 1, 1_300_000_000),
        (4, 0, 1_500_000_000),
        (END | 4, 0, 1_700_000_000),
        (5, 0, 1_900_000_000),
        (END | 5, 0, 1_950_000_000),
        (6, 0, 2_200_000_000),
        (END | 6, 0, 2_400_000_000),
    ];
    assert_eq!(ev, expect);
    let at = |t: f64| &r.zeta[(t / 200e-6).round() as usize];
    assert_eq!(at(0.55).zeta[4], 0.0, "dropout reads 0");
    assert_ne!(at(0.65).zeta[4], 0.0);
    assert_eq!(at(0.85).zeta[5], 0.05, "stuck");
    // command loss: held commands for 250 ticks
    let held = r
        .truth
        .iter()
        .filter(|t| t.flags & FLAG_COMMAND_HELD != 0)
        .count();
    assert_eq!(held, 250);
    // command delay 3: the applied command is the one answered 3 ticks earlier
    let k = (2.3 / 200e-6) as usize;
    assert_eq!(r.truth[k].u_applied_v, r.u[k - 3].u);
    assert_eq!(r.truth[k + 2000].u_applied_v, r.u[k + 2000].u);
    // and the disk survived all of it
    assert_eq!(s["touched"], false);
    assert!(r.truth.iter().all(finite));
    assert!(r.truth.last().unwrap().q[2].abs() < 0.5e-6);
}

fn run_pulse(test: &str, engine: &str, params: &Params) -> (serde_json::Value, Vec<TruthSample>) {
    let cfg = write_toml(test, "plant", params);
    let rec = TempFile(temp_path(test, "mcap"));
    let out = bin("levsim")
        .args([
            "run",
            "--lockstep",
            "--engine",
            engine,
            "--instance",
            &instance(test),
            "--json",
        ])
        .arg("--config")
        .arg(&cfg.0)
        .arg("--record")
        .arg(&rec.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    (s, read_recording(&rec.0).unwrap().truth)
}

#[test]
fn with_realistic_noise_quantization_and_mismatch_the_pulse_experiment_still_levitates() {
    let _s = serial();
    // the ideal plant's motion over the same window (the pulse response alone)
    let (_, ideal) = run_pulse("jitter_ideal", "sampled", &Params::default());
    let j0 = jitter(&ideal, 1.2, 2.2).unwrap();
    println!("JITTER ideal sampled (RMS 1.2–2.2 s, µm/µrad): {j0:.4?}");
    let mut p = Params::default();
    p.realism = Realism::realistic(7);
    for engine in ["sampled", "carrier"] {
        let (s, truth) = run_pulse(&format!("jitter_{engine}"), engine, &p);
        assert_eq!(truth.len(), 30000);
        assert_eq!(s["touched"], false);
        assert!(truth.iter().all(finite));
        let peak = |c: &str| s[c]["peak"].as_f64().unwrap();
        assert!(
            peak("z_um") > 0.1 && peak("z_um") < 5.0,
            "z peak {}",
            peak("z_um")
        );
        for c in ["theta_urad", "phi_urad"] {
            assert!(peak(c) < 300.0, "{c} peak {}", peak(c));
        }
        assert!(peak("x_um") < 100.0 && peak("y_um") < 100.0);
        // jitter (RMS about the linear trend) over the quiet second before the φ pulse
        let j = jitter(&truth, 1.2, 2.2).unwrap();
        let line: Vec<String> = JITTER_NAMES
            .iter()
            .zip(j)
            .map(|(n, v)| format!("{n} {v:.4}"))
            .collect();
        println!(
            "JITTER {engine} (RMS 1.2–2.2 s, µm/µrad): {}",
            line.join(", ")
        );
        // and the realism's own part: the deviation from the ideal run, sample by sample
        let diff: Vec<TruthSample> = truth
            .iter()
            .zip(&ideal)
            .map(|(a, b)| TruthSample {
                q: std::array::from_fn(|i| a.q[i] - b.q[i]),
                ..*a
            })
            .collect();
        let jd = jitter(&diff, 1.2, 2.2).unwrap();
        println!("JITTER {engine} minus ideal (RMS 1.2–2.2 s, µm/µrad): {jd:.4?}");
        assert!(j[0] > 1e-4 && j[0] < 0.5, "z jitter {}", j[0]);
        assert!(j.iter().all(|v| v.is_finite() && *v < 20.0));
    }
}

/// `levsim run --lockstep --initial rest` with the lift-off sequence and no pulses; the run
/// summary, and the recording in `record` if given.
fn run_from_rest(
    test: &str,
    plant: &Params,
    engine: &str,
    duration_s: &str,
    record: Option<&std::path::Path>,
) -> serde_json::Value {
    let cfg = write_toml(test, "plant", plant);
    let mut cc = ControllerConfig::default();
    cc.disturbance = Disturbance::none();
    cc.liftoff.enabled = true;
    let ccfg = write_toml(test, "ctrl", &cc);
    let mut cmd = bin("levsim");
    cmd.args(["run", "--lockstep", "--engine", engine, "--initial", "rest"])
        .args([
            "--instance",
            &instance(test),
            "--duration",
            duration_s,
            "--json",
        ])
        .arg("--config")
        .arg(&cfg.0)
        .arg("--controller-config")
        .arg(&ccfg.0);
    match record {
        Some(path) => cmd.arg("--record").arg(path),
        None => cmd.arg("--no-record"),
    };
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_run_from_rest_with_the_liftoff_sequence_ends_levitated() {
    let _s = serial();
    for engine in ["averaged", "carrier"] {
        let test = &format!("liftoff_{engine}");
        let rec = TempFile(temp_path(test, "mcap"));
        // the default landing stops (70 µm below the centre)
        let s = run_from_rest(test, &Params::default(), engine, "3", Some(&rec.0));
        let r = read_recording(&rec.0).unwrap();
        assert_eq!(s["touched"], true, "it started on the plate");
        let first = &r.truth[0];
        assert!((first.q[2] + 70e-6).abs() < 1e-9 && first.flags & FLAG_TOUCHDOWN != 0);
        assert!(r.truth.iter().all(finite));
        let last = r.truth.last().unwrap();
        println!("{engine}: z at the end: {} µm", last.q[2] * 1e6);
        assert!(last.q[2].abs() < 0.1e-6, "levitated at the centre");
        assert_eq!(last.flags & FLAG_TOUCHDOWN, 0);
        assert!(r
            .events
            .iter()
            .any(|e| e.kind == levsim::faults::EVENT_LIFTOFF));
    }
}

/// The finding behind the default clearance (docs/faults.md): from stops 30 µm from the
/// plate the same sequence cannot lift the disk, the bias charges' pull wins over ±10 V.
#[test]
fn from_close_stops_the_drive_cannot_lift_the_disk() {
    let _s = serial();
    let mut p = Params::default();
    p.contact.clearance_m = 30e-6;
    let s = run_from_rest("liftoff_close", &p, "averaged", "2", None);
    let final_um = s["z_um"]["final_abs"].as_f64().unwrap();
    assert!(
        (final_um - 104.0).abs() < 0.1,
        "still on the stops: |z| {final_um} µm"
    );
}

#[test]
fn rest_is_refused_on_the_linear_engine() {
    let _s = serial();
    let out = bin("levsim-plant")
        .args(["--instance", &instance("rest_sampled"), "--initial", "rest"])
        .args(["--duration", "0.1", "--wait-controller", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("--initial rest needs a nonlinear engine"));
}

#[test]
fn without_control_the_disk_touches_down_without_nan() {
    let _s = serial();
    for engine in ["averaged", "carrier"] {
        let (out, truth, events) = drive_lockstep(
            &format!("touchdown_{engine}"),
            &[
                "--engine",
                engine,
                "--duration",
                "1.5",
                "--initial",
                "z=-1e-6",
            ],
            |_, _| [TRIM; 4],
        );
        let sum: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(sum["touched"], true, "{engine}");
        assert_eq!(
            out.status.code(),
            Some(4),
            "the disk lost: {}",
            text(&out.stderr)
        );
        assert!(truth.iter().all(finite));
        let limit = 134e-6 - levsim::engine::contact::DEFAULT_CLEARANCE_M;
        assert!(
            truth.iter().all(|t| t.q[2] >= -limit - 1e-9),
            "no penetration"
        );
        let last = truth.last().unwrap();
        assert!(
            (last.q[2] + limit).abs() < 3e-6,
            "{engine}: resting, z {}",
            last.q[2]
        );
        assert_ne!(last.flags & FLAG_TOUCHDOWN, 0);
        let td: Vec<_> = events
            .iter()
            .filter(|e| e.kind == EVENT_TOUCHDOWN)
            .collect();
        assert!(!td.is_empty(), "touchdown event");
        println!("{engine}: touched down at {} s", td[0].t_ns as f64 * 1e-9);
    }
}

#[test]
fn lockstep_runs_with_realism_are_bit_reproducible_and_the_seed_matters() {
    let _s = serial();
    let mut p = Params::default();
    p.realism = Realism::realistic(11);
    let (_, a) = run_pulse("seed_a", "sampled", &p);
    let (_, b) = run_pulse("seed_b", "sampled", &p);
    p.realism.seed = 12;
    let (_, c) = run_pulse("seed_c", "sampled", &p);
    assert_eq!(a.len(), 30000);
    assert_eq!(a, b, "same seed, same stream");
    assert_ne!(a, c, "another seed, another noise");
}
