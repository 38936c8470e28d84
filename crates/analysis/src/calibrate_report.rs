//! A calibration run end to end and what it writes (`levsim calibrate`,
//! docs/calibration.md): the fit, its statistics, the calibrated model's unstable poles and
//! responses, the report (JSON and printed) and the calibrated plant TOML.
use crate::calibrate::{fit, Calibration, FitError};
use crate::calibrate_model::RigModel;
use crate::calibrate_stats::{stats, Combination, FitStats, CORRELATED, WEAK_SIGMA_UNITS};
use crate::labelled_eigenvalues;
use crate::plant_id_report::{mat, MatOut};
use levsim_model::params::Params;
use nalgebra::{Complex, DMatrix};
use serde::Serialize;

type C64 = Complex<f64>;

/// What a calibration found.
pub struct Outcome {
    pub stats: FitStats,
    pub calibrated: Params,
    pub evaluations: usize,
    pub termination: String,
    /// |s| of the unstable poles (rad/s), smallest first, of the start and calibrated models.
    pub unstable_start: Vec<f64>,
    pub unstable_calibrated: Vec<f64>,
    /// The responses at the fitted lines.
    pub start_model: Vec<DMatrix<C64>>,
    pub calibrated_model: Vec<DMatrix<C64>>,
}

/// The rig model of `p`, its unstable poles' |s| (smallest first) and its response at the
/// target's lines.
fn evaluate(cal: &Calibration, p: &Params) -> Result<(Vec<f64>, Vec<DMatrix<C64>>), FitError> {
    let rig = RigModel::new(p, cal.spec.engine, cal.spec.response.removes_feedthrough())
        .map_err(|e| FitError::End(e.to_string()))?;
    let mut unstable: Vec<f64> = labelled_eigenvalues(&rig.plant, &rig.sys)
        .iter()
        .filter(|e| e.re > 0.0)
        .map(|e| e.re.hypot(e.im))
        .collect();
    unstable.sort_by(f64::total_cmp);
    Ok((unstable, rig.response(&cal.spec, &cal.target.freq_hz)))
}

/// Fits `cal` (at most `patience` × (n + 1) evaluations) and describes the result.
pub fn calibrate(cal: &Calibration, patience: usize) -> Result<Outcome, FitError> {
    let sol = fit(cal, patience)?;
    let stats = stats(cal, &sol);
    let calibrated = cal.at(&sol.x).map_err(|e| FitError::End(e.to_string()))?;
    let (unstable_start, start_model) = evaluate(cal, cal.start)?;
    let (unstable_calibrated, calibrated_model) = evaluate(cal, &calibrated)?;
    Ok(Outcome {
        stats,
        calibrated,
        evaluations: sol.evaluations,
        termination: sol.termination,
        unstable_start,
        unstable_calibrated,
        start_model,
        calibrated_model,
    })
}

/// The report as `levsim calibrate --json` prints it.
#[derive(Serialize)]
pub struct CalibrationReport<'a> {
    pub recordings: &'a [String],
    pub engine: &'static str,
    pub response: &'static str,
    pub lines_used: usize,
    pub lines_total: usize,
    pub values: usize,
    #[serde(flatten)]
    pub stats: &'a FitStats,
    pub freq_hz: &'a [f64],
    pub unstable_rad_s_start: &'a [f64],
    pub unstable_rad_s_calibrated: &'a [f64],
    pub evaluations: usize,
    pub termination: &'a str,
    /// The identified response (with σ, floored) and the two models' at the fitted lines.
    pub identified: Vec<MatOut>,
    pub model_start: Vec<MatOut>,
    pub model_calibrated: Vec<MatOut>,
    /// The thresholds of the identifiability analysis.
    pub weak_sigma_units: f64,
    pub correlated_above: f64,
    pub sigma_floor_rel: f64,
}

impl Outcome {
    pub fn report<'a>(&'a self, cal: &'a Calibration) -> CalibrationReport<'a> {
        let t = cal.target;
        CalibrationReport {
            recordings: &t.recordings,
            engine: t.engine.name(),
            response: t.response.name(),
            lines_used: t.freq_hz.len(),
            lines_total: t.lines_total,
            values: t.values(),
            stats: &self.stats,
            freq_hz: &t.freq_hz,
            unstable_rad_s_start: &self.unstable_start,
            unstable_rad_s_calibrated: &self.unstable_calibrated,
            evaluations: self.evaluations,
            termination: &self.termination,
            identified: t
                .g
                .iter()
                .zip(&t.sigma)
                .map(|(g, s)| mat(g, Some(s)))
                .collect(),
            model_start: self.start_model.iter().map(|g| mat(g, None)).collect(),
            model_calibrated: self.calibrated_model.iter().map(|g| mat(g, None)).collect(),
            weak_sigma_units: WEAK_SIGMA_UNITS,
            sigma_floor_rel: crate::calibrate_data::SIGMA_FLOOR_REL,
            correlated_above: CORRELATED,
        }
    }
}

fn combination_text(c: &Combination) -> String {
    let terms: Vec<String> = c
        .terms
        .iter()
        .map(|(k, v)| format!("{v:+.3}·Δ{k}"))
        .collect();
    let sigma = if c.sigma_units.is_finite() {
        format!("σ {:.3e} units", c.sigma_units)
    } else {
        "no information".to_string()
    };
    format!("{} ({sigma})", terms.join(" "))
}

/// The printed summary.
pub fn summary(cal: &Calibration, o: &Outcome) -> String {
    let s = &o.stats;
    let t = cal.target;
    let mut out = format!(
        "calibrated {} parameters to the {} at {} reliable lines ({} values, {} engine): χ²/ν {:.4} (start {:.4}, ν = {}), {} evaluations, {}\n",
        s.params.len(),
        t.response.name(),
        t.freq_hz.len(),
        t.values(),
        t.engine.name(),
        s.chi2_per_dof,
        s.start_chi2_per_dof,
        s.dof,
        o.evaluations,
        o.termination
    );
    if s.sigma_scale > 1.0 {
        out += &format!(
            "  σ below widened by √(χ²/ν) = {:.3}: the model misses the data by more than their noise\n",
            s.sigma_scale
        );
    }
    for p in &s.params {
        let sigma = match p.sigma {
            Some(v) if p.value != 0.0 => format!("± {v:.4e} ({:.3} %)", 100.0 * v / p.value.abs()),
            Some(v) => format!("± {v:.4e}"),
            None => "± (not determined)".to_string(),
        };
        out += &format!(
            "  {:<40} {:>14.7e} {sigma}   start {:.7e}{}\n",
            p.key,
            p.value,
            p.start,
            if p.identifiable {
                ""
            } else {
                "   NOT IDENTIFIABLE"
            }
        );
    }
    for c in &s.not_determined {
        out += &format!("  not determined by the data: {}\n", combination_text(c));
    }
    for p in &s.not_separated {
        out += &format!(
            "  not separated: {} and {} (correlation {:+.4}); the data determine {}\n",
            p.a,
            p.b,
            p.correlation,
            combination_text(&p.determined)
        );
    }
    let poles = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    out += &format!(
        "  unstable poles (rad/s): start {}; calibrated {}\n",
        poles(&o.unstable_start),
        poles(&o.unstable_calibrated)
    );
    let worst = s.line_max_sigma.iter().copied().fold(0.0, f64::max);
    out += &format!("  largest residual {worst:.2} σ\n");
    out
}

/// The calibrated plant TOML: the full parameter set (every command reads it), headed by
/// the fit's provenance and results as comments.
pub fn plant_toml(cal: &Calibration, o: &Outcome, id_source: &str) -> Result<String, String> {
    let body = toml::to_string(&o.calibrated).map_err(|e| e.to_string())?;
    let t = cal.target;
    let mut head = format!(
        "# Calibrated by `levsim calibrate` (docs/calibration.md) from {id_source}\n# recordings: {}\n# fitted: the {} at {} reliable lines ({} values) with the {} engine's model; χ²/ν = {:.4} (start {:.4})\n",
        if t.recordings.is_empty() { "(not named)".to_string() } else { t.recordings.join(", ") },
        t.response.name(),
        t.freq_hz.len(),
        t.values(),
        t.engine.name(),
        o.stats.chi2_per_dof,
        o.stats.start_chi2_per_dof
    );
    for p in &o.stats.params {
        let sigma = p
            .sigma
            .map_or("not determined".to_string(), |v| format!("± {v:e}"));
        head += &format!(
            "#   {} = {:e} {sigma} (start {:e}){}\n",
            p.key,
            p.value,
            p.start,
            if p.identifiable {
                ""
            } else {
                ", not identifiable"
            }
        );
    }
    Ok(format!("{head}\n{body}"))
}
