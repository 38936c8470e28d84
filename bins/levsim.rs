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
    /// Plot a recording (Fig. 10 analogue) and its turnaround latency.
    Plot(PlotArgs),
}

#[derive(clap::Args)]
struct PlotArgs {
    /// The MCAP recording.
    file: PathBuf,
    /// Output PNG (also writes OUT.csv, OUT_latency.png and OUT_latency.csv).
    /// Default: FILE with the extension .png.
    #[arg(short, long, value_name = "OUT.png")]
    output: Option<PathBuf>,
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
    /// Write the figures (Fig. 5, 7, 9 analogues, s-plane eigenvalues) as PNG + CSV to DIR.
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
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
    if let Some(dir) = &args.plots {
        for p in levsim::plot::model_figures(&a, &ctrl.loops, dir)? {
            eprintln!("wrote {} (+ .csv)", p.display());
        }
    }
    Ok(())
}

fn plot(args: &PlotArgs) -> Result<()> {
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| args.file.with_extension("png"));
    let s = levsim::plot::timeseries::plot_recording(&args.file, &out)?;
    if let Some(n) = &s.truncation {
        eprintln!(
            "levsim: {}: {n}; plotted what was recovered",
            args.file.display()
        );
    }
    eprintln!(
        "wrote {} and {} (+ .csv): {} controller, {} truth, {} status samples, {} pulses",
        s.main.display(),
        s.latency.display(),
        s.controller_samples,
        s.truth_samples,
        s.status_samples,
        s.pulses.len()
    );
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Model(a) => model(a),
        Command::Plot(a) => plot(a),
    };
    if let Err(e) = result {
        eprintln!("levsim: {e:#}");
        std::process::exit(1);
    }
}
