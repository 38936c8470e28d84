use levsim::engine::*;
use levsim::model::*;
fn main() {
    let mut p = params::Params::default();
    let args: Vec<String> = std::env::args().collect();
    p.numerics.averaged_engine_steps_per_sample = args[1].parse().unwrap();
    let sys = system::CoupledSystem::new(&p).unwrap();
    let mut e = nonlinear::NonlinearEngine::averaged(&sys, &Initial::default());
    let u = sys.trim_command();
    let s0 = e.state().to_vec();
    for k in 0..50 {
        e.step(&u);
        if k < 3 || k == 49 {
            let o = e.output();
            println!(
                "k={k} z={:.4e} zd={:.4e} F={:?}",
                o.q[2], o.q_dot[2], o.pair_force_n
            );
        }
    }
    let s1 = e.state();
    let sc = sys.averaged_state_scales();
    let mut worst: Vec<(f64, usize)> = (0..s1.len())
        .map(|i| (((s1[i] - s0[i]) / sc[i]).abs(), i))
        .collect();
    worst.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap());
    let labels = system::averaged_state_labels();
    for (d, i) in worst.iter().take(8) {
        println!("{} {:.3e}", labels[*i], d);
    }
}
