//! The electrical model (eq. 5, Fig. 2, README, "The model", "Electrical") against an
//! independent circuit-level statement of the same network: a modified nodal analysis
//! (MNA) at the carrier frequency, written here from the circuit description.
//!
//! One group, the disk as the reference node (it sits at ground): node potentials of the
//! four electrodes, the two centre taps and the two secondary terminals, and the currents of
//! the seven windings as unknowns, with
//! - KCL at every node (electrode: jωC_i V_i plus the winding current; centre tap: the two
//!   half-winding currents and the coupling winding's; secondary: R_c from the control
//!   source v̂_c and the secondary winding);
//! - each pair transformer's three windings, top half (top electrode → centre tap), bottom
//!   half (centre tap → bottom electrode), secondary (terminal → return), coupled by
//!   V = (jω L_T + R_T) J with L_T = [[L1, k_ab L1, M_s], [k_ab L1, L1, M_s], [M_s, M_s, L_s]];
//! - the coupling transformer's tap-side winding (centre tap b → centre tap a), self
//!   inductance L_c, loss R_cw, driven through k_c L_c by the ideal source current Î_src.
//!
//! The model eliminates the charges' sum and writes Lagrange equations in loop coordinates
//! (crates/model/src/electrical.rs); the MNA keeps every node and branch and solves the 15×15
//! complex system by LU. Both are exact phasor solutions of the same linear network at
//! frozen q, so they must agree to rounding: the system's condition number is ~1e9 at most
//! (inductive 1e5 Ω against 1/(ωC) ≈ 8e4 Ω and R_half = 20 Ω), so 1e-9 relative is the
//! tolerance for quantities of order of their largest, and ζ, a sum over a 1.45 V sense
//! voltage, gets 1e-9 V.
#![allow(clippy::needless_range_loop)]
use levsim::engine::carrier::{CarrierEngine, CarrierOperators};
use levsim::engine::{Engine, Initial};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use nalgebra::{Complex, DMatrix, DVector};

type C64 = Complex<f64>;
const ZERO: C64 = C64::new(0.0, 0.0);

// unknowns: node potentials, then winding currents
const ETA: usize = 0; // top electrode of transformer a
const EBA: usize = 1; // bottom electrode of a
const ETB: usize = 2;
const EBB: usize = 3;
const CTA: usize = 4; // centre taps
const CTB: usize = 5;
const SA: usize = 6; // secondary terminals
const SB: usize = 7;
const JA: usize = 8; // [top half, bottom half, secondary] of a
const JB: usize = 11; // of b
const JC: usize = 14; // coupling winding, from CT_b to CT_a
const N: usize = 15;

/// The solved circuit of one group.
struct Solution {
    /// Electrode potentials [top a, bottom a, top b, bottom b] (V).
    electrode: [C64; 4],
    /// Sense voltages [a, b]: the secondary terminals (V).
    sense: [C64; 2],
    /// Centre-tap current (A).
    center_tap: C64,
}

/// MNA of one group: capacitances `c` [top a, bottom a, top b, bottom b] (F), control
/// phasors `v_c` [a, b] (V), source current `i_src` (A).
fn solve(p: &Params, c: [f64; 4], v_c: [C64; 2], i_src: C64) -> Solution {
    let t = &p.transformers;
    let w = 2.0 * std::f64::consts::PI * t.carrier_hz;
    let jw = C64::new(0.0, w);
    let l1 = t.l_half_h;
    let ls = 4.0 * l1 / (t.turns_ratio * t.turns_ratio);
    let ms = t.k_secondary * (l1 * ls).sqrt();
    let lt = [
        [l1, t.k_halves * l1, ms],
        [t.k_halves * l1, l1, ms],
        [ms, ms, ls],
    ];
    let rt = [t.r_half_ohm, t.r_half_ohm, t.r_secondary_ohm];
    let rc = t.r_control_ohm;
    let mut a = DMatrix::<C64>::zeros(N, N);
    let mut b = DVector::<C64>::zeros(N);
    let one = C64::new(1.0, 0.0);
    // KCL (currents leaving the node) at the electrodes: jωC V + winding current
    let electrodes = [
        (ETA, JA, one),
        (EBA, JA + 1, -one),
        (ETB, JB, one),
        (EBB, JB + 1, -one),
    ];
    for (i, &(node, branch, sign)) in electrodes.iter().enumerate() {
        a[(node, node)] = jw * c[i];
        // top halves run from the electrode (current leaves it), bottom halves into it
        a[(node, branch)] = sign;
    }
    // centre taps: a's top half arrives, its bottom half leaves, the coupling winding arrives
    a[(CTA, JA)] = -one;
    a[(CTA, JA + 1)] = one;
    a[(CTA, JC)] = -one;
    a[(CTB, JB)] = -one;
    a[(CTB, JB + 1)] = one;
    a[(CTB, JC)] = one;
    // secondaries: (v_c − V_S)/R_c arrives, the winding current leaves
    for (node, branch, vc) in [(SA, JA + 2, v_c[0]), (SB, JB + 2, v_c[1])] {
        a[(node, node)] = C64::new(1.0 / rc, 0.0);
        a[(node, branch)] = one;
        b[node] = vc / rc;
    }
    // winding equations: V_from − V_to − Σ (jωL + R) J = 0
    let windings = [
        (JA, [(ETA, CTA), (CTA, EBA), (SA, usize::MAX)]),
        (JB, [(ETB, CTB), (CTB, EBB), (SB, usize::MAX)]),
    ];
    for (j0, ends) in windings {
        for r in 0..3 {
            let row = j0 + r;
            let (from, to) = ends[r];
            a[(row, from)] += one;
            if to != usize::MAX {
                a[(row, to)] -= one;
            }
            for k in 0..3 {
                a[(row, j0 + k)] -= jw * lt[r][k];
            }
            a[(row, j0 + r)] -= C64::new(rt[r], 0.0);
        }
    }
    // coupling winding: V(CT_b) − V(CT_a) = (jωL_c + R_cw) i_c + jω k_c L_c Î_src
    a[(JC, CTB)] = one;
    a[(JC, CTA)] = -one;
    a[(JC, JC)] = -(jw * t.l_coupling_h + t.r_coupling_ohm);
    b[JC] = jw * t.k_coupling * t.l_coupling_h * i_src;
    let x = a
        .lu()
        .solve(&b)
        .expect("the network has a unique steady state");
    Solution {
        electrode: [x[ETA], x[EBA], x[ETB], x[EBB]],
        sense: [x[SA], x[SB]],
        center_tap: x[JC],
    }
}

/// Capacitances of group g at q, from the library's elastances (eq. 2; the primary ones
/// are checked against eq. 2 in tests/physics_energy.rs).
fn caps(sys: &CoupledSystem, q: &[f64; 5], g: usize) -> [f64; 4] {
    sys.geo.group_elastances(q)[g].map(|s| 1.0 / s)
}

/// The control phasors v̂_c = ū e^{jφ_u} of group g (zero on the lateral group).
fn controls(sys: &CoupledSystem, g: usize) -> [C64; 2] {
    let su = &sys.setup;
    if g == 2 {
        return [ZERO; 2];
    }
    std::array::from_fn(|side| C64::from_polar(su.u_bar_v, su.phi_u[2 * g + side]))
}

/// ζ_k = G_k Re(v̂_s,k e^{−jφ_s,k})/2 from the circuit's sense voltages (eq. 7 in baseband).
fn zeta_of(sys: &CoupledSystem, sense: &[[C64; 2]; 3]) -> [f64; 6] {
    let su = &sys.setup;
    std::array::from_fn(|k| {
        su.gains[k] * (sense[k / 2][k % 2] * C64::from_polar(1.0, -su.phi_s[k])).re / 2.0
    })
}

fn positions() -> Vec<[f64; 5]> {
    vec![
        [0.0; 5],
        [0.0, 0.0, 2e-6, 0.0, 0.0],
        [30e-6, -20e-6, -5e-6, 1e-4, -3e-4],
        [-80e-6, 60e-6, 12e-6, -5e-4, 2e-4],
        [5e-6, 100e-6, -20e-6, 8e-4, 6e-4],
    ]
}

fn rel(a: C64, b: C64, scale: f64) -> f64 {
    (a - b).norm() / scale
}

#[test]
fn source_calibration_matches_the_circuit() {
    // Î_src such that the circuit's centre-tap current is a_ct (real) at null, v_c = 0.
    let p = Params::default();
    let sys = CoupledSystem::new(&p).unwrap();
    let t = &p.transformers;
    let a_ct = [
        t.center_tap_primary_a,
        t.center_tap_primary_a,
        t.center_tap_lateral_a,
    ];
    for g in 0..3 {
        let unit = solve(&p, caps(&sys, &[0.0; 5], g), [ZERO; 2], C64::new(1.0, 0.0));
        let i_src = a_ct[g] / unit.center_tap;
        let e = rel(i_src, sys.setup.i_src[g], i_src.norm());
        assert!(
            e < 1e-9,
            "group {g}: circuit {i_src} vs model {} ({e:e})",
            sys.setup.i_src[g]
        );
    }
}

#[test]
fn electrode_and_sense_voltages_match_the_model_at_several_positions() {
    let p = Params::default();
    let sys = CoupledSystem::new(&p).unwrap();
    let mut worst = 0.0f64;
    for q in positions() {
        let s = sys.geo.group_elastances(&q);
        for g in 0..3 {
            let sol = solve(&p, caps(&sys, &q, g), controls(&sys, g), sys.setup.i_src[g]);
            // the model: phasor_response of the loop-coordinate equations
            let x = sys
                .circuit
                .phasor_response(&s[g], controls(&sys, g), sys.setup.i_src[g]);
            let qh = [x[0], x[1], x[2], -(x[0] + x[1] + x[2])];
            let scale = sol.electrode.iter().map(|v| v.norm()).fold(0.0, f64::max);
            for i in 0..4 {
                let e = rel(sol.electrode[i], qh[i] * s[g][i], scale);
                worst = worst.max(e);
                assert!(e < 1e-9, "q {q:?} group {g} electrode {i}: {e:e}");
            }
            let jw = C64::new(0.0, sys.omega0);
            let vc = controls(&sys, g);
            let vscale = sol.sense.iter().map(|v| v.norm()).fold(1e-3, f64::max);
            for side in 0..2 {
                let model = vc[side] - jw * x[3 + side] * sys.circuit.r_control_ohm;
                let e = rel(sol.sense[side], model, vscale);
                worst = worst.max(e);
                assert!(e < 1e-9, "q {q:?} group {g} sense {side}: {e:e}");
            }
            // the disk's total charge is zero: Σ jωC V = 0
            let c = caps(&sys, &q, g);
            let total: C64 = (0..4).map(|i| sol.electrode[i] * c[i]).sum();
            let q_scale = scale * c.iter().fold(0.0f64, |a, b| a.max(*b));
            assert!(
                total.norm() < 1e-9 * q_scale,
                "total charge {total} of {q_scale:e} C"
            );
        }
    }
    // the trim amplitudes the setup reports (674/608 V)
    let q0 = [0.0; 5];
    for g in 0..2 {
        let sol = solve(
            &p,
            caps(&sys, &q0, g),
            controls(&sys, g),
            sys.setup.i_src[g],
        );
        for i in 0..4 {
            let want = sys.setup.electrode_amplitude_v[4 * g + i];
            assert!((sol.electrode[i].norm() / want - 1.0).abs() < 1e-9);
        }
    }
    println!("circuit vs model phasors: worst relative error {worst:.2e}");
}

#[test]
fn demodulated_measurement_of_the_circuit_matches_the_models_offsets_and_slopes() {
    let p = Params::default();
    let sys = CoupledSystem::new(&p).unwrap();
    let sense_at = |q: &[f64; 5]| -> [[C64; 2]; 3] {
        std::array::from_fn(|g| {
            solve(&p, caps(&sys, q, g), controls(&sys, g), sys.setup.i_src[g]).sense
        })
    };
    // at null: the measurement offsets ζ_trim
    let z0 = zeta_of(&sys, &sense_at(&[0.0; 5]));
    for k in 0..6 {
        assert!(
            (z0[k] - sys.setup.zeta_trim_v[k]).abs() < 1e-9,
            "ζ{} {z0:?}",
            k + 1
        );
    }
    // the slope that sets each demodulator gain: |∂v̂_s,k/∂z_k| (pair k's two elastances
    // moved alone, README, "Signal chain"), here by central differences of the circuit
    let h = p.electrodes.gap_m;
    for k in 0..4 {
        let (g, side) = (k / 2, k % 2);
        let d = 1e-9; // m; the phasor is rational in z_k, error (d/h)² ≈ 6e-11
        let v = |dz: f64| {
            let mut c = caps(&sys, &[0.0; 5], g);
            let eps_a = c[2 * side] * h;
            c[2 * side] = eps_a / (h - dz);
            c[2 * side + 1] = eps_a / (h + dz);
            solve(&p, c, controls(&sys, g), sys.setup.i_src[g]).sense[side]
        };
        let slope = ((v(d) - v(-d)) / (2.0 * d)).norm();
        let want = sys.setup.sense_slope_v_per_m[k];
        assert!(
            (slope / want - 1.0).abs() < 1e-6,
            "k {k}: {slope} vs {want}"
        );
    }
}

/// ζ of the carrier engine (crates/engine/src/carrier.rs) with the disk frozen at each q, after
/// 1000 ticks (0.2 s; the slowest fast mode, the lateral centre-tap loop at Q ≈ 240, decays
/// in ~2 ms), with the circuit's expected ζ. Asserts that the last 100 ticks moved ζ by less
/// than 1e-9 V (settled).
fn engine_vs_circuit(p: &Params, qs: &[[f64; 5]]) -> Vec<([f64; 6], [f64; 6])> {
    let sys = CoupledSystem::new(p).unwrap();
    let n = p.numerics.carrier_engine_steps_per_carrier as usize;
    let per_sub = (p.numerics.magnus_steps_per_carrier as usize).div_ceil(n);
    let ops = CarrierOperators::new(&sys, n, per_sub);
    let su = &sys.setup;
    // the anti-alias filter (4-pole Butterworth) at the 2ω0 demodulation product
    let wc = 2.0 * std::f64::consts::PI * p.signal_chain.anti_alias_corner_hz;
    let s = C64::new(0.0, 2.0 * sys.omega0 / wc);
    let pole_pair = |k: f64| s * s + s * (2.0 * (k * std::f64::consts::PI / 8.0).cos()) + 1.0;
    let h2 = 1.0 / (pole_pair(1.0) * pole_pair(3.0));
    qs.iter()
        .map(|q| {
            let sense: [[C64; 2]; 3] = std::array::from_fn(|g| {
                solve(p, caps(&sys, q, g), controls(&sys, g), su.i_src[g]).sense
            });
            let base = zeta_of(&sys, &sense);
            // v_s cos(ω0t + φ) = Re(v̂ e^{−jφ})/2 + Re(v̂ e^{jφ} e^{2jω0t})/2, sampled at
            // t = k·ts (whole carrier periods); the second term leaves the filter as ×H(2jω0)
            let want: [f64; 6] = std::array::from_fn(|k| {
                let v = sense[k / 2][k % 2];
                base[k] + su.gains[k] * (v * C64::from_polar(1.0, su.phi_s[k]) * h2).re / 2.0
            });
            let init = Initial {
                q: *q,
                ..Default::default()
            };
            let mut eng = CarrierEngine::with_operators(&sys, ops.clone(), &init);
            eng.freeze_disk();
            let u = sys.trim_command();
            let mut prev = [0.0; 6];
            for tick in 0..1000 {
                eng.step(&u);
                if tick == 899 {
                    prev = eng.output().zeta;
                }
            }
            let got = eng.output().zeta;
            for k in 0..6 {
                assert!(
                    (got[k] - prev[k]).abs() < 1e-9,
                    "not settled: {prev:?} {got:?}"
                );
            }
            let err: Vec<String> = (0..6)
                .map(|k| format!("{:+.2e}", got[k] - want[k]))
                .collect();
            println!(
                "{n} sub-steps, q {q:?}: ζ − ζ_circuit = {} V",
                err.join(" ")
            );
            (got, want)
        })
        .collect()
}

fn max_error(pairs: &[([f64; 6], [f64; 6])]) -> Vec<f64> {
    pairs
        .iter()
        .map(|(got, want)| (0..6).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max))
        .collect()
}

#[test]
fn carrier_engine_converges_to_the_circuits_measurement() {
    // The time-domain carrier engine, disk frozen: its ζ must be the circuit's phasor steady
    // state demodulated, plus the anti-alias residue of the 2ω0 product.
    //
    // Default engine (8 sub-steps, 256 Magnus steps per carrier period): a numerical offset
    // of −7.7e-6 V on ζ1..4 near null (1.3e-4 of the 0.061 V signal of 1 µm, 0.13 nm of z);
    // 5.8e-6 V of it goes with the 256 Magnus steps, 1.8e-6 V with the 8 sub-steps. Bound
    // 1e-5 V. Far from null it grows: 1.7e-4 V on ζ5 at x = −80 µm, 7.6e-4 V at
    // y = 100 µm, θ = 0.8 mrad: the engine's treatment of the elastance change (README, "The
    // engines").
    //
    // Refined engine (64 sub-steps, 2048 Magnus steps): ≤ 3e-8 V near null, so the
    // tolerance there is 1e-7 V (1.6e-6 of the 1 µm signal); far from null its error must be
    // at most a tenth of the default engine's (measured: a 40th or less), i.e. the default
    // engine's error is discretization, and the engine converges to the circuit.
    let qs = positions();
    let default = engine_vs_circuit(&Params::default(), &qs);
    let mut p = Params::default();
    p.numerics.carrier_engine_steps_per_carrier = 64;
    p.numerics.magnus_steps_per_carrier = 2048;
    let refined = engine_vs_circuit(&p, &qs);
    let (ed, er) = (max_error(&default), max_error(&refined));
    for i in 0..qs.len() {
        println!(
            "q {:?}: max |Δζ| default {:.2e} V, refined {:.2e} V",
            qs[i], ed[i], er[i]
        );
    }
    for i in 0..2 {
        assert!(er[i] < 1e-7, "refined, q {:?}: {:e} V", qs[i], er[i]);
        assert!(ed[i] < 1e-5, "default, q {:?}: {:e} V", qs[i], ed[i]);
    }
    for i in 2..qs.len() {
        assert!(
            er[i] < 0.1 * ed[i],
            "q {:?}: refined {:e} V vs default {:e} V",
            qs[i],
            er[i],
            ed[i]
        );
    }
}
