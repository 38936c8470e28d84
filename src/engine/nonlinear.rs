//! The nonlinear engines: `carrier` integrates the coupled system (8) at sub-carrier
//! resolution, `averaged` its dynamic-phasor twin; both with ETDRK4 around the stiff
//! electrical dynamics at q = 0.
use super::contact::ContactModel;
use super::etd::Etdrk4;
use super::{Engine, EngineKind, Initial, PlantOutput};
use crate::model::electrical::GROUP_STATES;
use crate::model::system::{layout, CoupledSystem, Electrodes};
use nalgebra::DMatrix;

/// The constant electrical matrix A0 of one group at q = 0 (8×8).
fn electrical_block(sys: &CoupledSystem, group: usize) -> DMatrix<f64> {
    electrical_block_at(sys, group, &[0.0; 5])
}

/// The electrical matrix of one group with the elastances at q (8×8).
fn electrical_block_at(sys: &CoupledSystem, group: usize, q: &[f64; 5]) -> DMatrix<f64> {
    let s0 = sys.geo.group_elastances(q);
    let mut a = DMatrix::zeros(GROUP_STATES, GROUP_STATES);
    for j in 0..GROUP_STATES {
        let mut e = [0.0; GROUP_STATES];
        e[j] = 1.0;
        let col = sys.circuit.derivative(&e, &s0[group], [0.0; 2], 0.0);
        for i in 0..GROUP_STATES {
            a[(i, j)] = col[i];
        }
    }
    a
}

/// The averaged twin's electrical block [[A0, ω0 I], [−ω0 I, A0]] (16×16), at q.
fn averaged_block(sys: &CoupledSystem, group: usize, q: &[f64; 5]) -> DMatrix<f64> {
    let a0 = electrical_block_at(sys, group, q);
    let n = GROUP_STATES;
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    a.view_mut((0, 0), (n, n)).copy_from(&a0);
    a.view_mut((n, n), (n, n)).copy_from(&a0);
    for i in 0..n {
        a[(i, n + i)] = sys.omega0;
        a[(n + i, i)] = -sys.omega0;
    }
    a
}

/// A nonlinear engine (carrier-level or averaged).
pub struct NonlinearEngine {
    sys: CoupledSystem,
    kind: EngineKind,
    state: Vec<f64>,
    etd: Etdrk4,
    steps_per_tick: usize,
    t: f64,
    last: Electrodes,
    contact: ContactModel,
    touching: bool,
    /// Where the stiff linear part is linearized (far from the centre, e.g. resting on a
    /// plate, the elastances change by up to ~97 % and an explicit remainder would be
    /// unstable: the engine re-linearizes when they drift by more than 2 %).
    lin_q: [f64; 5],
}

impl NonlinearEngine {
    fn new(sys: &CoupledSystem, kind: EngineKind, mut state: Vec<f64>, initial: &Initial) -> Self {
        state[..5].copy_from_slice(&initial.q);
        state[5..10].copy_from_slice(&initial.q_dot);
        let contact = ContactModel::new(sys);
        if initial.rest {
            state[2] += contact.rest_z_m();
        }
        let n = state.len();
        let periods = sys.params.signal_chain.carrier_periods_per_sample as usize;
        let (h, steps, blocks) = match kind {
            EngineKind::Averaged => {
                let steps = sys.params.numerics.averaged_engine_steps_per_sample as usize;
                let blocks: Vec<_> = (0..3)
                    .map(|g| (layout::AVG_EL + 16 * g, averaged_block(sys, g, &[0.0; 5])))
                    .collect();
                (sys.ts / steps as f64, steps, blocks)
            }
            _ => {
                let per = sys.params.numerics.carrier_engine_steps_per_carrier as usize;
                let blocks: Vec<_> = (0..3)
                    .map(|g| (layout::EL + 8 * g, electrical_block(sys, g)))
                    .collect();
                (sys.carrier_period_s() / per as f64, per * periods, blocks)
            }
        };
        let mut eng = Self {
            sys: sys.clone(),
            kind,
            etd: Etdrk4::new(n, h, &blocks),
            state,
            steps_per_tick: steps,
            t: 0.0,
            last: Electrodes::default(),
            contact,
            touching: false,
            lin_q: [0.0; 5],
        };
        eng.touching = eng.enforce_contact();
        eng.last = eng.evaluate(&sys.trim_command());
        eng
    }

    /// The carrier-level engine, starting on the trim orbit with the disk offset by `initial`.
    pub fn carrier(sys: &CoupledSystem, initial: &Initial) -> Self {
        Self::new(sys, EngineKind::Carrier, sys.orbit_state(0.0), initial)
    }

    /// The averaged engine, starting at the averaged equilibrium offset by `initial`.
    pub fn averaged(sys: &CoupledSystem, initial: &Initial) -> Self {
        Self::new(
            sys,
            EngineKind::Averaged,
            sys.averaged_equilibrium(),
            initial,
        )
    }

    fn evaluate(&self, u_c: &[f64; 4]) -> Electrodes {
        let mut ds = vec![0.0; self.state.len()];
        match self.kind {
            EngineKind::Averaged => self.sys.averaged_derivative(&self.state, u_c, &mut ds),
            _ => self.sys.derivative(self.t, &self.state, u_c, &mut ds),
        }
    }

    /// Re-linearize the stiff electrical part at the current q if the elastances moved
    /// more than 2 % from the linearization point.
    fn maybe_relinearize(&mut self) {
        let q: [f64; 5] = self.state[0..5].try_into().unwrap_or_default();
        let (a, b) = (
            self.sys.geo.group_elastances(&q),
            self.sys.geo.group_elastances(&self.lin_q),
        );
        let drift = a
            .iter()
            .flatten()
            .zip(b.iter().flatten())
            .map(|(x, y)| ((x - y) / y).abs())
            .fold(0.0, f64::max);
        if drift <= 0.02 {
            return;
        }
        let h = self.etd.step_size();
        let n = self.state.len();
        let blocks: Vec<_> = (0..3)
            .map(|g| match self.kind {
                EngineKind::Averaged => (layout::AVG_EL + 16 * g, averaged_block(&self.sys, g, &q)),
                _ => (layout::EL + 8 * g, electrical_block_at(&self.sys, g, &q)),
            })
            .collect();
        self.etd = Etdrk4::new(n, h, &blocks);
        self.lin_q = q;
    }

    fn enforce_contact(&mut self) -> bool {
        let mut q: [f64; 5] = self.state[0..5].try_into().unwrap_or_default();
        let mut v: [f64; 5] = self.state[5..10].try_into().unwrap_or_default();
        let t = self.contact.enforce(&mut q, &mut v);
        if t {
            self.state[0..5].copy_from_slice(&q);
            self.state[5..10].copy_from_slice(&v);
        }
        t
    }

    /// The full state vector (carrier: 74 states, averaged: 98).
    pub fn state(&self) -> &[f64] {
        &self.state
    }
}

impl Engine for NonlinearEngine {
    fn kind(&self) -> EngineKind {
        self.kind
    }

    fn step(&mut self, u_c: &[f64; 4]) {
        self.step_split(u_c, u_c, 0.0);
    }

    fn step_split(&mut self, first: &[f64; 4], second: &[f64; 4], frac: f64) {
        let switch = (frac * self.steps_per_tick as f64).round() as usize;
        self.maybe_relinearize();
        let sys = &self.sys;
        let averaged = self.kind == EngineKind::Averaged;
        let mut calls = 0usize;
        let mut force_sum = [0.0; 4];
        let mut amp = [0.0f64; 8];
        let t_switch = self.t + switch as f64 * self.etd.step_size() - 1e-12;
        let mut f = |t: f64, s: &[f64], ds: &mut [f64]| {
            let u_c = if t < t_switch { first } else { second };
            let e = if averaged {
                sys.averaged_derivative(s, u_c, ds)
            } else {
                sys.derivative(t, s, u_c, ds)
            };
            if calls.is_multiple_of(4) {
                for k in 0..4 {
                    force_sum[k] += e.pair_force_n[k];
                }
                for k in 0..8 {
                    amp[k] = amp[k].max(e.electrode_v[k].abs());
                }
            }
            calls += 1;
        };
        let h = self.etd.step_size();
        let mut touching = false;
        for i in 0..self.steps_per_tick {
            self.etd
                .step(&mut f, self.t + i as f64 * h, &mut self.state);
            let mut q: [f64; 5] = self.state[0..5].try_into().unwrap_or_default();
            let mut v: [f64; 5] = self.state[5..10].try_into().unwrap_or_default();
            if self.contact.enforce(&mut q, &mut v) {
                touching = true;
                self.state[0..5].copy_from_slice(&q);
                self.state[5..10].copy_from_slice(&v);
            }
        }
        self.touching = touching;
        self.t += self.steps_per_tick as f64 * h;
        let n = self.steps_per_tick as f64;
        self.last = Electrodes {
            pair_force_n: force_sum.map(|v| v / n),
            electrode_v: amp,
        };
    }

    fn output(&self) -> PlantOutput {
        let zeta = match self.kind {
            EngineKind::Averaged => self.sys.averaged_zeta(&self.state),
            _ => self.sys.zeta(&self.state),
        };
        PlantOutput {
            zeta,
            q: self.state[0..5].try_into().unwrap_or_default(),
            q_dot: self.state[5..10].try_into().unwrap_or_default(),
            electrode_amplitude_v: self.last.electrode_v,
            pair_force_n: self.last.pair_force_n,
            touchdown: self.touching,
        }
    }

    fn time_s(&self) -> f64 {
        self.t
    }
}
