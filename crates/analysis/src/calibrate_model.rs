//! The model a calibration fits (docs/calibration.md): the frequency response of the plant
//! a rig with these parameters is, as the closed-loop identification measured it. The
//! linearization of the recorded engine's formulation (the one `levsim identify
//! --compare-model` compares with), of the system seen through the rig's transduction
//! mismatch (demodulator gain and phase errors in the sampled model, DAC gain errors on
//! Γ's columns), in the identification's input basis and response.
use crate::plant_id::InputBasis;
use levsim_base::numerics::{discrete_response, SingularResponse};
use levsim_control::decoupling::m_matrix;
use levsim_engine::realism::mismatched_system;
use levsim_engine::EngineKind;
use levsim_model::linearize::{averaged_sampled, carrier_sampled, SampledModel};
use levsim_model::params::{ParamError, Params};
use levsim_model::system::CoupledSystem;
use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

type C64 = Complex<f64>;

/// Which identified response a calibration fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Response {
    /// ζ/u in the identification's input basis (6 × inputs), feedthrough included.
    Plant,
    /// M P N (5 × 3), the decoupled plant of Fig. 7.
    Decoupled,
    /// P − P_ft, the feedthrough removed by the measured frozen-disk FIR.
    PlantMech,
    /// M (P − P_ft) N.
    DecoupledMech,
}

impl Response {
    /// Every response, in `--response`'s order, with its name there.
    pub const ALL: [(Response, &'static str); 4] = [
        (Response::Plant, "plant"),
        (Response::Decoupled, "decoupled"),
        (Response::PlantMech, "plant-mech"),
        (Response::DecoupledMech, "decoupled-mech"),
    ];

    /// The response `--response NAME` names.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().find(|(_, n)| *n == name).map(|(r, _)| *r)
    }

    /// What it is, in the report.
    pub fn name(self) -> &'static str {
        match self {
            Response::Plant => "plant ζ/u",
            Response::Decoupled => "decoupled M P N",
            Response::PlantMech => "P − P_ft",
            Response::DecoupledMech => "M (P − P_ft) N",
        }
    }

    /// Whether the measured feedthrough was removed from the data (the model removes P_ft).
    pub fn removes_feedthrough(self) -> bool {
        matches!(self, Response::PlantMech | Response::DecoupledMech)
    }

    fn decoupled(self) -> bool {
        matches!(self, Response::Decoupled | Response::DecoupledMech)
    }
}

/// What the model must match: the engine's formulation, the input basis, the response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelSpec {
    pub engine: EngineKind,
    pub basis: InputBasis,
    pub response: Response,
}

/// The sampled models of a rig with `params`: P and P_ft of its mismatched system, the DAC
/// gain errors on Γ's columns, and the (nominal) system.
pub struct RigModel {
    pub sys: CoupledSystem,
    pub plant: SampledModel,
    pub ft: SampledModel,
}

impl RigModel {
    pub fn new(params: &Params, engine: EngineKind, with_ft: bool) -> Result<Self, ParamError> {
        let sys = CoupledSystem::new(params)?;
        let m = &params.realism.mismatch;
        let rig = mismatched_system(&sys, m);
        let steps = params.numerics.magnus_steps_per_carrier as usize;
        let linearize = |frozen: bool| {
            let mut s = match engine {
                EngineKind::Averaged => averaged_sampled(&rig, frozen),
                _ => carrier_sampled(&rig, steps, frozen),
            };
            for j in 0..4 {
                s.gamma.column_mut(j).scale_mut(1.0 + m.u_gain[j]);
            }
            s
        };
        let plant = linearize(false);
        let ft = if with_ft {
            linearize(true)
        } else {
            plant.clone()
        };
        Ok(RigModel { sys, plant, ft })
    }

    /// ζ/u (6 × 4) of the plant, or of P_ft, at ω (rad/s).
    fn dac_response(model: &SampledModel, omega: f64) -> DMatrix<C64> {
        discrete_response(&model.phi, &model.gamma, &model.c, omega, model.ts)
            .unwrap_or_else(SingularResponse::unbounded)
    }

    /// The response `spec` at `freq_hz`, one matrix per line.
    pub fn response(&self, spec: &ModelSpec, freq_hz: &[f64]) -> Vec<DMatrix<C64>> {
        let (from_dac, to_dec) = (spec.basis.from_dac(), spec.basis.to_decoupled());
        let m = m_matrix().map(|v| C64::new(v, 0.0));
        freq_hz
            .iter()
            .map(|f| {
                let w = 2.0 * PI * f;
                let mut p = Self::dac_response(&self.plant, w);
                if spec.response.removes_feedthrough() {
                    p -= Self::dac_response(&self.ft, w);
                }
                let p = p * &from_dac;
                if spec.response.decoupled() {
                    &m * p * &to_dec
                } else {
                    p
                }
            })
            .collect()
    }
}

/// The response of the rig with `params` (see [`RigModel`]).
pub fn model_response(
    params: &Params,
    spec: &ModelSpec,
    freq_hz: &[f64],
) -> Result<Vec<DMatrix<C64>>, ParamError> {
    let rig = RigModel::new(params, spec.engine, spec.response.removes_feedthrough())?;
    Ok(rig.response(spec, freq_hz))
}
