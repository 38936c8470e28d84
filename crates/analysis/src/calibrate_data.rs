//! What a calibration fits: the reliable lines of a closed-loop identification, from the
//! `id.json` that `levsim identify --closed-loop` wrote or from an identification just made
//! (docs/calibration.md, "The data").
use crate::calibrate_model::Response;
use crate::closed_loop_id::ClosedLoopId;
use crate::plant_id::{Frf, InputBasis};
use levsim_engine::EngineKind;
use nalgebra::{Complex, DMatrix};
use serde::Deserialize;

type C64 = Complex<f64>;

/// The identified response at the lines the fit uses, with each element's σ.
#[derive(Debug, Clone)]
pub struct Target {
    pub basis: InputBasis,
    pub response: Response,
    /// The engine the recording was made with (its formulation is the model's).
    pub engine: EngineKind,
    pub recordings: Vec<String>,
    pub freq_hz: Vec<f64>,
    pub g: Vec<DMatrix<C64>>,
    /// σ of |ĝ − g| per element (NaN or 0: not used).
    pub sigma: Vec<DMatrix<f64>>,
    /// Lines in the identification, and reliable ones left out above `max_hz`.
    pub lines_total: usize,
    pub lines_above_max: usize,
}

/// Why the identification cannot be calibrated against.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: not an identification (levsim identify --closed-loop -o ID.json): {message}")]
    Parse { path: String, message: String },
    #[error("the identification has no {0} (identify with --feedthrough FIR.json to remove P_ft)")]
    NoResponse(&'static str),
    #[error("the identification's engine `{0}` is not one of sampled, averaged, carrier")]
    Engine(String),
    #[error("{0} reliable lines below {1} Hz: too few to fit")]
    TooFew(usize, f64),
}

#[derive(Deserialize)]
struct MatIn {
    re: Vec<Vec<f64>>,
    im: Vec<Vec<f64>>,
    sigma: Option<Vec<Vec<Option<f64>>>>,
}

#[derive(Deserialize)]
struct LineIn {
    freq_hz: f64,
    reliable: bool,
    plant: MatIn,
    decoupled: MatIn,
    plant_mech: Option<MatIn>,
    decoupled_mech: Option<MatIn>,
}

#[derive(Deserialize)]
struct IdIn {
    #[serde(default)]
    recordings: Vec<String>,
    input_basis: InputBasis,
    /// Identifications written before the engine was recorded: carrier-level.
    engine: Option<String>,
    lines: Vec<LineIn>,
}

fn complex(m: &MatIn) -> DMatrix<C64> {
    let (r, c) = (m.re.len(), m.re.first().map_or(0, Vec::len));
    DMatrix::from_fn(r, c, |i, j| {
        let at = |v: &Vec<Vec<f64>>| v.get(i).and_then(|row| row.get(j)).copied();
        C64::new(at(&m.re).unwrap_or(f64::NAN), at(&m.im).unwrap_or(f64::NAN))
    })
}

fn sigma(m: &MatIn, rows: usize, cols: usize) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |i, j| {
        m.sigma
            .as_ref()
            .and_then(|s| s.get(i).and_then(|row| row.get(j)).copied().flatten())
            .unwrap_or(f64::NAN)
    })
}

/// Keeps the lines that are reliable and at most `max_hz`.
fn select(
    mut t: Target,
    lines: Vec<(f64, bool, DMatrix<C64>, DMatrix<f64>)>,
    max_hz: f64,
) -> Result<Target, DataError> {
    t.lines_total = lines.len();
    for (f, reliable, g, s) in lines {
        if !reliable {
            continue;
        }
        if f > max_hz {
            t.lines_above_max += 1;
            continue;
        }
        t.freq_hz.push(f);
        t.g.push(g);
        t.sigma.push(s);
    }
    if t.freq_hz.len() < 2 {
        return Err(DataError::TooFew(t.freq_hz.len(), max_hz));
    }
    for (g, s) in t.g.iter().zip(t.sigma.iter_mut()) {
        floor_sigma(g, s);
    }
    Ok(t)
}

/// The resolution of a line, relative to its largest element. The σ of a noise-free
/// identification is round-off (1e-16 and below): weighted by it, the model's own numerical
/// error (trim, Magnus linearization) would dominate the residuals and the finite-difference
/// Jacobian (docs/calibration.md, "Weights").
pub const SIGMA_FLOOR_REL: f64 = 1e-4;

/// σ ← √(σ² + (SIGMA_FLOOR_REL · max|g|)²) for every element with a σ.
fn floor_sigma(g: &DMatrix<C64>, s: &mut DMatrix<f64>) {
    let floor = SIGMA_FLOOR_REL * g.iter().map(|v| v.norm()).fold(0.0, f64::max);
    for v in s.iter_mut().filter(|v| v.is_finite() && **v >= 0.0) {
        *v = v.hypot(floor);
    }
}

fn empty(basis: InputBasis, response: Response, engine: EngineKind) -> Target {
    Target {
        basis,
        response,
        engine,
        recordings: vec![],
        freq_hz: vec![],
        g: vec![],
        sigma: vec![],
        lines_total: 0,
        lines_above_max: 0,
    }
}

impl Target {
    /// The `response` of an `id.json` text (named `path` in errors), reliable lines up to
    /// `max_hz`; `engine` overrides the one the identification names.
    pub fn from_json(
        text: &str,
        path: &str,
        response: Response,
        engine: Option<EngineKind>,
        max_hz: f64,
    ) -> Result<Target, DataError> {
        let id: IdIn = serde_json::from_str(text).map_err(|e| DataError::Parse {
            path: path.to_string(),
            message: e.to_string(),
        })?;
        let named = match &id.engine {
            Some(n) => EngineKind::from_name(n).ok_or_else(|| DataError::Engine(n.clone()))?,
            None => EngineKind::Carrier,
        };
        let mut t = empty(id.input_basis, response, engine.unwrap_or(named));
        t.recordings = id.recordings;
        let mut lines = vec![];
        for l in &id.lines {
            let m = match response {
                Response::Plant => Some(&l.plant),
                Response::Decoupled => Some(&l.decoupled),
                Response::PlantMech => l.plant_mech.as_ref(),
                Response::DecoupledMech => l.decoupled_mech.as_ref(),
            }
            .ok_or(DataError::NoResponse(response.name()))?;
            let g = complex(m);
            let s = sigma(m, g.nrows(), g.ncols());
            lines.push((l.freq_hz, l.reliable, g, s));
        }
        select(t, lines, max_hz)
    }

    /// The `response` of an identification just made from `recordings`.
    pub fn from_identification(
        cl: &ClosedLoopId,
        recordings: Vec<String>,
        response: Response,
        engine: Option<EngineKind>,
        max_hz: f64,
    ) -> Result<Target, DataError> {
        let id = &cl.id;
        let frf: &Frf = match response {
            Response::Plant => Some(&id.plant),
            Response::Decoupled => Some(&id.decoupled),
            Response::PlantMech => id.plant_mech.as_ref(),
            Response::DecoupledMech => id.decoupled_mech.as_ref(),
        }
        .ok_or(DataError::NoResponse(response.name()))?;
        let mut t = empty(id.basis, response, engine.unwrap_or(cl.engine));
        t.recordings = recordings;
        let lines = (0..frf.freq_hz.len())
            .map(|i| {
                (
                    frf.freq_hz[i],
                    id.unreliable[i].is_empty(),
                    frf.g[i].clone(),
                    frf.sigma[i].clone(),
                )
            })
            .collect();
        select(t, lines, max_hz)
    }

    /// The number of real values the fit uses (two per element with a usable σ).
    pub fn values(&self) -> usize {
        self.sigma
            .iter()
            .map(|s| 2 * s.iter().filter(|v| usable(**v)).count())
            .sum()
    }
}

/// A σ the fit can weight by.
pub fn usable(sigma: f64) -> bool {
    sigma.is_finite() && sigma > 0.0
}
