use levsim::engine::*;
use levsim::model::*;
use levsim::runtime::in_process::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = match args[1].as_str() {
        "sampled" => EngineKind::Sampled,
        "averaged" => EngineKind::Averaged,
        _ => EngineKind::Carrier,
    };
    let sys = system::CoupledSystem::new(&params::Params::default()).unwrap();
    let cfg = levsim::control::config::ControllerConfig::default();
    let mut ctrl = default_controller(&sys, &cfg);
    let mut eng = build(kind, &sys, None, &"z=1e-6".parse().unwrap());
    let t = std::time::Instant::now();
    let log = run_closed_loop(eng.as_mut(), &mut ctrl, 30000);
    eprintln!("ran {:?}", t.elapsed());
    for k in (0..30000).step_by(1000) {
        let o = &log[k].out;
        println!(
            "t={:.2} z={:.3}um th={:.3}urad ph={:.3}urad x={:.3}um y={:.3}um u={:?}",
            k as f64 * 2e-4,
            o.q[2] * 1e6,
            o.q[3] * 1e6,
            o.q[4] * 1e6,
            o.q[0] * 1e6,
            o.q[1] * 1e6,
            log[k].u.map(|v| (v * 1000.0).round() / 1000.0)
        );
    }
}
