//! What tests/codegen.rs and tests/pil.rs share: generating and building a controller,
//! reading a summary line, the commands of a recording, the plan of the reference.
#![allow(dead_code)]
use super::common::*;
use levsim::codegen::plan::Plan;
use levsim::codegen::realization::Realization;
use levsim::control::config::ControllerConfig;
use levsim::model::{params::Params, system::CoupledSystem};
use levsim::sim::in_process::controller_setup;
use std::path::PathBuf;
use std::process::Command;

/// `levsim codegen ARGS -o DIR`, then `make -C DIR TARGET`; the directory.
pub fn generate(test: &str, args: &[&str], target: &str) -> PathBuf {
    let dir = temp_path(test, "c");
    let _ = std::fs::remove_dir_all(&dir);
    let out = bin("levsim")
        .arg("codegen")
        .args(args)
        .arg("-o")
        .arg(&dir)
        .output()
        .expect("levsim codegen runs");
    assert!(
        out.status.success(),
        "levsim codegen: {}",
        text(&out.stderr)
    );
    let out = Command::new("make")
        .arg("-C")
        .arg(&dir)
        .arg(target)
        .output()
        .expect("make runs");
    assert!(
        out.status.success(),
        "make {target}: {}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    dir
}

pub fn json_of(out: &std::process::Output, what: &str) -> serde_json::Value {
    let s = text(&out.stdout);
    let line = s
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("{what} printed no JSON: {s}\n{}", text(&out.stderr)));
    serde_json::from_str(line).expect("JSON summary")
}

/// The commands the plant applied, by tick.
pub fn commands(r: &levsim::record::reader::Recording, ticks: usize) -> Vec<[f64; 4]> {
    let mut u = vec![[f64::NAN; 4]; ticks];
    for c in &r.u {
        if (c.seq as usize) < ticks {
            u[c.seq as usize] = c.u;
        }
    }
    u
}

pub fn plan(r: Realization) -> Plan {
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let cfg = ControllerConfig::default();
    let (trim, taps) = controller_setup(&sys, cfg.feedthrough.model_taps);
    Plan::new(&cfg, &trim, &taps, r).unwrap()
}
