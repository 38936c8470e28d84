//! Figures of `levsim robust`: the histogram of the input disk margin over the samples, and
//! the samples over the two most influential parameters, coloured by their margin (unstable
//! ones marked).
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::csv::{csv_path, write_columns};
use super::style::{self, colour};
use super::PlotError;
use levsim_analysis::robust::{SampleResult, StudyResult};

fn deviation(s: &SampleResult, parameter: &str) -> f64 {
    let (name, ch) = match parameter.split_once('[') {
        Some((n, rest)) => (n, rest.trim_end_matches(']').parse().unwrap_or(0usize)),
        None => (parameter, 0),
    };
    s.draws
        .get(name)
        .and_then(|v| v.get(ch))
        .copied()
        .unwrap_or(0.0)
}

fn histogram(r: &StudyResult, png: &Path) -> Result<(), PlotError> {
    let ev: Vec<&SampleResult> = r.samples.iter().filter(|s| s.rejected.is_none()).collect();
    let vals: Vec<f64> = ev.iter().map(|s| s.disk_margin).collect();
    let (lo, hi) = style::range(vals.iter().copied().chain([0.0]), 0.02);
    let bins = 40usize;
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0u64; bins];
    for v in &vals {
        let b = (((v - lo) / width) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let centres: Vec<f64> = (0..bins).map(|b| lo + (b as f64 + 0.5) * width).collect();
    let cf: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
    write_columns(
        &csv_path(png),
        &["disk_margin", "samples"],
        &[&centres, &cf],
    )?;
    style::init_fonts();
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Input disk margin (all channels, balanced) over {} samples; 0 = unstable",
                ev.len()
            ),
            style::title(),
        )
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(lo..hi, 0.0..top)?;
    chart
        .configure_mesh()
        .x_desc("disk margin α")
        .y_desc("samples")
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .draw()?;
    let col = colour(0);
    chart.draw_series(counts.iter().enumerate().map(|(b, &c)| {
        let x0 = lo + b as f64 * width;
        Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], col.mix(0.7).filled())
    }))?;
    if let Some(s) = &r.summary {
        let n = s.nominal_disk_margin;
        chart
            .draw_series(LineSeries::new(
                vec![(n, 0.0), (n, top)],
                RED.stroke_width(2),
            ))?
            .label(format!("nominal {n:.3}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], RED.stroke_width(3)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(style::text(16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

fn scatter(r: &StudyResult, png: &Path) -> Result<(), PlotError> {
    let Some(s) = &r.summary else {
        return Err(PlotError::NoData(
            "a shard has no summary: merge the shards first".into(),
        ));
    };
    let (px, py) = match (s.sensitivity.first(), s.sensitivity.get(1)) {
        (Some(a), Some(b)) => (a.parameter.clone(), b.parameter.clone()),
        _ => {
            return Err(PlotError::NoData(
                "fewer than two uncertain parameters".into(),
            ))
        }
    };
    let ev: Vec<&SampleResult> = r.samples.iter().filter(|s| s.rejected.is_none()).collect();
    let xs: Vec<f64> = ev.iter().map(|s| deviation(s, &px)).collect();
    let ys: Vec<f64> = ev.iter().map(|s| deviation(s, &py)).collect();
    let ms: Vec<f64> = ev.iter().map(|s| s.disk_margin).collect();
    write_columns(&csv_path(png), &[&px, &py, "disk_margin"], &[&xs, &ys, &ms])?;
    style::init_fonts();
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (xlo, xhi) = style::range(xs.iter().copied(), 0.05);
    let (ylo, yhi) = style::range(ys.iter().copied(), 0.05);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Samples over the two most influential parameters (colour: disk margin, ✕: unstable)",
            style::title(),
        )
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(xlo..xhi, ylo..yhi)?;
    chart
        .configure_mesh()
        .x_desc(format!("{px} deviation"))
        .y_desc(format!("{py} deviation"))
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .draw()?;
    let (mlo, mhi) = ms
        .iter()
        .filter(|m| **m > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(a, b), &m| (a.min(m), b.max(m)));
    for ((x, y), m) in xs.iter().zip(&ys).zip(&ms) {
        if *m <= 0.0 {
            chart.draw_series(std::iter::once(Cross::new(
                (*x, *y),
                5,
                RED.stroke_width(2),
            )))?;
        } else {
            let t = if mhi > mlo {
                (m - mlo) / (mhi - mlo)
            } else {
                0.5
            };
            let c = RGBColor(
                (230.0 * (1.0 - t)) as u8,
                (60.0 + 120.0 * t) as u8,
                (200.0 * t) as u8,
            );
            chart.draw_series(std::iter::once(Circle::new((*x, *y), 3, c.filled())))?;
        }
    }
    root.present()?;
    Ok(())
}

/// Writes `robust_margin_histogram.png` and `robust_scatter.png` (each with its CSV).
pub fn figures(r: &StudyResult, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io {
        path: dir.display().to_string(),
        cause: e.to_string(),
    })?;
    let h = dir.join("robust_margin_histogram.png");
    histogram(r, &h)?;
    let sc = dir.join("robust_scatter.png");
    scatter(r, &sc)?;
    Ok(vec![h, sc])
}
