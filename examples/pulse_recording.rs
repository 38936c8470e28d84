//! Writes a pulse-disturbance recording (Fig. 10 experiment) from an in-process lockstep run
//! of the sampled engine with the reference controller: `/zeta`, `/u`, `/truth`,
//! `/controller` (no `/status`: nothing runs in real time here).
//!
//!     cargo run --release --example pulse_recording -- OUT.mcap [SECONDS]
use std::collections::BTreeMap;

use levsim::control::config::ControllerConfig;
use levsim::engine::{build, EngineKind, Initial};
use levsim::ipc::messages::{ActuatorCommand, SensorSample, TruthSample};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::record::writer::{RecordWriter, WriterOptions};
use levsim::sim::in_process::default_controller;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .ok_or("usage: pulse_recording OUT.mcap [SECONDS]")?;
    let seconds: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(6.0);
    let sys = CoupledSystem::new(&Params::default())?;
    let cfg = ControllerConfig::default();
    let mut ctrl = default_controller(&sys, &cfg)?;
    let mut eng = build(EngineKind::Sampled, &sys, &Initial::default());
    let meta = BTreeMap::from([
        ("engine".to_string(), "sampled".to_string()),
        (
            "source".to_string(),
            "examples/pulse_recording (in-process lockstep)".to_string(),
        ),
    ]);
    let mut w = RecordWriter::create(out.as_ref(), &WriterOptions::default(), &meta, &[])?;
    let ticks = (seconds / sys.ts).round() as u64;
    for k in 0..ticks {
        let o = eng.output();
        let t_ns = (k as f64 * sys.ts * 1e9).round() as u64;
        w.write_zeta(&SensorSample {
            seq: k,
            t_ns,
            zeta: o.zeta,
            flags: 0,
        })?;
        let (u, tel) = ctrl.step(k, &o.zeta);
        w.write_u(&ActuatorCommand { seq: k, u })?;
        w.write_controller(&levsim::runtime::controller::telemetry_payload(
            k, t_ns, &tel,
        ))?;
        w.write_truth(&TruthSample {
            seq: k,
            t_ns,
            q: o.q,
            q_dot: o.q_dot,
            electrode_amplitude_v: o.electrode_amplitude_v,
            pair_force_n: o.pair_force_n,
            u_applied_v: u,
            flags: 0,
        })?;
        eng.step(&u);
        w.maybe_flush()?;
    }
    w.finish(BTreeMap::new())?;
    eprintln!("wrote {out}: {ticks} ticks ({seconds} s)");
    Ok(())
}
