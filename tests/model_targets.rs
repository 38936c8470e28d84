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
        let loops = Loops::default();
        let k = levsim::control::closed_loop::MimoController::new(&loops, sys.ts);
        let a = analysis::analyse(&sys, &k, Some(&loops), true);
        (sys, a)
    })
}

fn within(value: f64, target: f64, rel: f64) -> bool {
    (value / target - 1.0).abs() <= rel
}

#[test]
fn trim_levitates_with_the_papers_u_bar() {
    // ū is computed (README, "The model": the force balance Σ⟨ΔF_k⟩ = m g at q = 0)
    let r = &model().1.report;
    assert!(within(r.u_bar_v, 1.77, 0.02), "ū = {}", r.u_bar_v);
}

#[test]
fn input_identity_null_capacitance_is_the_configured_c0() {
    // INPUT IDENTITY, not a model result: C0 = 77 pF is a parameter (electrodes.c_null_f,
    // εA = C0·h), and the reported C at null is εA/h = C0. This only checks that the report
    // and the library's capacitance function (eq. 2 at q = 0) return the input.
    let (sys, a) = model();
    assert!(
        within(a.report.c_null_pf, 77.0, 0.02),
        "C = {}",
        a.report.c_null_pf
    );
    let c0 = sys.params.electrodes.c_null_f;
    for s in &sys.geo.group_elastances(&[0.0; 5])[..2] {
        for v in s {
            assert!(within(1.0 / v, c0, 1e-12));
        }
    }
}

#[test]
fn null_capacitance_against_the_plate_geometry() {
    // Independent of the code: eq. (2) with the paper's Ap = 10.3 cm² and z0 = 134 µm gives
    // ε0·Ap/z0 = 68.06 pF for εr = 1; the paper's "about 77 pF" is therefore an effective
    // εr = 1.131 (fringe fields), which the model takes as its input C0 (README, "The
    // model"). What the code must get right is the parallel-plate law itself: dC/dz = C/(h − z)
    // for a top electrode, checked by central differences of the library's elastances
    // (step 1 nm: error (1 nm/134 µm)² ≈ 6e-11).
    const EPS0: f64 = 8.8541878128e-12;
    let (sys, _) = model();
    let e = &sys.params.electrodes;
    let geometric = EPS0 * e.primary_area_m2 / e.gap_m;
    assert!(within(geometric, 68.06e-12, 1e-3), "{geometric}");
    let eps_r = e.c_null_f / geometric;
    assert!(within(eps_r, 1.131, 1e-3), "effective εr {eps_r}");
    let c_top = |z: f64| 1.0 / sys.geo.group_elastances(&[0.0, 0.0, z, 0.0, 0.0])[0][0];
    let c_bot = |z: f64| 1.0 / sys.geo.group_elastances(&[0.0, 0.0, z, 0.0, 0.0])[0][1];
    for z in [-20e-6, 0.0, 5e-6, 30e-6] {
        let d = 1e-9;
        let dct = (c_top(z + d) - c_top(z - d)) / (2.0 * d);
        let dcb = (c_bot(z + d) - c_bot(z - d)) / (2.0 * d);
        assert!(within(dct, c_top(z) / (e.gap_m - z), 1e-7), "z {z}");
        assert!(within(dcb, -c_bot(z) / (e.gap_m + z), 1e-7), "z {z}");
    }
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
fn calibration_identity_scale_factors() {
    // CALIBRATION IDENTITY, not a model result: the demodulator gains are set FROM these
    // scale factors (G_k = 2/(SF·|∂v̂_s,k/∂z_k|), signal_chain.sense_scale_*; r0 = SF_z/SF_tilt
    // makes the tilt factor 1.03 mrad/V). Reading them back from the sampled plant at 1 Hz
    // checks the linearization and the decoupling, not the physics;
    // `scale_factors_by_finite_difference_of_the_nonlinear_measurement` below recomputes them.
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
    let rho = levsim::control::closed_loop::closed_loop_radius(
        &model().1.plant,
        &model().1.ft,
        &levsim::control::closed_loop::MimoController::new(&loops, model().1.plant.ts),
    );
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

/// ζ of the frozen disk at q: the electrical phasor steady state at S(q) (exact at frozen q),
/// demodulated, ζ_k = G_k Re(v̂_s,k e^{−jφ_s,k})/2 (eq. 7 in baseband), decoupled by the
/// paper's M (Sec. V): [v_z, v_φ, v_θ, v_x, v_y].
#[allow(clippy::needless_range_loop)]
fn decoupled_measurement(sys: &CoupledSystem, q: &[f64; 5]) -> [f64; 5] {
    use nalgebra::Complex;
    let su = &sys.setup;
    let s = sys.geo.group_elastances(q);
    let jw = Complex::new(0.0, sys.omega0);
    let mut z = [0.0; 6];
    for g in 0..3 {
        let vc: [Complex<f64>; 2] = std::array::from_fn(|side| {
            if g < 2 {
                Complex::from_polar(su.u_bar_v, su.phi_u[2 * g + side])
            } else {
                Complex::new(0.0, 0.0)
            }
        });
        let x = sys.circuit.phasor_response(&s[g], vc, su.i_src[g]);
        for side in 0..2 {
            let k = 2 * g + side;
            let vs = vc[side] - jw * x[3 + side] * sys.circuit.r_control_ohm;
            z[k] = su.gains[k] * (vs * Complex::from_polar(1.0, -su.phi_s[k])).re / 2.0;
        }
    }
    [
        (z[0] + z[1] + z[2] + z[3]) / 4.0,
        (z[0] - z[2]) / 2.0,
        (z[3] - z[1]) / 2.0,
        z[4],
        z[5],
    ]
}

#[test]
fn scale_factors_by_finite_difference_of_the_nonlinear_measurement() {
    // The static measurement map q → v (nonlinear in q through S(q) and the circuit),
    // differenced centrally about null, against the dynamic scale factors of the sampled
    // plant at 1 Hz (Magnus linearization, feedthrough removed). Two computations that share
    // only the circuit: their agreement is limited by the 256-step Magnus linearization
    // (README: its input/output maps converge to < 5e-4), hence 1e-3. Steps: 10 nm at the
    // electrodes (z, tilt) and 1 µm laterally (truncation (step/gap)² < 1e-7).
    // The static factors also equal the configured sense_scale_* (to 1e-6): the identity.
    let (sys, a) = model();
    let sc = &sys.params.signal_chain;
    let configured = [
        sc.sense_scale_primary_m_per_v,
        sc.sense_scale_primary_m_per_v / sys.geo.r0_m,
        sc.sense_scale_primary_m_per_v / sys.geo.r0_m,
        sc.sense_scale_lateral_m_per_v,
        sc.sense_scale_lateral_m_per_v,
    ];
    let sf = &a.report.scale_factors;
    let r0 = sys.geo.r0_m;
    // (coordinate index in q, decoupled output, step, reported factor in SI units)
    let cases = [
        (2usize, 0usize, 1e-8, sf.z_um_per_v * 1e-6, "z"),
        (4, 1, 1e-8 / r0, sf.phi_mrad_per_v * 1e-3, "phi"),
        (3, 2, 1e-8 / r0, sf.theta_mrad_per_v * 1e-3, "theta"),
        (0, 3, 1e-6, sf.x_mm_per_v * 1e-3, "x"),
        (1, 4, 1e-6, sf.y_mm_per_v * 1e-3, "y"),
    ];
    for (qi, out, step, reported, name) in cases {
        let (mut qp, mut qm) = ([0.0; 5], [0.0; 5]);
        qp[qi] = step;
        qm[qi] = -step;
        let dv = decoupled_measurement(sys, &qp)[out] - decoupled_measurement(sys, &qm)[out];
        let static_sf = (2.0 * step / dv).abs();
        println!("{name}: static {static_sf:.6e}, sampled plant at 1 Hz {reported:.6e}");
        assert!(
            within(static_sf, reported, 1e-3),
            "{name}: {static_sf} vs {reported}"
        );
        assert!(
            within(static_sf, configured[out], 1e-6),
            "{name}: {static_sf}"
        );
    }
}
