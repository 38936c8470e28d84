//! Controller files of any structure (docs/writing-your-own-controller.md, "A state-space
//! controller"): the reference controller exported as a state-space law flies the pulse
//! experiment in `levsim-controller` with the reference's commands; a malformed law is one
//! clear line.
mod common;
use common::*;
use levsim::record::reader::read_recording;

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

/// The pulse experiment in lockstep on `engine`, recorded; the commands sent.
fn commands(test: &str, engine: &str, controller: Option<&TempFile>) -> Vec<[f64; 4]> {
    let rec = TempFile(temp_path(test, "mcap"));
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
        "--record",
    ])
    .arg(&rec.0);
    if let Some(c) = controller {
        cmd.arg("--controller-config").arg(&c.0);
    }
    let out = cmd.output().expect("levsim run");
    assert!(out.status.success(), "levsim run: {}", text(&out.stderr));
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).expect("summary JSON");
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
