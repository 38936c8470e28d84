//! `levsim controller …`: controller files as state-space laws (`export`).
use anyhow::{Context, Result};
use std::path::PathBuf;

use super::emit;
use levsim_control::closed_loop::MimoController;
use levsim_control::config::ControllerConfig;
use levsim_control::export::{to_state_space, PoleSummary};

#[derive(clap::Args)]
pub struct ControllerArgs {
    #[command(subcommand)]
    pub action: ControllerAction,
}

#[derive(clap::Subcommand)]
pub enum ControllerAction {
    /// Write a controller file (the reference loops by default) as a discrete state-space law
    /// at the plant's period: its A, B, C, D, and everything around the law unchanged.
    Export(ExportArgs),
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// Plant parameters (TOML): the period the law is discretized at.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The controller file to export (TOML or .json); the reference controller without it.
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Write to FILE (TOML, or JSON for a .json name) instead of printing TOML.
    #[arg(long, short, value_name = "FILE")]
    pub output: Option<PathBuf>,
}

/// Runs `levsim controller …`.
pub fn run(args: &ControllerArgs) -> Result<()> {
    match &args.action {
        ControllerAction::Export(a) => export(a),
    }
}

fn export(args: &ExportArgs) -> Result<()> {
    use levsim_model::{params::Params, system::CoupledSystem};
    let params = Params::load(args.config.as_deref())?;
    let ctrl = ControllerConfig::load(args.controller_config.as_deref())?;
    let sys = CoupledSystem::new(&params)?;
    ctrl.check_sampling(sys.ts)?;
    let out = to_state_space(&ctrl, sys.ts)?;
    let poles = PoleSummary::of(&MimoController::from_config(&out, sys.ts)?, sys.ts);
    let source = args
        .controller_config
        .as_ref()
        .map_or("the reference controller".to_string(), |p| {
            p.display().to_string()
        });
    let json = args.output.as_ref().is_some_and(|p| {
        p.extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"))
    });
    // the law is the state space; the (default) loops beside it would only distract
    let body = if json {
        let mut value = serde_json::to_value(&out)?;
        if let Some(table) = value.as_object_mut() {
            table.remove("loops");
        }
        serde_json::to_string_pretty(&value)?
    } else {
        let mut value = toml::Value::try_from(&out).context("cannot write the controller file")?;
        if let Some(table) = value.as_table_mut() {
            table.remove("loops");
        }
        format!(
            "# {source} as a discrete state-space law at ts = {} s (levsim controller export):\n# {} states, largest pole |z| = {:.9}, {}\n{}",
            sys.ts,
            poles.states,
            poles.spectral_radius,
            if poles.stable { "stable" } else { "unstable" },
            toml::to_string(&value).context("cannot write the controller file")?
        )
    };
    match &args.output {
        None => emit(&body),
        Some(p) => {
            std::fs::write(p, body).with_context(|| format!("cannot write {}", p.display()))?;
            eprintln!(
                "wrote {}: {} states, largest pole |z| = {:.9} ({})",
                p.display(),
                poles.states,
                poles.spectral_radius,
                if poles.stable { "stable" } else { "unstable" }
            );
        }
    }
    Ok(())
}
