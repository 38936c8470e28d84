use levsim::model::*;
use levsim::numerics::*;
fn main() {
    let p = params::Params::default();
    let sys = system::CoupledSystem::new(&p).unwrap();
    for (name, m) in [("avg", {let t=std::time::Instant::now(); let m = linearize::averaged_sampled(&sys, false); eprintln!("avg {:?}", t.elapsed()); m}),
                      ("car", {let t=std::time::Instant::now(); let m = linearize::carrier_sampled(&sys, 256, false); eprintln!("car {:?}", t.elapsed()); m})] {
        let ev = eigenvalues(&m.scaled_phi());
        let mut lam: Vec<_> = ev.iter().map(|&mu| continuous_equivalent(mu, m.ts)).collect();
        lam.sort_by(|a,b| b.re.partial_cmp(&a.re).unwrap());
        println!("{name}:");
        for l in lam.iter().take(14) { println!("  {:.6} {:+.6}j   f={:.4}Hz", l.re, l.im, l.norm()/6.283185); }
        let r = discrete_response(&m.phi, &m.gamma, &m.c, 0.0, m.ts);
        println!("  dc zeta1/u1 {:.6} zeta2/u1 {:.6}", r[(0,0)].re, r[(1,0)].re);
    }
}
