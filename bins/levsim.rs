//! `levsim`: the umbrella command (run, model, identify, plot, info, bench).
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "levsim",
    version,
    about = "Hardware-in-the-loop simulator of an electrostatically levitated MEMS disk"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build, trim and linearize the plant model and print its analysis.
    Model(ModelArgs),
}

#[derive(clap::Args)]
struct ModelArgs {
    /// Plant parameters (TOML); every value defaults to MODEL-SPEC.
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
}

fn model(args: &ModelArgs) -> Result<()> {
    use levsim::model::{analysis, params::Params, report, system::CoupledSystem};
    let params = Params::load(args.config.as_deref())?;
    let ctrl = levsim::control::config::ControllerConfig::load(args.controller_config.as_deref())?;
    let sys = CoupledSystem::new(&params)?;
    let a = analysis::analyse(&sys, &ctrl.loops, !args.no_gain_intervals);
    if let Some(path) = &args.export {
        let doc = report::export(&a, &sys);
        std::fs::write(path, serde_json::to_vec(&doc)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&a.report)?);
    } else {
        print!("{}", report::summary(&a.report));
        if let Some(path) = &args.export {
            println!("\nexported the sampled model to {}", path.display());
        }
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Model(a) => model(a),
    };
    if let Err(e) = result {
        eprintln!("levsim: {e:#}");
        std::process::exit(1);
    }
}
