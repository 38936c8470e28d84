//! `levsim margins`: arguments and the run (the computation is `analysis::margins`).
use anyhow::Result;
use std::path::PathBuf;

use super::emit;

#[derive(clap::Args)]
pub struct MarginsArgs {
    /// Plant parameters (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Controller configuration (TOML): the loops whose margins are computed.
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Skew σ of the disks (0: balanced; > 0 allows more gain increase than decrease).
    #[arg(long, default_value_t = 0.0, value_parser = levsim_cli::f64_in(-1.0, true, 1.0, "skew"))]
    pub skew: f64,
    /// Points of the log-spaced frequency grid (0.001 Hz to Nyquist); maxima are refined.
    #[arg(long, default_value_t = 1200, value_parser = clap::value_parser!(u64).range(50..=100_000))]
    pub points: u64,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Write the figures (loop-at-a-time Nyquist with the disks and Bode, σ(S) and σ(T)) to DIR.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
}

/// Runs `levsim margins`.
pub fn run(args: &MarginsArgs) -> Result<()> {
    use levsim_analysis::{self as analysis, margins, margins_report};
    use levsim_model::{params::Params, system::CoupledSystem};
    let params = Params::load(args.config.as_deref())?;
    let ctrl = levsim_control::config::ControllerConfig::load(args.controller_config.as_deref())?;
    let sys = CoupledSystem::new(&params)?;
    ctrl.check_sampling(sys.ts)?;
    let k = levsim_control::closed_loop::MimoController::from_config(&ctrl, sys.ts)?;
    let a = analysis::analyse(&sys, &k, None, false);
    let grid = margins::Grid {
        points: args.points as usize,
        ..Default::default()
    };
    let m = margins::margins(&a.plant, &a.ft, &k, args.skew, grid);
    if args.json {
        emit(&format!("{}\n", serde_json::to_string_pretty(&m)?));
    } else {
        emit(&margins_report::summary(&m));
    }
    if let Some(dir) = &args.plots {
        for p in levsim_plot::margins::figures(&a, &k, &m, dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}
