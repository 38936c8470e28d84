//! `levsim tune`: fixed-structure robust tuning of the reference loops (the role MATLAB's
//! `systune`/`hinfstruct` play; Apkarian & Noll, "Nonsmooth H∞ synthesis", IEEE TAC 51(1),
//! 2006, is the anchor). The parameters of [`tune_structure`](super::tune_structure) are
//! chosen by CMA-ES (the `cmaes` crate, derivative-free, its population evaluated on all
//! cores) from several seeded starts to maximize the [`Goal`] over a [`PlantSet`]; the
//! first start is the given controller, the others random perturbations of it.
use serde::Serialize;

use super::tune_objective::{Evaluation, Goal, PlantSet};
use super::tune_structure::{Coordinates, LoopParameters};
use levsim_base::rng::{mix, Rng};
use levsim_control::config::ControllerConfig;

/// What to tune and how long.
#[derive(Debug, Clone, Serialize)]
pub struct TuneOptions {
    pub goal: Goal,
    /// Keep every controller pole strictly stable (the tilt pole in the left half plane).
    pub stable: bool,
    /// Tune a lead/lag in the lateral loops too.
    pub lateral: bool,
    /// Independent CMA-ES starts and the function evaluations of each.
    pub starts: usize,
    pub evaluations: usize,
    /// Seeds the starts' perturbations and the CMA-ES samplers.
    pub seed: u64,
    /// CMA-ES initial step size in θ (ln of the parameters).
    pub step: f64,
}

/// Why tuning could not start.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    #[error("the controller to start from is not of the reference loops' form (G_z a first-order lag; G_φ = G_θ a lead, a notch and a zero/pole pair; G_y = −G_x); `levsim tune` tunes that structure")]
    NotReferenceForm,
    #[error("cannot start CMA-ES: {0}")]
    Optimizer(String),
}

/// One start's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct StartResult {
    pub seed: u64,
    pub objective: f64,
    pub evaluations: usize,
    pub parameters: LoopParameters,
}

/// The tuned design and how it compares with the start.
#[derive(Debug, Clone, Serialize)]
pub struct TuneResult {
    pub options: TuneOptions,
    pub plants: usize,
    pub before: Evaluation,
    pub before_objective: f64,
    pub after: Evaluation,
    pub after_objective: f64,
    pub parameters: LoopParameters,
    pub starts: Vec<StartResult>,
    #[serde(skip)]
    pub controller: ControllerConfig,
}

/// Tunes the loops of `start` on `plants`; `progress` is called after each evaluation.
pub fn tune(
    start: &ControllerConfig,
    plants: &PlantSet,
    opts: &TuneOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<TuneResult, TuneError> {
    let p0 = LoopParameters::of(&start.loops).ok_or(TuneError::NotReferenceForm)?;
    let coords = Coordinates {
        stable: opts.stable,
        lateral: opts.lateral,
    };
    let theta0 = coords.theta(&p0);
    // each coordinate within ±7 (a factor of 1100) of the start: the search stays among
    // realizable loops and the closed-loop matrices finite
    let clamp = |theta: &[f64]| -> Vec<f64> {
        theta
            .iter()
            .zip(&theta0)
            .map(|(t, t0)| t.clamp(t0 - 7.0, t0 + 7.0))
            .collect()
    };
    let value = |theta: &[f64]| -> f64 {
        let e = plants.evaluate(&coords.parameters(&clamp(theta)).loops());
        opts.goal.objective(&e)
    };
    let mut starts = Vec::with_capacity(opts.starts);
    for k in 0..opts.starts.max(1) {
        let seed = mix(opts.seed, k as u64);
        let mut rng = Rng::new(seed);
        let from: Vec<f64> = theta0
            .iter()
            .map(|t| {
                if k == 0 {
                    *t
                } else {
                    t + opts.step * rng.normal()
                }
            })
            .collect();
        let f = |x: &cmaes::DVector<f64>| {
            let v = -value(x.as_slice());
            progress();
            v
        };
        let mut es = cmaes::CMAESOptions::new(from.clone(), opts.step)
            .seed(seed)
            .max_function_evals(opts.evaluations)
            .build(f)
            .map_err(|e| TuneError::Optimizer(format!("{e:?}")))?;
        let done = es.run_parallel();
        let evaluations = es.function_evals();
        let (theta, objective) = done.overall_best.map_or((from, f64::NEG_INFINITY), |b| {
            (b.point.iter().copied().collect(), -b.value)
        });
        starts.push(StartResult {
            seed,
            objective,
            evaluations,
            parameters: coords.parameters(&clamp(&theta)),
        });
    }
    let best = starts
        .iter()
        .max_by(|a, b| a.objective.total_cmp(&b.objective))
        .map(|s| s.parameters)
        .unwrap_or(p0);
    let before = plants.evaluate(&start.loops);
    let after = plants.evaluate(&best.loops());
    Ok(TuneResult {
        options: opts.clone(),
        plants: plants.len(),
        before_objective: opts.goal.objective(&before),
        before,
        after_objective: opts.goal.objective(&after),
        after,
        parameters: best,
        starts,
        controller: best.controller(start),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tune_objective::PlantSetSpec;
    use levsim_control::closed_loop::MimoController;
    use levsim_model::params::Params;

    fn small_set() -> PlantSet {
        let spec = PlantSetSpec::first(1, 3, &levsim_model::uncertainty::default_tolerances(), 80);
        PlantSet::new(&Params::default(), &spec).expect("plants")
    }

    fn options(stable: bool) -> TuneOptions {
        TuneOptions {
            goal: Goal {
                target_input: 0.7,
                target_output: 0.4,
                max_effort: f64::INFINITY,
                max_radius: 1.0 - 1e-9,
            },
            stable,
            lateral: stable,
            starts: 2,
            evaluations: 40,
            seed: 11,
            step: 0.3,
        }
    }

    /// The same seed gives the same design; the design is no worse than the start (the
    /// first start begins there) and, on this set, better.
    #[test]
    fn tuning_is_deterministic_for_a_seed_and_improves_the_objective() {
        let set = small_set();
        let start = ControllerConfig::default();
        let opts = options(false);
        let a = tune(&start, &set, &opts, &|| {}).expect("tune");
        let b = tune(&start, &set, &opts, &|| {}).expect("tune");
        assert_eq!(
            serde_json::to_string(&a.parameters).unwrap(),
            serde_json::to_string(&b.parameters).unwrap()
        );
        assert!(
            a.after_objective > a.before_objective,
            "{} → {}",
            a.before_objective,
            a.after_objective
        );
        assert_eq!(a.starts.len(), 2);
        assert!(a.starts.iter().all(|s| s.evaluations >= 40));
    }

    /// With `stable`, every controller pole of the result lies strictly inside the unit circle.
    #[test]
    fn a_stable_tuning_returns_a_stable_controller() {
        let set = small_set();
        let r = tune(&ControllerConfig::default(), &set, &options(true), &|| {}).expect("tune");
        let k = MimoController::new(&r.controller.loops, set.ts());
        let radius = k.poles().iter().map(|p| p.norm()).fold(0.0, f64::max);
        assert!(radius < 1.0, "largest controller pole |z| = {radius}");
        assert!(r.parameters.tilt_pole_rad_s < 0.0);
        assert!(r.parameters.lateral.is_some());
    }
}
