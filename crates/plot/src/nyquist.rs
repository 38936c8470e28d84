//! Fig. 9: Nyquist plots of the z and tilt loop gains L = G·P~_ii with the reference
//! controller (Tustin-discretized), the critical point −1 marked.
use std::f64::consts::PI;
use std::path::Path;

use nalgebra::Complex;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::{csv_path, write_columns};
use super::style::{self, colour};
use super::PlotError;
use levsim_analysis::{decoupled_plant, Analysis};
use levsim_control::closed_loop::discretize_loops;
use levsim_control::config::Loops;

/// Lowest frequency of the Nyquist plots (Hz).
pub const F_MIN_HZ: f64 = 0.001;
/// Points of the (log-spaced) positive-frequency grid.
pub const N_FREQ: usize = 2000;
/// The full views show |L| up to this radius.
pub const CLIP_RADIUS: f64 = 5.0;

/// Loop gains on the positive frequency grid (the negative half is the conjugate).
pub struct LoopGains {
    pub f_hz: Vec<f64>,
    /// L_z = G_z · P~_zz.
    pub z: Vec<Complex<f64>>,
    /// L_φ = G_φ · P~_φφ.
    pub tilt: Vec<Complex<f64>>,
}

/// L_z and L_φ from [`F_MIN_HZ`] to the Nyquist frequency. The Fig. 8 loops are negative
/// feedback (u = −G v), so the closed loop is stable iff L encircles −1 counter-clockwise
/// once per unstable pole of L.
pub fn loop_gains(a: &Analysis, loops: &Loops) -> LoopGains {
    let ts = a.plant.ts;
    let g = discretize_loops(loops, ts);
    let f_hz = style::log_grid(F_MIN_HZ, 0.5 / ts, N_FREQ, &[0.01, 0.1, 1.0, 10.0, 100.0]);
    let mut z = Vec::with_capacity(f_hz.len());
    let mut tilt = Vec::with_capacity(f_hz.len());
    for &f in &f_hz {
        let w = 2.0 * PI * f;
        let pt = decoupled_plant(&a.plant, &a.ft, w);
        z.push(g[0].response(w, ts) * pt[(0, 0)]);
        tilt.push(g[1].response(w, ts) * pt[(1, 1)]);
    }
    LoopGains { f_hz, z, tilt }
}

/// The closed Nyquist contour: the positive half, then its mirror (conjugate) back.
pub fn contour(l: &[Complex<f64>]) -> Vec<Complex<f64>> {
    let mut c: Vec<Complex<f64>> = l.to_vec();
    c.extend(l.iter().rev().map(|v| v.conj()));
    c
}

/// Net counter-clockwise encirclements of `about` by the closed polyline `pts`.
pub fn encirclements(pts: &[Complex<f64>], about: Complex<f64>) -> i64 {
    let mut total = 0.0;
    for i in 0..pts.len() {
        let a = pts[i] - about;
        let b = pts[(i + 1) % pts.len()] - about;
        total += (b / a).arg();
    }
    (total / (2.0 * PI)).round() as i64
}

/// Linear points for plotters.
fn xy(l: impl Iterator<Item = Complex<f64>>) -> Vec<(f64, f64)> {
    l.map(|c| (c.re, c.im)).collect()
}

/// Whether a panel draws the unit circle (the zoomed views near −1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Guide {
    Axes,
    UnitCircle,
}

/// One Nyquist panel: the loop gain `l` at `f_hz`, in the view `x` × `y`.
struct Panel<'a> {
    title: String,
    l: &'a [Complex<f64>],
    f_hz: &'a [f64],
    view: ((f64, f64), (f64, f64)),
    col: RGBColor,
    guide: Guide,
}

fn panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, p: &Panel<'_>) -> Result<(), PlotError> {
    let (title, l, f_hz, col) = (p.title.as_str(), p.l, p.f_hz, p.col);
    let (x, y) = p.view;
    let mut chart = ChartBuilder::on(area)
        .caption(title, style::text(20))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc("Re L")
        .y_desc("Im L")
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let grey = RGBColor(150, 150, 150);
    // axes through the origin
    chart.draw_series(LineSeries::new(vec![(x.0, 0.0), (x.1, 0.0)], grey))?;
    chart.draw_series(LineSeries::new(vec![(0.0, y.0), (0.0, y.1)], grey))?;
    if p.guide == Guide::UnitCircle {
        let circle = (0..=200).map(|k| {
            let t = 2.0 * PI * k as f64 / 200.0;
            (t.cos(), t.sin())
        });
        let circle: Vec<(f64, f64)> = circle.collect();
        for seg in style::clip_polyline(&circle, x, y, false, false) {
            chart.draw_series(DashedLineSeries::new(
                seg,
                4,
                4,
                ShapeStyle::from(&grey).stroke_width(1),
            ))?;
        }
    }
    for (i, seg) in style::clip_polyline(&xy(l.iter().copied()), x, y, false, false)
        .into_iter()
        .enumerate()
    {
        let a = chart.draw_series(LineSeries::new(seg, col.stroke_width(2)))?;
        if i == 0 {
            a.label("ω > 0").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(3))
            });
        }
    }
    let mirror = xy(l.iter().map(|c| c.conj()));
    for (i, seg) in style::clip_polyline(&mirror, x, y, false, false)
        .into_iter()
        .enumerate()
    {
        let a = chart.draw_series(DashedLineSeries::new(
            seg,
            8,
            5,
            ShapeStyle::from(&col.mix(0.6)).stroke_width(2),
        ))?;
        if i == 0 {
            a.label("ω < 0 (mirror)").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 10, y)], col.stroke_width(3))
            });
        }
    }
    // frequency markers on the positive branch
    let inside = |c: &Complex<f64>| c.re > x.0 && c.re < x.1 && c.im > y.0 && c.im < y.1;
    let mut drawn: Vec<Complex<f64>> = Vec::new();
    let near = |a: &Complex<f64>, b: &Complex<f64>| {
        ((a.re - b.re) / (x.1 - x.0)).abs() < 0.06 && ((a.im - b.im) / (y.1 - y.0)).abs() < 0.04
    };
    for mark in [0.01, 0.1, 1.0, 10.0, 100.0] {
        if let Some(i) = f_hz.iter().position(|f| (f - mark).abs() < 1e-9 * mark) {
            let c = l[i];
            if inside(&c) && !drawn.iter().any(|d| near(d, &c)) {
                drawn.push(c);
                chart.draw_series(std::iter::once(Circle::new((c.re, c.im), 4, col.filled())))?;
                chart.draw_series(std::iter::once(Text::new(
                    format!("{} Hz", style::hz_label(&mark)),
                    (c.re, c.im),
                    style::text(14),
                )))?;
            }
        }
    }
    let red = RGBColor(220, 0, 0);
    chart
        .draw_series(std::iter::once(Cross::new(
            (-1.0, 0.0),
            8,
            red.stroke_width(3),
        )))?
        .label("critical point −1")
        .legend(move |(x, y)| Cross::new((x + 8, y), 6, red.stroke_width(3)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(style::text(14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// The full view: the part of the curve within [`CLIP_RADIUS`], −1 included.
fn full_view(l: &[Complex<f64>]) -> ((f64, f64), (f64, f64)) {
    let inside: Vec<&Complex<f64>> = l.iter().filter(|c| c.norm() <= CLIP_RADIUS).collect();
    let (xlo, xhi) = style::range(inside.iter().map(|c| c.re).chain([-1.2, 0.2]), 0.05);
    let ymax = inside.iter().map(|c| c.im.abs()).fold(0.5f64, f64::max) * 1.05;
    ((xlo, xhi), (-ymax, ymax))
}

/// Fig. 9: Nyquist plots of L_z and L_φ; top a view clipped to |L| ≤ 5, bottom zoomed on −1.
pub fn fig9_nyquist(a: &Analysis, loops: &Loops, png: &Path) -> Result<(), PlotError> {
    style::init_fonts();
    let d = loop_gains(a, loops);
    let re = |v: &[Complex<f64>]| v.iter().map(|c| c.re).collect::<Vec<_>>();
    let im = |v: &[Complex<f64>]| v.iter().map(|c| c.im).collect::<Vec<_>>();
    let (zr, zi, tr, ti) = (re(&d.z), im(&d.z), re(&d.tilt), im(&d.tilt));
    write_columns(
        &csv_path(png),
        &["f_hz", "Lz_re", "Lz_im", "Lphi_re", "Lphi_im"],
        &[&d.f_hz, &zr, &zi, &tr, &ti],
    )?;
    let nz = encirclements(&contour(&d.z), Complex::new(-1.0, 0.0));
    let nt = encirclements(&contour(&d.tilt), Complex::new(-1.0, 0.0));

    let root = BitMapBackend::new(png, style::TALL).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(40);
    head.draw(&Text::new(
        "Fig. 9 analogue: Nyquist plots of the loop gains L = G·P~ii (reference controller, Tustin)",
        (20, 8),
        style::title(),
    ))?;
    let panels = body.split_evenly((2, 2));
    let zoom = ((-2.0, 0.3), (-1.15, 1.15));
    let views = [
        Panel {
            title: format!("z: L = Gz·(vz/uz), |L| ≤ {CLIP_RADIUS}; ccw encirclements of −1: {nz}"),
            l: &d.z,
            f_hz: &d.f_hz,
            view: full_view(&d.z),
            col: colour(0),
            guide: Guide::Axes,
        },
        Panel {
            title: format!("tilt: L = Gφ·(vφ/uφ), |L| ≤ {CLIP_RADIUS}; ccw encirclements: {nt}"),
            l: &d.tilt,
            f_hz: &d.f_hz,
            view: full_view(&d.tilt),
            col: colour(1),
            guide: Guide::Axes,
        },
        Panel {
            title: "z loop, near −1 (dashed: unit circle)".to_string(),
            l: &d.z,
            f_hz: &d.f_hz,
            view: zoom,
            col: colour(0),
            guide: Guide::UnitCircle,
        },
        Panel {
            title: "tilt loop, near −1 (dashed: unit circle)".to_string(),
            l: &d.tilt,
            f_hz: &d.f_hz,
            view: zoom,
            col: colour(1),
            guide: Guide::UnitCircle,
        },
    ];
    for (area, p) in panels.iter().zip(&views) {
        panel(area, p)?;
    }
    root.present()?;
    Ok(())
}
