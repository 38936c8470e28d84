//! Figures of `levsim identify --closed-loop`: the identified frequency response (points
//! ± 2σ) over the model's (lines) as Fig. 5 (ζ/u, first input) and Fig. 7 (the decoupled
//! plant) analogues, and the identified poles in the s-plane against the model's.
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::{Complex, DMatrix};
use plotters::prelude::*;

use super::csv::{csv_path, write_columns};
use super::style::{self, colour};
use super::PlotError;
use levsim_analysis::plant_id::{Frf, PlantId};
use levsim_analysis::plant_id_compare::model_plant;
use levsim_control::decoupling::m_matrix;
use levsim_model::linearize::SampledModel;

type C64 = Complex<f64>;

/// The model behind the lines: P and P_ft.
pub struct ModelLines<'a> {
    pub plant: &'a SampledModel,
    pub ft: &'a SampledModel,
    /// Model poles (s, rad/s) to mark.
    pub poles: Vec<C64>,
}

/// One panel's entries: (row, column, label).
type Entries<'a> = &'a [(usize, usize, &'a str)];

fn magnitude_chart(
    png: &Path,
    title: &str,
    frf: &Frf,
    entries: Entries<'_>,
    model: Option<&dyn Fn(f64) -> DMatrix<C64>>,
) -> Result<(), PlotError> {
    let f = &frf.freq_hz;
    let (f_lo, f_hi) = (f[0] / 1.5, f[f.len() - 1] * 1.5);
    let grid = style::log_grid(f_lo, f_hi, 300, &[]);
    let lines: Vec<Vec<f64>> = match model {
        Some(m) => {
            let resp: Vec<DMatrix<C64>> = grid.iter().map(|&x| m(2.0 * PI * x)).collect();
            entries
                .iter()
                .map(|&(r, c, _)| resp.iter().map(|g| g[(r, c)].norm()).collect())
                .collect()
        }
        None => vec![],
    };
    let mut header = vec!["f_hz".to_string()];
    let mut cols: Vec<Vec<f64>> = vec![f.clone()];
    for &(r, c, name) in entries {
        header.push(format!("{name} |V/V|"));
        header.push(format!("{name} sigma"));
        cols.push(frf.g.iter().map(|g| g[(r, c)].norm()).collect());
        cols.push(frf.sigma.iter().map(|s| s[(r, c)]).collect());
    }
    let h: Vec<&str> = header.iter().map(String::as_str).collect();
    let cr: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
    write_columns(&csv_path(png), &h, &cr)?;
    let vals = cols[1..]
        .iter()
        .step_by(2)
        .flatten()
        .chain(lines.iter().flatten())
        .copied()
        .filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = style::log_range(vals);
    // six decades below the largest value: the model's vanishing entries would squash the rest
    let lo = lo.max(hi * 1e-6);
    style::init_fonts();
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = magnitude_axes(&root, title, (f_lo, f_hi), (lo, hi))?;
    for (i, &(r, c, name)) in entries.iter().enumerate() {
        let col = colour(i);
        if let Some(l) = lines.get(i) {
            chart
                .draw_series(LineSeries::new(
                    grid.iter().copied().zip(l.iter().copied()),
                    col.stroke_width(2),
                ))?
                .label(format!("{name} model"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(3))
                });
        }
        let pts: Vec<(f64, f64, f64)> = frf
            .g
            .iter()
            .zip(&frf.sigma)
            .zip(f)
            .map(|((g, s), &x)| (x, g[(r, c)].norm(), s[(r, c)]))
            .collect();
        chart.draw_series(pts.iter().filter(|p| p.2.is_finite()).map(|&(x, m, s)| {
            PathElement::new(
                vec![(x, (m - 2.0 * s).max(lo)), (x, m + 2.0 * s)],
                col.stroke_width(1),
            )
        }))?;
        chart
            .draw_series(
                pts.iter()
                    .map(|&(x, m, _)| Circle::new((x, m), 3, col.filled())),
            )?
            .label(format!("{name} identified ± 2σ"))
            .legend(move |(x, y)| Circle::new((x + 12, y), 4, col.filled()));
    }
    style::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    root.present()?;
    Ok(())
}

fn poles_chart(png: &Path, id: &PlantId, model: &[C64]) -> Result<(), PlotError> {
    let Some(par) = &id.parametric else {
        return Ok(());
    };
    let ident: Vec<&levsim_analysis::plant_id::Pole> = par.poles.iter().collect();
    let re: Vec<f64> = ident.iter().map(|p| p.re).collect();
    let im: Vec<f64> = ident.iter().map(|p| p.im).collect();
    let sre: Vec<f64> = ident.iter().map(|p| p.sigma_re).collect();
    let sim: Vec<f64> = ident.iter().map(|p| p.sigma_im).collect();
    write_columns(
        &csv_path(png),
        &["re_rad_s", "im_rad_s", "sigma_re", "sigma_im"],
        &[&re, &im, &sre, &sim],
    )?;
    // the slow poles: the band of the mechanical modes
    let slow = |s: &C64| s.norm() < 50.0;
    let all: Vec<C64> = ident
        .iter()
        .map(|p| C64::new(p.re, p.im))
        .chain(model.iter().copied())
        .filter(slow)
        .collect();
    let (xlo, xhi) = style::range(all.iter().map(|s| s.re).chain([0.0]), 0.1);
    let ymax = all.iter().map(|s| s.im.abs()).fold(0.5, f64::max) * 1.15;
    style::init_fonts();
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Identified poles (order {}, {}) against the model's, |s| < 50 rad/s",
                par.order, par.rule
            ),
            style::title(),
        )
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(xlo..xhi, -ymax..ymax)?;
    chart
        .configure_mesh()
        .x_desc("Re s (rad/s)")
        .y_desc("Im s (rad/s)")
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .draw()?;
    let mc = colour(1);
    chart
        .draw_series(model.iter().filter(|s| slow(s)).flat_map(|s| {
            [C64::new(s.re, s.im), C64::new(s.re, -s.im)]
                .map(|q| Cross::new((q.re, q.im), 8, mc.stroke_width(2)))
        }))?
        .label("model")
        .legend(move |(x, y)| Cross::new((x + 12, y), 6, mc.stroke_width(2)));
    let ic = colour(0);
    chart
        .draw_series(
            ident
                .iter()
                .filter(|p| slow(&C64::new(p.re, p.im)))
                .flat_map(|p| [p.im, -p.im].map(|y| Circle::new((p.re, y), 5, ic.stroke_width(2)))),
        )?
        .label("identified")
        .legend(move |(x, y)| Circle::new((x + 12, y), 5, ic.stroke_width(2)));
    style::legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present()?;
    Ok(())
}

/// Writes the figures to `dir`; returns their paths.
pub fn figures(
    id: &PlantId,
    model: Option<&ModelLines<'_>>,
    dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io {
        path: dir.display().to_string(),
        cause: e.to_string(),
    })?;
    let b = id.basis;
    let m = m_matrix().map(|v| C64::new(v, 0.0));
    let to_dec = b.to_decoupled();
    let input = match b {
        levsim_analysis::plant_id::InputBasis::Dac => "u1",
        levsim_analysis::plant_id::InputBasis::Decoupled => "u_z",
    };
    let fig5 = dir.join("identified-plant.png");
    let e5 = [
        (0, 0, format!("ζ1/{input}")),
        (1, 0, format!("ζ2/{input}")),
        (2, 0, format!("ζ3/{input}")),
        (4, 0, format!("ζ5/{input}")),
    ];
    let e5r: Vec<(usize, usize, &str)> = e5.iter().map(|(r, c, n)| (*r, *c, n.as_str())).collect();
    let pm = model.map(|ml| move |w: f64| model_plant(ml.plant, b, w));
    magnitude_chart(
        &fig5,
        "Fig. 5 analogue: plant ζ/u identified in closed loop",
        &id.plant,
        &e5r,
        pm.as_ref().map(|f| f as &dyn Fn(f64) -> DMatrix<C64>),
    )?;
    let fig7 = dir.join("identified-decoupled.png");
    let (frf, what) = match &id.decoupled_mech {
        Some(d) => (d, "M(P − P_ft)N"),
        None => (&id.decoupled, "M P N"),
    };
    let mech = id.decoupled_mech.is_some();
    let dm = model.map(|ml| {
        let (m, to_dec) = (m.clone(), to_dec.clone());
        move |w: f64| {
            let p = model_plant(ml.plant, b, w);
            let p = if mech {
                p - model_plant(ml.ft, b, w)
            } else {
                p
            };
            &m * p * &to_dec
        }
    });
    magnitude_chart(
        &fig7,
        &format!("Fig. 7 analogue: decoupled plant {what} identified in closed loop"),
        frf,
        &[(0, 0, "vz/uz"), (1, 1, "vφ/uφ"), (3, 1, "vx/uφ")],
        dm.as_ref().map(|f| f as &dyn Fn(f64) -> DMatrix<C64>),
    )?;
    let poles = dir.join("identified-poles.png");
    poles_chart(&poles, id, model.map(|m| m.poles.as_slice()).unwrap_or(&[]))?;
    Ok(vec![fig5, fig7, poles])
}

/// A log–log chart over frequency.
pub(crate) type LogLogChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<LogCoord<f64>, LogCoord<f64>>>;

/// Log–log axes of a magnitude (V/V) over frequency (Hz) chart, titled `title`.
pub(crate) fn magnitude_axes<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    (f_lo, f_hi): (f64, f64),
    (lo, hi): (f64, f64),
) -> Result<LogLogChart<'a, 'b>, PlotError> {
    let mut chart = ChartBuilder::on(root)
        .caption(title, style::title())
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((f_lo..f_hi).log_scale(), (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc("|·| (V/V)")
        .x_label_formatter(&style::hz_label)
        .y_label_formatter(&style::pow10_label)
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    Ok(chart)
}
