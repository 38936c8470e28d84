//! What a calibration's solution says (docs/calibration.md, "Uncertainty and
//! identifiability"): χ² per degree of freedom, each parameter's σ from the Jacobian, their
//! correlations, and the directions of parameter space the data do not determine.
//!
//! The Jacobian is taken per *unit* of each parameter: a relative change (ln p) for the
//! positive ones, 1 % of gain or 10 mrad of phase for the transduction mismatch. A direction
//! (a singular vector of that Jacobian) is not determined when its σ exceeds
//! [`WEAK_SIGMA_UNITS`] units: 10 % relative, 0.1 % of gain, 1 mrad.
use crate::calibrate::{Calibration, Solution};
use crate::calibrate_data::usable;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::Serialize;

/// Above this σ (in units of the parameters) a direction is not determined by the data.
pub const WEAK_SIGMA_UNITS: f64 = 0.1;
/// Above this |correlation| two parameters are reported as not separated.
pub const CORRELATED: f64 = 0.95;
/// Singular values below this fraction of the largest are numerically zero.
const RANK_EPS: f64 = 1e-12;

/// One fitted parameter's result.
#[derive(Debug, Clone, Serialize)]
pub struct ParamResult {
    pub key: String,
    pub start: f64,
    pub value: f64,
    /// σ (null: not determined at all).
    pub sigma: Option<f64>,
    /// The unit of the parameter in the identifiability analysis.
    pub unit: f64,
    pub relative_unit: bool,
    /// Not part of a direction the data do not determine.
    pub identifiable: bool,
}

/// A combination of parameters: Σ coefficient · Δ(parameter in its unit).
#[derive(Debug, Clone, Serialize)]
pub struct Combination {
    pub terms: Vec<(String, f64)>,
    /// σ of the combination, in units.
    pub sigma_units: f64,
}

/// Two parameters the data do not separate: their correlation, and the combination the
/// data do determine.
#[derive(Debug, Clone, Serialize)]
pub struct Pair {
    pub a: String,
    pub b: String,
    pub correlation: f64,
    pub determined: Combination,
}

/// The statistics of a solution.
#[derive(Debug, Clone, Serialize)]
pub struct FitStats {
    pub chi2: f64,
    pub dof: usize,
    pub chi2_per_dof: f64,
    pub start_chi2_per_dof: f64,
    /// √max(1, χ²/ν): the factor the σ's carry (a misfit beyond the data's noise widens them).
    pub sigma_scale: f64,
    pub params: Vec<ParamResult>,
    pub correlation: Vec<Vec<f64>>,
    /// The singular values of the unit-scaled Jacobian, largest first, with their directions.
    pub directions: Vec<(f64, Combination)>,
    pub not_determined: Vec<Combination>,
    pub not_separated: Vec<Pair>,
    /// Per line: RMS and largest |residual| in σ.
    pub line_rms_sigma: Vec<f64>,
    pub line_max_sigma: Vec<f64>,
}

fn combination(keys: &[String], v: &[f64], sigma_units: f64) -> Combination {
    let big = v.iter().map(|c| c.abs()).fold(0.0, f64::max);
    Combination {
        terms: keys
            .iter()
            .zip(v)
            .filter(|(_, c)| c.abs() >= 0.1 * big)
            .map(|(k, c)| (k.clone(), *c))
            .collect(),
        sigma_units,
    }
}

/// The statistics of `sol`, a solution of `cal`.
pub fn stats(cal: &Calibration, sol: &Solution) -> FitStats {
    let n = cal.params.len();
    let values = cal.values_at(&sol.x);
    let keys: Vec<String> = cal.params.iter().map(|p| p.key.to_string()).collect();
    let (units, relative): (Vec<f64>, Vec<bool>) = cal
        .params
        .iter()
        .zip(&values)
        .map(|(p, v)| {
            let rel = p.coord.relative();
            (if rel { v.abs() } else { p.coord.unit() }, rel)
        })
        .unzip();
    // ∂r/∂(unit) = ∂r/∂x · (dx/dp) · unit
    let mut ju = sol.jacobian.clone();
    for k in 0..n {
        let f = units[k] / cal.params[k].coord.slope(sol.x[k]);
        ju.column_mut(k).scale_mut(f);
    }
    let chi2 = sol.residuals.norm_squared();
    let m = sol.residuals.len();
    let dof = m.saturating_sub(n).max(1);
    let scale = (chi2 / dof as f64).max(1.0).sqrt();
    let svd = ju.svd(false, true);
    let v_t = svd.v_t.unwrap_or_else(|| DMatrix::identity(n, n));
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let s_max = order.first().map_or(0.0, |&i| svd.singular_values[i]);
    let mut cov = DMatrix::zeros(n, n);
    let mut loose = vec![false; n];
    let mut directions = vec![];
    let mut not_determined = vec![];
    for &i in &order {
        let s = svd.singular_values[i];
        let v: Vec<f64> = v_t.row(i).iter().copied().collect();
        let sigma_units = if s > RANK_EPS * s_max {
            scale / s
        } else {
            f64::INFINITY
        };
        let c = combination(&keys, &v, sigma_units);
        if sigma_units > WEAK_SIGMA_UNITS {
            for (k, vk) in v.iter().enumerate() {
                loose[k] |= vk.abs() >= 0.3;
            }
            not_determined.push(c.clone());
        }
        if sigma_units.is_finite() {
            let vv = DVector::from_vec(v);
            cov += &vv * vv.transpose() * sigma_units.powi(2);
        } else {
            for (k, vk) in v.iter().enumerate() {
                if vk.abs() >= 0.1 {
                    cov[(k, k)] = f64::INFINITY;
                }
            }
        }
        directions.push((s / scale, c));
    }
    let params = (0..n)
        .map(|k| ParamResult {
            key: keys[k].clone(),
            start: cal.params[k].start,
            value: values[k],
            sigma: cov[(k, k)]
                .is_finite()
                .then(|| units[k] * cov[(k, k)].sqrt()),
            unit: units[k],
            relative_unit: relative[k],
            identifiable: !loose[k] && cov[(k, k)].is_finite(),
        })
        .collect();
    let correlation: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt())
                .collect()
        })
        .collect();
    let not_separated = pairs(&keys, &cov, &correlation);
    let (line_rms_sigma, line_max_sigma) = per_line(cal, &sol.residuals);
    FitStats {
        chi2,
        dof,
        chi2_per_dof: chi2 / dof as f64,
        start_chi2_per_dof: sol.start_chi2 / dof as f64,
        sigma_scale: scale,
        params,
        correlation,
        directions,
        not_determined,
        not_separated,
        line_rms_sigma,
        line_max_sigma,
    }
}

/// Pairs correlated beyond [`CORRELATED`], with the combination of least variance.
fn pairs(keys: &[String], cov: &DMatrix<f64>, corr: &[Vec<f64>]) -> Vec<Pair> {
    let n = keys.len();
    let mut out = vec![];
    for i in 0..n {
        for j in i + 1..n {
            let rho = corr[i][j];
            if rho.is_nan() || rho.abs() <= CORRELATED {
                continue;
            }
            let sub = nalgebra::Matrix2::new(cov[(i, i)], cov[(i, j)], cov[(j, i)], cov[(j, j)]);
            let e = SymmetricEigen::new(sub);
            let k = if e.eigenvalues[0] <= e.eigenvalues[1] {
                0
            } else {
                1
            };
            let w = e.eigenvectors.column(k);
            let norm = if w[0] != 0.0 { w[0] } else { 1.0 };
            out.push(Pair {
                a: keys[i].clone(),
                b: keys[j].clone(),
                correlation: rho,
                determined: Combination {
                    terms: vec![(keys[i].clone(), 1.0), (keys[j].clone(), w[1] / norm)],
                    sigma_units: e.eigenvalues[k].max(0.0).sqrt() / norm.abs(),
                },
            });
        }
    }
    out
}

/// RMS and largest |residual| of each line, in σ (the residuals are σ/√2-weighted per real
/// part: |Δ|/σ of an element is the root of the sum of its two squares over 2).
fn per_line(cal: &Calibration, r: &DVector<f64>) -> (Vec<f64>, Vec<f64>) {
    let mut at = 0;
    let mut rms = vec![];
    let mut max = vec![];
    for s in &cal.target.sigma {
        let k = s.iter().filter(|v| usable(**v)).count();
        let mut sum = 0.0;
        let mut big: f64 = 0.0;
        for e in 0..k {
            let (a, b) = (r[at + 2 * e], r[at + 2 * e + 1]);
            let z2 = (a * a + b * b) / 2.0;
            sum += z2;
            big = big.max(z2.sqrt());
        }
        at += 2 * k;
        rms.push(if k > 0 {
            (sum / k as f64).sqrt()
        } else {
            f64::NAN
        });
        max.push(big);
    }
    (rms, max)
}
