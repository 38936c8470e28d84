//! Convergence of the linearization, agreement of the carrier-level and averaged models,
//! and an independent dynamic check of the z instability on the nonlinear model.
#![allow(clippy::needless_range_loop)]
use levsim::analysis::labelled_eigenvalues;
use levsim::engine::{Engine, Initial};
use levsim::model::linearize::{averaged_sampled, carrier_sampled, SampledModel};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::numerics::discrete_response;
use std::f64::consts::PI;

#[path = "support/etdrk4_carrier.rs"]
mod etdrk4_carrier;
use etdrk4_carrier::Etdrk4Carrier;

fn sys() -> CoupledSystem {
    CoupledSystem::new(&Params::default()).unwrap()
}

fn slow(m: &SampledModel, s: &CoupledSystem) -> Vec<(f64, f64)> {
    labelled_eigenvalues(m, s)
        .iter()
        .filter(|e| e.block == "mechanical")
        .map(|e| (e.re, e.im))
        .collect()
}

fn response(m: &SampledModel, out: usize, inp: usize, f_hz: f64) -> nalgebra::Complex<f64> {
    discrete_response(&m.phi, &m.gamma, &m.c, 2.0 * PI * f_hz, m.ts)
        .expect("no pole on the unit circle")[(out, inp)]
}

#[test]
fn halving_the_magnus_step_converges_eigenvalues_and_io_maps() {
    let s = sys();
    let coarse = carrier_sampled(&s, 256, false);
    let fine = carrier_sampled(&s, 512, false);
    let (a, b) = (slow(&coarse, &s), slow(&fine, &s));
    assert_eq!(a.len(), 7, "{a:?}");
    for (x, y) in a.iter().zip(&b) {
        let rel = ((x.0 - y.0).powi(2) + (x.1 - y.1).powi(2)).sqrt() / (y.0.hypot(y.1));
        assert!(rel < 1e-4, "eigenvalue {x:?} vs {y:?}: {rel}");
    }
    let io = |m: &SampledModel| (response(m, 4, 0, 1.0).norm(), response(m, 0, 0, 1.0).norm());
    let ((l1, _), (l2, _)) = (io(&coarse), io(&fine));
    assert!(
        (l1 / l2 - 1.0).abs() < 5e-4,
        "|ζ5/u1| at 1 Hz: {l1} vs {l2}"
    );
    let ft_c = carrier_sampled(&s, 256, true);
    let ft_f = carrier_sampled(&s, 512, true);
    let (d1, d2) = (response(&ft_c, 0, 0, 0.0).re, response(&ft_f, 0, 0, 0.0).re);
    assert!((d1 / d2 - 1.0).abs() < 5e-4, "DC feedthrough {d1} vs {d2}");
}

#[test]
fn carrier_and_averaged_linearizations_agree() {
    let s = sys();
    let car = carrier_sampled(&s, 256, false);
    let avg = averaged_sampled(&s, false);
    let (a, b) = (slow(&car, &s), slow(&avg, &s));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        let rel = ((x.0 - y.0).powi(2) + (x.1 - y.1).powi(2)).sqrt() / (y.0.hypot(y.1));
        assert!(
            rel < 2e-4,
            "eigenvalue carrier {x:?} vs averaged {y:?}: {rel}"
        );
    }
    for f in [0.05, 1.0, 10.0, 100.0, 1000.0] {
        for (o, i) in [(0, 0), (1, 0), (2, 0), (4, 0), (3, 3)] {
            let (hc, ha) = (response(&car, o, i, f), response(&avg, o, i, f));
            let rel = (hc - ha).norm() / ha.norm();
            assert!(
                rel < 0.01,
                "ζ{}/u{} at {f} Hz: carrier {hc} averaged {ha} ({rel})",
                o + 1,
                i + 1
            );
        }
    }
}

#[test]
fn nonlinear_carrier_model_diverges_at_the_z_eigenvalue() {
    let mut p = Params::default();
    p.numerics.carrier_engine_steps_per_carrier = 64;
    let s = CoupledSystem::new(&p).unwrap();
    let init = Initial {
        q: [0.0, 0.0, 1e-7, 0.0, 0.0],
        q_dot: [0.0; 5],
        ..Default::default()
    };
    let mut eng = Etdrk4Carrier::new(&s, &init);
    let u = s.trim_command();
    let mut z = Vec::new();
    for k in 1..=2000 {
        eng.step(&u);
        if k % 500 == 0 {
            z.push((eng.time_s(), eng.output().q[2]));
        }
    }
    // after the fast transients the motion is a pure exponential e^{λt}
    let rate = |i: usize, j: usize| (z[j].1 / z[i].1).ln() / (z[j].0 - z[i].0);
    let lambda = labelled_eigenvalues(&carrier_sampled(&s, 256, false), &s)
        .into_iter()
        .find(|e| e.label == "z" && e.re > 0.0)
        .unwrap()
        .re;
    for (i, j) in [(1, 2), (2, 3)] {
        let r = rate(i, j);
        assert!(
            (r / lambda - 1.0).abs() < 0.01,
            "growth {r} between {:?} and {:?} vs eigenvalue {lambda}",
            z[i],
            z[j]
        );
    }
    // no tilt or lateral motion from a pure z offset
    let q = eng.output().q;
    assert!(q[0].abs() < 1e-12 && q[3].abs() < 1e-12, "{q:?}");
}

#[test]
fn structured_carrier_engine_agrees_with_an_independent_integrator_and_converges() {
    // The real-time carrier engine (precomputed periodic operators, 8 sub-steps per carrier
    // period) against itself at 32 sub-steps and against the generic ETDRK4 integrator at
    // 64 steps per period, over 0.2 s of open-loop divergence from z = 1 µm, θ = 20 µrad.
    use levsim::engine::carrier::CarrierEngine;
    let init = Initial {
        q: [0.0, 0.0, 1e-6, 2e-5, 0.0],
        q_dot: [0.0; 5],
        ..Default::default()
    };
    let run = |eng: &mut dyn Engine, s: &CoupledSystem| {
        let u = s.trim_command();
        (0..1000)
            .map(|_| {
                eng.step(&u);
                eng.output()
            })
            .collect::<Vec<_>>()
    };
    let mut p = Params::default();
    let s8 = CoupledSystem::new(&p).unwrap();
    let a = run(&mut CarrierEngine::new(&s8, &init), &s8);
    p.numerics.carrier_engine_steps_per_carrier = 32;
    let s32 = CoupledSystem::new(&p).unwrap();
    let b = run(&mut CarrierEngine::new(&s32, &init), &s32);
    p.numerics.carrier_engine_steps_per_carrier = 64;
    let s64 = CoupledSystem::new(&p).unwrap();
    let c = run(&mut Etdrk4Carrier::new(&s64, &init), &s64);
    let worst = |x: &[levsim::engine::PlantOutput], y: &[levsim::engine::PlantOutput]| {
        let mut dz = 0.0f64;
        let mut dq = 0.0f64;
        for (p, q) in x.iter().zip(y) {
            for k in 0..6 {
                dz = dz.max((p.zeta[k] - q.zeta[k]).abs());
            }
            dq = dq
                .max((p.q[2] - q.q[2]).abs() / q.q[2].abs())
                .max((p.q[3] - q.q[3]).abs() / q.q[3].abs());
        }
        (dz, dq)
    };
    let (dz, dq) = worst(&a, &b);
    println!("8 vs 32 sub-steps: max |Δζ| {dz:.2e} V, max relative Δq {dq:.2e}");
    assert!(dz < 2e-5 && dq < 2e-3, "8 vs 32 sub-steps: {dz} V, {dq}");
    // The generic ETDRK4 integrator carries a known ζ offset error (~1e-3 V at 64 steps per
    // period, README, "The model"); it is an independent check of the disk motion.
    let (dz, dq) = worst(&b, &c);
    println!("structured (32) vs ETDRK4 (64): max |Δζ| {dz:.2e} V, max relative Δq {dq:.2e}");
    assert!(dq < 5e-3, "structured vs ETDRK4 disk motion: {dq}");
    // ζ against the exact small-signal model (sampled Φ, Γ, C) at a small amplitude
    let small = Initial {
        q: [0.0, 0.0, 5e-8, 1e-6, 0.0],
        q_dot: [0.0; 5],
        ..Default::default()
    };
    let lin = run(
        levsim::engine::build(levsim::engine::EngineKind::Sampled, &s8, &small).as_mut(),
        &s8,
    );
    let car = run(&mut CarrierEngine::new(&s8, &small), &s8);
    let trim = s8.setup.zeta_trim_v;
    let (mut dev, mut err) = (0.0f64, 0.0f64);
    for (l, c) in lin.iter().zip(&car) {
        for k in 0..4 {
            dev = dev.max((l.zeta[k] - trim[k]).abs());
            err = err.max((l.zeta[k] - c.zeta[k]).abs());
        }
    }
    println!("structured carrier vs sampled model: max |Δζ| {err:.2e} V of a {dev:.2e} V signal");
    assert!(
        err < 0.01 * dev,
        "carrier engine vs linear model: {err} V of {dev} V"
    );
}
