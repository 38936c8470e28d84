//! README, "Targets": every figure the model must reproduce, computed by the code.
use levsim::analysis::{self, Analysis};
use levsim::control::config::Loops;
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use std::f64::consts::PI;
use std::sync::OnceLock;

fn model() -> &'static (CoupledSystem, Analysis) {
    static M: OnceLock<(CoupledSystem, Analysis)> = OnceLock::new();
    M.get_or_init(|| {
        let sys = CoupledSystem::new(&Params::default()).unwrap();
        let a = analysis::analyse(&sys, &Loops::default(), true);
        (sys, a)
    })
}

fn within(value: f64, target: f64, rel: f64) -> bool {
    (value / target - 1.0).abs() <= rel
}

#[test]
fn trim_and_null_capacitance() {
    let r = &model().1.report;
    assert!(within(r.u_bar_v, 1.77, 0.02), "ū = {}", r.u_bar_v);
    assert!(within(r.c_null_pf, 77.0, 0.02), "C = {}", r.c_null_pf);
}

#[test]
fn three_unstable_eigenvalues_z_and_two_tilts() {
    let r = &model().1.report;
    assert_eq!(r.unstable_rad_s.len(), 3, "{:?}", r.unstable_rad_s);
    let z: Vec<_> = r
        .eigen_labels
        .iter()
        .filter(|e| e.re > 0.0 && e.label == "z")
        .collect();
    assert_eq!(z.len(), 1);
    assert!(within(z[0].re, 6.4, 0.02), "z instability {}", z[0].re);
    assert!(z[0].im.abs() < 1e-9);
    let tilt: Vec<_> = r
        .eigen_labels
        .iter()
        .filter(|e| e.re > 0.0 && e.label.contains("theta"))
        .collect();
    assert_eq!(tilt.len(), 2);
    for t in tilt {
        assert!(within(t.re, 7.0, 0.02), "tilt instability {}", t.re);
        assert!(t.label.contains("phi"));
    }
}

#[test]
fn two_lightly_damped_pairs_near_0_2_hz() {
    let r = &model().1.report;
    assert_eq!(r.lightly_damped.len(), 2, "{:?}", r.lightly_damped);
    for l in &r.lightly_damped {
        assert!((0.18..=0.22).contains(&l.freq_hz), "{l:?}");
        assert!(l.damping < 0.2 && l.damping > 0.0, "{l:?}");
    }
}

#[test]
fn every_other_eigenvalue_is_stable() {
    let r = &model().1.report;
    let unstable = r.eigenvalues_rad_s.iter().filter(|e| e[0] >= 0.0).count();
    assert_eq!(unstable, 3);
}

#[test]
fn scale_factors() {
    let sf = &model().1.report.scale_factors;
    assert!(within(sf.z_um_per_v, 16.5, 0.02), "{sf:?}");
    assert!(within(sf.theta_mrad_per_v, 1.03, 0.02), "{sf:?}");
    assert!(within(sf.phi_mrad_per_v, 1.03, 0.02), "{sf:?}");
    assert!(within(sf.x_mm_per_v, 2.87, 0.02), "{sf:?}");
    assert!(within(sf.y_mm_per_v, 2.87, 0.02), "{sf:?}");
}

#[test]
fn decoupled_plant_has_the_papers_pattern() {
    let (_, a) = model();
    let pt = analysis::decoupled_plant(&a.plant, &a.ft, 2.0 * PI);
    for &(r, c) in &analysis::DECOUPLED_PATTERN {
        assert!(pt[(r, c)].norm() > 1e-3, "({r},{c}) should be non-zero");
    }
    let worst = analysis::off_pattern_ratio(&pt);
    assert!(worst < 0.01, "off-pattern {worst}");
}

#[test]
fn tilt_channels_have_a_double_zero_at_the_origin() {
    let (_, a) = model();
    for ch in [1usize, 2] {
        let m = |f: f64| analysis::decoupled_plant(&a.plant, &a.ft, 2.0 * PI * f)[(ch, ch)].norm();
        for (f1, f2) in [(0.005, 0.01), (0.02, 0.04)] {
            let slope = (m(f2) / m(f1)).ln() / (f2 / f1).ln();
            assert!(
                (slope - 2.0).abs() < 0.1,
                "channel {ch} slope {slope} at {f1} Hz"
            );
        }
    }
}

#[test]
fn feedthrough_is_present_in_the_diagonal_channels() {
    let r = &model().1.report;
    for k in 0..4 {
        assert!(
            within(r.feedthrough_dc[k][k], -0.1139, 0.01),
            "{:?}",
            r.feedthrough_dc[k]
        );
    }
    // lateral channels see no control input
    assert!(r.feedthrough_dc[4].iter().all(|v| v.abs() < 1e-9));
    let taps = &r.first_taps_zeta1_u1;
    for (got, want) in taps.iter().zip([-7.29e-6, -8.99e-4, -8.92e-3, -2.84e-2]) {
        assert!(within(*got, want, 0.01), "taps {taps:?}");
    }
}

#[test]
fn reference_controller_closes_a_stable_loop() {
    let r = &model().1.report;
    assert!(
        r.closed_loop_spectral_radius < 1.0,
        "{}",
        r.closed_loop_spectral_radius
    );
    // The gains of the paper sit inside their stability intervals, K_tilt = 1 does not.
    let kt = r.gain_intervals.k_tilt.unwrap();
    assert!(kt[0] < 5.0 && 5.0 < kt[1] && kt[0] > 1.0, "{kt:?}");
    let kz = r.gain_intervals.k_z.unwrap();
    assert!(kz[0] < 4.0 && 4.0 < kz[1], "{kz:?}");
    let mut loops = Loops::default();
    loops.g_phi.gain = 1.0;
    loops.g_theta.gain = 1.0;
    let rho =
        levsim::control::closed_loop::closed_loop_radius(&model().1.plant, &model().1.ft, &loops);
    assert!(rho > 1.0, "K_tilt = 1 should be unstable, ρ = {rho}");
}

#[test]
fn setup_is_computed_as_model_spec_expects() {
    let s = &model().0.setup;
    assert!(
        (s.i_src[0].re * 1e3 + 13.899).abs() < 1e-3 && (s.i_src[0].im * 1e3 - 0.0993).abs() < 1e-4
    );
    assert!(
        (s.i_src[2].re * 1e6 - 70.61).abs() < 0.01 && (s.i_src[2].im * 1e6 - 0.32).abs() < 0.01
    );
    for (got, want) in s.phi_u.iter().zip([-0.9625, 2.1791, -0.9625, 2.1791]) {
        assert!((got - want).abs() < 1e-4, "φ_u {:?}", s.phi_u);
    }
    for (got, want) in s
        .phi_s
        .iter()
        .zip([2.5333, -0.6083, 2.5333, -0.6083, -2.5312, 0.6104])
    {
        assert!((got - want).abs() < 1e-4, "φ_s {:?}", s.phi_s);
    }
    assert!(within(s.sense_slope_v_per_m[0], 2.5368e5, 1e-4));
    assert!(within(s.sense_slope_v_per_m[4], 71.82, 1e-4));
    assert!(within(s.gains[0], 0.4778, 1e-4) && within(s.gains[5], 9.703, 1e-4));
    assert!(within(s.zeta_trim_v[0], -0.2016, 1e-3) && s.zeta_trim_v[4].abs() < 1e-12);
    assert!(within(s.sense_amplitude_v[0], 1.452, 1e-3));
    assert!(
        (s.electrode_amplitude_v[0] - 674.0).abs() < 1.0
            && (s.electrode_amplitude_v[1] - 608.0).abs() < 1.0
    );
}
