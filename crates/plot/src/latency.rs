//! The turnaround-latency figure of a recording, from its `/status` percentiles.
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::csv::{csv_path, write_columns};
use super::style::{self, colour};
use super::timeseries::{time_panel, trace, Panel, Trace};
use super::PlotError;
use levsim_record::messages::{PlantStatus, FLAG_END_OF_RUN};
use levsim_record::reader::Recording;

/// `OUT.png` → `OUT_latency.png`.
pub fn latency_path(png: &Path) -> PathBuf {
    let stem = png
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "plot".into());
    png.with_file_name(format!("{stem}_latency.png"))
}

/// The plant's default command deadline (µs), drawn as a line: a turnaround above it is a
/// missed command.
const DEADLINE_US: f64 = 150.0;

/// The windows' percentiles over time (each status covers the 0.1 s before it; the final
/// status, over the whole run, is said in the caption instead of drawn as a window), with the
/// command deadline, and a histogram of the windows' p99.
pub(super) fn plot_latency(rec: &Recording, title: &str, png: &Path) -> Result<(), PlotError> {
    style::init_fonts();
    let whole_run = |s: &PlantStatus| s.flags & FLAG_END_OF_RUN != 0;
    let st: Vec<&PlantStatus> = rec.status.iter().filter(|s| !whole_run(s)).collect();
    let t: Vec<f64> = st.iter().map(|s| s.t_ns as f64 * 1e-9).collect();
    let us =
        |f: fn(&PlantStatus) -> u64| st.iter().map(|s| f(s) as f64 * 1e-3).collect::<Vec<f64>>();
    let series = [
        ("p50", us(|s| s.rtt_p50_ns)),
        ("p99", us(|s| s.rtt_p99_ns)),
        ("p99.9", us(|s| s.rtt_p999_ns)),
        ("max", us(|s| s.rtt_max_ns)),
    ];
    write_latency_csv(png, &rec.status)?;
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let lockstep = rec.status.iter().any(|s| s.lockstep == 1);
    let (left, right) = root.split_horizontally(760);
    let run = rec
        .status
        .iter()
        .rev()
        .find(|s| whole_run(s))
        .map_or(String::new(), |s| {
            format!(
                "; whole run p50 {:.1}, p99 {:.1}, max {:.1} µs",
                s.rtt_p50_ns as f64 * 1e-3,
                s.rtt_p99_ns as f64 * 1e-3,
                s.rtt_max_ns as f64 * 1e-3
            )
        });
    let caption = format!(
        "{title}: turnaround (rtt) per 0.1 s{}{run}",
        if lockstep { ", lockstep run" } else { "" }
    );
    let traces: Vec<Trace> = series
        .iter()
        .enumerate()
        .map(|(i, (n, y))| trace(n, &t, y.clone(), colour(i)))
        .collect();
    let t_range = if t.is_empty() {
        style::range(
            rec.controller
                .iter()
                .map(|s| s.t_ns as f64 * 1e-9)
                .chain(rec.truth.iter().map(|s| s.t_ns as f64 * 1e-9)),
            0.0,
        )
    } else {
        style::range(t.iter().copied(), 0.0)
    };
    // a latency is never negative: the axis starts at 0 and reaches past the deadline
    let panel = Panel {
        empty_note: "no /status windows (e.g. an in-process run)",
        y_from: Some(0.0),
        title_px: 18,
        reference: Some((
            DEADLINE_US,
            format!("command deadline {DEADLINE_US:.0} µs (default)"),
        )),
        ..Panel::new(&caption, "rtt (µs)", t_range, &traces)
    };
    time_panel(&left, &panel)?;

    // Histogram of the reported p99 values.
    let p99 = &series[1].1;
    let (lo, hi) = style::range(p99.iter().copied(), 0.0);
    let bins = 30usize;
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0u64; bins];
    for &v in p99 {
        let b = (((v - lo) / w) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let cmax = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let mut chart = ChartBuilder::on(&right)
        .caption(
            format!("histogram of p99 ({} windows)", st.len()),
            style::text(20),
        )
        .margin(8)
        .x_label_area_size(42)
        .y_label_area_size(60)
        .build_cartesian_2d(lo..hi, 0.0..cmax * 1.1)?;
    chart
        .configure_mesh()
        .x_desc("rtt p99 (µs)")
        .y_desc("windows")
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let col = colour(1);
    chart.draw_series(
        counts
            .iter()
            .enumerate()
            .filter(|c| *c.1 > 0)
            .map(|(i, &c)| {
                let x0 = lo + i as f64 * w;
                Rectangle::new([(x0, 0.0), (x0 + w, c as f64)], col.mix(0.7).filled())
            }),
    )?;
    root.present()?;
    Ok(())
}

/// `OUT_latency.csv`: every status's percentiles, the final one flagged `whole_run` (its
/// percentiles are over the whole run, not a window).
fn write_latency_csv(png: &Path, st: &[PlantStatus]) -> Result<(), PlotError> {
    let col = |f: fn(&PlantStatus) -> f64| st.iter().map(f).collect::<Vec<f64>>();
    write_columns(
        &csv_path(png),
        &[
            "t_s",
            "rtt_p50_us",
            "rtt_p99_us",
            "rtt_p999_us",
            "rtt_max_us",
            "whole_run",
        ],
        &[
            &col(|s| s.t_ns as f64 * 1e-9),
            &col(|s| s.rtt_p50_ns as f64 * 1e-3),
            &col(|s| s.rtt_p99_ns as f64 * 1e-3),
            &col(|s| s.rtt_p999_ns as f64 * 1e-3),
            &col(|s| s.rtt_max_ns as f64 * 1e-3),
            &col(|s| f64::from(u8::from(s.flags & FLAG_END_OF_RUN != 0))),
        ],
    )?;
    Ok(())
}
