//! The full coupled system (eq. 8): smoothing filters → modulation → transformer groups ↔
//! disk mechanics → demodulation → anti-alias filters, at carrier level; and its
//! carrier-averaged (dynamic-phasor) twin (README, "The model").
use super::electrical::{GroupCircuit, GROUP_STATES};
use super::filters::Butterworth4;
use super::geometry::{Geometry, COORD_NAMES};
use super::mechanics::Mechanics;
use super::params::{ParamError, Params};
use super::setup::Setup;
use nalgebra::Complex;

/// Index ranges of the carrier-level state vector (74 states).
pub mod layout {
    /// q = [x, y, z, θ, φ] then q̇.
    pub const MECH: usize = 0;
    pub const N_MECH: usize = 10;
    /// Four smoothing filters, four states each.
    pub const SM: usize = 10;
    pub const N_SM: usize = 16;
    /// Three transformer groups, eight states each.
    pub const EL: usize = 26;
    pub const N_EL: usize = 24;
    /// Six anti-alias filters, four states each.
    pub const AA: usize = 50;
    pub const N_AA: usize = 24;
    pub const N: usize = 74;
    /// The averaged twin: electrical phasors as [re(8), im(8)] per group.
    pub const AVG_EL: usize = 26;
    pub const AVG_N_EL: usize = 48;
    pub const AVG_AA: usize = 74;
    pub const AVG_N: usize = 98;
}
use layout::*;

const GROUP_NAMES: [&str; 3] = ["A", "B", "C"];
const EL_NAMES: [&str; GROUP_STATES] = ["Qta", "Qba", "Qtb", "dQta", "dQba", "dQtb", "isa", "isb"];

/// Labels of the carrier-level states, with units.
pub fn state_labels() -> Vec<String> {
    let mut l = Vec::with_capacity(N);
    for n in COORD_NAMES {
        l.push(n.to_string());
    }
    for n in COORD_NAMES {
        l.push(format!("d{n}/dt"));
    }
    for k in 1..=4 {
        for s in ["y1", "v1", "y2", "v2"] {
            l.push(format!("sm{k}.{s} [V]"));
        }
    }
    for g in GROUP_NAMES {
        for n in EL_NAMES {
            l.push(format!("el{g}.{n}"));
        }
    }
    for k in 1..=6 {
        for s in ["y1", "v1", "y2", "v2"] {
            l.push(format!("aa{k}.{s} [V]"));
        }
    }
    l
}

/// Labels of the averaged twin's states.
pub fn averaged_state_labels() -> Vec<String> {
    let base = state_labels();
    let mut l: Vec<String> = base[..EL].to_vec();
    for g in GROUP_NAMES {
        for part in ["re", "im"] {
            for n in EL_NAMES {
                l.push(format!("el{g}.{n}.{part}"));
            }
        }
    }
    l.extend_from_slice(&base[AA..]);
    l
}

/// Which block a state index belongs to.
pub fn block_of(index: usize, averaged: bool) -> &'static str {
    let (el_end, n) = if averaged { (AVG_AA, AVG_N) } else { (AA, N) };
    match index {
        i if i < N_MECH => "mechanical",
        i if i < EL => "smoothing",
        i if i < el_end => "electrical",
        i if i < n => "anti_alias",
        _ => "input",
    }
}

/// Instantaneous electrical quantities of one evaluation (for `truth`).
#[derive(Debug, Clone, Copy, Default)]
pub struct ElectrodeState {
    /// ΔF_k = F_k − F_1k per primary pair (N).
    pub pair_force_n: [f64; 4],
    /// Electrode voltages (instantaneous or carrier amplitude) [E1, E11, …, E4, E14] (V).
    pub electrode_v: [f64; 8],
}

/// The coupled electro-mechanical plant with its computed setup.
#[derive(Debug, Clone)]
pub struct CoupledSystem {
    pub params: Params,
    pub geo: Geometry,
    pub mech: Mechanics,
    pub circuit: GroupCircuit,
    pub smoothing: Butterworth4,
    pub anti_alias: Butterworth4,
    pub setup: Setup,
    /// ω0 (rad/s).
    pub omega0: f64,
    /// DSP period ts (s).
    pub ts: f64,
}

impl CoupledSystem {
    /// The constant-coefficient electrical matrix of one group (8×8) with the elastances
    /// at the disk position q: the stiff part an exponential integrator treats exactly.
    pub fn electrical_matrix(&self, group: usize, q: &[f64; 5]) -> nalgebra::DMatrix<f64> {
        let s0 = self.geo.group_elastances(q);
        let mut a = nalgebra::DMatrix::zeros(GROUP_STATES, GROUP_STATES);
        for j in 0..GROUP_STATES {
            let mut e = [0.0; GROUP_STATES];
            e[j] = 1.0;
            let col = self.circuit.derivative(&e, &s0[group], [0.0; 2], 0.0);
            for i in 0..GROUP_STATES {
                a[(i, j)] = col[i];
            }
        }
        a
    }

    pub fn new(params: &Params) -> Result<Self, ParamError> {
        params.validate()?;
        let geo = Geometry::new(params);
        let mech = Mechanics::new(params);
        let circuit = GroupCircuit::new(params)?;
        let setup = Setup::compute(params, &circuit, &geo, &mech);
        Ok(Self {
            params: params.clone(),
            geo,
            mech,
            circuit,
            smoothing: Butterworth4::new(params.signal_chain.smoothing_corner_hz),
            anti_alias: Butterworth4::new(params.signal_chain.anti_alias_corner_hz),
            setup,
            omega0: params.omega0_rad_s(),
            ts: params.ts_s(),
        })
    }

    /// Carrier period 1/f0 (s).
    pub fn carrier_period_s(&self) -> f64 {
        1.0 / self.params.transformers.carrier_hz
    }

    /// Source-current derivative di_src/dt of group g at time t (A/s).
    pub fn source_rate(&self, g: usize, t: f64) -> f64 {
        let i = self.setup.i_src[g];
        let (s, c) = (self.omega0 * t).sin_cos();
        -self.omega0 * (i.re * s + i.im * c)
    }

    /// Pair force from top and bottom charges, eq. (3) in charges: (Q_t² − Q_b²)/(2εA) (N).
    fn pair_force(&self, q_top: f64, q_bot: f64) -> f64 {
        (q_top * q_top - q_bot * q_bot) / (2.0 * self.geo.eps_a)
    }

    // eq. (8): the full coupled system at carrier level, ṡ = f(t, s, u_c).
    /// `u_c` are the DAC voltages u_c = ū + u (V). Returns the pair forces as a by-product.
    pub fn derivative(&self, t: f64, s: &[f64], u_c: &[f64; 4], ds: &mut [f64]) -> ElectrodeState {
        let q: [f64; 5] = s[0..5].try_into().expect("5 coordinates");
        let qd: [f64; 5] = s[5..10].try_into().expect("5 rates");
        let su = &self.setup;
        let wt = self.omega0 * t;
        let mut v_c = [0.0; 4];
        for k in 0..4 {
            let x = &s[SM + 4 * k..SM + 4 * k + 4];
            ds[SM + 4 * k..SM + 4 * k + 4].copy_from_slice(&self.smoothing.derivative(x, u_c[k]));
            // eq. (6): v_c,k = a_c,k cos(ω0 t + φ_u,k)
            v_c[k] = Butterworth4::output(x) * (wt + su.phi_u[k]).cos();
        }
        let sel = self.geo.group_elastances(&q);
        let mut out = ElectrodeState::default();
        let mut v_s = [0.0; 6];
        for g in 0..3 {
            let e = &s[EL + 8 * g..EL + 8 * g + 8];
            let vc = if g < 2 {
                [v_c[2 * g], v_c[2 * g + 1]]
            } else {
                [0.0, 0.0]
            };
            let de = self
                .circuit
                .derivative(e, &sel[g], vc, self.source_rate(g, t));
            ds[EL + 8 * g..EL + 8 * g + 8].copy_from_slice(&de);
            let vs = self.circuit.sense_voltages(e, vc);
            v_s[2 * g] = vs[0];
            v_s[2 * g + 1] = vs[1];
            if g < 2 {
                let qc = GroupCircuit::charges(e);
                for side in 0..2 {
                    let k = 2 * g + side;
                    out.pair_force_n[k] = self.pair_force(qc[2 * side], qc[2 * side + 1]);
                    out.electrode_v[2 * k] = qc[2 * side] * sel[g][2 * side];
                    out.electrode_v[2 * k + 1] = qc[2 * side + 1] * sel[g][2 * side + 1];
                }
            }
        }
        let acc = self.mech.accelerations(&q, &qd, &out.pair_force_n);
        ds[0..5].copy_from_slice(&qd);
        ds[5..10].copy_from_slice(&acc);
        for k in 0..6 {
            // eq. (7): a_s,k = G_k v_s,k cos(ω0 t + φ_s,k)
            let a_s = su.gains[k] * v_s[k] * (wt + su.phi_s[k]).cos();
            let x = &s[AA + 4 * k..AA + 4 * k + 4];
            ds[AA + 4 * k..AA + 4 * k + 4].copy_from_slice(&self.anti_alias.derivative(x, a_s));
        }
        out
    }

    /// ζ = C_aa q_aa of a carrier-level state (V).
    pub fn zeta(&self, s: &[f64]) -> [f64; 6] {
        std::array::from_fn(|k| Butterworth4::output(&s[AA + 4 * k..]))
    }

    /// The periodic trim orbit at time t: q = 0, electrical phasor steady state at ū,
    /// filters at their DC values.
    pub fn orbit_state(&self, t: f64) -> Vec<f64> {
        let mut s = vec![0.0; N];
        let su = &self.setup;
        for k in 0..4 {
            s[SM + 4 * k..SM + 4 * k + 4].copy_from_slice(&Butterworth4::steady_state(su.u_bar_v));
        }
        let rot = Complex::from_polar(1.0, self.omega0 * t);
        for g in 0..3 {
            let e = self.circuit.state_phasor(&su.x_trim[g]);
            for i in 0..GROUP_STATES {
                s[EL + 8 * g + i] = (e[i] * rot).re;
            }
        }
        for k in 0..6 {
            s[AA + 4 * k..AA + 4 * k + 4]
                .copy_from_slice(&Butterworth4::steady_state(su.zeta_trim_v[k]));
        }
        s
    }

    /// The trim command u_c = ū on every channel (V).
    pub fn trim_command(&self) -> [f64; 4] {
        [self.setup.u_bar_v; 4]
    }

    // The carrier-averaged twin (dynamic phasors): ê̇ = (A_el(q) − jω0)ê + b̂,
    // ⟨F⟩ = |Q̂|²/(4εA), baseband a_s = G·Re(V̂_s e^{−jφ_s})/2.
    pub fn averaged_derivative(&self, s: &[f64], u_c: &[f64; 4], ds: &mut [f64]) -> ElectrodeState {
        let q: [f64; 5] = s[0..5].try_into().expect("5 coordinates");
        let qd: [f64; 5] = s[5..10].try_into().expect("5 rates");
        let su = &self.setup;
        let w0 = self.omega0;
        let mut vc_re = [0.0; 4];
        let mut vc_im = [0.0; 4];
        for k in 0..4 {
            let x = &s[SM + 4 * k..SM + 4 * k + 4];
            ds[SM + 4 * k..SM + 4 * k + 4].copy_from_slice(&self.smoothing.derivative(x, u_c[k]));
            let a = Butterworth4::output(x);
            vc_re[k] = a * su.phi_u[k].cos();
            vc_im[k] = a * su.phi_u[k].sin();
        }
        let sel = self.geo.group_elastances(&q);
        let mut out = ElectrodeState::default();
        let mut a_s = [0.0; 6];
        for g in 0..3 {
            let base = AVG_EL + 16 * g;
            let (er, ei) = (&s[base..base + 8], &s[base + 8..base + 16]);
            let (vr, vi) = if g < 2 {
                (
                    [vc_re[2 * g], vc_re[2 * g + 1]],
                    [vc_im[2 * g], vc_im[2 * g + 1]],
                )
            } else {
                ([0.0; 2], [0.0; 2])
            };
            // phasor of di_src/dt is jω0 Î
            let i = su.i_src[g];
            let dr = self.circuit.derivative(er, &sel[g], vr, -w0 * i.im);
            let di = self.circuit.derivative(ei, &sel[g], vi, w0 * i.re);
            for n in 0..8 {
                ds[base + n] = dr[n] + w0 * ei[n];
                ds[base + 8 + n] = di[n] - w0 * er[n];
            }
            let vsr = self.circuit.sense_voltages(er, vr);
            let vsi = self.circuit.sense_voltages(ei, vi);
            for side in 0..2 {
                let k = 2 * g + side;
                let (c, sn) = (su.phi_s[k].cos(), su.phi_s[k].sin());
                // Re(V̂ e^{−jφ}) = V_re cos φ + V_im sin φ
                a_s[k] = su.gains[k] * (vsr[side] * c + vsi[side] * sn) / 2.0;
            }
            if g < 2 {
                let qr = GroupCircuit::charges(er);
                let qi = GroupCircuit::charges(ei);
                let sq = |n: usize| qr[n] * qr[n] + qi[n] * qi[n];
                for side in 0..2 {
                    let k = 2 * g + side;
                    out.pair_force_n[k] =
                        (sq(2 * side) - sq(2 * side + 1)) / (4.0 * self.geo.eps_a);
                    out.electrode_v[2 * k] = sq(2 * side).sqrt() * sel[g][2 * side];
                    out.electrode_v[2 * k + 1] = sq(2 * side + 1).sqrt() * sel[g][2 * side + 1];
                }
            }
        }
        let acc = self.mech.accelerations(&q, &qd, &out.pair_force_n);
        ds[0..5].copy_from_slice(&qd);
        ds[5..10].copy_from_slice(&acc);
        for k in 0..6 {
            let x = &s[AVG_AA + 4 * k..AVG_AA + 4 * k + 4];
            ds[AVG_AA + 4 * k..AVG_AA + 4 * k + 4]
                .copy_from_slice(&self.anti_alias.derivative(x, a_s[k]));
        }
        out
    }

    /// ζ of an averaged state (V).
    pub fn averaged_zeta(&self, s: &[f64]) -> [f64; 6] {
        std::array::from_fn(|k| Butterworth4::output(&s[AVG_AA + 4 * k..]))
    }

    /// The averaged twin's equilibrium at q = 0, u_c = ū.
    pub fn averaged_equilibrium(&self) -> Vec<f64> {
        let orbit = self.orbit_state(0.0);
        let mut s = vec![0.0; AVG_N];
        s[..EL].copy_from_slice(&orbit[..EL]);
        for g in 0..3 {
            let e = self.circuit.state_phasor(&self.setup.x_trim[g]);
            for n in 0..8 {
                s[AVG_EL + 16 * g + n] = e[n].re;
                s[AVG_EL + 16 * g + 8 + n] = e[n].im;
            }
        }
        s[AVG_AA..].copy_from_slice(&orbit[AA..]);
        s
    }

    /// Nominal magnitude of each carrier-level state, used as units for differentiation
    /// and balancing: 1 µm at the electrodes for the mechanics, 1 V for the filters, the
    /// trim amplitudes for the electrical states.
    pub fn state_scales(&self) -> Vec<f64> {
        let mut sc = vec![1.0; N];
        let r0 = self.geo.r0_m;
        let mech_rate = 10.0; // 1/s: the slow mechanical time scale
        for i in 0..5 {
            let pos = if i < 3 { 1e-6 } else { 1e-6 / r0 };
            sc[i] = pos;
            sc[5 + i] = pos * mech_rate;
        }
        for g in 0..3 {
            let e = self.circuit.state_phasor(&self.setup.x_trim[g]);
            let q_scale = e[..3].iter().map(|c| c.norm()).fold(0.0, f64::max);
            let i_scale = e[3..].iter().map(|c| c.norm()).fold(0.0, f64::max);
            for n in 0..8 {
                sc[EL + 8 * g + n] = if n < 3 { q_scale } else { i_scale };
            }
        }
        sc
    }

    /// Scales of the averaged twin's states.
    pub fn averaged_state_scales(&self) -> Vec<f64> {
        let c = self.state_scales();
        let mut sc = vec![1.0; AVG_N];
        sc[..EL].copy_from_slice(&c[..EL]);
        for g in 0..3 {
            for part in 0..2 {
                for n in 0..8 {
                    sc[AVG_EL + 16 * g + 8 * part + n] = c[EL + 8 * g + n];
                }
            }
        }
        sc[AVG_AA..].copy_from_slice(&c[AA..]);
        sc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orbit_is_a_solution_of_the_electrical_equations() {
        // On the trim orbit the electrical derivative equals the derivative of the orbit.
        let sys = CoupledSystem::new(&Params::default()).unwrap();
        let t = 3.7e-6;
        let s = sys.orbit_state(t);
        let mut ds = vec![0.0; N];
        sys.derivative(t, &s, &sys.trim_command(), &mut ds);
        let dt = 1e-10;
        let (a, b) = (sys.orbit_state(t + dt), sys.orbit_state(t - dt));
        let sc = sys.state_scales();
        for i in EL..AA {
            let num = (a[i] - b[i]) / (2.0 * dt);
            let tol = 1e-5 * sc[i] * sys.omega0 * 10.0;
            assert!((num - ds[i]).abs() < tol, "state {i}: {num} vs {}", ds[i]);
        }
        // smoothing filters at DC
        for (i, d) in ds.iter().enumerate().take(EL).skip(SM) {
            assert!(d.abs() < 1e-9, "state {i}: {d}");
        }
    }

    #[test]
    fn averaged_equilibrium_is_stationary_and_levitates() {
        let sys = CoupledSystem::new(&Params::default()).unwrap();
        let s = sys.averaged_equilibrium();
        let mut ds = vec![0.0; AVG_N];
        let e = sys.averaged_derivative(&s, &sys.trim_command(), &mut ds);
        let w: f64 = e.pair_force_n.iter().sum();
        assert!((w / sys.mech.weight_n() - 1.0).abs() < 1e-9);
        for (i, sc) in sys.averaged_state_scales().iter().enumerate() {
            assert!(ds[i].abs() < 1e-6 * sc * sys.omega0, "state {i}: {}", ds[i]);
        }
    }
}
