use levsim::engine::*;
use levsim::model::*;
fn main() {
    let sys = system::CoupledSystem::new(&params::Params::default()).unwrap();
    let init: Initial = std::env::args().nth(1).unwrap_or_default().parse().unwrap();
    let mut c = periodic::CarrierEngine::new(&sys, &init);
    let mut s = build(EngineKind::Sampled, &sys, None, &init);
    let u = sys.trim_command();
    for k in 0..1000 {
        c.step(&u);
        s.step(&u);
        if k < 5 || k % 100 == 99 {
            let (a, b) = (c.output(), s.output());
            println!(
                "k={k} dz1={:.3e} dz2={:.3e} dz4={:.3e} q_th {:.4e} vs {:.4e}  zeta2-trim {:.3e}",
                a.zeta[0] - b.zeta[0],
                a.zeta[1] - b.zeta[1],
                a.zeta[3] - b.zeta[3],
                a.q[3],
                b.q[3],
                b.zeta[1] - sys.setup.zeta_trim_v[1]
            );
        }
    }
}
