//! The electrostatic forces and torques of the model against the stored energy of the
//! electrode/disk capacitor network (README, "The model", "Mechanics").
//!
//! The disk sits at ground, each primary electrode i at voltage V_i, with the parallel-plate
//! capacitances of eq. (2) at the gaps of eq. (1). The stored energy is
//!
//!   W(q) = ½ Σ_i C_i(q) V_i²      (8 primary electrodes)
//!
//! and by virtual work at constant voltages the generalized force is Q_j = +∂W/∂q_j (at
//! constant charges, equivalently, Q_j = −∂/∂q_j ½ Σ Q_i²/C_i). The energy is computed here
//! from this file's own statement of eqs. (1)–(2); the model's forces come from its charge
//! form of eq. (3), F = Q²/(2εA), and the generalized forces and accelerations of its
//! Lagrange equations, evaluated through `CoupledSystem::derivative` (carrier level) and
//! `CoupledSystem::averaged_derivative` (carrier-averaged twin, ⟨F⟩ = |Q̂|²/(4εA)).
//!
//! The lateral electrodes are left out of W: the model neglects their forces, as the paper
//! does (README, "The model"); `lateral_electrode_forces_are_neglected` measures how large
//! the neglected force is.
#![allow(clippy::needless_range_loop)]
use levsim::model::params::Params;
use levsim::model::system::{layout, CoupledSystem};
use nalgebra::Complex;

type C64 = Complex<f64>;

/// A small deterministic generator for the test states (splitmix64), independent of
/// levsim's generator (crates/base/src/rng.rs), as an independent check should be.
struct Draw(u64);
impl Draw {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        // in [−1, 1)
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// This file's own statement of eqs. (1)–(2).
struct Plates {
    /// Null gap h = z0 (m).
    h: f64,
    /// ε0 εr Ap (F·m): C0·h, with C0 the configured null capacitance (an input).
    eps_a: f64,
    r0: f64,
}

impl Plates {
    fn new(p: &Params) -> Self {
        let e = &p.electrodes;
        Self {
            h: e.gap_m,
            eps_a: e.c_null_f * e.gap_m,
            r0: e.r0_m,
        }
    }

    // eq. (1): z_k of the centroids of E1..E4, q = [x, y, z, θ, φ].
    fn heights(&self, q: &[f64; 5]) -> [f64; 4] {
        let [x, y, z, th, ph] = *q;
        let r0 = self.r0;
        [
            z + (r0 + x) * ph - y * th,
            z - (r0 + y) * th + x * ph,
            z - (r0 - x) * ph - y * th,
            z + (r0 - y) * th + x * ph,
        ]
    }

    /// ∂z_k/∂q_j of eq. (1) at q.
    fn height_jacobian(&self, q: &[f64; 5]) -> [[f64; 5]; 4] {
        let [x, y, _, th, ph] = *q;
        let r0 = self.r0;
        [
            [ph, -th, 1.0, -y, r0 + x],
            [ph, -th, 1.0, -(r0 + y), x],
            [ph, -th, 1.0, -y, -(r0 - x)],
            [ph, -th, 1.0, r0 - y, x],
        ]
    }

    // eq. (2): C_k = ε0εrAp/(z0 − z_k), C_1k = ε0εrAp/(z0 + z_k), in the model's electrode
    // order [E1, E11, E2, E12, E3, E13, E4, E14].
    fn capacitances(&self, q: &[f64; 5]) -> [f64; 8] {
        let zk = self.heights(q);
        std::array::from_fn(|i| {
            let k = i / 2;
            let gap = if i % 2 == 0 {
                self.h - zk[k]
            } else {
                self.h + zk[k]
            };
            self.eps_a / gap
        })
    }

    /// W = ½ Σ C_i V_i² (or the carrier mean ¼ Σ C_i |V̂_i|² with `v2` = |V̂|²/2).
    fn energy(&self, q: &[f64; 5], v2: &[f64; 8]) -> f64 {
        let c = self.capacitances(q);
        (0..8).map(|i| 0.5 * c[i] * v2[i]).sum()
    }
}

/// A random disk state well inside the gap: |x|, |y| ≤ 100 µm, |z| ≤ 30 µm, |θ|, |φ| ≤ 1 mrad
/// (centroid gaps ≥ 88 µm).
fn random_q(d: &mut Draw) -> [f64; 5] {
    [
        100e-6 * d.unit(),
        100e-6 * d.unit(),
        30e-6 * d.unit(),
        1e-3 * d.unit(),
        1e-3 * d.unit(),
    ]
}

/// ∂W/∂q by central differences, and the scale Σ_i |F_i| |∂z_i/∂q_j| of each component
/// (the sum of the magnitudes of the individual electrode forces that make it up).
///
/// Step: δ_j = η·h / max_k |∂z_k/∂q_j| with η = 1e-5, so no gap moves by more than 1.34 nm.
/// Along one coordinate each gap is linear in δ (eq. 1 is linear in each coordinate), so
/// the truncation error of the central difference is (δ·∂z/∂q / gap)² ≤ (1.34 nm / 88 µm)²
/// = 2.3e-10 of each electrode's term. The round-off is ~ε·Σ W_i/δ with W_i = F_i·gap_i
/// (½CV² of a parallel plate), i.e. ~8ε/(2η) ≈ 1e-10 of the scale. The tolerance 1e-8 of the
/// scale is ~40× both.
fn energy_gradient(pl: &Plates, q: &[f64; 5], v2: &[f64; 8]) -> ([f64; 5], [f64; 5]) {
    const ETA: f64 = 1e-5;
    let jac = pl.height_jacobian(q);
    let c = pl.capacitances(q);
    let zk = pl.heights(q);
    let mut grad = [0.0; 5];
    let mut scale = [0.0; 5];
    for j in 0..5 {
        let bmax = (0..4).map(|k| jac[k][j].abs()).fold(0.0, f64::max);
        let step = ETA * pl.h / bmax;
        let (mut qp, mut qm) = (*q, *q);
        qp[j] += step;
        qm[j] -= step;
        grad[j] = (pl.energy(&qp, v2) - pl.energy(&qm, v2)) / (2.0 * step);
        for i in 0..8 {
            let k = i / 2;
            let gap = if i % 2 == 0 {
                pl.h - zk[k]
            } else {
                pl.h + zk[k]
            };
            scale[j] += 0.5 * c[i] * v2[i] / gap * jac[k][j].abs();
        }
    }
    (grad, scale)
}

const TOL: f64 = 1e-8;

fn assert_close(what: &str, got: &[f64; 5], want: &[f64; 5], scale: &[f64; 5], worst: &mut f64) {
    for j in 0..5 {
        let rel = (got[j] - want[j]).abs() / scale[j];
        *worst = worst.max(rel);
        assert!(
            rel < TOL,
            "{what} [{j}]: model {:e} vs energy {:e} (error {rel:e} of the scale {:e})",
            got[j],
            want[j],
            scale[j]
        );
    }
}

/// Disk mass and inertia from the disk parameters (README, "The model"): m = ρπR²t,
/// J_xy = m(R²/4 + t²/12), J_z = mR²/2.
fn inertia(p: &Params) -> (f64, f64, f64) {
    let d = &p.disk;
    let m = d.density_kg_m3 * std::f64::consts::PI * d.radius_m.powi(2) * d.thickness_m;
    let jxy = m * (d.radius_m.powi(2) / 4.0 + d.thickness_m.powi(2) / 12.0);
    (m, jxy, m * d.radius_m.powi(2) / 2.0)
}

/// The generalized forces implied by the model's accelerations at q̇ = 0 (the Lagrange
/// equations with q̇ = 0: the damping and the velocity terms vanish), gravity added back.
fn forces_from_accelerations(p: &Params, q: &[f64; 5], acc: &[f64]) -> [f64; 5] {
    let (m, jxy, jz) = inertia(p);
    let c = q[4].cos();
    let j_theta = jxy * c * c + jz * (1.0 - c * c);
    [
        m * acc[0],
        m * acc[1],
        m * acc[2] + m * p.disk.gravity_m_s2,
        j_theta * acc[3],
        jxy * acc[4],
    ]
}

#[test]
fn the_library_capacitances_are_eq_2_at_the_gaps_of_eq_1() {
    // The library's elastances against this file's capacitances (so the energy below is of
    // the same network the model integrates).
    let p = Params::default();
    let sys = CoupledSystem::new(&p).unwrap();
    let pl = Plates::new(&p);
    let mut d = Draw(11);
    for _ in 0..20 {
        let q = random_q(&mut d);
        let c = pl.capacitances(&q);
        let s = sys.geo.group_elastances(&q);
        for i in 0..8 {
            let lib = 1.0 / s[i / 4][i % 4];
            assert!(
                (lib / c[i] - 1.0).abs() < 1e-13,
                "electrode {i}: {lib} vs {}",
                c[i]
            );
        }
    }
}

#[test]
fn carrier_level_forces_are_the_energy_gradient_at_constant_voltage() {
    let p = Params::default();
    let sys = CoupledSystem::new(&p).unwrap();
    let pl = Plates::new(&p);
    let mut d = Draw(2024);
    let mut worst = 0.0f64;
    for case in 0..12 {
        let q = random_q(&mut d);
        let c = pl.capacitances(&q);
        // electrode voltages up to ±700 V (the trim amplitudes are 674/608 V); in each group
        // the fourth follows from the zero total charge of the disk (README, "Electrical")
        let mut v = [0.0; 8];
        for g in 0..2 {
            let b = 4 * g;
            for i in 0..3 {
                v[b + i] = 700.0 * d.unit();
            }
            v[b + 3] = -(0..3).map(|i| c[b + i] * v[b + i]).sum::<f64>() / c[b + 3];
        }
        let charge: [f64; 8] = std::array::from_fn(|i| c[i] * v[i]);
        let mut s = vec![0.0; layout::N];
        s[..5].copy_from_slice(&q);
        for g in 0..2 {
            for i in 0..3 {
                s[layout::EL + 8 * g + i] = charge[4 * g + i];
            }
        }
        let mut ds = vec![0.0; layout::N];
        let out = sys.derivative(1.3e-6 * case as f64, &s, &sys.trim_command(), &mut ds);
        // eq. (2): the electrode voltages the model reports are Q/C
        for i in 0..8 {
            let rel =
                (out.electrode_v[i] - v[i]).abs() / v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            assert!(
                rel < 1e-12,
                "case {case} electrode {i}: {} vs {}",
                out.electrode_v[i],
                v[i]
            );
        }
        let v2 = v.map(|x| x * x);
        let (grad, scale) = energy_gradient(&pl, &q, &v2);
        let mut gf = sys.mech.generalized_forces(&q, &out.pair_force_n);
        gf[2] += sys.mech.weight_n();
        assert_close("generalized force", &gf, &grad, &scale, &mut worst);
        let from_acc = forces_from_accelerations(&p, &q, &ds[5..10]);
        assert_close("m·q̈ of derivative()", &from_acc, &grad, &scale, &mut worst);
        // the same forces at constant charge: −∂/∂q ½ Σ Q²/C
        let sq: [f64; 8] = std::array::from_fn(|i| charge[i] * charge[i]);
        let w_q = |q: &[f64; 5]| {
            let c = pl.capacitances(q);
            (0..8).map(|i| 0.5 * sq[i] / c[i]).sum::<f64>()
        };
        let mut at_q = [0.0; 5];
        let jac = pl.height_jacobian(&q);
        for j in 0..5 {
            let bmax = (0..4).map(|k| jac[k][j].abs()).fold(0.0, f64::max);
            let step = 1e-5 * pl.h / bmax;
            let (mut qp, mut qm) = (q, q);
            qp[j] += step;
            qm[j] -= step;
            at_q[j] = -(w_q(&qp) - w_q(&qm)) / (2.0 * step);
        }
        assert_close("constant-charge gradient", &gf, &at_q, &scale, &mut worst);
    }
    println!("carrier level: worst error {worst:.2e} of the force scale (tolerance {TOL:e})");
}

#[test]
fn averaged_forces_are_the_gradient_of_the_mean_energy() {
    // Carrier-averaged twin: V_i = Re(V̂_i e^{jω0t}), mean energy ⟨W⟩ = ¼ Σ C_i |V̂_i|².
    let p = Params::default();
    let sys = CoupledSystem::new(&p).unwrap();
    let pl = Plates::new(&p);
    let mut d = Draw(7);
    let mut worst = 0.0f64;
    for case in 0..12 {
        let q = random_q(&mut d);
        let c = pl.capacitances(&q);
        let mut v = [C64::new(0.0, 0.0); 8];
        for g in 0..2 {
            let b = 4 * g;
            for i in 0..3 {
                v[b + i] = C64::new(700.0 * d.unit(), 700.0 * d.unit());
            }
            v[b + 3] = -(0..3).map(|i| v[b + i] * c[b + i]).sum::<C64>() / c[b + 3];
        }
        let mut s = vec![0.0; layout::AVG_N];
        s[..5].copy_from_slice(&q);
        for g in 0..2 {
            for i in 0..3 {
                let qh = v[4 * g + i] * c[4 * g + i];
                s[layout::AVG_EL + 16 * g + i] = qh.re;
                s[layout::AVG_EL + 16 * g + 8 + i] = qh.im;
            }
        }
        let mut ds = vec![0.0; layout::AVG_N];
        let out = sys.averaged_derivative(&s, &sys.trim_command(), &mut ds);
        for i in 0..8 {
            let rel = (out.electrode_v[i] - v[i].norm()).abs() / v[i].norm();
            assert!(rel < 1e-12, "case {case} electrode {i} amplitude");
        }
        // |V̂|²/2 in place of V² gives ½ Σ C |V̂|²/2 = ⟨W⟩
        let v2 = v.map(|x| x.norm_sqr() / 2.0);
        let (grad, scale) = energy_gradient(&pl, &q, &v2);
        let mut gf = sys.mech.generalized_forces(&q, &out.pair_force_n);
        gf[2] += sys.mech.weight_n();
        assert_close("mean generalized force", &gf, &grad, &scale, &mut worst);
        let from_acc = forces_from_accelerations(&p, &q, &ds[5..10]);
        assert_close(
            "m·q̈ of averaged_derivative()",
            &from_acc,
            &grad,
            &scale,
            &mut worst,
        );
    }
    println!("averaged: worst error {worst:.2e} of the force scale (tolerance {TOL:e})");
}

#[test]
fn lateral_electrode_forces_are_neglected() {
    // The model's lateral motion sees no lateral-electrode force (the paper neglects it):
    // the accelerations do not change when the lateral group's charges do.
    let p = Params::default();
    let sys = CoupledSystem::new(&p).unwrap();
    let q = [20e-6, -10e-6, 1e-6, 1e-4, -2e-4];
    let mut s = vec![0.0; layout::N];
    s[..5].copy_from_slice(&q);
    let (mut a, mut b) = (vec![0.0; layout::N], vec![0.0; layout::N]);
    sys.derivative(0.0, &s, &sys.trim_command(), &mut a);
    for i in 0..3 {
        s[layout::EL + 16 + i] = 1e-9 * (i as f64 + 1.0);
    }
    sys.derivative(0.0, &s, &sys.trim_command(), &mut b);
    assert_eq!(a[..10], b[..10]);
    // What is neglected: the mean force ∂⟨W⟩/∂x = ¼ Σ |V̂_i|² ∂C_i/∂x of the lateral
    // electrodes, with V̂ the circuit's steady state at the displaced disk (the library's
    // lateral capacitances and phasor solution). Its stiffness k = −dF_x/dx against the
    // stiffness scale m·ω² of the 0.2 Hz lateral modes.
    let lateral_force = |x: f64| {
        let c = |xx: f64| {
            sys.geo
                .lateral_elastances(&[xx, 0.0, 0.0, 0.0, 0.0])
                .map(|v| 1.0 / v)
        };
        let sl = sys.geo.lateral_elastances(&[x, 0.0, 0.0, 0.0, 0.0]);
        let z = C64::new(0.0, 0.0);
        let xh = sys.circuit.phasor_response(&sl, [z, z], sys.setup.i_src[2]);
        let qh = [xh[0], xh[1], xh[2], -(xh[0] + xh[1] + xh[2])];
        let d = 1e-9;
        let (cp, cm) = (c(x + d), c(x - d));
        (0..4)
            .map(|i| 0.25 * (qh[i] * sl[i]).norm_sqr() * (cp[i] - cm[i]) / (2.0 * d))
            .sum::<f64>()
    };
    assert!(lateral_force(0.0).abs() < 1e-15, "{}", lateral_force(0.0));
    let k = -(lateral_force(1e-6) - lateral_force(-1e-6)) / 2e-6;
    let (m, _, _) = inertia(&p);
    let k_mode = m * (2.0 * std::f64::consts::PI * 0.2f64).powi(2);
    println!(
        "neglected lateral-electrode stiffness {k:.3e} N/m = {:.2} % of m·(2π·0.2 Hz)² = {k_mode:.3e} N/m",
        100.0 * k / k_mode
    );
    assert!(
        k < 0.0,
        "the lateral electrodes pull the disk outwards (negative stiffness)"
    );
    assert!(
        k.abs() < 0.02 * k_mode,
        "neglected lateral stiffness {k:e} N/m"
    );
}
