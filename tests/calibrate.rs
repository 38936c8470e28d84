//! Grey-box calibration end to end (docs/calibration.md): `levsim run` records an excited
//! closed-loop experiment on a rig whose parameters differ from the default plant,
//! `levsim calibrate` fits the named parameters to the identification of that recording,
//! and the rig's own plant file is the oracle the fit never sees.
mod common;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A Hadamard multisine at the decoupled inputs, 1 s period (lines 1 Hz … 1 kHz), `periods`
/// periods after 12 to settle (the lateral pairs, 0.2 Hz with τ ≈ 9 s, are the slowest
/// transient). With noise, σ comes from the spread over the periods: 6 give it enough
/// degrees of freedom to weight by (docs/calibration.md, "Designing the experiment").
fn controller_toml(periods: u32) -> String {
    format!(
        "[disturbance]\nstart_s = []\nchannel = []\n\n[excitation]\nenabled = true\npoint = \"decoupled\"\npattern = \"hadamard\"\namplitude_v = 0.02\nperiod_samples = 5000\nf_min_hz = 1.0\nf_max_hz = 1000.0\nlines = 40\nperiods = {periods}\nsettle_periods = 12\nstart_s = 0.5\n"
    )
}

struct Rig {
    rec: TempFile,
    plant: TempFile,
    _ctrl: TempFile,
}

/// Records the experiment (lockstep) on the rig `plant` with `engine`.
fn record(test: &str, engine: &str, plant: &str, periods: u32) -> Rig {
    let rec = TempFile(temp_path(test, "mcap"));
    let ctrl = TempFile(temp_path(&format!("{test}-ctrl"), "toml"));
    std::fs::write(&ctrl.0, controller_toml(periods)).unwrap();
    let rig = TempFile(temp_path(&format!("{test}-rig"), "toml"));
    std::fs::write(&rig.0, plant).unwrap();
    let out = bin("levsim")
        .args(["run", "--lockstep", "--json", "--engine", engine])
        .args(["--instance", &instance(test)])
        .arg("--config")
        .arg(&rig.0)
        .arg("--controller-config")
        .arg(&ctrl.0)
        .arg("--record")
        .arg(&rec.0)
        .args([
            "--recorder-arg=--exclude=truth",
            "--recorder-arg=--viz-rate-hz=10",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    Rig {
        rec,
        plant: rig,
        _ctrl: ctrl,
    }
}

/// `levsim calibrate ARGS… --json`: the report.
fn calibrate(args: &[&std::ffi::OsStr]) -> Value {
    let out = bin("levsim")
        .arg("calibrate")
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("calibration report JSON")
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The fitted parameter `key`: (value, σ, identifiable).
fn param(report: &Value, key: &str) -> (f64, f64, bool) {
    let p = report["params"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["key"] == key)
        .unwrap_or_else(|| panic!("{key} not in the report"));
    (f(&p["value"]), f(&p["sigma"]), p["identifiable"] == true)
}

/// |s| of the unstable poles of the plant file `config` (`levsim model`), smallest first.
fn unstable_of(config: &Path) -> Vec<f64> {
    let out = bin("levsim")
        .args(["model", "--json", "--config"])
        .arg(config)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    sorted(&v["unstable_rad_s"])
}

fn sorted(v: &Value) -> Vec<f64> {
    let mut u: Vec<f64> = v.as_array().unwrap().iter().map(f).collect();
    u.sort_by(f64::total_cmp);
    u
}

fn assert_poles_within(report: &Value, truth: &[f64], rel: f64) {
    let got = sorted(&report["unstable_rad_s_calibrated"]);
    assert_eq!(got.len(), 3, "{got:?}");
    for (g, t) in got.iter().zip(truth) {
        assert!(
            (g - t).abs() <= rel * t,
            "unstable pole {g} rad/s, rig's {t}"
        );
    }
}

/// Each named parameter within 3σ of the rig's value (and identifiable).
fn assert_within_3_sigma(report: &Value, truth: &[(&str, f64)]) {
    for (key, t) in truth {
        let (v, s, ok) = param(report, key);
        assert!(ok, "{key} not identifiable: {report}");
        assert!((v - t).abs() <= 3.0 * s, "{key} = {v} ± {s}, rig's {t}");
    }
}

/// The margins of `levsim margins --config PLANT`: every finite number of every channel and
/// the multi-loop disk margins, by name.
fn margins(config: &Path) -> Vec<(String, f64)> {
    let out = bin("levsim")
        .args(["margins", "--json", "--points", "300", "--config"])
        .arg(config)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut m = vec![];
    for side in ["input", "output"] {
        m.push((
            format!("{side} multi-loop disk margin"),
            f(&v[side]["multi_loop"]["disk_margin"]),
        ));
        for c in v[side]["channels"].as_array().unwrap() {
            for k in [
                "gain_margin_low",
                "gain_margin_high",
                "phase_margin_deg",
                "disk_margin",
            ] {
                m.push((format!("{side} {} {k}", c["channel"]), f(&c[k])));
            }
        }
    }
    m
}

/// Sampled engine, no noise: a rig with the gap 3 % wider, c_θ 17 % higher and R_c 5.5 %
/// higher is recovered to 0.1 % in one step from its recording; its unstable poles within
/// 1 % and, through the calibrated plant file, its margins within 2 %.
#[test]
fn a_noise_free_rig_is_recovered_to_a_tenth_of_a_percent() {
    let _s = serial();
    let truth = [
        ("electrodes.gap_m", 138.02e-6),
        ("electrodes.damping_tilt_n_m_s", 0.05),
        ("transformers.r_control_ohm", 125.0),
    ];
    let plant = "[electrodes]\ngap_m = 138.02e-6\ndamping_tilt_n_m_s = 0.05\n\n[transformers]\nr_control_ohm = 125.0\n";
    let rig = record("cal_clean", "sampled", plant, 2);
    let toml = TempFile(temp_path("cal_clean_out", "toml"));
    let plots = temp_path("cal_clean_plots", "d");
    let fit = "electrodes.gap_m,electrodes.damping_tilt_n_m_s,transformers.r_control_ohm";
    let r = calibrate(&[
        os("--recording"),
        rig.rec.0.as_os_str(),
        os("--fit"),
        os(fit),
        os("-o"),
        toml.0.as_os_str(),
        os("--plots"),
        plots.as_os_str(),
    ]);
    // one figure per decoupled input, with its data
    for input in ["u_z", "u_phi", "u_theta"] {
        for ext in ["png", "csv"] {
            let f = plots.join(format!("calibration-{input}.{ext}"));
            let len = std::fs::metadata(&f).map_or(0, |m| m.len());
            assert!(len > 1000, "{}: {len} bytes", f.display());
        }
    }
    let _ = std::fs::remove_dir_all(&plots);
    for (key, t) in truth {
        let (v, _, _) = param(&r, key);
        assert!((v - t).abs() <= 1e-3 * t, "{key} = {v}, rig's {t}");
    }
    assert_within_3_sigma(&r, &truth);
    let unstable = unstable_of(&rig.plant.0);
    assert_poles_within(&r, &unstable, 0.01);
    assert!(
        unstable[0] < 5.5,
        "the rig must differ from the default: {unstable:?}"
    );
    // the calibrated file is a plant file every command takes, headed by its provenance
    let written = std::fs::read_to_string(&toml.0).unwrap();
    assert!(
        written.starts_with("# Calibrated by `levsim calibrate`"),
        "{written}"
    );
    assert_eq!(unstable_of(&toml.0).len(), 3);
    for ((name, t), (_, c)) in margins(&rig.plant.0).iter().zip(margins(&toml.0)) {
        if t.is_finite() {
            assert!(
                (c - t).abs() <= 0.02 * t.abs(),
                "{name}: calibrated {c}, rig's {t}"
            );
        }
    }
}

/// Carrier engine, measurement noise, c_z 15 % lower: the fit from the recording (one step)
/// puts every parameter within 3σ of the rig's and the unstable poles within 1 %.
#[test]
fn a_noisy_carrier_rig_is_calibrated_within_three_sigma() {
    let _s = serial();
    let plant = "[electrodes]\ndamping_z_n_s_m = 300.0\n\n[realism]\nseed = 7\nnoise_density_v_per_rt_hz = 20e-6\n";
    let rig = record("cal_noisy", "carrier", plant, 6);
    let r = calibrate(&[
        os("--recording"),
        rig.rec.0.as_os_str(),
        os("--fit"),
        os("electrodes.gap_m,electrodes.damping_z_n_s_m,electrodes.damping_tilt_n_m_s,transformers.r_control_ohm"),
    ]);
    println!("χ²/ν {}", r["chi2_per_dof"]);
    assert_within_3_sigma(
        &r,
        &[
            ("electrodes.gap_m", 134e-6),
            ("electrodes.damping_z_n_s_m", 300.0),
            ("electrodes.damping_tilt_n_m_s", 0.042844),
            ("transformers.r_control_ohm", 118.454),
        ],
    );
    assert_poles_within(&r, &unstable_of(&rig.plant.0), 0.01);
}

/// The default plant calibrated from its own noisy recording: no bias. Each parameter within
/// its σ of the default (for this seed), and the deviations, in σ, those of chance: their χ²
/// below the 99 % point of χ²₄, 13.28.
#[test]
fn the_default_plant_calibrates_to_itself() {
    let _s = serial();
    let plant = "[realism]\nseed = 11\nnoise_density_v_per_rt_hz = 20e-6\n";
    let rig = record("cal_self", "sampled", plant, 6);
    let defaults = [
        ("electrodes.gap_m", 134e-6),
        ("electrodes.damping_z_n_s_m", 353.36),
        ("electrodes.damping_tilt_n_m_s", 0.042844),
        ("transformers.r_control_ohm", 118.454),
    ];
    let keys: Vec<&str> = defaults.iter().map(|(k, _)| *k).collect();
    let r = calibrate(&[
        os("--recording"),
        rig.rec.0.as_os_str(),
        os("--fit"),
        os(&keys.join(",")),
    ]);
    let chi2: f64 = defaults
        .iter()
        .map(|(k, t)| {
            let (v, s, _) = param(&r, k);
            println!("{k}: {v} ± {s}, default {t}: {:+.2} σ", (v - t) / s);
            ((v - t) / s).powi(2)
        })
        .sum();
    assert!(chi2 < 13.28, "deviations' χ² {chi2}");
    for (k, t) in defaults {
        let (v, s, ok) = param(&r, k);
        assert!(ok && (v - t).abs() <= s, "{k} = {v} ± {s}, default {t}");
    }
}

/// The complex element (i, j) of a report's matrix.
fn at(m: &Value, i: usize, j: usize) -> (f64, f64) {
    (f(&m["re"][i][j]), f(&m["im"][i][j]))
}

/// DAC and demodulator gain and phase errors couple the channels (Sec. VI): the calibrated
/// model's decoupled response has the rig's off-diagonal entries (z/u_φ, z/u_θ, φ/u_z,
/// θ/u_z) within 10 % at every line, where the start model has none; the DAC and
/// demodulator gains of one electrode, which act only as a product, are named as not
/// separated.
#[test]
fn transduction_mismatch_is_calibrated_into_the_cross_coupling() {
    let _s = serial();
    let plant = "[realism.mismatch]\nu_gain = [0.02, -0.01, 0.015, -0.02]\nzeta_gain = [0.01, -0.02, 0.005, 0.015, -0.01, 0.02]\ndemod_phase_rad = [0.02, -0.01, 0.0, 0.015, -0.02, 0.01]\n";
    let rig = record("cal_mismatch", "sampled", plant, 2);
    let id = TempFile(temp_path("cal_mismatch_id", "json"));
    let fit =
        os("realism.mismatch.u_gain,realism.mismatch.zeta_gain,realism.mismatch.demod_phase_rad");
    let r = calibrate(&[
        os("--recording"),
        rig.rec.0.as_os_str(),
        os("--save-id"),
        id.0.as_os_str(),
        os("--fit"),
        fit,
    ]);
    // the rig's own model, as the start of a calibration that does not move
    let truth = calibrate(&[
        id.0.as_os_str(),
        os("--config"),
        rig.plant.0.as_os_str(),
        os("--fit"),
        os("realism.mismatch.demod_phase_rad[0]"),
        os("--patience"),
        os("1"),
    ]);
    let lines = r["freq_hz"].as_array().unwrap().len();
    for k in 0..lines {
        for (i, j) in [(0, 1), (0, 2), (1, 0), (2, 0)] {
            let (tr, ti) = at(&truth["model_start"][k], i, j);
            let (cr, ci) = at(&r["model_calibrated"][k], i, j);
            let (sr, si) = at(&r["model_start"][k], i, j);
            let t = tr.hypot(ti);
            let f_hz = &r["freq_hz"][k];
            assert!(
                (cr - tr).hypot(ci - ti) <= 0.1 * t,
                "{f_hz} Hz ({i},{j}): calibrated {cr}+{ci}i, rig's {tr}+{ti}i"
            );
            assert!(sr.hypot(si) < 0.01 * t, "the start model has the coupling");
        }
    }
    for p in [0, 1, 2, 3] {
        let (a, b) = (
            format!("realism.mismatch.u_gain[{p}]"),
            format!("realism.mismatch.zeta_gain[{p}]"),
        );
        assert!(
            r["not_separated"]
                .as_array()
                .unwrap()
                .iter()
                .any(|q| q["a"] == a.as_str() && q["b"] == b.as_str()),
            "{a} and {b} not named: {}",
            r["not_separated"]
        );
    }
    // the demodulation phases of the four primary electrodes are identified
    for (p, t) in [0.02, -0.01, 0.0, 0.015].iter().enumerate() {
        let (v, s, ok) = param(&r, &format!("realism.mismatch.demod_phase_rad[{p}]"));
        assert!(
            ok && (v - t).abs() <= 3.0 * s,
            "φ_s,{p}: {v} ± {s}, rig's {t}"
        );
    }
}

/// A synthetic identification (three lines of a decoupled 5×3 response with σ).
fn synthetic_id(path: &PathBuf) {
    let m = |v: f64| {
        serde_json::json!({
            "re": [[v, 0.0, 0.0], [0.0, v, 0.0], [0.0, 0.0, v], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]],
            "im": vec![vec![0.0; 3]; 5],
            "sigma": vec![vec![1e-3; 3]; 5],
        })
    };
    let lines: Vec<Value> = [10.0, 20.0, 40.0]
        .iter()
        .map(|f| serde_json::json!({"freq_hz": f, "reliable": true, "plant": m(0.1), "decoupled": m(0.1)}))
        .collect();
    let id = serde_json::json!({"input_basis": "decoupled", "engine": "sampled", "lines": lines});
    std::fs::write(path, id.to_string()).unwrap();
}

/// Bad input: a one-line cause, no backtrace, and no plant file half written.
#[test]
fn bad_input_gets_a_one_line_error() {
    let id = TempFile(temp_path("cal_bad_id", "json"));
    synthetic_id(&id.0);
    let broken = TempFile(temp_path("cal_bad_broken", "json"));
    std::fs::write(&broken.0, "{\"lines\": [").unwrap();
    let out_dir = temp_path("cal_bad_nodir", "d");
    let out_file = out_dir.join("plant.toml");
    let idp = id.0.display().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "/nonexistent/id.json".into(),
                "--fit".into(),
                "electrodes.gap_m".into(),
            ],
            "cannot read",
        ),
        (
            vec![
                broken.0.display().to_string(),
                "--fit".into(),
                "electrodes.gap_m".into(),
            ],
            "not an identification",
        ),
        (
            vec![idp.clone(), "--fit".into(), "electrodes.gapp_m".into()],
            "electrodes.gapp_m",
        ),
        (
            vec![
                idp.clone(),
                "--fit".into(),
                "numerics.magnus_steps_per_carrier".into(),
            ],
            "continuous",
        ),
        (
            vec![
                idp.clone(),
                "--fit".into(),
                "realism.mismatch.u_gain[7]".into(),
            ],
            "index 7",
        ),
        (
            vec![
                idp.clone(),
                "--fit".into(),
                "electrodes.gap_m,electrodes.gap_m".into(),
            ],
            "twice",
        ),
        (
            vec![
                idp.clone(),
                "--fit".into(),
                "electrodes.gap_m".into(),
                "--response".into(),
                "plant-mech".into(),
            ],
            "--feedthrough",
        ),
        (
            vec![
                idp.clone(),
                "--fit".into(),
                "electrodes.gap_m".into(),
                "--max-hz".into(),
                "15".into(),
            ],
            "too few",
        ),
        (vec![idp.clone()], "--fit"),
        (
            vec![
                idp.clone(),
                "--fit".into(),
                "electrodes.gap_m".into(),
                "-o".into(),
                out_file.display().to_string(),
            ],
            "cannot write",
        ),
    ];
    for (args, needle) in cases {
        let out = bin("levsim").arg("calibrate").args(&args).output().unwrap();
        let err = text(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: `{err}` lacks `{needle}`");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
    assert!(!out_dir.exists());
}
