//! Figures: the paper's plots (Fig. 5, 7, 9, 10) from the model and from recordings.
//!
//! Every PNG is drawn with plotters' bitmap backend and an embedded DejaVu Sans font (no
//! system fonts needed); the data behind each plot is written as CSV next to it (same stem).
//!
//! May use: levsim-base, levsim-model, levsim-control, levsim-analysis, levsim-record. The only crate with plotters.
pub mod bode;
pub mod calibrate;
pub mod csv;
pub mod eigen;
pub mod explore;
pub mod identify;
mod latency;
pub mod margins;
pub mod nyquist;
pub mod robust;
pub mod style;
pub mod timeseries;

use std::path::{Path, PathBuf};

use levsim_analysis::Analysis;
use levsim_control::config::Loops;

/// A figure could not be made. One line, naming the file where there is one.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{path}: {cause}")]
    Io { path: String, cause: String },
    #[error("drawing failed: {0}")]
    Draw(String),
    #[error(transparent)]
    Record(#[from] levsim_record::RecordError),
    #[error("{0}")]
    NoData(String),
}

impl<E: std::error::Error + Send + Sync> From<plotters::drawing::DrawingAreaErrorKind<E>>
    for PlotError
{
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

/// File names of the model figures, in the order [`model_figures`] writes them.
pub const MODEL_FIGURES: [&str; 4] = [
    "fig5_plant.png",
    "fig7_decoupled.png",
    "fig9_nyquist.png",
    "eigen_splane.png",
];

/// Writes the model figures (and their CSVs) into `dir`, creating it; Fig. 9 (the reference
/// loops' Nyquist plots) only for the reference loops. Returns the PNG paths.
pub fn model_figures(
    a: &Analysis,
    loops: Option<&Loops>,
    dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io {
        path: dir.display().to_string(),
        cause: format!("cannot create directory: {e}"),
    })?;
    let mut paths: Vec<PathBuf> = MODEL_FIGURES.iter().map(|f| dir.join(f)).collect();
    bode::fig5_plant(a, &paths[0])?;
    bode::fig7_decoupled(a, &paths[1])?;
    eigen::eigen_splane(&a.report.eigen_labels, &paths[3])?;
    match loops {
        Some(loops) => nyquist::fig9_nyquist(a, loops, &paths[2])?,
        None => {
            paths.remove(2);
        }
    }
    Ok(paths)
}
