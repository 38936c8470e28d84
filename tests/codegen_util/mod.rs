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

/// Ticks whose command differs, in any bit, from the prediction.
pub fn differing_ticks(got: &[[f64; 4]], predicted: &[[f64; 4]]) -> usize {
    got.iter()
        .zip(predicted)
        .filter(|(a, b)| a.map(f64::to_bits) != b.map(f64::to_bits))
        .count()
}

pub fn plan(r: Realization) -> Plan {
    let sys = CoupledSystem::new(&Params::default()).unwrap();
    let cfg = ControllerConfig::default();
    let (trim, taps) = controller_setup(&sys, cfg.feedthrough.model_taps);
    Plan::new(&cfg, &trim, &taps, r).unwrap()
}

/// A recorded plant behind `levsim-bridge`, waiting for a board on `peer` (the bridge sends ζ
/// there and takes commands from there only).
pub struct BridgedPlant {
    pub bind: std::net::SocketAddr,
    pub peer: std::net::SocketAddr,
    recorder: std::process::Child,
    bridge: std::process::Child,
    plant: std::process::Child,
    rec_file: TempFile,
}

/// What the run left: the plant's summary, the bridge's output and the recording.
pub struct Landed {
    pub plant: serde_json::Value,
    pub bridge: std::process::Output,
    pub recording: levsim::record::reader::Recording,
}

impl BridgedPlant {
    /// Recorder, bridge and plant (`levsim-plant PLANT_ARGS`) on a fresh instance.
    pub fn start(test: &str, plant_args: &[&str]) -> Self {
        let inst = instance(test);
        let rec_file = TempFile(temp_path(test, "mcap"));
        let (bind, peer) = (free_udp_addr(), free_udp_addr());
        let (bind_s, peer_s) = (bind.to_string(), peer.to_string());
        let recorder = spawn_recorder(&inst, &rec_file.0);
        let bridge = spawn(
            "levsim-bridge",
            &[
                "--instance",
                &inst,
                "--bind",
                &bind_s,
                "--peer",
                &peer_s,
                "--json",
                "--quiet",
            ],
        );
        let args = plant_cli(&inst, "2", plant_args);
        let plant = spawn("levsim-plant", &args);
        Self {
            bind,
            peer,
            recorder,
            bridge,
            plant,
            rec_file,
        }
    }

    /// Waits for the plant (up to `timeout`), the bridge and the recording; every tick
    /// accounted for.
    pub fn land(self, timeout: std::time::Duration) -> Landed {
        let plant = json_of(&wait_output(self.plant, timeout), "levsim-plant");
        let bridge = wait_output(self.bridge, std::time::Duration::from_secs(30));
        let recording = finish_recording(self.recorder, &self.rec_file.0);
        println!("plant: {plant}\nbridge: {}", text(&bridge.stdout));
        assert_every_tick_accounted(&plant);
        Landed {
            plant,
            bridge,
            recording,
        }
    }
}
