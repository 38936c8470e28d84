//! A reference integrator of the carrier-level coupled system (8), for the tests only: the
//! generic ETDRK4 scheme (`levsim::engine::etd`) on the full right-hand side
//! `CoupledSystem::derivative`, the stiff electrical part linearized at the current disk
//! position (re-linearized on the step whenever the elastances drift by 1 %), no contact.
//! It shares nothing with the real-time carrier engine (`engine::carrier`: precomputed
//! periodic operators, Magnus steps, velocity Verlet) but the equations, so agreement of
//! the two checks the engine's numerics.
use levsim::engine::etd::Etdrk4;
use levsim::engine::{Engine, EngineKind, Initial, PlantOutput};
use levsim::model::system::{layout, CoupledSystem, ElectrodeState};

/// Elastance drift from the linearization point past which the stiff part is rebuilt.
const RELIN_DRIFT: f64 = 0.01;

pub struct Etdrk4Carrier {
    sys: CoupledSystem,
    state: Vec<f64>,
    etd: Etdrk4,
    steps_per_tick: usize,
    t: f64,
    lin_q: [f64; 5],
    last: ElectrodeState,
}

fn integrator(sys: &CoupledSystem, n: usize, h: f64, q: &[f64; 5]) -> Etdrk4 {
    let blocks: Vec<_> = (0..3)
        .map(|g| (layout::EL + 8 * g, sys.electrical_matrix(g, q)))
        .collect();
    Etdrk4::new(n, h, &blocks)
}

impl Etdrk4Carrier {
    /// Starts on the trim orbit with the disk offset by `initial`, with
    /// `numerics.carrier_engine_steps_per_carrier` steps per carrier period.
    pub fn new(sys: &CoupledSystem, initial: &Initial) -> Self {
        let mut state = sys.orbit_state(0.0);
        state[..5].copy_from_slice(&initial.q);
        state[5..10].copy_from_slice(&initial.q_dot);
        let n = state.len();
        let per = sys.params.numerics.carrier_engine_steps_per_carrier as usize;
        let periods = sys.params.signal_chain.carrier_periods_per_sample as usize;
        let h = sys.carrier_period_s() / per as f64;
        let q0 = initial.q;
        let mut ds = vec![0.0; n];
        let last = sys.derivative(0.0, &state, &sys.trim_command(), &mut ds);
        Self {
            etd: integrator(sys, n, h, &q0),
            sys: sys.clone(),
            state,
            steps_per_tick: per * periods,
            t: 0.0,
            lin_q: q0,
            last,
        }
    }

    fn drift(&self, q: &[f64; 5]) -> f64 {
        self.sys.geo.elastance_drift(q, &self.lin_q)
    }
}

impl Engine for Etdrk4Carrier {
    fn kind(&self) -> EngineKind {
        EngineKind::Carrier
    }

    fn step(&mut self, u_c: &[f64; 4]) {
        self.step_split(u_c, u_c, 0.0);
    }

    fn step_split(&mut self, first: &[f64; 4], second: &[f64; 4], frac: f64) {
        let q: [f64; 5] = self.state[0..5].try_into().unwrap();
        if self.drift(&q) > RELIN_DRIFT {
            self.etd = integrator(&self.sys, self.state.len(), self.etd.step_size(), &q);
            self.lin_q = q;
        }
        let h = self.etd.step_size();
        let t_switch = self.t + (frac * self.steps_per_tick as f64).round() * h - 1e-12;
        let sys = &self.sys;
        let mut last = self.last;
        let mut f = |t: f64, s: &[f64], ds: &mut [f64]| {
            let u_c = if t < t_switch { first } else { second };
            last = sys.derivative(t, s, u_c, ds);
        };
        for i in 0..self.steps_per_tick {
            self.etd
                .step(&mut f, self.t + i as f64 * h, &mut self.state);
        }
        self.last = last;
        self.t += self.steps_per_tick as f64 * h;
    }

    fn output(&self) -> PlantOutput {
        PlantOutput {
            zeta: self.sys.zeta(&self.state),
            q: self.state[0..5].try_into().unwrap(),
            q_dot: self.state[5..10].try_into().unwrap(),
            electrode_amplitude_v: self.last.electrode_v,
            pair_force_n: self.last.pair_force_n,
            touchdown: false,
        }
    }

    fn time_s(&self) -> f64 {
        self.t
    }
}
