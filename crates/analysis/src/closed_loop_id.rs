//! Closed-loop identification from recordings (docs/identification.md), as a pipeline:
//! each recording's samples as the estimator wants them ([`ticks_from_recording`]: the
//! applied input in the basis of the injection point, a held command replaced by the one
//! the plant held, untrusted samples marked), the indirect estimate of every block, the
//! state-space fit, and the comparison with the model of the recorded engine. `levsim
//! identify --closed-loop` and the Python package call [`identify_closed_loop`].
use std::collections::HashMap;

use crate::frf::{estimate, FrfError, FrfLayout, IdTick};
use crate::plant_id::{identify as identify_plant, IdOptions, InputBasis, PlantId};
use crate::plant_id_compare::{compare, Comparison};
use crate::plant_id_report::IdReport;
use levsim_control::config::ConfigError;
use levsim_control::controller::TELEMETRY_EXCITATION_SETTLING;
use levsim_control::excitation::{Excitation, ExcitationPlan, ExcitationSample, Point};
use levsim_control::feedthrough::FirTaps;
use levsim_engine::EngineKind;
use levsim_model::linearize::{averaged_sampled, carrier_sampled, SampledModel};
use levsim_model::params::{ParamError, Params};
use levsim_model::system::CoupledSystem;
use levsim_record::messages::{
    ControllerTelemetry, FLAG_COMMAND_CLAMPED, FLAG_COMMAND_HELD, FLAG_LEVITATION_LOST,
    FLAG_TOUCHDOWN, FLAG_TRIM_FALLBACK,
};
use levsim_record::reader::Recording;
use levsim_record::{recorded_meta, ATTACH_PLANT_CONFIG};

/// Why a closed-loop identification could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ClosedLoopIdError {
    #[error("no excitation in the recording: run the controller with an [excitation] section (or pass --excitation CONTROLLER.toml for a controller that publishes no telemetry)")]
    NoExcitation,
    #[error("{recording}: excited at {point:?}, the other recordings elsewhere; identify them separately")]
    MixedPoints { recording: String, point: Point },
    #[error("[excitation] is not enabled")]
    ExcitationDisabled,
    #[error("the recording has no {ATTACH_PLANT_CONFIG}: pass --config PLANT.toml to compare")]
    NoPlantConfig,
    #[error("no recording to identify from")]
    NoRecording,
    #[error(transparent)]
    Estimate(#[from] FrfError),
    #[error(transparent)]
    Params(#[from] ParamError),
    #[error(transparent)]
    Excitation(#[from] ConfigError),
}

/// How the samples of a recording were taken.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct SampleAccounting {
    pub samples: usize,
    /// Ticks whose command was missing and held by the plant: the input is the previous one.
    pub held_reconstructed: usize,
    /// Ticks that cannot be used (trim fallback, clamped command, no command, a disturbance
    /// pulse, touchdown or lost levitation, the last sample): their periods are dropped.
    pub untrusted: usize,
}

/// The excitation of one sample and its injection point: from a plan, or from the
/// controller's telemetry.
fn excitation_of(
    seq: u64,
    tel: Option<&ControllerTelemetry>,
    plan: Option<&(ExcitationPlan, Point)>,
) -> (ExcitationSample, Option<Point>) {
    if let Some((p, point)) = plan {
        return (p.at(seq), Some(*point));
    }
    match tel {
        Some(t) => (
            ExcitationSample {
                value_v: t.excitation_v,
                block: t.excitation_block,
                period_samples: t.excitation_period,
                settling: t.flags & TELEMETRY_EXCITATION_SETTLING != 0,
            },
            Point::from_code(t.excitation_point),
        ),
        None => (ExcitationSample::default(), None),
    }
}

/// The samples of one recording as the estimator wants them: the applied input in the
/// basis of the injection point (a held command replaced by the one the plant held), the
/// excitation, and which samples cannot be trusted.
pub fn ticks_from_recording(
    rec: &Recording,
    plan: Option<&(ExcitationPlan, Point)>,
    block_offset: u32,
) -> Result<(Vec<IdTick>, Point, SampleAccounting), ClosedLoopIdError> {
    let mut zeta = rec.zeta.clone();
    zeta.sort_by_key(|s| s.seq);
    let cmd: HashMap<u64, [f64; 4]> = rec.u.iter().map(|c| (c.seq, c.u)).collect();
    let tel: HashMap<u64, &ControllerTelemetry> =
        rec.controller.iter().map(|t| (t.seq, t)).collect();
    let mut point = None;
    let mut acc = SampleAccounting::default();
    let mut ticks = Vec::with_capacity(zeta.len());
    let mut applied: Option<[f64; 4]> = None;
    for (i, s) in zeta.iter().enumerate() {
        let t = tel.get(&s.seq).copied();
        let (ex, at) = excitation_of(s.seq, t, plan);
        point = point.or(at);
        // the flags of the next sample tell what the plant did with this tick's command
        let next = zeta
            .get(i + 1)
            .filter(|n| n.seq == s.seq + 1)
            .map(|n| n.flags);
        let mut valid = s.flags & (FLAG_TOUCHDOWN | FLAG_LEVITATION_LOST) == 0;
        let u = match next {
            Some(f) if f & FLAG_TRIM_FALLBACK != 0 || f & FLAG_COMMAND_CLAMPED != 0 => None,
            Some(f) if f & FLAG_COMMAND_HELD != 0 => {
                acc.held_reconstructed += 1;
                applied
            }
            Some(_) => cmd.get(&s.seq).copied(),
            None => None,
        };
        if let Some(t) = t {
            valid &= t.disturbance_v.iter().all(|d| *d == 0.0);
        }
        valid &= u.is_some();
        if !valid {
            acc.untrusted += 1;
        }
        applied = u.or(applied);
        ticks.push(IdTick {
            seq: s.seq,
            zeta_v: s.zeta,
            input_v: u.unwrap_or([0.0; 4]),
            r_v: ex.value_v,
            block: ex.block + block_offset,
            period: ex.period_samples,
            settling: ex.settling,
            valid,
        });
    }
    acc.samples = ticks.len();
    let Some(point) = point else {
        return Err(ClosedLoopIdError::NoExcitation);
    };
    let basis = basis_of(point);
    for t in &mut ticks {
        t.input_v = basis.input_of(&t.input_v);
    }
    Ok((ticks, point, acc))
}

/// The input basis of an injection point: the DAC, or the decoupled inputs.
pub fn basis_of(point: Point) -> InputBasis {
    match point {
        Point::Dac => InputBasis::Dac,
        _ => InputBasis::Decoupled,
    }
}

/// What a closed-loop identification is asked for, beside the recordings.
#[derive(Debug, Clone)]
pub struct ClosedLoopRequest {
    /// The plant parameters (the model to compare with, and the sample period); `None`:
    /// the first recording's attached plant configuration, if any.
    pub params: Option<Params>,
    /// The `[excitation]` that ran, for recordings whose controller published no excitation
    /// telemetry (a foreign controller).
    pub excitation: Option<Excitation>,
    /// The frozen-disk FIR that removes the feedthrough.
    pub feedthrough: Option<FirTaps>,
    /// Highest line of the parametric fit (Hz), and the largest model order tried.
    pub fit_max_hz: f64,
    pub max_order: usize,
    /// Compare with the model of the recorded engine's formulation.
    pub compare_model: bool,
}

impl Default for ClosedLoopRequest {
    fn default() -> Self {
        let id = IdOptions::default();
        Self {
            params: None,
            excitation: None,
            feedthrough: None,
            fit_max_hz: id.fit_max_hz,
            max_order: id.max_order,
            compare_model: false,
        }
    }
}

/// A closed-loop identification: the injection point, how each recording's samples were
/// taken, the identified plant, and (when asked) the model and the comparison with it.
pub struct ClosedLoopId {
    pub point: Point,
    /// The engine the (first) recording was made with: its formulation is the model's.
    pub engine: EngineKind,
    pub samples: Vec<SampleAccounting>,
    pub id: PlantId,
    pub fit_max_hz: f64,
    pub model: Option<ModelRef>,
    pub comparison: Option<Comparison>,
}

/// The identification as `id.json` holds it: the recordings, the injection point, how
/// their samples were taken, the identified plant and, when asked, the comparison.
#[derive(serde::Serialize)]
pub struct ClosedLoopReport<'a> {
    pub recordings: Vec<String>,
    pub point: Point,
    pub engine: &'static str,
    pub samples: &'a [SampleAccounting],
    #[serde(flatten)]
    pub id: IdReport<'a>,
    pub comparison: Option<&'a Comparison>,
}

impl ClosedLoopId {
    /// The report of this identification from the named recordings.
    pub fn report(&self, recordings: Vec<String>) -> ClosedLoopReport<'_> {
        ClosedLoopReport {
            recordings,
            point: self.point,
            engine: self.engine.name(),
            samples: &self.samples,
            id: IdReport::new(&self.id),
            comparison: self.comparison.as_ref(),
        }
    }
}

/// Identifies the plant from `recordings` (named for the errors) of excited closed-loop
/// runs: one estimate over the blocks of all of them.
pub fn identify_closed_loop(
    recordings: &[(String, Recording)],
    req: &ClosedLoopRequest,
) -> Result<ClosedLoopId, ClosedLoopIdError> {
    let first = recordings.first().map(|(_, r)| r);
    let params = match (
        &req.params,
        first.and_then(|r| r.attachment_text(ATTACH_PLANT_CONFIG)),
    ) {
        (Some(p), _) => Some(p.clone()),
        (None, Some(text)) => Some(Params::from_toml_str(text, ATTACH_PLANT_CONFIG)?),
        (None, None) => None,
    };
    let ts = params
        .as_ref()
        .map_or_else(|| Params::default().ts_s(), Params::ts_s);
    let plan = match &req.excitation {
        Some(ex) if !ex.enabled => return Err(ClosedLoopIdError::ExcitationDisabled),
        Some(ex) => {
            ex.check_sampling(ts)?;
            Some((ExcitationPlan::new(ex, ts), ex.point))
        }
        None => None,
    };
    let (all, point, samples) = all_ticks(recordings, plan.as_ref())?;
    let basis = basis_of(point);
    let est = estimate(&all, &layout_of(&all, basis), ts)?;
    let opts = IdOptions {
        basis,
        feedthrough: req.feedthrough.clone(),
        fit_max_hz: req.fit_max_hz,
        max_order: req.max_order,
        ..IdOptions::default()
    };
    let id = identify_plant(est, &opts);
    let engine = recorded_engine(first);
    let model = match (&params, req.compare_model) {
        (Some(p), true) => Some(ModelRef::new(p, engine)?),
        (None, true) => return Err(ClosedLoopIdError::NoPlantConfig),
        _ => None,
    };
    let comparison = model
        .as_ref()
        .map(|m| compare(&id, &m.plant, &m.ft, &m.sys));
    Ok(ClosedLoopId {
        point,
        engine,
        samples,
        id,
        fit_max_hz: opts.fit_max_hz,
        model,
        comparison,
    })
}

/// The samples of every recording, their blocks numbered on from the previous recording's,
/// all excited at one point.
fn all_ticks(
    recordings: &[(String, Recording)],
    plan: Option<&(ExcitationPlan, Point)>,
) -> Result<(Vec<IdTick>, Point, Vec<SampleAccounting>), ClosedLoopIdError> {
    let mut all: Vec<IdTick> = Vec::new();
    let mut accounts = Vec::new();
    let mut point: Option<Point> = None;
    for (name, rec) in recordings {
        let offset = all.iter().map(|t| t.block + 1).max().unwrap_or(0);
        let (ticks, p, acc) = ticks_from_recording(rec, plan, offset)?;
        if point.is_some_and(|q| basis_of(q) != basis_of(p)) {
            return Err(ClosedLoopIdError::MixedPoints {
                recording: name.clone(),
                point: p,
            });
        }
        point = Some(p);
        all.extend(ticks);
        accounts.push(acc);
    }
    let point = point.ok_or(ClosedLoopIdError::NoRecording)?;
    Ok((all, point, accounts))
}

/// The estimator's layout: the basis's inputs, and the reference channels ever excited.
fn layout_of(ticks: &[IdTick], basis: InputBasis) -> FrfLayout {
    let mut r_channels = [false; 4];
    for t in ticks {
        for (c, v) in t.r_v.iter().enumerate() {
            r_channels[c] |= *v != 0.0;
        }
    }
    FrfLayout {
        inputs: basis.inputs(),
        r_channels,
    }
}

/// The model an identification is compared with.
pub struct ModelRef {
    pub sys: CoupledSystem,
    pub plant: SampledModel,
    pub ft: SampledModel,
}

impl ModelRef {
    /// The linearization of the engine's formulation: the averaged engine integrates the
    /// carrier-averaged equations, the others the carrier-level ones.
    pub fn new(params: &Params, engine: EngineKind) -> Result<Self, ParamError> {
        let sys = CoupledSystem::new(params)?;
        let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
        let (plant, ft) = match engine {
            EngineKind::Averaged => (averaged_sampled(&sys, false), averaged_sampled(&sys, true)),
            _ => (
                carrier_sampled(&sys, steps, false),
                carrier_sampled(&sys, steps, true),
            ),
        };
        Ok(ModelRef { plant, ft, sys })
    }
}

/// The engine a recording was made with (carrier-level when it does not say).
pub fn recorded_engine(rec: Option<&Recording>) -> EngineKind {
    rec.and_then(|r| recorded_meta(r, "engine"))
        .and_then(EngineKind::from_name)
        .unwrap_or(EngineKind::Carrier)
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_record::messages::{ActuatorCommand, SensorSample};

    /// Ten samples of a block with period 5; the commands are u = seq.
    fn recording(flags: &[(u64, u32)], missing_zeta: &[u64]) -> Recording {
        let mut rec = Recording::default();
        for k in 0..10u64 {
            let f = flags
                .iter()
                .find(|(s, _)| *s == k)
                .map(|(_, f)| *f)
                .unwrap_or(0);
            if !missing_zeta.contains(&k) {
                rec.zeta.push(SensorSample {
                    seq: k,
                    t_ns: k * 200_000,
                    zeta: [k as f64; 6],
                    flags: f,
                });
            }
            rec.u.push(ActuatorCommand {
                seq: k,
                u: [k as f64; 4],
            });
            rec.controller.push(ControllerTelemetry {
                seq: k,
                excitation_v: [1.0, 0.0, 0.0, 0.0],
                excitation_point: Point::Dac.code(),
                excitation_period: 5,
                ..Default::default()
            });
        }
        rec
    }

    #[test]
    fn held_commands_are_replaced_by_what_the_plant_held() {
        // ζ[4] says the command for tick 3 was missing: the plant held tick 2's
        let (t, point, acc) =
            ticks_from_recording(&recording(&[(4, FLAG_COMMAND_HELD)], &[]), None, 0).unwrap();
        assert_eq!(point, Point::Dac);
        assert_eq!(acc.held_reconstructed, 1);
        assert_eq!(t[3].input_v, [2.0; 4]);
        assert!(t[3].valid && t[4].valid);
        assert_eq!(t[4].input_v, [4.0; 4]);
        // the last sample has no successor to say what happened to its command
        assert!(!t[9].valid);
        assert_eq!(acc.untrusted, 1);
    }

    #[test]
    fn trim_fallback_clamping_and_gaps_are_not_trusted() {
        let rec = recording(&[(2, FLAG_TRIM_FALLBACK), (7, FLAG_COMMAND_CLAMPED)], &[]);
        let (t, _, _) = ticks_from_recording(&rec, None, 0).unwrap();
        assert!(!t[1].valid, "the trim was applied, not the command");
        assert!(!t[6].valid, "the command was clamped");
        assert!(t[0].valid && t[2].valid && t[5].valid);
        // a missing ζ sample: its predecessor's fate is unknown and the seq has a gap
        let (t, _, _) = ticks_from_recording(&recording(&[], &[3]), None, 0).unwrap();
        assert!(!t[2].valid);
        assert_eq!(t[3].seq, 4);
    }

    #[test]
    fn a_recording_without_excitation_says_so() {
        let mut rec = recording(&[], &[]);
        rec.controller.clear();
        let e = ticks_from_recording(&rec, None, 0).unwrap_err().to_string();
        assert!(e.contains("no excitation"), "{e}");
    }
}
