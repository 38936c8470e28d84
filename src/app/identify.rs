//! `levsim identify`: the feedthrough FIR with the disk frozen
//! (`levsim_analysis::feedthrough_id`), or, with `--closed-loop`, the plant from recordings
//! of excited closed-loop runs (`levsim_analysis::closed_loop_id`; docs/identification.md):
//! the arguments, the files written and the report.
use anyhow::{bail, Context, Result};
use levsim_analysis::closed_loop_id::{identify_closed_loop, ClosedLoopRequest};
use levsim_control::config::ControllerConfig;
use levsim_control::feedthrough::FirTaps;
use levsim_engine::EngineKind;
use levsim_model::params::Params;
use levsim_record::reader::read_recording;
use std::path::PathBuf;

use super::emit;

#[derive(clap::Args)]
pub struct IdentifyArgs {
    /// Plant parameters (TOML). With --closed-loop: the model to compare with (default: the
    /// recording's attached plant configuration).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "carrier")]
    pub engine: EngineKind,
    /// Number of FIR taps.
    #[arg(long, default_value_t = 40, value_parser = levsim_cli::u64_in(1, 10_000, "number of taps"))]
    pub taps: u64,
    /// PRBS samples.
    #[arg(long, default_value_t = 8000, value_parser = levsim_cli::u64_in(5, 10_000_000, "number of samples"))]
    pub samples: u64,
    /// PRBS amplitude (V).
    #[arg(long, default_value_t = 0.05, value_parser = levsim_cli::f64_in(0.0, true, 1.0, "number of volts"))]
    pub amplitude: f64,
    /// Where to write the taps (JSON, loaded by `levsim-controller --fir`), or with
    /// --closed-loop the identification (JSON; default id.json).
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Identify the plant from recordings of closed-loop runs with an `[excitation]`.
    #[arg(long, value_name = "REC.mcap", num_args = 1..)]
    pub closed_loop: Vec<PathBuf>,
    /// --closed-loop: use what is intact of a damaged recording (the gaps are not trusted)
    /// instead of refusing it.
    #[arg(long, requires = "closed_loop")]
    pub allow_damaged: bool,
    /// Compare with the model (of --config, else of the recording's plant configuration).
    #[arg(long)]
    pub compare_model: bool,
    #[command(flatten)]
    pub id: ClosedLoopArgs,
    /// Write the figures (Fig. 5 and Fig. 7 analogues, poles) to DIR.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
}

/// How a closed-loop identification is made (`levsim identify --closed-loop`, `levsim
/// calibrate --recording`).
#[derive(clap::Args)]
pub struct ClosedLoopArgs {
    /// The frozen-disk FIR (`levsim identify -o fir.json`) to remove the feedthrough.
    #[arg(long, value_name = "FIR.json")]
    pub feedthrough: Option<PathBuf>,
    /// The controller configuration whose `[excitation]` ran, for recordings whose
    /// controller published no excitation telemetry (a foreign controller).
    #[arg(long, value_name = "CONTROLLER.toml")]
    pub excitation: Option<PathBuf>,
    /// Highest line of the parametric fit (Hz).
    #[arg(long, default_value_t = 30.0, value_parser = levsim_cli::f64_in(0.0, true, 2500.0, "frequency in Hz"))]
    pub fit_max_hz: f64,
    /// Largest model order tried.
    #[arg(long, default_value_t = 20, value_parser = levsim_cli::u64_in(1, 60, "model order"))]
    pub max_order: u64,
}

/// Runs `levsim identify`.
pub fn run(a: &IdentifyArgs) -> Result<()> {
    if a.closed_loop.is_empty() {
        frozen_disk(a)
    } else {
        closed_loop(a)
    }
}

fn frozen_disk(a: &IdentifyArgs) -> Result<()> {
    use levsim_analysis::feedthrough_id::{identify, IdentifyOptions};
    if a.taps == 0 || a.samples < 4 * a.taps + 1 {
        bail!(
            "--samples must exceed 4 × --taps (got {} samples for {} taps)",
            a.samples,
            a.taps
        );
    }
    let params = levsim_model::params::Params::load(a.config.as_deref())?;
    let sys = levsim_model::system::CoupledSystem::new(&params)?;
    let opts = IdentifyOptions {
        engine: a.engine,
        taps: a.taps as usize,
        samples: a.samples as usize,
        amplitude_v: a.amplitude,
        ..Default::default()
    };
    let (taps, rep) = identify(&sys, &opts)?;
    let out = a
        .output
        .clone()
        .unwrap_or_else(|| PathBuf::from("fir.json"));
    std::fs::write(&out, serde_json::to_vec_pretty(&taps)?)
        .with_context(|| format!("cannot write {}", out.display()))?;
    if a.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&rep)?));
    } else {
        emit(&format!(
            "identified {} taps on the {} engine from {} PRBS samples; wrote {}\n  max tap error vs the model's P_ft: {:.2e} of the largest tap\n  DC ζ1/u1: fit {:.5}, model {:.5}; residual RMS {:.2e} V\n",
            rep.taps, rep.engine, rep.samples, out.display(), rep.max_rel_tap_error, rep.dc_fit, rep.dc_model, rep.residual_rms_v
        ));
    }
    Ok(())
}

/// Reads `paths` (refusing damaged recordings unless `allow_damaged`) and identifies the
/// plant from them; returns the identification and the recordings' names.
pub(crate) fn identify_recordings(
    paths: &[PathBuf],
    o: &ClosedLoopArgs,
    allow_damaged: bool,
    config: Option<&std::path::Path>,
    compare_model: bool,
) -> Result<(levsim_analysis::closed_loop_id::ClosedLoopId, Vec<String>)> {
    let excitation = match &o.excitation {
        Some(p) => {
            let cfg = ControllerConfig::load(Some(p))?;
            if !cfg.excitation.enabled {
                bail!("{}: [excitation] is not enabled", p.display());
            }
            Some(cfg.excitation)
        }
        None => None,
    };
    let mut recordings = Vec::new();
    for path in paths {
        let rec =
            read_recording(path).with_context(|| format!("cannot read {}", path.display()))?;
        if let Some(n) = rec.truncation_notice() {
            eprintln!("{}: {n}", path.display());
        }
        match rec.check_intact(allow_damaged) {
            Ok(Some(n)) => eprintln!("{}: {n}", path.display()),
            Ok(None) => {}
            Err(e) => bail!("{}: {e}", path.display()),
        }
        recordings.push((path.display().to_string(), rec));
    }
    let req = ClosedLoopRequest {
        params: match config {
            Some(p) => Some(Params::load(Some(p))?),
            None => None,
        },
        excitation,
        feedthrough: match &o.feedthrough {
            Some(p) => Some(FirTaps::load(p)?),
            None => None,
        },
        fit_max_hz: o.fit_max_hz,
        max_order: o.max_order as usize,
        compare_model,
    };
    let r = identify_closed_loop(&recordings, &req)?;
    Ok((r, recordings.into_iter().map(|(name, _)| name).collect()))
}

fn closed_loop(a: &IdentifyArgs) -> Result<()> {
    let (r, names) = identify_recordings(
        &a.closed_loop,
        &a.id,
        a.allow_damaged,
        a.config.as_deref(),
        a.compare_model,
    )?;
    let out = r.report(names);
    let path = a.output.clone().unwrap_or_else(|| PathBuf::from("id.json"));
    std::fs::write(&path, serde_json::to_vec_pretty(&out)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if a.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&out)?));
    } else {
        emit(&levsim_analysis::plant_id_report::summary(
            &r.id,
            r.comparison.as_ref(),
            &path,
        ));
    }
    if let Some(dir) = &a.plots {
        let lines = r.model.as_ref().map(|m| levsim_plot::identify::ModelLines {
            plant: &m.plant,
            ft: &m.ft,
            poles: levsim_analysis::plant_id_compare::model_poles(&m.plant, &m.sys, r.fit_max_hz)
                .iter()
                .map(|e| nalgebra::Complex::new(e.re, e.im))
                .collect(),
        });
        for p in levsim_plot::identify::figures(&r.id, lines.as_ref(), dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}
