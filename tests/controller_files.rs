//! Controller files of any structure (docs/writing-your-own-controller.md, "A state-space
//! controller"): the reference controller exported as a state-space law flies the pulse
//! experiment in `levsim-controller` with the reference's commands; a malformed law is one
//! clear line.
mod common;
use common::*;
use levsim::record::reader::read_recording;
use std::path::Path;

fn export(test: &str, ext: &str) -> TempFile {
    let file = TempFile(temp_path(test, ext));
    let out = bin("levsim")
        .args(["controller", "export", "--output"])
        .arg(&file.0)
        .output()
        .expect("levsim controller export");
    assert!(out.status.success(), "export: {}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("largest pole |z| = 1.000600"),
        "eq. (15)'s pole at s = +3: {}",
        text(&out.stderr)
    );
    file
}

/// `levsim run --lockstep` on `engine` with `controller` (the reference without it), recorded to
/// `record` if given, with `extra` arguments; its summary.
fn lockstep(
    test: &str,
    engine: &str,
    controller: Option<&Path>,
    record: Option<&Path>,
    extra: &[&str],
) -> serde_json::Value {
    let inst = instance(test);
    let mut cmd = bin("levsim");
    cmd.args([
        "run",
        "--lockstep",
        "--engine",
        engine,
        "--instance",
        &inst,
        "--json",
    ])
    .args(extra);
    if let Some(c) = controller {
        cmd.arg("--controller-config").arg(c);
    }
    if let Some(r) = record {
        cmd.arg("--record").arg(r);
    }
    let out = cmd.output().expect("levsim run");
    assert!(out.status.success(), "levsim run: {}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("summary JSON")
}

/// The pulse experiment in lockstep on `engine`, recorded; the commands sent.
fn commands(test: &str, engine: &str, controller: Option<&TempFile>) -> Vec<[f64; 4]> {
    let rec = TempFile(temp_path(test, "mcap"));
    let s = lockstep(
        test,
        engine,
        controller.map(|c| c.0.as_path()),
        Some(&rec.0),
        &[],
    );
    assert_eq!(s["touched"], false, "{s}");
    let r = read_recording(&rec.0).expect("recording");
    assert_eq!(r.u.len(), 30_000);
    r.u.iter().map(|c| c.u).collect()
}

fn largest_difference(a: &[[f64; 4]], b: &[[f64; 4]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..4).map(move |i| (x[i] - y[i]).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn the_exported_reference_flies_the_pulse_experiment_with_the_references_commands() {
    let _s = serial();
    let toml = export("ctlfile_export", "toml");
    let json = export("ctlfile_export_json", "json");
    let reference = commands("ctlfile_ref", "sampled", None);
    let peak = reference
        .iter()
        .flatten()
        .map(|v| v.abs())
        .fold(0.0, f64::max);
    assert!(peak > 1.0, "the pulses move the commands: peak {peak} V");
    for file in [&toml, &json] {
        let exported = commands("ctlfile_ss", "sampled", Some(file));
        let d = largest_difference(&reference, &exported);
        println!("{}: largest command difference {d:e} V", file.0.display());
        assert!(d <= 1e-12, "{d:e} V");
    }
}

#[test]
fn a_malformed_law_is_one_line_naming_the_field() {
    let bad = TempFile(temp_path("ctlfile_bad", "toml"));
    std::fs::write(
        &bad.0,
        "[state_space]\nts_s = 0.0002\na = [[0.5]]\nb = [[1.0, 0.0]]\nc = [[1.0], [0.0], [0.0]]\nd = [[0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0]]\n",
    )
    .unwrap();
    for args in [
        vec!["margins", "--controller-config"],
        vec!["controller", "export", "--controller-config"],
    ] {
        let out = bin("levsim")
            .args(&args)
            .arg(&bad.0)
            .output()
            .expect("levsim");
        assert!(!out.status.success());
        let err = text(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(
            err.contains("state_space.b") && err.contains("1 × 5"),
            "{err}"
        );
    }
    let out = bin("levsim-controller")
        .args(["--instance", &instance("ctlfile_bad"), "--config"])
        .arg(&bad.0)
        .output()
        .expect("levsim-controller");
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("state_space.b"), "{err}");
}

/// The pulse peaks of a lockstep run on `engine` with `controller`, and whether it touched.
fn pulse_peaks(test: &str, engine: &str, controller: Option<&str>) -> (Vec<f64>, bool) {
    let s = lockstep(test, engine, controller.map(Path::new), None, &[]);
    let peaks = ["z_um", "theta_urad", "phi_urad", "x_um", "y_um"]
        .iter()
        .map(|c| s[c]["peak"].as_f64().expect("peak"))
        .collect();
    (peaks, s["touched"].as_bool().expect("touched"))
}

/// Whether `levsim controller export` says every pole of the file's law is inside the unit
/// circle (its header's second line).
fn exported_as_stable(file: &str) -> bool {
    let out = bin("levsim")
        .args(["controller", "export", "--controller-config", file])
        .output()
        .expect("export");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let header = text(&out.stdout);
    let second = header.lines().nth(1).unwrap_or_default().to_string();
    assert!(second.ends_with("stable"), "{header}");
    second.ends_with(", stable")
}

/// The committed designs fly the pulse experiment on the carrier engine in
/// `levsim-controller`, each with every pulse peak below the reference's: the tuned stable
/// one (`levsim tune --stable --lateral`, every pole inside the unit circle), the full-order
/// H∞ design (unstable, as H∞ controllers of unstable plants often are) and the LQG
/// (stable) of `python/examples/hinf.py`.
#[test]
fn the_committed_designs_fly_the_carrier_engine_below_the_references_peaks() {
    let _s = serial();
    let (reference, touched_ref) = pulse_peaks("ctlfile_carrier_ref", "carrier", None);
    assert!(!touched_ref);
    for (name, stable) in [("tuned-stable", true), ("hinf", false), ("lqg", true)] {
        let file = format!(
            "{}/configs/controller-{name}.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        assert_eq!(exported_as_stable(&file), stable, "{name}");
        let (peaks, touched) =
            pulse_peaks(&format!("ctlfile_carrier_{name}"), "carrier", Some(&file));
        println!("peaks z, θ, φ, x, y: reference {reference:?}, {name} {peaks:?}");
        assert!(!touched, "{name} touched a plate");
        for (t, r) in peaks.iter().zip(&reference) {
            assert!(t <= r, "{name}: {t} > the reference's {r}");
        }
    }
}

/// A tuned law run by `levsim-controller` in lockstep on the sampled engine commands what the
/// linear closed loop of `levsim margins` (P, P_ft and K, the canceller as P_ft) commands, for
/// a small pulse: the loop computed here from the exported matrices, step by step.
#[test]
fn a_tuned_law_in_the_runtime_is_the_linear_loop_the_margins_analyse() {
    use levsim::control::closed_loop::MimoController;
    use levsim::control::config::ControllerConfig;
    use levsim::control::decoupling::{m_matrix, n_matrix};
    use levsim::model::linearize::carrier_sampled;
    use levsim::model::params::Params;
    use levsim::model::system::CoupledSystem;
    use nalgebra::DVector;
    let _s = serial();
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/controller-tuned-stable.toml"
    );
    let mut cfg = ControllerConfig::load(Some(std::path::Path::new(file))).expect("tuned file");
    cfg.disturbance.amplitude_v = 0.02;
    cfg.disturbance.start_s = vec![0.1];
    cfg.disturbance.channel = vec!["phi".into()];
    // enough taps that the FIR is P_ft to well below 1e-9
    cfg.feedthrough.model_taps = 4000;
    let ctl = TempFile(temp_path("ctlfile_linear", "toml"));
    std::fs::write(&ctl.0, toml::to_string(&cfg).unwrap()).unwrap();
    let rec = TempFile(temp_path("ctlfile_linear", "mcap"));
    lockstep(
        "ctlfile_linear",
        "sampled",
        Some(&ctl.0),
        Some(&rec.0),
        &["--duration", "1"],
    );
    let recorded = read_recording(&rec.0).expect("recording").u;
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
    let (p, f) = (
        carrier_sampled(&sys, steps, false),
        carrier_sampled(&sys, steps, true),
    );
    let k = MimoController::from_config(&cfg, sys.ts).unwrap();
    let (m, n) = (m_matrix(), n_matrix());
    let (mut x, mut xf, mut xk) = (
        DVector::zeros(p.n()),
        DVector::zeros(f.n()),
        DVector::zeros(k.a.nrows()),
    );
    let u_bar = sys.setup.u_bar_v;
    let mut worst: f64 = 0.0;
    let mut peak: f64 = 0.0;
    for (i, c) in recorded.iter().enumerate() {
        let t = i as f64 * sys.ts;
        // the controller's pulse test (`Disturbance::at`), as it computes it
        let d = if (0.1..0.1 + 0.05).contains(&t) {
            0.02
        } else {
            0.0
        };
        let y = &m * (&p.c * &x - &f.c * &xf);
        let o = &k.c * &xk + &k.d * &y + DVector::from_vec(vec![0.0, d, 0.0]);
        let du: DVector<f64> = &n * o;
        xk = &k.a * &xk + &k.b * &y;
        x = &p.phi * &x + &p.gamma * &du;
        xf = &f.phi * &xf + &f.gamma * &du;
        for j in 0..4 {
            worst = worst.max((c.u[j] - u_bar - du[j]).abs());
            peak = peak.max(du[j].abs());
        }
    }
    println!(
        "{} ticks: largest |u_runtime − u_linear| {worst:e} V of a {peak:e} V peak",
        recorded.len()
    );
    assert_eq!(recorded.len(), 5000);
    assert!(peak > 1e-3, "the pulse moves the commands");
    assert!(worst <= 1e-9 * peak, "{worst:e} V vs {peak:e} V");
}
