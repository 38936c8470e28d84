//! Grey-box calibration (`levsim calibrate`, docs/calibration.md): the physical parameters,
//! named by their TOML keys, that make the model's frequency response match a closed-loop
//! identification at its reliable lines, by weighted nonlinear least squares
//! (Levenberg–Marquardt, the `levenberg-marquardt` crate) in bounded, scaled coordinates,
//! with finite-difference Jacobians computed on every core.
use crate::calibrate_data::{usable, Target};
use crate::calibrate_model::{ModelSpec, RigModel};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use levsim_model::param_keys::{KeyError, ParamKey, SetError};
use levsim_model::params::Params;
use levsim_model::ranges::Range;
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use rayon::prelude::*;

/// A parameter's fit coordinate x (0 at the start value) and its physical value p(x): the
/// map keeps a positive parameter positive and a bounded one inside its interval (the ranges
/// [`Params::validate`] allows); a step past a positive parameter's upper sanity bound is
/// refused by the validation, and the solver rejects it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Coordinate {
    /// p = p₀ eˣ (positive parameters): x is the relative change, ln(p/p₀).
    Log { p0: f64 },
    /// p = lo + (hi − lo) σ(x + logit((p₀ − lo)/(hi − lo))) (an open interval).
    Logistic { lo: f64, hi: f64, y0: f64 },
    /// p = h tanh(s x / h + atanh(p₀/h)) (symmetric ranges; s is the unit of x: |p₀|, or
    /// 2 % of h, e.g. 1 % of gain or 10 mrad of phase for the transduction mismatch).
    Tanh { h: f64, s: f64, y0: f64 },
    /// p = p₀ + s x (no range).
    Linear { p0: f64, s: f64 },
}

impl Coordinate {
    /// The coordinate of a parameter starting at `p0` in `range`.
    pub fn new(p0: f64, range: Option<Range>) -> Self {
        let unit = |p0: f64, fallback: f64| if p0 != 0.0 { p0.abs() } else { fallback };
        match range {
            Some(Range::Positive { .. }) if p0 > 0.0 => Coordinate::Log { p0 },
            Some(Range::Coupling) => {
                let (lo, hi) = (0.0, 1.0);
                let u = ((p0 - lo) / (hi - lo)).clamp(1e-12, 1.0 - 1e-12);
                Coordinate::Logistic {
                    lo,
                    hi,
                    y0: (u / (1.0 - u)).ln(),
                }
            }
            Some(Range::Bounded { hi: h }) | Some(Range::Open { hi: h }) => Coordinate::Tanh {
                h,
                s: unit(p0, 0.02 * h),
                y0: (p0 / h).clamp(-1.0 + 1e-12, 1.0 - 1e-12).atanh(),
            },
            _ => Coordinate::Linear {
                p0,
                s: unit(p0, 1.0),
            },
        }
    }

    /// p(x).
    pub fn value(self, x: f64) -> f64 {
        match self {
            Coordinate::Log { p0 } => p0 * x.exp(),
            Coordinate::Logistic { lo, hi, y0 } => lo + (hi - lo) / (1.0 + (-(x + y0)).exp()),
            Coordinate::Tanh { h, s, y0 } => h * (s * x / h + y0).tanh(),
            Coordinate::Linear { p0, s } => p0 + s * x,
        }
    }

    /// dp/dx at x.
    pub fn slope(self, x: f64) -> f64 {
        match self {
            Coordinate::Log { p0 } => p0 * x.exp(),
            Coordinate::Logistic { lo, hi, y0 } => {
                let e = 1.0 / (1.0 + (-(x + y0)).exp());
                (hi - lo) * e * (1.0 - e)
            }
            Coordinate::Tanh { h, s, y0 } => s / (s * x / h + y0).cosh().powi(2),
            Coordinate::Linear { s, .. } => s,
        }
    }

    /// The unit of an additive parameter (its coordinate's s; 1 for the others).
    pub fn unit(self) -> f64 {
        match self {
            Coordinate::Tanh { s, .. } | Coordinate::Linear { s, .. } => s,
            _ => 1.0,
        }
    }

    /// Whether the parameter's natural unit is relative (ln p) rather than additive.
    pub fn relative(self) -> bool {
        !matches!(self, Coordinate::Tanh { .. })
            && !matches!(self, Coordinate::Linear { p0, .. } if p0 == 0.0)
    }
}

/// One fitted parameter.
#[derive(Debug, Clone)]
pub struct FitParam {
    pub key: ParamKey,
    pub start: f64,
    pub coord: Coordinate,
}

/// Why a calibration cannot run.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error(transparent)]
    Key(#[from] KeyError),
    #[error("the start model cannot be evaluated: {0}")]
    Start(SetError),
    #[error("nothing to fit: name the parameters with --fit KEY,…")]
    NoParameters,
    #[error("`{0}` is named twice")]
    Twice(String),
    #[error("{values} data values for {params} parameters: too few to fit")]
    TooFewValues { values: usize, params: usize },
}

/// What is fitted, to what, from where.
pub struct Calibration<'a> {
    pub start: &'a Params,
    pub params: Vec<FitParam>,
    pub target: &'a Target,
    pub spec: ModelSpec,
}

/// Relative step of the forward differences, in fit coordinates.
const FD_STEP: f64 = 1e-5;
/// A residual that rejects a step into invalid parameters (its norm exceeds any real one).
const REJECTED: f64 = 1e150;

impl<'a> Calibration<'a> {
    /// The parameters `keys` (arrays expand to their entries) of `start`, to fit `target`.
    pub fn new(
        start: &'a Params,
        keys: &[String],
        target: &'a Target,
    ) -> Result<Self, CalibrateError> {
        let mut params: Vec<FitParam> = vec![];
        for k in keys {
            for key in ParamKey::parse(k)?.expand(start)? {
                if params.iter().any(|p| p.key == key) {
                    return Err(CalibrateError::Twice(key.to_string()));
                }
                let p0 = key.value_in(start)?;
                params.push(FitParam {
                    coord: Coordinate::new(p0, key.range()),
                    start: p0,
                    key,
                });
            }
        }
        if params.is_empty() {
            return Err(CalibrateError::NoParameters);
        }
        let values = target.values();
        if values <= params.len() {
            return Err(CalibrateError::TooFewValues {
                values,
                params: params.len(),
            });
        }
        let spec = ModelSpec {
            engine: target.engine,
            basis: target.basis,
            response: target.response,
        };
        let c = Calibration {
            start,
            params,
            target,
            spec,
        };
        c.at(&DVector::zeros(c.params.len()))
            .map_err(CalibrateError::Start)?;
        Ok(c)
    }

    /// The parameters at fit coordinates `x`.
    pub fn at(&self, x: &DVector<f64>) -> Result<Params, SetError> {
        let mut p = self.start.clone();
        for (f, xi) in self.params.iter().zip(x.iter()) {
            p = f.key.set_in(&p, f.coord.value(*xi))?;
        }
        Ok(p)
    }

    /// The physical values at `x`.
    pub fn values_at(&self, x: &DVector<f64>) -> Vec<f64> {
        self.params
            .iter()
            .zip(x.iter())
            .map(|(f, xi)| f.coord.value(*xi))
            .collect()
    }

    /// The weighted residuals (model − identified) / (σ/√2), real and imaginary parts of
    /// every element with a usable σ at every line; `None` if the parameters are invalid or
    /// the model cannot be built (its trim unreachable).
    pub fn residuals(&self, x: &DVector<f64>) -> Option<DVector<f64>> {
        let p = self.at(x).ok()?;
        let rig = RigModel::new(
            &p,
            self.spec.engine,
            self.spec.response.removes_feedthrough(),
        )
        .ok()?;
        let model = rig.response(&self.spec, &self.target.freq_hz);
        let mut r = Vec::with_capacity(self.target.values());
        for ((m, g), s) in model.iter().zip(&self.target.g).zip(&self.target.sigma) {
            for ((mv, gv), sv) in m.iter().zip(g.iter()).zip(s.iter()) {
                if usable(*sv) {
                    let w = std::f64::consts::SQRT_2 / sv;
                    r.push((mv.re - gv.re) * w);
                    r.push((mv.im - gv.im) * w);
                }
            }
        }
        r.iter()
            .all(|v| v.is_finite())
            .then(|| DVector::from_vec(r))
    }

    /// The Jacobian ∂r/∂x at `x` (whose residuals are `r0`), by forward differences, one
    /// column per core at a time; a column whose forward step is invalid steps backward.
    pub fn jacobian(&self, x: &DVector<f64>, r0: &DVector<f64>) -> Option<DMatrix<f64>> {
        let cols: Vec<Option<DVector<f64>>> = (0..self.params.len())
            .into_par_iter()
            .map(|k| {
                let h = FD_STEP * x[k].abs().max(1.0);
                [h, -h].into_iter().find_map(|step| {
                    let mut xs = x.clone();
                    xs[k] += step;
                    self.residuals(&xs).map(|r| (r - r0) / step)
                })
            })
            .collect();
        let cols: Option<Vec<DVector<f64>>> = cols.into_iter().collect();
        Some(DMatrix::from_columns(&cols?))
    }
}

/// The fit's state for the Levenberg–Marquardt solver: the coordinates and their residuals.
struct Problem<'c, 'a> {
    cal: &'c Calibration<'a>,
    x: DVector<f64>,
    r: Option<DVector<f64>>,
    m: usize,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_, '_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
        self.r = self.cal.residuals(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        // a step into invalid parameters is a step the solver rejects, not the end
        Some(
            self.r
                .clone()
                .unwrap_or_else(|| DVector::from_element(self.m, REJECTED)),
        )
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        self.cal.jacobian(&self.x, self.r.as_ref()?)
    }
}

/// The solution: coordinates, residuals and Jacobian there, and how the solver ended.
pub struct Solution {
    pub x: DVector<f64>,
    pub residuals: DVector<f64>,
    pub jacobian: DMatrix<f64>,
    pub start_chi2: f64,
    pub evaluations: usize,
    pub termination: String,
}

/// Why the fit has no solution.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("the model cannot be evaluated at the start values")]
    Start,
    #[error("the fit ended at parameters the model cannot be evaluated at ({0})")]
    End(String),
}

/// Runs Levenberg–Marquardt from the start values, with at most `patience` × (n + 1)
/// evaluations of the residuals.
pub fn fit(cal: &Calibration, patience: usize) -> Result<Solution, FitError> {
    let n = cal.params.len();
    let x0 = DVector::zeros(n);
    let r0 = cal.residuals(&x0).ok_or(FitError::Start)?;
    let start_chi2 = r0.norm_squared();
    let problem = Problem {
        cal,
        m: r0.len(),
        x: x0,
        r: Some(r0),
    };
    let (done, report) = LevenbergMarquardt::new()
        .with_patience(patience)
        .minimize(problem);
    let termination = format!("{:?}", report.termination);
    let r = done.r.ok_or_else(|| FitError::End(termination.clone()))?;
    let jacobian = cal
        .jacobian(&done.x, &r)
        .ok_or_else(|| FitError::End(termination.clone()))?;
    Ok(Solution {
        x: done.x,
        residuals: r,
        jacobian,
        start_chi2,
        evaluations: report.number_of_evaluations,
        termination,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each coordinate starts at p₀, its slope is dp/dx, and no x takes a positive parameter
    /// to zero or a bounded one out of its interval.
    #[test]
    fn coordinates_start_at_the_value_and_keep_it_in_range() {
        let cases = [
            (134e-6, Some(Range::Positive { hi: 1.0 })),
            (0.997, Some(Range::Coupling)),
            (0.01, Some(Range::Bounded { hi: 0.5 })),
            (0.0, Some(Range::Open { hi: 0.5 })),
            (-3.0, None),
        ];
        for (p0, range) in cases {
            let c = Coordinate::new(p0, range);
            assert!(
                (c.value(0.0) - p0).abs() <= 1e-12 * p0.abs().max(1.0),
                "{c:?}"
            );
            for x in [-0.3, 0.0, 0.2] {
                let h = 1e-6;
                let fd = (c.value(x + h) - c.value(x - h)) / (2.0 * h);
                assert!(
                    (fd - c.slope(x)).abs() <= 1e-6 * fd.abs().max(1e-12),
                    "{c:?} at {x}"
                );
            }
            if let Some(r) = range {
                let (lo, hi) = match r {
                    Range::Positive { .. } => (f64::MIN_POSITIVE, f64::INFINITY),
                    _ => r.interval(),
                };
                for x in [-30.0, -5.0, 5.0, 30.0] {
                    let v = c.value(x);
                    assert!(
                        v >= lo && v <= hi,
                        "{c:?}: p({x}) = {v} outside [{lo}, {hi}]"
                    );
                }
            }
        }
    }
}
