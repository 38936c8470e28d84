//! Linearization about the periodic trim orbit and the sampled model Φ, Γ, C over one
//! DSP period with zero-order hold (eqs. 9–13).
//!
//! The carrier-level variational equations δ̇ = A(t)δ + B(t)u are integrated over one
//! carrier period with a 4th-order Magnus scheme (the electrical subsystem is stiff,
//! ρ(A) ≈ 1.3e7 s⁻¹; README, "The model"), in scaled state units so the matrix exponentials
//! are well conditioned. A(t) has the carrier period, so Φ = Θ₁⁵ and Γ = Σ Θ₁ⁱ Γ₁ exactly.
use super::system::{averaged_state_labels, layout, state_labels, CoupledSystem};
use levsim_base::numerics::{magnus4_nodes, magnus4_step, scaled_jacobian, zoh};
use nalgebra::DMatrix;

/// Relative finite-difference step (in state units) for the Jacobians.
const FD_STEP: f64 = 1e-3;

/// Which linear model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Formulation {
    /// Carrier-level linear time-periodic model, Magnus-integrated.
    Carrier,
    /// Carrier-averaged (dynamic-phasor) linear time-invariant model.
    Averaged,
}

/// δ[k+1] = Φ δ[k] + Γ u[k], ζ[k] − ζ_trim = C δ[k] (eq. 12), states in SI units.
#[derive(Debug, Clone)]
pub struct SampledModel {
    pub formulation: Formulation,
    /// True for the feedthrough model P_ft (disk frozen, mechanical states removed).
    pub frozen_disk: bool,
    /// Sample period ts (s).
    pub ts: f64,
    pub phi: DMatrix<f64>,
    pub gamma: DMatrix<f64>,
    pub c: DMatrix<f64>,
    /// Labels of the states.
    pub labels: Vec<String>,
    /// Nominal magnitude of each state (its unit for balancing and labelling).
    pub scales: Vec<f64>,
    /// Indices of these states in the full state vector of the formulation.
    pub indices: Vec<usize>,
}

impl SampledModel {
    /// Φ in scaled units, S⁻¹ Φ S.
    pub fn scaled_phi(&self) -> DMatrix<f64> {
        let s = &self.scales;
        DMatrix::from_fn(self.phi.nrows(), self.phi.ncols(), |i, j| {
            self.phi[(i, j)] * s[j] / s[i]
        })
    }

    /// Number of states.
    pub fn n(&self) -> usize {
        self.phi.nrows()
    }

    /// Index within this model of the full-state index `full`, if present.
    pub fn local_index(&self, full: usize) -> Option<usize> {
        self.indices.iter().position(|&i| i == full)
    }
}

fn output_matrix(sys_aa: usize, indices: &[usize]) -> DMatrix<f64> {
    let mut c = DMatrix::zeros(6, indices.len());
    for k in 0..6 {
        if let Some(j) = indices.iter().position(|&i| i == sys_aa + 4 * k + 2) {
            c[(k, j)] = 1.0;
        }
    }
    c
}

fn unscale(
    phi_s: &DMatrix<f64>,
    gamma_s: &DMatrix<f64>,
    scales: &[f64],
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = phi_s.nrows();
    let phi = DMatrix::from_fn(n, n, |i, j| phi_s[(i, j)] * scales[i] / scales[j]);
    let gamma = DMatrix::from_fn(n, gamma_s.ncols(), |i, j| gamma_s[(i, j)] * scales[i]);
    (phi, gamma)
}

/// Scaled Jacobian [[A, B], [0, 0]] of the carrier-level system at time t on the orbit.
fn carrier_jacobian(
    sys: &CoupledSystem,
    t: f64,
    indices: &[usize],
    scales: &[f64],
) -> DMatrix<f64> {
    let base = sys.orbit_state(t);
    let n = indices.len();
    let mut x0: Vec<f64> = indices.iter().map(|&i| base[i]).collect();
    x0.extend_from_slice(&sys.trim_command());
    let mut s = base.clone();
    let mut ds = vec![0.0; layout::N];
    let mut f = |x: &[f64], out: &mut [f64]| {
        for (k, &i) in indices.iter().enumerate() {
            s[i] = x[k];
        }
        let u = [x[n], x[n + 1], x[n + 2], x[n + 3]];
        sys.derivative(t, &s, &u, &mut ds);
        for (k, &i) in indices.iter().enumerate() {
            out[k] = ds[i];
        }
        out[n..].fill(0.0);
    };
    scaled_jacobian(&mut f, &x0, scales, FD_STEP)
}

/// The carrier-level sampled model with `steps` Magnus steps per carrier period.
/// `frozen_disk` gives the feedthrough model P_ft (no mechanical states).
pub fn carrier_sampled(sys: &CoupledSystem, steps: usize, frozen_disk: bool) -> SampledModel {
    let first = if frozen_disk { layout::N_MECH } else { 0 };
    let indices: Vec<usize> = (first..layout::N).collect();
    let all_scales = sys.state_scales();
    let mut scales: Vec<f64> = indices.iter().map(|&i| all_scales[i]).collect();
    scales.extend_from_slice(&[1.0; 4]);
    let n = indices.len();
    let h = sys.carrier_period_s() / steps as f64;
    let [c1, c2] = magnus4_nodes();
    let mut theta = DMatrix::identity(n + 4, n + 4);
    for i in 0..steps {
        let t = i as f64 * h;
        let a1 = carrier_jacobian(sys, t + c1 * h, &indices, &scales);
        let a2 = carrier_jacobian(sys, t + c2 * h, &indices, &scales);
        theta = magnus4_step(&a1, &a2, h) * theta;
    }
    let periods = sys.params.signal_chain.carrier_periods_per_sample;
    let theta_ts = theta.pow(periods);
    let phi_s = theta_ts.view((0, 0), (n, n)).into_owned();
    let gamma_s = theta_ts.view((0, n), (n, 4)).into_owned();
    scales.truncate(n);
    let (phi, gamma) = unscale(&phi_s, &gamma_s, &scales);
    let labels = state_labels();
    SampledModel {
        formulation: Formulation::Carrier,
        frozen_disk,
        ts: sys.ts,
        phi,
        gamma,
        c: output_matrix(layout::AA, &indices),
        labels: indices.iter().map(|&i| labels[i].clone()).collect(),
        scales,
        indices,
    }
}

/// The averaged twin's continuous-time linearization (A, B) in scaled units.
pub fn averaged_continuous(
    sys: &CoupledSystem,
    indices: &[usize],
    scales: &[f64],
) -> (DMatrix<f64>, DMatrix<f64>) {
    let base = sys.averaged_equilibrium();
    let n = indices.len();
    let mut x0: Vec<f64> = indices.iter().map(|&i| base[i]).collect();
    x0.extend_from_slice(&sys.trim_command());
    let mut s = base.clone();
    let mut ds = vec![0.0; layout::AVG_N];
    let mut f = |x: &[f64], out: &mut [f64]| {
        for (k, &i) in indices.iter().enumerate() {
            s[i] = x[k];
        }
        let u = [x[n], x[n + 1], x[n + 2], x[n + 3]];
        sys.averaged_derivative(&s, &u, &mut ds);
        for (k, &i) in indices.iter().enumerate() {
            out[k] = ds[i];
        }
        out[n..].fill(0.0);
    };
    let j = scaled_jacobian(&mut f, &x0, scales, FD_STEP);
    (
        j.view((0, 0), (n, n)).into_owned(),
        j.view((0, n), (n, 4)).into_owned(),
    )
}

/// The averaged twin's sampled model (exact ZOH of its LTI linearization).
pub fn averaged_sampled(sys: &CoupledSystem, frozen_disk: bool) -> SampledModel {
    let first = if frozen_disk { layout::N_MECH } else { 0 };
    let indices: Vec<usize> = (first..layout::AVG_N).collect();
    let all_scales = sys.averaged_state_scales();
    let mut scales: Vec<f64> = indices.iter().map(|&i| all_scales[i]).collect();
    scales.extend_from_slice(&[1.0; 4]);
    let (a, b) = averaged_continuous(sys, &indices, &scales);
    let (phi_s, gamma_s) = zoh(&a, &b, sys.ts);
    scales.truncate(indices.len());
    let (phi, gamma) = unscale(&phi_s, &gamma_s, &scales);
    let labels = averaged_state_labels();
    SampledModel {
        formulation: Formulation::Averaged,
        frozen_disk,
        ts: sys.ts,
        phi,
        gamma,
        c: output_matrix(layout::AVG_AA, &indices),
        labels: indices.iter().map(|&i| labels[i].clone()).collect(),
        scales,
        indices,
    }
}

/// The Markov parameters H_i = C_f Φ_f^{i−1} Γ_f, i = 1..=n, of the feedthrough model.
pub fn markov_parameters(ft: &SampledModel, n: usize) -> Vec<DMatrix<f64>> {
    let mut taps = Vec::with_capacity(n);
    let mut x = ft.gamma.clone();
    for _ in 0..n {
        taps.push(&ft.c * &x);
        x = &ft.phi * x;
    }
    taps
}
