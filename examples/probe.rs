use levsim::engine::*;
use levsim::model::*;
fn main() {
    let mut p = params::Params::default();
    let args: Vec<String> = std::env::args().collect();
    p.numerics.carrier_engine_steps_per_carrier = args[1].parse().unwrap();
    let sys = system::CoupledSystem::new(&p).unwrap();
    let init: Initial = "z=1e-7".parse().unwrap();
    for kind in [
        EngineKind::Carrier,
        EngineKind::Averaged,
        EngineKind::Sampled,
    ] {
        let t = std::time::Instant::now();
        let mut e = build(kind, &sys, None, &init);
        let t1 = std::time::Instant::now();
        let u = sys.trim_command();
        let mut zs = vec![];
        for k in 0..2500 {
            e.step(&u);
            if k % 250 == 249 {
                let o = e.output();
                zs.push((e.time_s(), o.q[2], o.zeta[0]));
            }
        }
        eprintln!("{:?} build {:?} run 0.5s {:?}", kind, t1 - t, t1.elapsed());
        for (t, z, zeta) in &zs {
            println!("  t={t:.3} z={z:.6e} zeta1={zeta:.8}");
        }
        let (t0, z0, _) = zs[3];
        let (t1, z1, _) = zs[9];
        println!("  growth {:.5}", (z1 / z0).ln() / (t1 - t0));
    }
}
