//! Setup derived from the parameters (README, "The model"): the source-current calibration,
//! the modulation and demodulation phases, the demodulator gains, the trim ū and the
//! measurement offsets. Nothing here is copied from the paper: it is all computed.
use super::electrical::{CVec5, GroupCircuit};
use super::geometry::Geometry;
use super::mechanics::Mechanics;
use super::params::Params;
use nalgebra::Complex;

type C64 = Complex<f64>;
const ZERO: C64 = C64::new(0.0, 0.0);

/// The operating point of the electrical system at q = 0.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Source current phasor Î_src of groups A, B, C (A).
    pub i_src: [C64; 3],
    /// Modulation phases φ_u,1..4 (rad).
    pub phi_u: [f64; 4],
    /// Demodulation phases φ_s,1..6 (rad).
    pub phi_s: [f64; 6],
    /// Demodulator/ADC gains G_1..6.
    pub gains: [f64; 6],
    /// |∂V̂_s,k/∂z_k| (k ≤ 4) and |∂V̂_s/∂x|, |∂V̂_s/∂y| (V/m).
    pub sense_slope_v_per_m: [f64; 6],
    /// d⟨ΔF_k⟩/da_c,k at the optimal phase (N/V).
    pub force_slope_n_per_v: [f64; 4],
    /// Trim offset ū of every channel (V).
    pub u_bar_v: f64,
    /// Phasor steady state X̂ of each group at q = 0, u_c = ū.
    pub x_trim: [CVec5; 3],
    /// ζ at equilibrium (the measurement offsets) (V).
    pub zeta_trim_v: [f64; 6],
    /// Sense-voltage amplitudes |v̂_s| at equilibrium (V).
    pub sense_amplitude_v: [f64; 6],
    /// Sense-voltage phasors v̂_s at equilibrium (V): the offsets of a demodulator with
    /// another phase or gain follow from them (realism: mismatch).
    pub sense_phasor_v: [C64; 6],
    /// Carrier amplitudes of the electrode voltages [E1, E11, E2, E12, E3, E13, E4, E14] (V).
    pub electrode_amplitude_v: [f64; 8],
}

/// Mean force difference d⟨ΔF⟩/da of a pair (top/bottom charges qt, qb) for a unit control
/// phasor that adds (vt, vb): ⟨F⟩ = |Q̂|²/(4εA).
fn mean_force_slope(src: (C64, C64), unit: (C64, C64), eps_a: f64) -> C64 {
    (src.0.conj() * unit.0 - src.1.conj() * unit.1) / (2.0 * eps_a)
}

impl Setup {
    pub fn compute(p: &Params, circuit: &GroupCircuit, geo: &Geometry, mech: &Mechanics) -> Self {
        let s0 = geo.group_elastances(&[0.0; 5]);
        let w0 = p.omega0_rad_s();
        let jw = C64::new(0.0, w0);
        let a_ct = [
            p.transformers.center_tap_primary_a,
            p.transformers.center_tap_primary_a,
            p.transformers.center_tap_lateral_a,
        ];
        // Source calibration: the centre-tap current jω0(X̂1 + X̂2) equals a_ct (real) at q = 0.
        let mut i_src = [ZERO; 3];
        for g in 0..3 {
            let unit = circuit.phasor_response(&s0[g], [ZERO, ZERO], C64::new(1.0, 0.0));
            i_src[g] = C64::new(a_ct[g], 0.0) / (jw * (unit[0] + unit[1]));
        }
        // Modulation phases: φ_u maximizes d⟨ΔF_k⟩/da_c,k (eq. 6 and Sec. III).
        let mut phi_u = [0.0; 4];
        let mut force_slope = [0.0; 4];
        let mut unit_v = [[CVec5::zeros(); 2]; 2];
        for g in 0..2 {
            let src = circuit.phasor_response(&s0[g], [ZERO, ZERO], i_src[g]);
            for side in 0..2 {
                let mut v = [ZERO, ZERO];
                v[side] = C64::new(1.0, 0.0);
                let x_unit = circuit.phasor_response(&s0[g], v, ZERO);
                unit_v[g][side] = x_unit;
                let qs = charges(&src);
                let qu = charges(&x_unit);
                let wk = mean_force_slope(
                    (qs[2 * side], qs[2 * side + 1]),
                    (qu[2 * side], qu[2 * side + 1]),
                    geo.eps_a,
                );
                let k = 2 * g + side;
                phi_u[k] = -wk.arg();
                force_slope[k] = wk.norm();
            }
        }
        // Trim: Σ_k ⟨ΔF_k⟩ = m g with the same ū on every channel; ⟨ΔF⟩ is linear in a_c.
        let u_bar = mech.weight_n() / force_slope.iter().sum::<f64>();
        let mut x_trim = [CVec5::zeros(); 3];
        for g in 0..3 {
            let mut v = [ZERO, ZERO];
            if g < 2 {
                for side in 0..2 {
                    v[side] = C64::from_polar(u_bar, phi_u[2 * g + side]);
                }
            }
            x_trim[g] = circuit.phasor_response(&s0[g], v, i_src[g]);
        }
        // Demodulation phases and gains from ∂V̂_s/∂(z_k | x | y) at the trim.
        let sf = [
            p.signal_chain.sense_scale_primary_m_per_v,
            p.signal_chain.sense_scale_lateral_m_per_v,
        ];
        let mut phi_s = [0.0; 6];
        let mut gains = [0.0; 6];
        let mut slope = [0.0; 6];
        for k in 0..6 {
            let g = k / 2;
            let side = k % 2;
            // dS/d(coordinate) of the two elements of pair k
            let mut ds = [0.0; 4];
            if g < 2 {
                ds[2 * side] = -1.0 / geo.eps_a;
                ds[2 * side + 1] = 1.0 / geo.eps_a;
            } else {
                ds[2 * side] = -s0[2][2 * side] / geo.overlap_m;
                ds[2 * side + 1] = s0[2][2 * side + 1] / geo.overlap_m;
            }
            // ∂X̂ = −Z⁻¹ (∂K) X̂
            let dk = GroupCircuit::stiffness_matrix(&ds);
            let dkx: CVec5 = dk.map(|v| C64::new(v, 0.0)) * x_trim[g];
            let dx = circuit
                .impedance(&s0[g])
                .lu()
                .solve(&(-dkx))
                .expect("regular impedance");
            let dv = -jw * dx[3 + side] * circuit.r_control_ohm;
            phi_s[k] = dv.arg();
            slope[k] = dv.norm();
            gains[k] = 2.0 / (sf[usize::from(g == 2)] * dv.norm());
        }
        // Measurement offsets ζ = G Re(V̂_s e^{−jφ_s})/2 at the trim.
        let mut zeta_trim = [0.0; 6];
        let mut vs_amp = [0.0; 6];
        let mut vs_phasor = [ZERO; 6];
        for k in 0..6 {
            let g = k / 2;
            let side = k % 2;
            let vc = if g < 2 {
                C64::from_polar(u_bar, phi_u[k])
            } else {
                ZERO
            };
            let vs = vc - jw * x_trim[g][3 + side] * circuit.r_control_ohm;
            vs_amp[k] = vs.norm();
            vs_phasor[k] = vs;
            zeta_trim[k] = gains[k] * (vs * C64::from_polar(1.0, -phi_s[k])).re / 2.0;
        }
        let mut amp = [0.0; 8];
        for g in 0..2 {
            let q = charges(&x_trim[g]);
            for i in 0..4 {
                amp[4 * g + i] = (q[i] * s0[g][i]).norm();
            }
        }
        Self {
            i_src,
            phi_u,
            phi_s,
            gains,
            sense_slope_v_per_m: slope,
            force_slope_n_per_v: force_slope,
            u_bar_v: u_bar,
            x_trim,
            zeta_trim_v: zeta_trim,
            sense_amplitude_v: vs_amp,
            sense_phasor_v: vs_phasor,
            electrode_amplitude_v: amp,
        }
    }
}

impl Setup {
    /// The measurement offsets ζ = G Re(v̂_s e^{−jφ_s})/2 of demodulators with phases
    /// `phi_s` and gains `gains` (V).
    pub fn offsets_for(&self, phi_s: &[f64; 6], gains: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|k| {
            gains[k] * (self.sense_phasor_v[k] * C64::from_polar(1.0, -phi_s[k])).re / 2.0
        })
    }
}

/// Charge phasors [Q̂_top,a, Q̂_bot,a, Q̂_top,b, Q̂_bot,b] of a coordinate phasor.
pub fn charges(x: &CVec5) -> [C64; 4] {
    [x[0], x[1], x[2], -(x[0] + x[1] + x[2])]
}
