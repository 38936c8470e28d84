//! Figures of `levsim margins`: the loop-at-a-time Nyquist plots at the plant input (Fig. 9
//! style, near −1) with each channel's exclusion disk drawn, and σ̄(S), σ̄(T) at the input and
//! the output over frequency.
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::Complex;
use plotters::prelude::*;

use super::csv::{csv_path, write_columns};
use super::style::{self, colour};
use super::PlotError;
use levsim_analysis::margins::{LoopModel, Margins, Side};
use levsim_analysis::Analysis;
use levsim_control::closed_loop::MimoController;

/// The critical region of the disk margin α (skew σ): l must avoid −1/f for every f in
/// D(α, σ), a disk on the real axis between −1/γ_min and −1/γ_max (a half-plane when
/// γ_max is unbounded). Returns (centre, radius); `None` for a half-plane.
pub fn exclusion_disk(gain_range: [f64; 2]) -> Option<(f64, f64)> {
    let [lo, hi] = gain_range;
    if !hi.is_finite() || lo <= 0.0 {
        return None;
    }
    let (a, b) = (-1.0 / lo, -1.0 / hi);
    Some(((a + b) / 2.0, (b - a).abs() / 2.0))
}

/// The loop-at-a-time loop gains l_j = 1/S_jj − 1 at the plant input (the other loops
/// closed) on `f_hz`, one curve per channel.
fn loops_at_a_time(lm: &LoopModel<'_>, f_hz: &[f64]) -> Vec<Vec<Complex<f64>>> {
    (0..lm.names(Side::Input).len())
        .map(|j| {
            f_hz.iter()
                .map(|&f| {
                    lm.at(2.0 * PI * f)
                        .sensitivity(Side::Input)
                        .map_or(Complex::new(f64::NAN, 0.0), |s| {
                            Complex::new(1.0, 0.0) / s[(j, j)] - 1.0
                        })
                })
                .collect()
        })
        .collect()
}

fn nyquist(a: &Analysis, k: &MimoController, m: &Margins, png: &Path) -> Result<(), PlotError> {
    let lm = LoopModel::new(&a.plant, &a.ft, k);
    let names = lm.names(Side::Input);
    let f_hz = style::log_grid(1e-3, 0.5 / a.plant.ts, 2000, &[]);
    let curves = loops_at_a_time(&lm, &f_hz);
    let mut cols: Vec<Vec<f64>> = vec![f_hz.clone()];
    for l in &curves {
        cols.push(l.iter().map(|c| c.re).collect());
        cols.push(l.iter().map(|c| c.im).collect());
    }
    let refs: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
    // l_uz_re, l_uz_im, l_uphi_re, … (l_u1_re, … for a law driving the DAC)
    let mut header = vec!["f_hz".to_string()];
    for n in names {
        let short = n.replace('_', "");
        header.push(format!("l_{short}_re"));
        header.push(format!("l_{short}_im"));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    write_columns(&csv_path(png), &header, &refs)?;
    style::init_fonts();
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(40);
    head.draw(&Text::new(
        "Loop at a time at the plant input (the other loops closed), near −1, with the disk-margin exclusion disk",
        (20, 8),
        style::title(),
    ))?;
    let panels = body.split_evenly((1, names.len()));
    let (x, y) = ((-3.0, 1.0), (-2.0, 2.0));
    for (j, area) in panels.iter().enumerate() {
        let c = &m.input.channels[j];
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{}: disk α = {:.3}", names[j], c.disk_margin),
                style::text(18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
        chart
            .configure_mesh()
            .x_desc("Re")
            .y_desc("Im")
            .label_style(style::tick())
            .draw()?;
        if let Some((cx, r)) = exclusion_disk(c.disk_gain_range) {
            let ring: Vec<(f64, f64)> = (0..=200)
                .map(|k| {
                    let t = 2.0 * PI * k as f64 / 200.0;
                    (cx + r * t.cos(), r * t.sin())
                })
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(
                ring.clone(),
                RGBColor(220, 0, 0).mix(0.15).filled(),
            )))?;
            chart.draw_series(LineSeries::new(ring, RGBColor(220, 0, 0).stroke_width(1)))?;
        }
        let col = colour(j);
        let pts: Vec<(f64, f64)> = curves[j].iter().map(|c| (c.re, c.im)).collect();
        for seg in style::clip_polyline(&pts, x, y, false, false) {
            chart.draw_series(LineSeries::new(seg, col.stroke_width(2)))?;
        }
        let mirror: Vec<(f64, f64)> = curves[j].iter().map(|c| (c.re, -c.im)).collect();
        for seg in style::clip_polyline(&mirror, x, y, false, false) {
            chart.draw_series(DashedLineSeries::new(
                seg,
                8,
                5,
                ShapeStyle::from(&col.mix(0.6)).stroke_width(2),
            ))?;
        }
        chart.draw_series(std::iter::once(Cross::new(
            (-1.0, 0.0),
            8,
            RGBColor(220, 0, 0).stroke_width(3),
        )))?;
    }
    root.present()?;
    Ok(())
}

fn sigma(m: &Margins, png: &Path) -> Result<(), PlotError> {
    let (i, o) = (&m.input.sigma, &m.output.sigma);
    write_columns(
        &csv_path(png),
        &[
            "f_hz",
            "input_s_max",
            "input_t_max",
            "output_s_max",
            "output_t_max",
        ],
        &[&i.freq_hz, &i.s_max, &i.t_max, &o.s_max, &o.t_max],
    )?;
    style::init_fonts();
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(40);
    head.draw(&Text::new(
        "Largest singular values of S and T, loop broken at the plant input and at the output",
        (20, 8),
        style::title(),
    ))?;
    let panels = body.split_evenly((1, 2));
    for (area, s, what) in [(&panels[0], i, "input"), (&panels[1], o, "output")] {
        let (ylo, yhi) = style::log_range(
            s.s_max
                .iter()
                .chain(&s.t_max)
                .copied()
                .filter(|v| *v > 1e-6),
        );
        let (flo, fhi) = (s.freq_hz[0], s.freq_hz[s.freq_hz.len() - 1]);
        let mut chart = ChartBuilder::on(area)
            .caption(format!("at the plant {what}"), style::text(18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((flo..fhi).log_scale(), (ylo..yhi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("frequency (Hz)")
            .y_desc("σ̄")
            .x_label_formatter(&style::hz_label)
            .label_style(style::tick())
            .draw()?;
        for (k, (name, v)) in [("σ̄(S)", &s.s_max), ("σ̄(T)", &s.t_max)]
            .into_iter()
            .enumerate()
        {
            let col = colour(k);
            chart
                .draw_series(LineSeries::new(
                    s.freq_hz
                        .iter()
                        .copied()
                        .zip(v.iter().copied().map(|x| x.max(ylo))),
                    col.stroke_width(2),
                ))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(style::text(14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// One curve per channel, and a dashed reference line if given.
fn bode_curves<'a>(
    f_hz: &'a [f64],
    ys: &'a [Vec<f64>],
    names: &[&str],
    line: Option<&'a [f64]>,
) -> Vec<super::bode::Curve<'a>> {
    let solid = ys.iter().enumerate().map(|(j, y)| super::bode::Curve {
        label: names[j].to_string(),
        x: f_hz,
        y,
        colour: colour(j),
        dashed: false,
        width: 2,
        alpha: 1.0,
    });
    let dashed = line.map(|y| super::bode::Curve {
        label: "0 dB".into(),
        x: f_hz,
        y,
        colour: RGBColor(120, 120, 120),
        dashed: true,
        width: 1,
        alpha: 1.0,
    });
    solid.chain(dashed).collect()
}

/// Bode diagram of the same loop gains: |l_j| (dB) and ∠l_j (°), the 0 dB line and the
/// gain crossovers where the phase margins are read.
fn bode(a: &Analysis, k: &MimoController, png: &Path) -> Result<(), PlotError> {
    let lm = LoopModel::new(&a.plant, &a.ft, k);
    let names = lm.names(Side::Input);
    let f_hz = style::log_grid(1e-3, 0.5 / a.plant.ts, 600, &[]);
    let curves = loops_at_a_time(&lm, &f_hz);
    let db: Vec<Vec<f64>> = curves
        .iter()
        .map(|l| l.iter().map(|c| 20.0 * c.norm().log10()).collect())
        .collect();
    let deg: Vec<Vec<f64>> = curves
        .iter()
        .map(|l| l.iter().map(|c| c.arg().to_degrees()).collect())
        .collect();
    let mut header = vec!["f_hz".to_string()];
    let mut cols: Vec<&[f64]> = vec![&f_hz];
    for (j, n) in names.iter().enumerate() {
        let short = n.replace('_', "");
        header.push(format!("l_{short}_db"));
        header.push(format!("l_{short}_deg"));
        cols.push(&db[j]);
        cols.push(&deg[j]);
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    write_columns(&csv_path(png), &header, &cols)?;
    style::init_fonts();
    let zero = vec![0.0; f_hz.len()];
    let x_range = (f_hz[0], *f_hz.last().unwrap_or(&2500.0));
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(470);
    let (lo, hi) = style::range(db.iter().flatten().copied().filter(|v| v.is_finite()), 0.05);
    let lo = lo.max(hi - 160.0);
    super::bode::freq_panel(
        &top,
        "Loop at a time at the plant input (the other loops closed): l_j",
        "|l_j| (dB)",
        x_range,
        lo..hi,
        (lo, hi),
        &|v| format!("{v:.0}"),
        false,
        &bode_curves(&f_hz, &db, names, Some(&zero)),
        Some(SeriesLabelPosition::LowerLeft),
    )?;
    super::bode::freq_panel(
        &bottom,
        "",
        "∠l_j (°)",
        x_range,
        -180.0..180.0,
        (-180.0, 180.0),
        &|v| format!("{v:.0}"),
        false,
        &bode_curves(&f_hz, &deg, names, None),
        None,
    )?;
    root.present()?;
    Ok(())
}

/// Writes `margins_nyquist.png`, `margins_bode.png` and `margins_sigma.png` (each with its
/// CSV) to `dir`.
pub fn figures(
    a: &Analysis,
    k: &MimoController,
    m: &Margins,
    dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io {
        path: dir.display().to_string(),
        cause: e.to_string(),
    })?;
    let ny = dir.join("margins_nyquist.png");
    nyquist(a, k, m, &ny)?;
    let bd = dir.join("margins_bode.png");
    bode(a, k, &bd)?;
    let sg = dir.join("margins_sigma.png");
    sigma(m, &sg)?;
    Ok(vec![ny, bd, sg])
}
