//! Plant and controller in one process, in lockstep: the deterministic reference for the
//! IPC runs and the in-process batch benchmark.
use levsim_control::config::ControllerConfig;
use levsim_control::controller::Controller;
use levsim_control::state_space::StateSpaceError;
use levsim_engine::{Engine, PlantOutput};
use levsim_model::system::CoupledSystem;

pub use levsim_control::setup::controller_setup;

/// One recorded tick of an in-process run.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    pub out: PlantOutput,
    pub u: [f64; 4],
}

/// Run `ticks` closed-loop samples: ζ[k] → u[k] → step.
pub fn run_closed_loop(engine: &mut dyn Engine, ctrl: &mut Controller, ticks: u64) -> Vec<Tick> {
    let mut log = Vec::with_capacity(ticks as usize);
    for k in 0..ticks {
        let out = engine.output();
        let (u, _) = ctrl.step(k, &out.zeta);
        engine.step(&u);
        log.push(Tick { out, u });
    }
    log
}

/// The controller of `cfg` for a system, its canceller's taps from the model.
pub fn default_controller(
    sys: &CoupledSystem,
    cfg: &ControllerConfig,
) -> Result<Controller, StateSpaceError> {
    let (trim, taps) = controller_setup(sys, cfg.feedthrough.model_taps);
    Controller::new(cfg, trim, &taps)
}
