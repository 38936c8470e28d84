//! The plant process's lockstep tick without the process: the same engine (with realism and
//! contact), fault injector, levitation check and command accounting as `levsim-plant
//! --lockstep` ([`PlantCore`]), driven by calls instead of ports. The Python package steps
//! it; a run of it with the reference controller is the lockstep IPC run, bit for bit.
use super::plant_core::{Answer, CommandPolicy, PlantCore};
use super::policy::{MissingPolicy, TickError};
use levsim_engine::levitation::LevitationMonitor;
use levsim_engine::{EngineKind, Initial, PlantOutput};
use levsim_faults::injector::Injector;
use levsim_model::params::Params;
use levsim_model::system::CoupledSystem;
use levsim_record::messages::{ActuatorCommand, SensorSample, TruthSample};

/// A lockstep plant in this process.
pub struct PlantSim {
    core: PlantCore,
    ts_s: f64,
    seq: u64,
    /// The sample of tick `seq` (and the engine's output behind it), awaiting its command.
    pending: Option<(SensorSample, PlantOutput)>,
    /// The command applied over the previous tick (V).
    last_applied_v: [f64; 4],
}

impl PlantSim {
    /// The plant of `params` on `engine` from `initial` (`seed` replaces the realism seed).
    pub fn new(
        params: &Params,
        engine: EngineKind,
        initial: &Initial,
        seed: Option<u64>,
    ) -> Result<Self, TickError> {
        let mut params = params.clone();
        if let Some(s) = seed {
            params.realism.seed = s;
        }
        if initial.rest && engine == EngineKind::Sampled {
            return Err(TickError::RestNeedsNonlinear);
        }
        let sys = CoupledSystem::new(&params)?;
        let ts_ns = (sys.ts * 1e9).round() as u64;
        let core = PlantCore::new(
            levsim_engine::build(engine, &sys, initial),
            Injector::new(&params.faults, sys.ts, params.realism.seed),
            LevitationMonitor::new(sys.geo, engine == EngineKind::Sampled, initial.rest),
            CommandPolicy {
                engine,
                lockstep: true,
                on_missing: MissingPolicy::Hold,
                liveness_timeout_s: f64::INFINITY,
            },
            sys.trim_command(),
            ts_ns,
        );
        Ok(PlantSim {
            core,
            ts_s: sys.ts,
            seq: 0,
            pending: None,
            last_applied_v: sys.trim_command(),
        })
    }

    /// Sample period (s).
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The current sample ζ[k] (taken once per tick, as the plant publishes it).
    pub fn sample(&mut self) -> Result<SensorSample, TickError> {
        Ok(self.pending()?.0)
    }

    fn pending(&mut self) -> Result<(SensorSample, PlantOutput), TickError> {
        if let Some(p) = self.pending {
            return Ok(p);
        }
        let out = self.core.sample(self.seq)?;
        let flags = self.core.flags(&out, false, false);
        let p = (self.core.sensor_sample(self.seq, &out, flags), out);
        self.pending = Some(p);
        Ok(p)
    }

    /// Apply `u` (total DAC voltages, V) over tick k and advance to k + 1; returns the truth
    /// of tick k (the command actually applied included).
    pub fn step(&mut self, u: [f64; 4]) -> Result<TruthSample, TickError> {
        let (s, out) = self.pending()?;
        let cmd = ActuatorCommand { seq: s.seq, u };
        self.core.take_answer(Answer::Got(cmd, 0), s.seq, 0)?;
        let (u_apply, truth) = self.core.apply(s.seq, &out, s.flags);
        let _ = self.core.integrate(&u_apply);
        self.pending = None;
        self.seq += 1;
        self.last_applied_v = u_apply;
        Ok(truth)
    }

    /// The truth at the current sample, with the command applied over the previous tick.
    pub fn truth(&mut self) -> Result<TruthSample, TickError> {
        let (s, out) = self.pending()?;
        Ok(TruthSample {
            seq: s.seq,
            t_ns: s.t_ns,
            q: out.q,
            q_dot: out.q_dot,
            electrode_amplitude_v: out.electrode_amplitude_v,
            pair_force_n: out.pair_force_n,
            u_applied_v: self.last_applied_v,
            flags: s.flags,
        })
    }

    /// Ticks stepped so far.
    pub fn seq(&self) -> u64 {
        self.seq
    }
}
