//! Convergence of the linearization, agreement of the carrier-level and averaged models,
//! and an independent dynamic check of the z instability on the nonlinear model.
use levsim::engine::nonlinear::NonlinearEngine;
use levsim::engine::{Engine, Initial};
use levsim::model::analysis::labelled_eigenvalues;
use levsim::model::linearize::{averaged_sampled, carrier_sampled, SampledModel};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::numerics::discrete_response;
use std::f64::consts::PI;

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
    discrete_response(&m.phi, &m.gamma, &m.c, 2.0 * PI * f_hz, m.ts)[(out, inp)]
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
    };
    let mut eng = NonlinearEngine::carrier(&s, &init);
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
