//! The `averaged` engine: the dynamic-phasor twin of the coupled system (8) (the carrier
//! envelopes of the electrical states instead of the carrier itself, docs/model.md,
//! "Engines"), integrated with ETDRK4 around its stiff electrical dynamics, re-linearized
//! off the tick as the disk moves.
use super::contact::ContactModel;
use super::etd::Etdrk4;
use super::{Engine, EngineKind, Initial, PlantOutput};
use levsim_model::electrical::GROUP_STATES;
use levsim_model::system::{layout, CoupledSystem, ElectrodeState};
use nalgebra::DMatrix;

/// The averaged twin's electrical block [[A0, ω0 I], [−ω0 I, A0]] (16×16), at q.
fn averaged_block(sys: &CoupledSystem, group: usize, q: &[f64; 5]) -> DMatrix<f64> {
    let a0 = sys.electrical_matrix(group, q);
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

/// The averaged nonlinear engine.
pub struct AveragedEngine {
    sys: CoupledSystem,
    state: Vec<f64>,
    etd: Etdrk4,
    steps_per_tick: usize,
    t: f64,
    last: ElectrodeState,
    contact: ContactModel,
    touching: bool,
    /// Where the stiff linear part is linearized (far from the centre, e.g. resting on a
    /// plate, the elastances change by up to ~97 % and an explicit remainder would be
    /// unstable), and the off-tick re-linearization.
    lin_q: [f64; 5],
    relin: Relinearizer,
}

/// Elastance drift from the linearization point at which a new one is asked for.
const RELIN_REQUEST_DRIFT: f64 = 0.01;
/// Drift at which the integrator in flight is swapped in at once, before its delay (the
/// step waits for the worker if it is still building it); counted.
const RELIN_URGENT_DRIFT: f64 = 0.04;
/// Ticks after a request at which the new linearization is swapped in (the step waits for
/// it then if it is late): a fixed delay keeps lockstep runs bit-reproducible.
const RELIN_DELAY_TICKS: u64 = 25;

/// Builds re-linearized integrators on a worker thread, off the tick: the tick sends the
/// q to linearize at (a bounded channel, no allocation) and, a fixed number of ticks
/// later, takes the finished integrator; the replaced one goes back to the worker to be
/// freed there.
struct Relinearizer {
    request: std::sync::mpsc::SyncSender<Job>,
    done: std::sync::mpsc::Receiver<Etdrk4>,
    /// Tick count and the q of the request in flight.
    pending: Option<(u64, [f64; 5])>,
    ticks: u64,
    /// Re-linearizations swapped in from the worker.
    pub swapped: u64,
    /// Of those, swapped in early because the drift passed [`RELIN_URGENT_DRIFT`].
    pub urgent: u64,
    /// Ticks integrated past [`RELIN_URGENT_DRIFT`] with no integrator in flight yet (the
    /// last linearization held while the worker builds the next).
    pub held_ticks: u64,
}

/// The averaged engine's re-linearizations: every one is built off the tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Relinearizations {
    /// Integrators swapped in from the worker.
    pub swapped: u64,
    /// Of those, swapped in before their delay because the drift passed 4 %.
    pub urgent: u64,
    /// Ticks integrated past 4 % drift with no integrator in flight yet.
    pub held_ticks: u64,
}

// Unboxed on purpose: the tick hands the old integrator back to be freed, and boxing it
// there would allocate on the tick.
#[allow(clippy::large_enum_variant)]
enum Job {
    Build([f64; 5]),
    Free(Etdrk4),
}

impl Relinearizer {
    fn new(sys: &CoupledSystem, n: usize, h: f64) -> Self {
        let (request, jobs) = std::sync::mpsc::sync_channel::<Job>(2);
        let (finished, done) = std::sync::mpsc::sync_channel::<Etdrk4>(1);
        let sys = sys.clone();
        // the worker ends when the engine (the sender) is dropped
        let _ = std::thread::Builder::new()
            .name("levsim-relinearize".into())
            .spawn(move || {
                for job in jobs {
                    if let Job::Build(q) = job {
                        if finished.send(integrator(&sys, n, h, &q)).is_err() {
                            break;
                        }
                    }
                }
            });
        Self {
            request,
            done,
            pending: None,
            ticks: 0,
            swapped: 0,
            urgent: 0,
            held_ticks: 0,
        }
    }
}

impl Relinearizer {
    /// The integrator in flight, waiting for it if the worker is late (polling with short
    /// sleeps: a blocking receive would allocate its wait context on first use); `None` if
    /// the worker is gone.
    fn take(&self) -> Option<Etdrk4> {
        loop {
            match self.done.try_recv() {
                Ok(e) => return Some(e),
                Err(std::sync::mpsc::TryRecvError::Empty) => {
                    std::thread::sleep(std::time::Duration::from_micros(20))
                }
                Err(std::sync::mpsc::TryRecvError::Disconnected) => return None,
            }
        }
    }
}

/// The ETDRK4 integrator with the stiff electrical part linearized at q.
fn integrator(sys: &CoupledSystem, n: usize, h: f64, q: &[f64; 5]) -> Etdrk4 {
    let blocks: Vec<_> = (0..3)
        .map(|g| (layout::AVG_EL + 16 * g, averaged_block(sys, g, q)))
        .collect();
    Etdrk4::new(n, h, &blocks)
}

impl AveragedEngine {
    /// The averaged engine, starting at the averaged equilibrium offset by `initial`.
    pub fn new(sys: &CoupledSystem, initial: &Initial) -> Self {
        let mut state = sys.averaged_equilibrium();
        state[..5].copy_from_slice(&initial.q);
        state[5..10].copy_from_slice(&initial.q_dot);
        let contact = ContactModel::new(sys);
        if initial.rest {
            state[2] += contact.rest_z_m();
        }
        let n = state.len();
        let steps = sys.params.numerics.averaged_engine_steps_per_sample as usize;
        let h = sys.ts / steps as f64;
        let mut eng = Self {
            sys: sys.clone(),
            etd: integrator(sys, n, h, &[0.0; 5]),
            state,
            steps_per_tick: steps,
            t: 0.0,
            last: ElectrodeState::default(),
            contact,
            touching: false,
            lin_q: [0.0; 5],
            relin: Relinearizer::new(sys, n, h),
        };
        eng.touching = eng.enforce_contact();
        // linearize at the start (e.g. resting on a plate), not at the centre
        let q0: [f64; 5] = eng.state[0..5].try_into().unwrap_or_default();
        if eng.drift(&q0) > RELIN_REQUEST_DRIFT {
            eng.etd = integrator(sys, n, h, &q0);
            eng.lin_q = q0;
        }
        eng.last = eng.evaluate(&sys.trim_command());
        eng
    }

    fn evaluate(&self, u_c: &[f64; 4]) -> ElectrodeState {
        let mut ds = vec![0.0; self.state.len()];
        self.sys.averaged_derivative(&self.state, u_c, &mut ds)
    }

    /// The largest relative change of the elastances between q and the linearization point.
    fn drift(&self, q: &[f64; 5]) -> f64 {
        self.sys.geo.elastance_drift(q, &self.lin_q)
    }

    /// Keep the stiff electrical part linearized near the current q: past 1 % of elastance
    /// drift ask the worker for a new integrator and swap it in 25 ticks later; past 4 %
    /// (a disk moving fast) swap the one in flight in at once, waiting for the worker if it
    /// is late, or, with none in flight, hold the last one and ask (counted). Nothing is
    /// built or allocated on the tick, and every decision depends on the state and the tick
    /// count only, so lockstep runs stay bit-reproducible.
    fn maybe_relinearize(&mut self) {
        let q: [f64; 5] = self.state[0..5].try_into().unwrap_or_default();
        self.relin.ticks += 1;
        let ticks = self.relin.ticks;
        let drift = self.drift(&q);
        let urgent = drift > RELIN_URGENT_DRIFT;
        if let Some((at, q_req)) = self.relin.pending {
            if urgent || ticks >= at + RELIN_DELAY_TICKS {
                self.relin.pending = None;
                // `None`: the worker is gone (it panicked); the last linearization stays
                if let Some(next) = self.relin.take() {
                    self.swap(next, q_req);
                    self.relin.swapped += 1;
                    self.relin.urgent += u64::from(ticks < at + RELIN_DELAY_TICKS);
                }
                return;
            }
        }
        if drift > RELIN_REQUEST_DRIFT
            && self.relin.pending.is_none()
            && self.relin.request.try_send(Job::Build(q)).is_ok()
        {
            self.relin.pending = Some((ticks, q));
        }
        self.relin.held_ticks += u64::from(urgent);
    }

    /// Swap in a new integrator; the old one is freed by the worker.
    fn swap(&mut self, next: Etdrk4, q: [f64; 5]) {
        let old = std::mem::replace(&mut self.etd, next);
        if let Err(std::sync::mpsc::TrySendError::Full(Job::Free(b))) =
            self.relin.request.try_send(Job::Free(old))
        {
            drop(b);
        }
        self.lin_q = q;
    }

    /// What the re-linearization did so far.
    pub fn relinearizations(&self) -> Relinearizations {
        Relinearizations {
            swapped: self.relin.swapped,
            urgent: self.relin.urgent,
            held_ticks: self.relin.held_ticks,
        }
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

    /// The full state vector (98 states).
    pub fn state(&self) -> &[f64] {
        &self.state
    }
}

impl Engine for AveragedEngine {
    fn kind(&self) -> EngineKind {
        EngineKind::Averaged
    }

    fn step(&mut self, u_c: &[f64; 4]) {
        self.step_split(u_c, u_c, 0.0);
    }

    fn step_split(&mut self, first: &[f64; 4], second: &[f64; 4], frac: f64) {
        let switch = (frac * self.steps_per_tick as f64).round() as usize;
        self.maybe_relinearize();
        let sys = &self.sys;
        let mut calls = 0usize;
        let mut force_sum = [0.0; 4];
        let mut amp = [0.0f64; 8];
        let t_switch = self.t + switch as f64 * self.etd.step_size() - 1e-12;
        let mut f = |t: f64, s: &[f64], ds: &mut [f64]| {
            let u_c = if t < t_switch { first } else { second };
            let e = sys.averaged_derivative(s, u_c, ds);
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
        self.last = ElectrodeState {
            pair_force_n: force_sum.map(|v| v / n),
            electrode_v: amp,
        };
    }

    fn output(&self) -> PlantOutput {
        let zeta = self.sys.averaged_zeta(&self.state);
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
