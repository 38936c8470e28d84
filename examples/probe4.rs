use levsim::engine::*;
use levsim::model::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut p = params::Params::default();
    p.numerics.carrier_engine_steps_per_carrier = args[1].parse().unwrap();
    let sys = system::CoupledSystem::new(&p).unwrap();
    let init: Initial = "z=1e-7".parse().unwrap();
    let t = std::time::Instant::now();
    let mut e = periodic::CarrierEngine::new(&sys, &init);
    eprintln!("build {:?} nnz {}", t.elapsed(), e.mean_nnz());
    let mut s = build(EngineKind::Sampled, &sys, None, &init);
    let u = sys.trim_command();
    let t1 = std::time::Instant::now();
    for k in 0..2500 {
        e.step(&u);
        s.step(&u);
        if k % 250 == 249 {
            let o = e.output();
            let os = s.output();
            println!(
                "t={:.3} z={:.6e} zs={:.6e} zeta1={:.8} zs1={:.8}",
                e.time_s(),
                o.q[2],
                os.q[2],
                o.zeta[0],
                os.zeta[0]
            );
        }
    }
    eprintln!("run 0.5 s {:?}", t1.elapsed());
}
