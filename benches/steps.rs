//! Criterion benchmarks of the per-tick work: each engine's step and the controller's step.
use criterion::{criterion_group, criterion_main, Criterion};
use levsim::control::config::ControllerConfig;
use levsim::engine::{build, EngineKind, Initial};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::sim::in_process::default_controller;
use std::hint::black_box;

fn engines(c: &mut Criterion) {
    let sys = CoupledSystem::new(&Params::default()).expect("default parameters");
    let u = sys.trim_command();
    for kind in [
        EngineKind::Sampled,
        EngineKind::Averaged,
        EngineKind::Carrier,
    ] {
        let mut eng = build(
            kind,
            &sys,
            &Initial {
                q: [0.0, 0.0, 1e-8, 0.0, 0.0],
                q_dot: [0.0; 5],
                ..Default::default()
            },
        );
        c.bench_function(&format!("engine_step_{}", kind.name()), |b| {
            b.iter(|| {
                eng.step(black_box(&u));
                black_box(eng.output().zeta)
            })
        });
    }
}

fn controller(c: &mut Criterion) {
    let sys = CoupledSystem::new(&Params::default()).expect("default parameters");
    let mut ctrl =
        default_controller(&sys, &ControllerConfig::default()).expect("the reference loops");
    let zeta = sys.setup.zeta_trim_v;
    let mut k = 0u64;
    c.bench_function("controller_step_40_taps", |b| {
        b.iter(|| {
            k += 1;
            black_box(ctrl.step(k, black_box(&zeta)))
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = engines, controller
}
criterion_main!(benches);
