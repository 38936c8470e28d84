//! The real-time `carrier` engine: the coupled system (8) at sub-carrier resolution,
//! exploiting its structure (README, "The model", last paragraph).
//!
//! At q = 0 the fast subsystem z = [smoothing, electrical, anti-alias] (64 states) is linear
//! and carrier-periodic: ż = A(t) z + B u_c + f_src(t). Its transition over each of the N
//! sub-steps of a carrier period — and its exact response to the held command, to the
//! source current, and to a unit elastance change acting on the trim orbit — is computed
//! once with 4th-order Magnus steps and stored per sub-step in the panels of `kernel`
//! (16 rows each, only the columns nonzero there, AVX when the CPU has it, summed in one
//! fixed order so every machine gets the same bits). Per sub-step the engine then applies
//!
//!   z⁺ = Φ_j z + Γ_j u_c + c_j + W_j ΔS(q) + Ψ_j r,
//!
//! where ΔS(q) are the 12 elastance changes (taken at the sub-step midpoint) and
//! r = −M_e⁻¹ ΔK(q)(X − X_orb) is the small second-order remainder (trapezoidal
//! predictor–corrector). The disk mechanics is integrated alongside with velocity Verlet
//! from the instantaneous charge forces.
use super::contact::ContactModel;
use super::kernel::PanelMatrix;
use super::{Engine, EngineKind, Initial, PlantOutput};
use levsim_base::numerics::{magnus4_nodes, magnus4_step, scaled_jacobian};
use levsim_model::electrical::{GroupCircuit, Vec5};
use levsim_model::system::{layout, CoupledSystem};
use nalgebra::DMatrix;

const NZ: usize = layout::N - layout::N_MECH; // 64 fast states
const NU: usize = 4;
const NS: usize = 12; // elastances: 4 per group
const NR: usize = 15; // remainder forcing: 5 velocity rows per group
const NA: usize = NZ + NU + 1 + NS + NR; // augmented columns
const ONE: usize = NZ + NU;
const DS0: usize = ONE + 1;
const R0: usize = DS0 + NS;

/// The precomputed operators of one carrier period.
#[derive(Debug, Clone)]
pub struct CarrierOperators {
    /// The fast rows of each sub-step's transition over all augmented columns
    /// [z, u_c, 1, ΔS, r]: [Φ_j | Γ_j | c_j | W_j | Ψ_j], in panels (`kernel`).
    steps: Vec<PanelMatrix>,
    /// The remainder columns Ψ_j alone, for the corrector.
    remainder: Vec<PanelMatrix>,
    /// Scale of each augmented coordinate (physical = scaled × scale).
    scale: Vec<f64>,
    /// Trim orbit charges per sub-step boundary: [group][charge x1..x3] (C).
    orbit_x: Vec<[[f64; 3]; 3]>,
    /// Elastances at q = 0 per group (1/F).
    s0: [[f64; 4]; 3],
    /// The exact periodic steady state of the fast states at t = 0 with u_c = ū (scaled):
    /// the fixed point of the one-period map, anti-alias ripple included.
    orbit_z0: Vec<f64>,
    pub sub_steps: usize,
}

/// `m` with the entries below 10⁻¹⁵ of their row's largest set to zero: the rounding
/// residue of the Magnus products, which would otherwise widen every panel of the product.
fn without_negligible(mut m: DMatrix<f64>) -> DMatrix<f64> {
    for r in 0..m.nrows() {
        let row_max = m.row(r).iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for v in m.row_mut(r).iter_mut() {
            if v.abs() <= 1e-15 * row_max {
                *v = 0.0;
            }
        }
    }
    m
}

/// The augmented derivative at q = 0: linear in [z, u_c, 1, ΔS, r].
fn augmented_derivative(sys: &CoupledSystem, t: f64, aug: &[f64], out: &mut [f64]) {
    let mut s = vec![0.0; layout::N];
    s[layout::N_MECH..].copy_from_slice(&aug[..NZ]);
    let u = [aug[NZ], aug[NZ + 1], aug[NZ + 2], aug[NZ + 3]];
    let mut ds = vec![0.0; layout::N];
    sys.derivative(t, &s, &u, &mut ds);
    // the source forcing scales with the "1" coordinate
    let mut d0 = vec![0.0; layout::N];
    sys.derivative(t, &vec![0.0; layout::N], &[0.0; 4], &mut d0);
    for i in 0..NZ {
        out[i] = ds[layout::N_MECH + i] - d0[layout::N_MECH + i] * (1.0 - aug[ONE]);
    }
    // unit elastance changes acting on the trim orbit, and the remainder forcing
    let orbit = sys.orbit_state(t);
    let el = layout::EL - layout::N_MECH;
    for g in 0..3 {
        let xo = &orbit[layout::EL + 8 * g..layout::EL + 8 * g + 3];
        let mut ds_g = [0.0; 4];
        ds_g.copy_from_slice(&aug[DS0 + 4 * g..DS0 + 4 * g + 4]);
        let kx = GroupCircuit::stiffness_times(&ds_g, xo);
        let acc = sys.circuit.m_inv * Vec5::new(-kx[0], -kx[1], -kx[2], 0.0, 0.0);
        for k in 0..5 {
            out[el + 8 * g + 3 + k] += acc[k] + aug[R0 + 5 * g + k];
        }
    }
    out[NZ..].fill(0.0);
}

impl CarrierOperators {
    /// Precompute N sub-steps per carrier period with `magnus_per_sub` Magnus steps each.
    pub fn new(sys: &CoupledSystem, sub_steps: usize, magnus_per_sub: usize) -> Self {
        let sc_full = sys.state_scales();
        let mut scale = vec![1.0; NA];
        scale[..NZ].copy_from_slice(&sc_full[layout::N_MECH..]);
        let s0 = sys.geo.group_elastances(&[0.0; 5]);
        for g in 0..3 {
            for i in 0..4 {
                scale[DS0 + 4 * g + i] = 1e-2 * s0[g][i];
                scale[R0 + 5 * g + i.min(4)] = sc_full[layout::EL + 8 * g + 3] * sys.omega0 * 1e-2;
            }
            scale[R0 + 5 * g + 4] = sc_full[layout::EL + 8 * g + 6] * sys.omega0 * 1e-2;
        }
        let period = sys.carrier_period_s();
        let h_sub = period / sub_steps as f64;
        let hm = h_sub / magnus_per_sub as f64;
        let [c1, c2] = magnus4_nodes();
        let x0 = vec![0.0; NA];
        let jac = |t: f64| {
            let mut f = |x: &[f64], out: &mut [f64]| augmented_derivative(sys, t, x, out);
            scaled_jacobian(&mut f, &x0, &scale, 1.0)
        };
        let mut period_map = DMatrix::identity(NA, NA);
        let mut steps = Vec::with_capacity(sub_steps);
        let mut remainder = Vec::with_capacity(sub_steps);
        let mut orbit_x = Vec::with_capacity(sub_steps + 1);
        for j in 0..sub_steps {
            let t0 = j as f64 * h_sub;
            let orbit = sys.orbit_state(t0);
            orbit_x.push(std::array::from_fn(|g| {
                std::array::from_fn(|i| orbit[layout::EL + 8 * g + i])
            }));
            let mut theta = DMatrix::identity(NA, NA);
            for m in 0..magnus_per_sub {
                let t = t0 + m as f64 * hm;
                theta = magnus4_step(&jac(t + c1 * hm), &jac(t + c2 * hm), hm) * theta;
            }
            let fast_rows = without_negligible(theta.view((0, 0), (NZ, NA)).into_owned());
            steps.push(PanelMatrix::from_dense(&fast_rows));
            remainder.push(PanelMatrix::from_dense(
                &fast_rows.view((0, R0), (NZ, NR)).into_owned(),
            ));
            period_map = &theta * period_map;
        }
        let orbit = sys.orbit_state(period);
        orbit_x.push(std::array::from_fn(|g| {
            std::array::from_fn(|i| orbit[layout::EL + 8 * g + i])
        }));
        // z_p = Φ_T z_p + Γ_T ū + c_T  →  (I − Φ_T) z_p = Γ_T ū + c_T
        let mut rhs = period_map.view((0, ONE), (NZ, 1)).into_owned();
        for k in 0..NU {
            rhs += period_map.view((0, NZ + k), (NZ, 1)) * sys.setup.u_bar_v;
        }
        let lhs = DMatrix::identity(NZ, NZ) - period_map.view((0, 0), (NZ, NZ));
        let orbit_z0 = match lhs.lu().solve(&rhs) {
            Some(z) => z.iter().copied().collect(),
            None => (0..NZ)
                .map(|i| sys.orbit_state(0.0)[layout::N_MECH + i] / scale[i])
                .collect(),
        };
        Self {
            steps,
            remainder,
            scale,
            orbit_x,
            s0,
            orbit_z0,
            sub_steps,
        }
    }

    /// Multiply-adds of one sub-step's products (mean): the transition and the corrector.
    pub fn mean_multiply_adds(&self) -> f64 {
        self.steps
            .iter()
            .chain(&self.remainder)
            .map(|s| s.multiply_adds())
            .sum::<usize>() as f64
            / self.steps.len() as f64
    }
}

/// The structured carrier-level engine.
pub struct CarrierEngine {
    sys: CoupledSystem,
    ops: CarrierOperators,
    /// Augmented vector in scaled units: [z, u_c, 1, ΔS, r].
    aug: Vec<f64>,
    next: Vec<f64>,
    /// Ψ_j times the corrector's remainder change (scaled).
    correction: [f64; NZ],
    r_start: [f64; NR],
    r_end: [f64; NR],
    r_mean: [f64; NR],
    q: [f64; 5],
    v: [f64; 5],
    k: u64,
    periods: usize,
    force_mean: [f64; 4],
    amp: [f64; 8],
    /// Damping rates c/m, c/J of each coordinate (1/s), integrated implicitly.
    damping_rates: [f64; 5],
    /// Hold the disk where it is (feedthrough identification, P_ft).
    frozen: bool,
    contact: ContactModel,
    /// The disk touched a plate during the last tick.
    touching: bool,
}

impl CarrierEngine {
    pub fn new(sys: &CoupledSystem, initial: &Initial) -> Self {
        let n = sys.params.numerics.carrier_engine_steps_per_carrier as usize;
        let per_sub = (sys.params.numerics.magnus_steps_per_carrier as usize)
            .div_ceil(n)
            .max(1);
        Self::with_operators(sys, CarrierOperators::new(sys, n, per_sub), initial)
    }

    pub fn with_operators(sys: &CoupledSystem, ops: CarrierOperators, initial: &Initial) -> Self {
        let mut aug = vec![0.0; NA];
        aug[..NZ].copy_from_slice(&ops.orbit_z0);
        aug[ONE] = 1.0;
        let contact = ContactModel::new(sys);
        let mut q = initial.q;
        if initial.rest {
            q[2] += contact.rest_z_m();
        }
        let mut e = Self {
            sys: sys.clone(),
            next: aug.clone(),
            aug,
            correction: [0.0; NZ],
            r_start: [0.0; NR],
            r_end: [0.0; NR],
            r_mean: [0.0; NR],
            ops,
            q,
            v: initial.q_dot,
            touching: false,
            k: 0,
            periods: sys.params.signal_chain.carrier_periods_per_sample as usize,
            force_mean: [0.0; 4],
            amp: [0.0; 8],
            damping_rates: {
                let m = &sys.mech;
                [
                    0.0,
                    0.0,
                    m.c_z_n_s_m / m.mass_kg,
                    m.c_tilt_n_m_s / m.j_xy_kg_m2,
                    m.c_tilt_n_m_s / m.j_xy_kg_m2,
                ]
            },
            frozen: false,
            contact,
        };
        e.touching = e.contact.enforce(&mut e.q, &mut e.v);
        let sel = sys.geo.group_elastances(&e.q);
        e.force_mean = e.charges_forces(&sel, false).0;
        e
    }

    fn phys(&self, i: usize) -> f64 {
        self.aug[i] * self.ops.scale[i]
    }

    /// Pair forces (and, if asked, electrode voltages with elastances `sel`) from the charges.
    fn charges_forces(&self, sel: &[[f64; 4]; 3], voltages: bool) -> ([f64; 4], [f64; 8]) {
        let mut f = [0.0; 4];
        let mut v = [0.0; 8];
        let el = layout::EL - layout::N_MECH;
        for g in 0..2 {
            let x: [f64; 3] = std::array::from_fn(|i| self.phys(el + 8 * g + i));
            let qc = GroupCircuit::charges(&x);
            for side in 0..2 {
                let k = 2 * g + side;
                let (qt, qb) = (qc[2 * side], qc[2 * side + 1]);
                f[k] = (qt * qt - qb * qb) / (2.0 * self.sys.geo.eps_a);
                if voltages {
                    v[2 * k] = qt * sel[g][2 * side];
                    v[2 * k + 1] = qb * sel[g][2 * side + 1];
                }
            }
        }
        (f, v)
    }

    /// The remainder r = −M⁻¹ ΔK (X − X_orb) for the given state (scaled).
    fn remainder(&self, z: &[f64], ds: &[[f64; 4]; 3], orbit: &[[f64; 3]; 3], out: &mut [f64; NR]) {
        let el = layout::EL - layout::N_MECH;
        for g in 0..3 {
            let xt: [f64; 3] = std::array::from_fn(|i| {
                z[el + 8 * g + i] * self.ops.scale[el + 8 * g + i] - orbit[g][i]
            });
            let kx = GroupCircuit::stiffness_times(&ds[g], &xt);
            let acc = self.sys.circuit.m_inv * Vec5::new(-kx[0], -kx[1], -kx[2], 0.0, 0.0);
            for k in 0..5 {
                out[5 * g + k] = acc[k] / self.ops.scale[R0 + 5 * g + k];
            }
        }
    }

    fn sub_step(&mut self, j: usize, h: f64, u_c: &[f64; 4], a0: &mut [f64; 5]) {
        let mech = self.sys.mech;
        // elastance changes at the sub-step midpoint
        let qm: [f64; 5] =
            std::array::from_fn(|i| self.q[i] + 0.5 * h * self.v[i] + 0.125 * h * h * a0[i]);
        let sel = self.sys.geo.group_elastances(&qm);
        let ds: [[f64; 4]; 3] =
            std::array::from_fn(|g| std::array::from_fn(|i| sel[g][i] - self.ops.s0[g][i]));
        self.aug[NZ..NZ + 4].copy_from_slice(u_c);
        for g in 0..3 {
            for i in 0..4 {
                self.aug[DS0 + 4 * g + i] = ds[g][i] / self.ops.scale[DS0 + 4 * g + i];
            }
        }
        // predictor with the remainder at the start, corrector with its trapezoidal mean
        let (op, psi) = (&self.ops.steps[j], &self.ops.remainder[j]);
        let mut r_start = self.r_start;
        self.remainder(&self.aug, &ds, &self.ops.orbit_x[j], &mut r_start);
        self.aug[R0..].copy_from_slice(&r_start);
        op.mul_into(&self.aug, &mut self.next[..NZ]);
        let mut r_end = self.r_end;
        self.remainder(&self.next, &ds, &self.ops.orbit_x[j + 1], &mut r_end);
        for i in 0..NR {
            self.r_mean[i] = 0.5 * (r_end[i] - r_start[i]);
        }
        psi.mul_into(&self.r_mean, &mut self.correction);
        for (z, c) in self.next[..NZ].iter_mut().zip(&self.correction) {
            *z += c;
        }
        std::mem::swap(&mut self.aug, &mut self.next);
        self.aug[NZ..].copy_from_slice(&self.next[NZ..]);
        // the disk: squeeze-film damping (stiff: h·c_z/m ≈ 0.36) by the trapezoidal rule,
        // the other forces by a predictor–corrector on the positions
        if self.frozen {
            let (f1, v1) = self.charges_forces(&sel, true);
            self.accumulate(&f1, &v1);
            return;
        }
        let gamma = self.damping_rates;
        let q0 = self.q;
        for i in 0..5 {
            self.q[i] += h * self.v[i] + 0.5 * h * h * (a0[i] - gamma[i] * self.v[i]);
        }
        let (f1, v1) = self.charges_forces(&sel, true);
        let a1 = mech.accelerations(&self.q, &[0.0; 5], &f1);
        for i in 0..5 {
            let v_new = (self.v[i] * (1.0 - 0.5 * h * gamma[i]) + 0.5 * h * (a0[i] + a1[i]))
                / (1.0 + 0.5 * h * gamma[i]);
            self.q[i] = q0[i] + 0.5 * h * (self.v[i] + v_new);
            self.v[i] = v_new;
        }
        self.touching |= self.contact.enforce(&mut self.q, &mut self.v);
        *a0 = a1;
        self.accumulate(&f1, &v1);
    }

    fn accumulate(&mut self, f1: &[f64; 4], v1: &[f64; 8]) {
        for k in 0..4 {
            self.force_mean[k] += f1[k];
        }
        for k in 0..8 {
            self.amp[k] = self.amp[k].max(v1[k].abs());
        }
    }

    /// Freeze the disk (its coordinates stay as they are): the engine then produces the
    /// feedthrough P_ft, as on a rig with the disk clamped.
    pub fn freeze_disk(&mut self) {
        self.frozen = true;
        self.v = [0.0; 5];
    }

    /// Mean multiply-adds per sub-step.
    pub fn mean_multiply_adds(&self) -> f64 {
        self.ops.mean_multiply_adds()
    }
}

impl Engine for CarrierEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Carrier
    }

    fn step(&mut self, u_c: &[f64; 4]) {
        self.step_split(u_c, u_c, 0.0);
    }

    fn step_split(&mut self, first: &[f64; 4], second: &[f64; 4], frac: f64) {
        let n = self.ops.sub_steps;
        let h = self.sys.carrier_period_s() / n as f64;
        let switch = (frac * (n * self.periods) as f64).round() as usize;
        self.force_mean = [0.0; 4];
        self.amp = [0.0; 8];
        self.touching = false;
        let sel = self.sys.geo.group_elastances(&self.q);
        let (f0, _) = self.charges_forces(&sel, false);
        let mut a0 = self.sys.mech.accelerations(&self.q, &[0.0; 5], &f0);
        for p in 0..self.periods {
            for j in 0..n {
                let u_c = if p * n + j < switch { first } else { second };
                self.sub_step(j, h, u_c, &mut a0);
            }
        }
        let total = (n * self.periods) as f64;
        self.force_mean = self.force_mean.map(|f| f / total);
        self.k += 1;
    }

    fn output(&self) -> PlantOutput {
        let aa = layout::AA - layout::N_MECH;
        PlantOutput {
            zeta: std::array::from_fn(|k| self.phys(aa + 4 * k + 2)),
            q: self.q,
            q_dot: self.v,
            electrode_amplitude_v: self.amp,
            pair_force_n: self.force_mean,
            touchdown: self.touching,
        }
    }

    fn time_s(&self) -> f64 {
        self.k as f64 * self.sys.ts
    }
}
