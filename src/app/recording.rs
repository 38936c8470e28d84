//! `levsim info` and `levsim plot`: a recording's summary and its figures.
use anyhow::Result;
use std::path::PathBuf;

use super::emit;

#[derive(clap::Args)]
pub struct InfoArgs {
    /// An MCAP recording.
    file: PathBuf,
}

#[derive(clap::Args)]
pub struct PlotArgs {
    /// The MCAP recording.
    file: PathBuf,
    /// Output PNG (also writes OUT.csv, OUT_latency.png and OUT_latency.csv).
    /// Default: FILE with the extension .png.
    #[arg(short, long, value_name = "OUT.png")]
    output: Option<PathBuf>,
}

pub fn info(a: &InfoArgs) -> Result<()> {
    let info = crate::record::info::summarize(&a.file)?;
    emit(&info.to_string());
    Ok(())
}

pub fn plot(args: &PlotArgs) -> Result<()> {
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| args.file.with_extension("png"));
    let s = crate::plot::timeseries::plot_recording(&args.file, &out)?;
    if let Some(n) = &s.damage {
        eprintln!(
            "levsim: warning: {}: {n}; plotted the rest",
            args.file.display()
        );
    }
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
