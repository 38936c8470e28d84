//! Figures of `levsim calibrate`: per input, the identified response's magnitudes (points
//! ± 2σ) over the start model (thin) and the calibrated model (thick), one figure per input
//! column, of the entries measured above their noise.
use std::path::{Path, PathBuf};

use nalgebra::{Complex, DMatrix};
use plotters::prelude::*;

use super::csv::{csv_path, write_columns};
use super::identify::magnitude_axes;
use super::style::{self, colour};
use super::PlotError;

type C64 = Complex<f64>;

/// The data and the two models' responses on a fine grid.
pub struct CalibrationLines<'a> {
    pub freq_hz: &'a [f64],
    pub g: &'a [DMatrix<C64>],
    pub sigma: &'a [DMatrix<f64>],
    pub grid_hz: &'a [f64],
    pub start: &'a [DMatrix<C64>],
    pub calibrated: &'a [DMatrix<C64>],
    /// Names of the outputs (rows), and of the inputs (columns) as labels and in file names.
    pub outputs: &'a [&'a str],
    pub inputs: &'a [(&'a str, &'a str)],
}

/// Whether the identified element stands out of its noise (|ĝ| ≥ 2σ).
fn measured(l: &CalibrationLines, k: usize, r: usize, c: usize) -> bool {
    l.g[k][(r, c)].norm() >= 2.0 * l.sigma[k][(r, c)]
}

/// The rows of column `c` measured above their noise at a quarter of the lines or more: the
/// entries that carry the response (the others are noise around a near-zero model).
fn carrying_rows(l: &CalibrationLines, c: usize) -> Vec<usize> {
    let rows = l.g.first().map_or(0, |g| g.nrows());
    let above = |r: usize| (0..l.g.len()).filter(|&k| measured(l, k, r, c)).count();
    (0..rows).filter(|&r| 4 * above(r) >= l.g.len()).collect()
}

fn column_chart(l: &CalibrationLines, c: usize, png: &Path) -> Result<(), PlotError> {
    let rows = carrying_rows(l, c);
    let mut header = vec!["f_hz".to_string()];
    let mut cols: Vec<Vec<f64>> = vec![l.freq_hz.to_vec()];
    for &r in &rows {
        let name = format!("{}/{}", l.outputs[r], l.inputs[c].0);
        header.push(format!("{name} |V/V|"));
        header.push(format!("{name} sigma"));
        cols.push(l.g.iter().map(|g| g[(r, c)].norm()).collect());
        cols.push(l.sigma.iter().map(|s| s[(r, c)]).collect());
    }
    let h: Vec<&str> = header.iter().map(String::as_str).collect();
    let cr: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
    write_columns(&csv_path(png), &h, &cr)?;
    let model =
        |m: &[DMatrix<C64>], r: usize| -> Vec<f64> { m.iter().map(|g| g[(r, c)].norm()).collect() };
    let vals = rows
        .iter()
        .flat_map(|&r| model(l.calibrated, r).into_iter().chain(model(l.start, r)))
        .chain(cols[1..].iter().step_by(2).flatten().copied())
        .filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = style::log_range(vals);
    let lo = lo.max(hi * 1e-6);
    let (f_lo, f_hi) = (l.grid_hz[0], l.grid_hz[l.grid_hz.len() - 1]);
    style::init_fonts();
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let title = format!(
        "Calibration, input {}: identified ± 2σ, start model (thin), calibrated (thick)",
        l.inputs[c].0
    );
    let mut chart = magnitude_axes(&root, &title, (f_lo, f_hi), (lo, hi))?;
    for (i, &r) in rows.iter().enumerate() {
        let col = colour(i);
        let name = format!("{}/{}", l.outputs[r], l.inputs[c].0);
        let clip = |v: f64| v.max(lo);
        chart.draw_series(LineSeries::new(
            l.grid_hz
                .iter()
                .copied()
                .zip(model(l.start, r).into_iter().map(clip)),
            col.mix(0.6).stroke_width(1),
        ))?;
        chart
            .draw_series(LineSeries::new(
                l.grid_hz
                    .iter()
                    .copied()
                    .zip(model(l.calibrated, r).into_iter().map(clip)),
                col.stroke_width(3),
            ))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(3)));
        // the points below 2σ are noise: not drawn (the CSV has every line)
        let pts: Vec<(f64, f64, f64)> = (0..l.freq_hz.len())
            .filter(|&k| measured(l, k, r, c))
            .map(|k| (l.freq_hz[k], l.g[k][(r, c)].norm(), l.sigma[k][(r, c)]))
            .collect();
        chart.draw_series(pts.iter().filter(|p| p.2.is_finite()).map(|&(x, m, s)| {
            PathElement::new(
                vec![(x, (m - 2.0 * s).max(lo)), (x, m + 2.0 * s)],
                col.stroke_width(1),
            )
        }))?;
        chart.draw_series(
            pts.iter()
                .map(|&(x, m, _)| Circle::new((x, m.max(lo)), 3, col.filled())),
        )?;
    }
    style::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    root.present()?;
    Ok(())
}

/// Writes one figure per input to `dir` (`calibration-<input>.png` + .csv); returns them.
pub fn figures(l: &CalibrationLines, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io {
        path: dir.display().to_string(),
        cause: e.to_string(),
    })?;
    let mut out = vec![];
    for (c, (_, file)) in l.inputs.iter().enumerate() {
        let png = dir.join(format!("calibration-{file}.png"));
        column_chart(l, c, &png)?;
        out.push(png);
    }
    Ok(out)
}
