//! `levsim plot`: the Fig. 10 analogue from a recording (decoupled outputs and disk motion
//! against time, disturbance pulses shaded) and the turnaround-latency figure from `/status`.
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::{csv_path, write_csv, Cell};
use super::style::{self, colour};
use super::PlotError;
use levsim_record::reader::{read_recording, Recording};

pub use super::latency::latency_path;
use super::latency::plot_latency;

/// Points per plotted series at most (min/max decimation).
pub const MAX_POINTS: usize = 5000;

/// Colours of the pulses on u_z, u_φ, u_θ.
const PULSE_COLOURS: [RGBColor; 3] = [
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
];
const PULSE_NAMES: [&str; 3] = ["uz", "uφ", "uθ"];

/// A disturbance pulse: [t0, t1) (s) on channel 0 (u_z), 1 (u_φ) or 2 (u_θ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pulse {
    pub t0: f64,
    pub t1: f64,
    pub channel: usize,
}

/// What [`plot_recording`] wrote.
#[derive(Debug, Clone)]
pub struct PlotSummary {
    pub main: PathBuf,
    pub latency: PathBuf,
    /// `Some("truncated: recovered N messages")` for a truncated file.
    pub truncation: Option<String>,
    /// `Some("skipped N damaged chunks …")` when chunks failed their checks (they are not
    /// plotted).
    pub damage: Option<String>,
    pub controller_samples: usize,
    pub truth_samples: usize,
    pub status_samples: usize,
    pub pulses: Vec<Pulse>,
}

/// Min/max decimation to at most `max_points` points: each bucket keeps its extremes in
/// time order, so peaks survive.
pub fn decimate(t: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = t.len().min(y.len());
    if n <= max_points.max(2) {
        return (0..n).map(|i| (t[i], y[i])).collect();
    }
    let buckets = (max_points / 2).max(1);
    let mut out = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let (lo, hi) = (b * n / buckets, ((b + 1) * n / buckets).min(n));
        if lo >= hi {
            continue;
        }
        let (mut imin, mut imax) = (lo, lo);
        for i in lo..hi {
            if y[i] < y[imin] || y[imin].is_nan() {
                imin = i;
            }
            if y[i] > y[imax] || y[imax].is_nan() {
                imax = i;
            }
        }
        let (a, b) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push((t[a], y[a]));
        if b != a {
            out.push((t[b], y[b]));
        }
    }
    out
}

/// The intervals where the controller telemetry's `disturbance_v` is non-zero.
pub fn pulses(rec: &Recording) -> Vec<Pulse> {
    let c = &rec.controller;
    let mut out = Vec::new();
    for ch in 0..3 {
        let mut start: Option<f64> = None;
        for (i, s) in c.iter().enumerate() {
            let t = s.t_ns as f64 * 1e-9;
            let on = s.disturbance_v[ch].is_finite() && s.disturbance_v[ch] != 0.0;
            match (on, start) {
                (true, None) => start = Some(t),
                (false, Some(t0)) => {
                    out.push(Pulse {
                        t0,
                        t1: t,
                        channel: ch,
                    });
                    start = None;
                }
                _ => {}
            }
            if i + 1 == c.len() {
                if let Some(t0) = start {
                    out.push(Pulse {
                        t0,
                        t1: t,
                        channel: ch,
                    });
                }
            }
        }
    }
    out.sort_by(|a, b| a.t0.total_cmp(&b.t0));
    out
}

/// One plotted series: name, unit scale applied, decimated points.
pub(super) struct Trace {
    pub(super) name: String,
    pub(super) pts: Vec<(f64, f64)>,
    pub(super) colour: RGBColor,
}

pub(super) fn trace(name: &str, t: &[f64], y: Vec<f64>, colour: RGBColor) -> Trace {
    Trace {
        name: name.to_string(),
        pts: decimate(t, &y, MAX_POINTS),
        colour,
    }
}

/// One panel of traces over time: what it shows and how its y axis is set.
pub(super) struct Panel<'a> {
    pub(super) title: &'a str,
    pub(super) y_desc: &'a str,
    pub(super) t_range: (f64, f64),
    pub(super) traces: &'a [Trace],
    pub(super) pulses: &'a [Pulse],
    /// Said in the panel when no trace has a point.
    pub(super) empty_note: &'a str,
    /// The y axis starts here (a latency is never negative); else it fits the data.
    pub(super) y_from: Option<f64>,
    /// A dashed horizontal reference line and its legend, kept inside the axis.
    pub(super) reference: Option<(f64, String)>,
    /// The title's font size (px): smaller for a long title.
    pub(super) title_px: u32,
}

impl<'a> Panel<'a> {
    /// A panel whose y axis fits its data, with no reference line.
    pub(super) fn new(
        title: &'a str,
        y_desc: &'a str,
        t_range: (f64, f64),
        traces: &'a [Trace],
    ) -> Self {
        Self {
            title,
            y_desc,
            t_range,
            traces,
            pulses: &[],
            empty_note: "",
            y_from: None,
            reference: None,
            title_px: 20,
        }
    }

    /// The y axis: the data's range (8 % margin), or from `y_from` up past the reference.
    fn y_range(&self) -> (f64, f64) {
        let ys = || self.traces.iter().flat_map(|t| t.pts.iter().map(|p| p.1));
        let (lo, hi) = style::range(ys(), 0.08);
        match self.y_from {
            None => (lo, hi),
            Some(from) => {
                let reach = self.reference.as_ref().map_or(hi, |(r, _)| hi.max(1.1 * r));
                (from, reach.max(from + 1.0))
            }
        }
    }
}

pub(super) fn time_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    p: &Panel<'_>,
) -> Result<(), PlotError> {
    let (t_range, traces) = (p.t_range, p.traces);
    let (lo, hi) = p.y_range();
    let mut chart = ChartBuilder::on(area)
        .caption(p.title, style::text(p.title_px))
        .margin(8)
        .x_label_area_size(42)
        .y_label_area_size(75)
        .build_cartesian_2d(t_range.0..t_range.1, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(p.y_desc)
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let min_w = 0.004 * (t_range.1 - t_range.0);
    for pulse in p.pulses {
        let col = PULSE_COLOURS[pulse.channel];
        let t1 = pulse.t1.max(pulse.t0 + min_w);
        chart.draw_series(std::iter::once(Rectangle::new(
            [(pulse.t0, lo), (t1, hi)],
            col.mix(0.25).filled(),
        )))?;
    }
    if traces.iter().all(|t| t.pts.is_empty()) {
        chart.draw_series(std::iter::once(Text::new(
            p.empty_note.to_string(),
            (t_range.0 + 0.1 * (t_range.1 - t_range.0), 0.5 * (lo + hi)),
            style::text(18),
        )))?;
        return Ok(());
    }
    for t in traces {
        let col = t.colour;
        chart
            // values beyond the axis (only past style::AXIS_LIMIT) are drawn on its border
            .draw_series(LineSeries::new(
                t.pts.iter().map(|&(x, y)| (x, y.clamp(lo, hi))),
                col.stroke_width(2),
            ))?
            .label(t.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3)));
    }
    if let Some((r, label)) = &p.reference {
        let line = [(t_range.0, *r), (t_range.1, *r)];
        chart
            .draw_series(DashedLineSeries::new(line, 8, 6, BLACK.stroke_width(2)))?
            .label(label.clone())
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    }
    if traces.len() > 1 || p.reference.is_some() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(style::text(14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// Reads `mcap` and writes `out` (Fig. 10 analogue) and `OUT_latency.png`, each with its CSV.
/// A truncated file is plotted as far as it was recovered (see [`PlotSummary::truncation`]).
pub fn plot_recording(mcap: &Path, out: &Path) -> Result<PlotSummary, PlotError> {
    let mut rec = read_recording(mcap)?;
    // a small file may carry truth and telemetry only on their decimated /viz channels
    if rec.truth.is_empty() {
        rec.truth = std::mem::take(&mut rec.viz_truth);
    }
    if rec.controller.is_empty() {
        rec.controller = std::mem::take(&mut rec.viz_controller);
    }
    if rec.controller.is_empty() && rec.truth.is_empty() {
        let what = if rec.total_messages() == 0 {
            "no messages".to_string()
        } else {
            format!(
                "{} messages but none on /controller or /truth",
                rec.total_messages()
            )
        };
        let trunc: String = [rec.truncation_notice(), rec.damage_notice()]
            .into_iter()
            .flatten()
            .map(|n| format!(" ({n})"))
            .collect();
        return Err(PlotError::NoData(format!(
            "{}: nothing to plot: {what}{trunc}",
            mcap.display()
        )));
    }
    let name = mcap
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let title = match rec.truncation_notice() {
        Some(n) => format!("{name} ({n})"),
        None => name,
    };
    let p = pulses(&rec);
    plot_motion(&rec, &p, &title, out)?;
    let latency = latency_path(out);
    plot_latency(&rec, &title, &latency)?;
    Ok(PlotSummary {
        main: out.to_path_buf(),
        latency,
        truncation: rec.truncation_notice(),
        damage: rec.damage_notice(),
        controller_samples: rec.controller.len(),
        truth_samples: rec.truth.len(),
        status_samples: rec.status.len(),
        pulses: p,
    })
}

fn plot_motion(
    rec: &Recording,
    pulses: &[Pulse],
    title: &str,
    png: &Path,
) -> Result<(), PlotError> {
    style::init_fonts();
    let tc: Vec<f64> = rec
        .controller
        .iter()
        .map(|s| s.t_ns as f64 * 1e-9)
        .collect();
    let tt: Vec<f64> = rec.truth.iter().map(|s| s.t_ns as f64 * 1e-9).collect();
    let v = |i: usize| rec.controller.iter().map(|s| s.v[i]).collect::<Vec<_>>();
    // q = [x, y, z] (m), θ, φ (rad) → µm, µrad
    let q = |i: usize| rec.truth.iter().map(|s| s.q[i] * 1e6).collect::<Vec<_>>();
    let left = [
        ("vz (V)", vec![trace("vz", &tc, v(0), colour(0))]),
        ("vφ (V)", vec![trace("vφ", &tc, v(1), colour(0))]),
        ("vθ (V)", vec![trace("vθ", &tc, v(2), colour(0))]),
    ];
    let right = [
        ("z (µm)", vec![trace("z", &tt, q(2), colour(6))]),
        (
            "angle (µrad)",
            vec![
                trace("φ", &tt, q(4), colour(6)),
                trace("θ", &tt, q(3), colour(5)),
            ],
        ),
        (
            "lateral (µm)",
            vec![
                trace("x", &tt, q(0), colour(6)),
                trace("y", &tt, q(1), colour(5)),
            ],
        ),
    ];
    // The data behind the plot, long format (the series have different time bases).
    let mut rows = Vec::new();
    for (unit, traces) in left.iter().chain(right.iter()) {
        for t in traces {
            for &(x, y) in &t.pts {
                rows.push(vec![
                    Cell::from(t.name.as_str()),
                    Cell::from(*unit),
                    Cell::Num(x),
                    Cell::Num(y),
                ]);
            }
        }
    }
    for p in pulses {
        rows.push(vec![
            Cell::from(format!("pulse {}", PULSE_NAMES[p.channel])),
            Cell::from("start/end (s)"),
            Cell::Num(p.t0),
            Cell::Num(p.t1),
        ]);
    }
    write_csv(&csv_path(png), &["series", "unit", "t_s", "value"], &rows)?;

    let t_range = style::range(tc.iter().chain(tt.iter()).copied(), 0.0);
    let root = BitMapBackend::new(png, style::TALL).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(60);
    head.draw(&Text::new(
        format!("Fig. 10 analogue: {title}"),
        (20, 6),
        style::title(),
    ))?;
    let mut x = 20;
    let legend = "shaded: disturbance pulses on";
    head.draw(&Text::new(legend, (x, 34), style::text(16)))?;
    x += 250;
    for (i, n) in PULSE_NAMES.iter().enumerate() {
        head.draw(&Rectangle::new(
            [(x, 34), (x + 18, 50)],
            PULSE_COLOURS[i].mix(0.5).filled(),
        ))?;
        head.draw(&Text::new(*n, (x + 22, 34), style::text(16)))?;
        x += 70;
    }
    head.draw(&Text::new(
        "left: decoupled measurements (/controller v), right: disk motion (/truth q)",
        (x + 20, 34),
        style::text(16),
    ))?;
    let cols = body.split_evenly((3, 2));
    for (k, (unit, traces)) in left.iter().enumerate() {
        let name = &traces[0].name;
        let panel = Panel {
            pulses,
            empty_note: "no /controller messages in this recording",
            ..Panel::new(name, unit, t_range, traces)
        };
        time_panel(&cols[2 * k], &panel)?;
    }
    for (k, (unit, traces)) in right.iter().enumerate() {
        let names: Vec<&str> = traces.iter().map(|t| t.name.as_str()).collect();
        let title = names.join(", ");
        let panel = Panel {
            pulses,
            empty_note: "no /truth messages in this recording",
            ..Panel::new(&title, unit, t_range, traces)
        };
        time_panel(&cols[2 * k + 1], &panel)?;
    }
    root.present()?;
    Ok(())
}
