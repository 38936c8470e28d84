//! `levsim model`: build, trim, linearize and analyse the plant; export and figures.
use anyhow::{Context, Result};
use std::path::PathBuf;

use super::emit;

#[derive(clap::Args)]
pub struct ModelArgs {
    /// Plant parameters (TOML); every value defaults as in the README.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Reference controller configuration (TOML) for the closed-loop analysis.
    #[arg(long)]
    controller_config: Option<PathBuf>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    json: bool,
    /// Write Φ, Γ, C, P_ft, labels, ū, ζ_trim, M, N as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    export: Option<PathBuf>,
    /// Skip the stability intervals of the loop gains (faster).
    #[arg(long)]
    no_gain_intervals: bool,
    /// Write the figures (Fig. 5, 7, 9 analogues, s-plane eigenvalues) as PNG + CSV to DIR.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
}

pub fn model(args: &ModelArgs) -> Result<()> {
    use crate::analysis::{self, report};
    use crate::model::{params::Params, system::CoupledSystem};
    let params = Params::load(args.config.as_deref())?;
    let ctrl = crate::control::config::ControllerConfig::load(args.controller_config.as_deref())?;
    let sys = CoupledSystem::new(&params)?;
    ctrl.check_sampling(sys.ts)?;
    let k = crate::control::closed_loop::MimoController::from_config(&ctrl, sys.ts)?;
    let loops = ctrl.state_space.is_none().then_some(&ctrl.loops);
    let a = analysis::analyse(&sys, &k, loops, !args.no_gain_intervals);
    let design = analysis::design::checks(&sys, &a, &k, ctrl.disturbance.width_s);
    if let Some(path) = &args.export {
        let doc = report::export(&a, &sys, &k);
        std::fs::write(path, serde_json::to_vec(&doc)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        let doc = analysis::design_report::model_document(&a.report, &design)?;
        emit(&format!("{}\n", serde_json::to_string_pretty(&doc)?));
    } else {
        emit(&report::summary(&a.report));
        emit(&analysis::design_report::summary(&design));
        if let Some(path) = &args.export {
            emit(&format!(
                "\nexported the sampled model to {}\n",
                path.display()
            ));
        }
    }
    if let Some(dir) = &args.plots {
        for p in crate::plot::model_figures(&a, loops, dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}
