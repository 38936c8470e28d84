//! `levsim calibrate`: the named physical parameters fitted to a closed-loop identification
//! (`levsim_analysis::calibrate`; docs/calibration.md): the arguments, the data (an
//! `id.json`, or recordings identified first), the files written and the report.
use anyhow::{bail, Context, Result};
use levsim_analysis::calibrate::Calibration;
use levsim_analysis::calibrate_data::Target;
use levsim_analysis::calibrate_model::{Response, RigModel};
use levsim_analysis::calibrate_report::{calibrate, plant_toml, summary, Outcome};
use levsim_analysis::plant_id::InputBasis;
use levsim_engine::EngineKind;
use levsim_model::params::Params;
use std::path::{Path, PathBuf};

use super::emit;
use super::identify::{identify_recordings, ClosedLoopArgs};

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// The identification to fit (`levsim identify --closed-loop -o ID.json`).
    #[arg(
        value_name = "ID.json",
        required_unless_present = "recording",
        conflicts_with = "recording"
    )]
    pub identification: Option<PathBuf>,
    /// Identify the plant from these recordings of excited closed-loop runs first (the
    /// options of `levsim identify --closed-loop` apply).
    #[arg(long, value_name = "REC.mcap", num_args = 1..)]
    pub recording: Vec<PathBuf>,
    #[command(flatten)]
    pub id: ClosedLoopArgs,
    /// --recording: use what is intact of a damaged recording instead of refusing it.
    #[arg(long, requires = "recording")]
    pub allow_damaged: bool,
    /// --recording: also write the identification (JSON) to this file.
    #[arg(long, value_name = "ID.json", requires = "recording")]
    pub save_id: Option<PathBuf>,
    /// The start model (plant TOML; default: levsim's default plant). Every parameter not
    /// fitted keeps its value from here.
    #[arg(long, value_name = "START.toml")]
    pub config: Option<PathBuf>,
    /// The parameters to fit, by their plant-TOML keys (`electrodes.gap_m`,
    /// `realism.mismatch.u_gain[2]`; an array names all its entries).
    #[arg(long, value_name = "KEY,…", value_delimiter = ',', required = true)]
    pub fit: Vec<String>,
    /// Where to write the calibrated plant TOML (default: the report only).
    #[arg(long, short, value_name = "plant.toml")]
    pub output: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the figures (identified ± 2σ over the start and calibrated models) to DIR.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Which identified response to fit: plant (ζ/u), decoupled (M P N), plant-mech or
    /// decoupled-mech (with P_ft removed; needs an identification made with --feedthrough).
    #[arg(long, default_value = "decoupled", value_parser = response_name)]
    pub response: Response,
    /// The engine whose formulation the model uses (default: the identification's).
    #[arg(long, value_enum)]
    pub engine: Option<EngineKind>,
    /// Fit the reliable lines up to this frequency (Hz).
    #[arg(long, default_value_t = 2500.0, value_parser = levsim_cli::f64_in(0.0, false, 1e6, "frequency in Hz"))]
    pub max_hz: f64,
    /// Levenberg–Marquardt's budget: at most PATIENCE × (parameters + 1) evaluations.
    #[arg(long, default_value_t = 40, value_parser = levsim_cli::u64_in(1, 10_000, "patience"))]
    pub patience: u64,
}

fn response_name(s: &str) -> Result<Response, String> {
    Response::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Response::ALL.iter().map(|(_, n)| *n).collect();
        format!("`{s}` is not one of {}", names.join(", "))
    })
}

/// The data to fit and where they came from.
fn target(a: &CalibrateArgs) -> Result<(Target, String)> {
    if let Some(path) = &a.identification {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let name = path.display().to_string();
        let t = Target::from_json(&text, &name, a.response, a.engine, a.max_hz)?;
        return Ok((t, name));
    }
    let (cl, names) = identify_recordings(&a.recording, &a.id, a.allow_damaged, None, false)?;
    if let Some(path) = &a.save_id {
        let report = cl.report(names.clone());
        std::fs::write(path, serde_json::to_vec_pretty(&report)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    let source = format!("the identification of {}", names.join(", "));
    let t = Target::from_identification(&cl, names, a.response, a.engine, a.max_hz)?;
    Ok((t, source))
}

/// Runs `levsim calibrate`.
pub fn run(a: &CalibrateArgs) -> Result<()> {
    let start = Params::load(a.config.as_deref())?;
    let (target, source) = target(a)?;
    let cal = Calibration::new(&start, &a.fit, &target)?;
    let outcome = calibrate(&cal, a.patience as usize)?;
    if let Some(path) = &a.output {
        let text = plant_toml(&cal, &outcome, &source).map_err(anyhow::Error::msg)?;
        write_new(path, &text)?;
        eprintln!("wrote {}", path.display());
    }
    if a.json {
        let report = outcome.report(&cal);
        emit(&format!("{}\n", serde_json::to_string_pretty(&report)?));
    } else {
        emit(&summary(&cal, &outcome));
    }
    if let Some(dir) = &a.plots {
        plots(&cal, &outcome, dir)?;
    }
    Ok(())
}

/// Writes `text` to `path` through a temporary file, so a failure leaves no half file.
fn write_new(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("toml.partial");
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// The figures: the data and both models on a log grid over the fitted band.
fn plots(cal: &Calibration, o: &Outcome, dir: &Path) -> Result<()> {
    let t = cal.target;
    let (lo, hi) = (t.freq_hz[0], t.freq_hz[t.freq_hz.len() - 1]);
    let grid: Vec<f64> = (0..200)
        .map(|k| lo * (hi / lo).powf(k as f64 / 199.0))
        .collect();
    let response = |p: &Params| -> Result<Vec<_>> {
        let rig = RigModel::new(p, cal.spec.engine, cal.spec.response.removes_feedthrough())?;
        Ok(rig.response(&cal.spec, &grid))
    };
    let (start, calibrated) = (response(cal.start)?, response(&o.calibrated)?);
    let decoupled = matches!(t.response, Response::Decoupled | Response::DecoupledMech);
    let outputs: &[&str] = if decoupled {
        &["z", "φ", "θ", "x", "y"]
    } else {
        &["ζ1", "ζ2", "ζ3", "ζ4", "ζ5", "ζ6"]
    };
    let inputs: &[(&str, &str)] = match (decoupled, t.basis) {
        (false, InputBasis::Dac) => &[("u1", "u1"), ("u2", "u2"), ("u3", "u3"), ("u4", "u4")],
        _ => &[("u_z", "u_z"), ("u_φ", "u_phi"), ("u_θ", "u_theta")],
    };
    if t.g.first().map(|g| (g.nrows(), g.ncols())) != Some((outputs.len(), inputs.len())) {
        bail!(
            "the identification's matrices are not {}×{}",
            outputs.len(),
            inputs.len()
        );
    }
    let lines = levsim_plot::calibrate::CalibrationLines {
        freq_hz: &t.freq_hz,
        g: &t.g,
        sigma: &t.sigma,
        grid_hz: &grid,
        start: &start,
        calibrated: &calibrated,
        outputs,
        inputs,
    };
    for p in levsim_plot::calibrate::figures(&lines, dir)? {
        eprintln!("wrote {} (+ .csv)", p.display());
    }
    Ok(())
}
