//! An identification against a plant model (`levsim identify --closed-loop --compare-model`):
//! the model's response at the identified lines, the per-channel relative errors, the share
//! of model values inside the ±3σ band, and the pole errors (docs/identification.md).
use super::plant_id::{Frf, InputBasis, PlantId};
use super::{labelled_eigenvalues, Eigen};
use levsim_base::numerics::{discrete_response, SingularResponse};
use levsim_control::decoupling::m_matrix;
use levsim_model::linearize::SampledModel;
use levsim_model::system::CoupledSystem;
use nalgebra::{Complex, DMatrix};
use serde::Serialize;
use std::f64::consts::PI;

type C64 = Complex<f64>;

/// Errors of one response (plant ζ/u or decoupled) against the model.
#[derive(Debug, Clone, Serialize)]
pub struct ResponseErrors {
    /// ‖P̂ − P‖₂ / ‖P‖₂ at each line.
    pub line_rel_error: Vec<f64>,
    pub max_line_rel_error: f64,
    /// Per element: the largest |P̂ − P| / |P| over the lines, for elements at least 1e-3 of
    /// their row's largest (null: an element too small to compare relatively).
    pub element_max_rel_error: Vec<Vec<Option<f64>>>,
    /// Share of (line, element) values with |P̂ − P| ≤ 3σ (among those with a finite σ > 0).
    pub within_3sigma: f64,
    pub compared_values: usize,
}

/// A model pole and the nearest identified one.
#[derive(Debug, Clone, Serialize)]
pub struct PoleMatch {
    pub kind: &'static str,
    pub label: String,
    pub model: [f64; 2],
    pub identified: Option<[f64; 2]>,
    pub identified_sigma: Option<[f64; 2]>,
    /// |s_id − s| / |s|.
    pub rel_error: Option<f64>,
    /// (|s_id| − |s|) / |s|.
    pub freq_rel_error: Option<f64>,
}

/// The comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub plant: ResponseErrors,
    pub decoupled: ResponseErrors,
    pub plant_mech: Option<ResponseErrors>,
    pub poles: Vec<PoleMatch>,
}

/// The model's ζ/u in the identification's basis (6 × inputs) at ω.
pub fn model_plant(model: &SampledModel, basis: InputBasis, omega: f64) -> DMatrix<C64> {
    discrete_response(&model.phi, &model.gamma, &model.c, omega, model.ts)
        .unwrap_or_else(SingularResponse::unbounded)
        * basis.from_dac()
}

fn errors(id: &Frf, model: &dyn Fn(f64) -> DMatrix<C64>) -> ResponseErrors {
    let mut line_rel_error = vec![];
    let (mut inside, mut counted) = (0usize, 0usize);
    let (rows, cols) = id.g.first().map(|g| g.shape()).unwrap_or((0, 0));
    let mut elem = vec![vec![Some(0.0f64); cols]; rows];
    for ((f, g), s) in id.freq_hz.iter().zip(&id.g).zip(&id.sigma) {
        let p = model(2.0 * PI * f);
        let d = g - &p;
        let pn = p.clone().singular_values().max();
        line_rel_error.push(d.clone().singular_values().max() / pn);
        for i in 0..rows {
            let row_max = (0..cols).map(|j| p[(i, j)].norm()).fold(0.0, f64::max);
            for j in 0..cols {
                let (dv, pv, sv) = (d[(i, j)].norm(), p[(i, j)].norm(), s[(i, j)]);
                if pv >= 1e-3 * row_max && pv > 0.0 {
                    if let Some(e) = elem[i][j].as_mut() {
                        *e = e.max(dv / pv);
                    }
                } else {
                    elem[i][j] = None;
                }
                if sv.is_finite() && sv > 0.0 {
                    counted += 1;
                    if dv <= 3.0 * sv {
                        inside += 1;
                    }
                }
            }
        }
    }
    ResponseErrors {
        max_line_rel_error: line_rel_error.iter().copied().fold(0.0, f64::max),
        line_rel_error,
        element_max_rel_error: elem,
        within_3sigma: if counted > 0 {
            inside as f64 / counted as f64
        } else {
            f64::NAN
        },
        compared_values: counted,
    }
}

/// The model's unstable poles and lightly damped pairs (damping < 0.3) below `top_hz`.
pub fn model_poles(plant: &SampledModel, sys: &CoupledSystem, top_hz: f64) -> Vec<Eigen> {
    labelled_eigenvalues(plant, sys)
        .into_iter()
        .filter(|e| e.freq_hz() <= top_hz && (e.re > 0.0 || (e.im > 0.0 && e.damping() < 0.3)))
        .collect()
}

/// Compare an identification with the model `plant` (P) and `ft` (P_ft) of `sys`.
pub fn compare(
    id: &PlantId,
    plant: &SampledModel,
    ft: &SampledModel,
    sys: &CoupledSystem,
) -> Comparison {
    let b = id.basis;
    let m = m_matrix().map(|v| C64::new(v, 0.0));
    let to_dec = b.to_decoupled();
    let p = |w: f64| model_plant(plant, b, w);
    let dec = |w: f64| &m * model_plant(plant, b, w) * &to_dec;
    let mech = |w: f64| model_plant(plant, b, w) - model_plant(ft, b, w);
    let top_hz = id.parametric.as_ref().map(|p| p.band_hz[1]).unwrap_or(0.0);
    let poles = match_poles(id, &model_poles(plant, sys, top_hz));
    Comparison {
        plant: errors(&id.plant, &p),
        decoupled: errors(&id.decoupled, &dec),
        plant_mech: id.plant_mech.as_ref().map(|f| errors(f, &mech)),
        poles,
    }
}

/// Each model pole with an identified pole of the same kind, one to one, closest pairs first.
fn match_poles(id: &PlantId, model: &[Eigen]) -> Vec<PoleMatch> {
    let kind = |e: &Eigen| {
        if e.re > 0.0 {
            "unstable"
        } else {
            "lightly_damped"
        }
    };
    // each listed pole, and the conjugate of a complex one (a nearly repeated real pair may
    // be identified as a complex pair)
    let ident: Vec<(&super::plant_id::Pole, f64)> = id
        .parametric
        .as_ref()
        .map(|p| {
            p.poles
                .iter()
                .flat_map(|q| {
                    let conj = (q.im > 0.0).then_some((q, -1.0));
                    std::iter::once((q, 1.0)).chain(conj)
                })
                .collect()
        })
        .unwrap_or_default();
    let mut pairs: Vec<(f64, usize, usize)> = vec![];
    for (i, e) in model.iter().enumerate() {
        for (j, (q, sign)) in ident.iter().enumerate() {
            if q.kind == kind(e) {
                let d = (C64::new(q.re, sign * q.im) - C64::new(e.re, e.im)).norm();
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut assigned: Vec<Option<usize>> = vec![None; model.len()];
    let mut taken = vec![false; ident.len()];
    for (_, i, j) in pairs {
        if assigned[i].is_none() && !taken[j] {
            assigned[i] = Some(j);
            taken[j] = true;
        }
    }
    model
        .iter()
        .zip(assigned)
        .map(|(e, a)| {
            let s = C64::new(e.re, e.im);
            let found = a.map(|j| ident[j]);
            let q = found.map(|(q, sign)| C64::new(q.re, sign * q.im));
            let found = found.map(|(q, _)| q);
            PoleMatch {
                kind: kind(e),
                label: e.label.clone(),
                model: [e.re, e.im],
                identified: q.map(|q| [q.re, q.im]),
                identified_sigma: found.map(|q| [q.sigma_re, q.sigma_im]),
                rel_error: q.map(|q| (q - s).norm() / s.norm()),
                freq_rel_error: q.map(|q| (q.norm() - s.norm()) / s.norm()),
            }
        })
        .collect()
}
