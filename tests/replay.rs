//! Recordings as the issue asks: levsim-replay (drive-controller, resimulate, publish), the
//! official Python MCAP reader's counts, and the shipped example recording.
mod common;
use common::*;
use levsim::record::reader::read_recording;
use std::time::Duration;

fn record_lockstep(test: &str, duration: &str) -> TempFile {
    let rec = TempFile(temp_path(test, "mcap"));
    let out = bin("levsim")
        .args([
            "run",
            "--lockstep",
            "--duration",
            duration,
            "--instance",
            &instance(test),
            "--json",
            "--record",
        ])
        .arg(&rec.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    rec
}

fn python_counts(path: &std::path::Path) -> Option<serde_json::Value> {
    let ok = std::process::Command::new("python3")
        .args(["-c", "import mcap"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        oracle_missing(
            "the Python mcap package",
            "python3 -m pip install mcap==1.6.0",
        );
        return None;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/check_mcap.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

#[test]
fn drive_controller_reproduces_u_exactly_and_flags_a_changed_controller() {
    let _s = serial();
    let rec = record_lockstep("drive", "2.5");
    let inst = instance("drive_same");
    let ctrl = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    let out = bin("levsim-replay")
        .arg(&rec.0)
        .args(["--drive-controller", "--instance", &inst])
        .output()
        .unwrap();
    let _ = wait_output(ctrl, Duration::from_secs(20));
    println!("{}", text(&out.stdout));
    assert!(
        out.status.success(),
        "{} {}",
        text(&out.stdout),
        text(&out.stderr)
    );
    assert!(
        text(&out.stdout).contains("drove 12500 samples; max |u_live − u_recorded| = 0.000e0 V")
    );
    // a different loop gain is a regression the replay must catch
    let cfg = TempFile(temp_path("drive_cfg", "toml"));
    std::fs::write(&cfg.0, "[loops.g_z]\ngain = 4.5\nfactors = [{ num = [628.3185307179587], den = [1.0, 628.3185307179587] }]\n").unwrap();
    let inst = instance("drive_changed");
    let ctrl = spawn(
        "levsim-controller",
        &[
            "--instance",
            &inst,
            "--quiet",
            "--config",
            cfg.0.to_str().unwrap(),
        ],
    );
    let out = bin("levsim-replay")
        .arg(&rec.0)
        .args([
            "--drive-controller",
            "--instance",
            &inst,
            "--tolerance",
            "1e-6",
        ])
        .output()
        .unwrap();
    let _ = wait_output(ctrl, Duration::from_secs(20));
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stdout));
    assert!(text(&out.stdout).contains("first difference beyond the tolerance"));
}

/// `levsim-replay --resimulate` reproduces every ζ of `file` to 0 V.
fn assert_resimulates_exactly(file: &std::path::Path, samples: u64) {
    assert_resimulates_exactly_on(file, samples, "sampled")
}

fn assert_resimulates_exactly_on(file: &std::path::Path, samples: u64, engine: &str) {
    let out = bin("levsim-replay")
        .arg(file)
        .arg("--resimulate")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stdout));
    let want = format!(
        "resimulated {samples} samples on the {engine} engine; max |ζ_sim − ζ_recorded| = 0.000e0 V"
    );
    assert!(text(&out.stdout).contains(&want), "{}", text(&out.stdout));
}

#[test]
fn resimulate_reproduces_zeta_of_a_lockstep_recording() {
    let _s = serial();
    let rec = record_lockstep("resim", "1.0");
    assert_resimulates_exactly(&rec.0, 5000);
}

#[test]
fn resimulate_reproduces_zeta_of_a_lockstep_recording_made_with_realism() {
    let _s = serial();
    let p = levsim::model::params::Params {
        realism: levsim::engine::realism::Realism::realistic(9),
        ..Default::default()
    };
    let cfg = TempFile(temp_path("resim_realism", "toml"));
    std::fs::write(&cfg.0, toml::to_string(&p).unwrap()).unwrap();
    let rec = TempFile(temp_path("resim_realism", "mcap"));
    let out = bin("levsim")
        .args(["run", "--lockstep", "--duration", "1", "--instance"])
        .arg(instance("resim_realism"))
        .arg("--config")
        .arg(&cfg.0)
        .arg("--record")
        .arg(&rec.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    // the noise, quantization, drift, delay and mismatch are replayed too: bit for bit
    assert_resimulates_exactly(&rec.0, 5000);
}

#[test]
fn a_recorder_started_by_hand_gets_the_plants_configuration_and_the_recording_resimulates() {
    // No --plant-config, no --meta: the recorder learns engine, initial condition and the
    // plant TOML (realism on) from the plant's `plant_config` service.
    let _s = serial();
    let inst = instance("resim_by_hand");
    let p = levsim::model::params::Params {
        realism: levsim::engine::realism::Realism::realistic(4),
        ..Default::default()
    };
    let cfg = TempFile(temp_path("resim_by_hand", "toml"));
    std::fs::write(&cfg.0, toml::to_string(&p).unwrap()).unwrap();
    let file = TempFile(temp_path("resim_by_hand", "mcap"));
    let rec = spawn_recorder(&inst, &file.0);
    let cfg_path = cfg.0.to_str().unwrap();
    let ctrl = spawn(
        "levsim-controller",
        &["--instance", &inst, "--plant-config", cfg_path, "--quiet"],
    );
    let plant = bin("levsim-plant")
        .args(["--instance", &inst, "--lockstep", "--engine", "carrier"])
        .args([
            "--config",
            cfg_path,
            "--duration",
            "0.2",
            "--initial",
            "z=1e-6,dphi=1e-4",
        ])
        .args(["--min-subscribers", "2", "--wait-recorder", "--quiet"])
        .output()
        .unwrap();
    assert!(plant.status.success(), "{}", text(&plant.stderr));
    let _ = wait_output(ctrl, Duration::from_secs(10));
    let r = finish_recording(rec, &file.0);
    let plant_meta = &r.metadata[levsim::record::META_PLANT];
    assert_eq!(plant_meta["engine"], "carrier");
    assert_eq!(plant_meta["lockstep"], "true");
    assert_eq!(plant_meta["initial"], "z=1e-6,dphi=1e-4");
    let recorded = r
        .attachment_text(levsim::record::ATTACH_PLANT_CONFIG)
        .unwrap();
    assert_eq!(recorded, toml::to_string(&p).unwrap());
    assert_resimulates_exactly_on(&file.0, 1000, "carrier");
    // and `levsim info` shows where the run's configuration came from
    let info = bin("levsim").arg("info").arg(&file.0).output().unwrap();
    assert!(
        text(&info.stdout).contains("engine carrier") && text(&info.stdout).contains("plant:"),
        "{}",
        text(&info.stdout)
    );
}

/// At the recorded pace, to a recorder and a live controller: the recorder gets every ζ, the
/// replay counts the controller's answers (as many as the controller says it gave), and it
/// republishes the recorded plant configuration, so the recording of the replay names its
/// engine and resimulates.
#[test]
fn publish_plays_a_recording_to_a_subscriber() {
    let _s = serial();
    let rec = record_lockstep("publish", "0.5");
    let inst = instance("publish_play");
    let out_file = TempFile(temp_path("publish_play_out", "mcap"));
    let recorder = spawn_recorder(&inst, &out_file.0);
    let ctrl = spawn(
        "levsim-controller",
        &["--instance", &inst, "--quiet", "--json", "--watchdog", "60"],
    );
    let player = spawn(
        "levsim-replay",
        &[
            rec.0.to_str().unwrap(),
            "--publish",
            "--instance",
            &inst,
            "--speed",
            "1",
            "--min-subscribers",
            "2",
            "--wait-subscribers",
            "60",
        ],
    );
    let out = wait_output(player, Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report = text(&out.stdout);
    let got = finish_recording(recorder, &out_file.0);
    let want = read_recording(&rec.0).unwrap();
    assert_eq!(got.zeta.len(), want.zeta.len());
    assert_eq!(got.zeta, want.zeta);
    let c = wait_output(ctrl, Duration::from_secs(20));
    assert!(c.status.success(), "{}", text(&c.stderr));
    let csum: serde_json::Value =
        serde_json::from_str(text(&c.stdout).lines().last().unwrap()).unwrap();
    let answered = csum["answered"].as_u64().unwrap();
    assert!(answered > 0, "{csum}");
    assert!(
        report.contains(&format!("{answered} answered by a live controller")),
        "{report} vs the controller's {answered}"
    );
    assert!(
        report.contains("the plant configuration republished"),
        "{report}"
    );
    assert_eq!(
        levsim::record::recorded_meta(&got, "engine"),
        Some("sampled"),
        "{:?}",
        got.metadata
    );
    let resim = bin("levsim-replay")
        .arg(&out_file.0)
        .arg("--resimulate")
        .output()
        .unwrap();
    assert!(
        resim.status.success(),
        "the replay's recording resimulates: {} {}",
        text(&resim.stdout),
        text(&resim.stderr)
    );
}

#[test]
fn fast_publish_waits_for_its_subscribers_and_paces_itself_to_a_live_controller() {
    let _s = serial();
    let rec = record_lockstep("publish_fast", "2");
    let want = read_recording(&rec.0).unwrap();
    let inst = instance("publish_fast_play");
    let out_file = TempFile(temp_path("publish_fast_out", "mcap"));
    // the player starts first and waits for a controller and a recorder
    let player = spawn(
        "levsim-replay",
        &[
            rec.0.to_str().unwrap(),
            "--publish",
            "--fast",
            "--instance",
            &inst,
            "--min-subscribers",
            "2",
            "--wait-subscribers",
            "60",
        ],
    );
    std::thread::sleep(Duration::from_millis(500));
    let recorder = spawn_recorder(&inst, &out_file.0);
    let ctrl = spawn(
        "levsim-controller",
        &["--instance", &inst, "--quiet", "--json"],
    );
    let out = wait_output(player, Duration::from_secs(120));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report = text(&out.stdout);
    println!("{report}");
    let c = wait_output(ctrl, Duration::from_secs(20));
    assert!(c.status.success(), "{}", text(&c.stderr));
    let csum: serde_json::Value =
        serde_json::from_str(text(&c.stdout).lines().last().unwrap()).unwrap();
    let got = finish_recording(recorder, &out_file.0);
    let n = want.zeta.len();
    assert_eq!(n, 10_000);
    assert!(report.contains("to 2 subscriber(s)"), "{report}");
    assert!(
        report.contains(&format!(
            "{n} answered by a live controller, 0 sent on unpaced"
        )),
        "{report}"
    );
    // nobody was overrun: the controller saw and answered every sample, the recorder
    // wrote every one
    assert_eq!(csum["answered"], n as u64, "{csum}");
    assert_eq!(csum["seq_gaps"], 0);
    assert_eq!(got.zeta, want.zeta);
    assert_eq!(got.u.len(), n);
    // and the controller, fed the same ζ, gave the same commands
    assert_eq!(got.u, want.u);
}

#[test]
fn the_python_reader_agrees_with_levsim_on_a_run_recording() {
    let _s = serial();
    let rec = record_lockstep("pycount", "1.0");
    let ours = read_recording(&rec.0).unwrap();
    let Some(py) = python_counts(&rec.0) else {
        return;
    };
    assert_eq!(py["truncated"], false);
    for (topic, n) in &ours.message_counts {
        assert_eq!(py["counts"][topic].as_u64(), Some(*n), "{topic}: {py}");
    }
    assert_eq!(py["counts"]["/zeta"], 5000);
}

#[test]
fn the_shipped_example_recording_replays() {
    let _s = serial();
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/example-pulse.mcap");
    let size = std::fs::metadata(&path)
        .expect("recordings/example-pulse.mcap")
        .len();
    assert!(size <= 5_000_000, "{size} bytes");
    let rec = read_recording(&path).unwrap();
    assert!(!rec.truncated);
    assert_eq!(rec.zeta.len(), 30000);
    let inst = instance("example");
    let ctrl = spawn("levsim-controller", &["--instance", &inst, "--quiet"]);
    let out = bin("levsim-replay")
        .arg(&path)
        .args(["--drive-controller", "--instance", &inst])
        .output()
        .unwrap();
    let _ = wait_output(ctrl, Duration::from_secs(30));
    assert!(
        out.status.success(),
        "{} {}",
        text(&out.stdout),
        text(&out.stderr)
    );
    let out = bin("levsim-replay")
        .arg(&path)
        .arg("--resimulate")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stdout));
    if let Some(py) = python_counts(&path) {
        assert_eq!(py["counts"]["/zeta"], 30000);
    }
}
