//! `levsim identify`: the FIR fitted from a PRBS experiment with the disk frozen matches the
//! model's feedthrough, and the controller levitates the disk with it.
#![allow(clippy::field_reassign_with_default)]
mod common;
use common::*;
use levsim::control::config::ControllerConfig;
use levsim::control::controller::Controller;
use levsim::control::feedthrough::FirTaps;
use levsim::engine::{build, EngineKind, Initial};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::sim::in_process::{controller_setup, run_closed_loop};

#[test]
fn identified_taps_match_the_model_and_stabilize_the_carrier_engine() {
    let out_file = TempFile(temp_path("fir", "json"));
    let out = bin("levsim")
        .args(["identify", "--engine", "carrier", "--json", "-o"])
        .arg(&out_file.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{rep}");
    assert!(rep["max_rel_tap_error"].as_f64().unwrap() < 1e-4, "{rep}");
    assert!((rep["dc_fit"].as_f64().unwrap() / -0.1139 - 1.0).abs() < 0.01);
    let taps = FirTaps::load(&out_file.0).unwrap();
    assert_eq!(taps.taps.len(), 40);
    // closed loop in-process on the carrier engine through the pulse experiment
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let (trim, _) = controller_setup(&sys, 40);
    let mut ctrl =
        Controller::new(&ControllerConfig::default(), trim, &taps).expect("reference loops");
    let mut eng = build(EngineKind::Carrier, &sys, &Initial::default());
    let log = run_closed_loop(eng.as_mut(), &mut ctrl, 30000);
    let zmax = log.iter().map(|t| t.out.q[2].abs()).fold(0.0, f64::max);
    let zend = log.last().unwrap().out.q[2].abs();
    println!(
        "identified FIR on the carrier engine: peak |z| {:.3} µm, final {:.4} µm",
        zmax * 1e6,
        zend * 1e6
    );
    assert!(zmax < 2e-6 && zmax > 1e-7 && zend < 0.05 * zmax);
}

#[test]
fn identify_rejects_bad_settings_with_one_line() {
    let out = bin("levsim")
        .args(["identify", "--taps", "40", "--samples", "10"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("--samples"), "{err}");
}

#[test]
fn identify_sees_the_plant_through_the_configured_dac() {
    // a DAC whose channel 1 gives 1 % more than commanded: the fitted DC ζ1/u1 is 1 % larger
    // than the nominal model's, as it would be on such a rig
    let mut p = Params::default();
    p.realism.mismatch.u_gain = [0.01, 0.0, 0.0, 0.0];
    let cfg = TempFile(temp_path("identify_dac", "toml"));
    std::fs::write(&cfg.0, toml::to_string(&p).unwrap()).unwrap();
    let out_file = TempFile(temp_path("identify_dac_fir", "json"));
    let out = bin("levsim")
        .args(["identify", "--engine", "sampled", "--json", "--config"])
        .arg(&cfg.0)
        .arg("-o")
        .arg(&out_file.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{rep}");
    let ratio = rep["dc_fit"].as_f64().unwrap() / rep["dc_model"].as_f64().unwrap();
    assert!((ratio - 1.01).abs() < 1e-3, "fit / model = {ratio}");
}
