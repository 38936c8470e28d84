//! The eigenvalues of the sampled plant as continuous-time equivalents in the s-plane (slow
//! region), labelled with their dominant coordinates.
use std::path::Path;

use plotters::prelude::*;

use super::csv::{csv_path, write_csv, Cell};
use super::style::{self, colour};
use super::PlotError;
use levsim_analysis::Eigen;

/// The slow region shown: |Re λ| < 20 and |Im λ| < 20 (rad/s).
pub const SLOW_RAD_S: f64 = 20.0;

/// Eigenvalues that coincide within this (rad/s) share one label.
const SAME_RAD_S: f64 = 0.05;

/// The eigenvalues in the slow region, with the labels of coinciding ones merged:
/// (re, im, label, multiplicity).
pub fn slow_eigenvalues(eig: &[Eigen]) -> Vec<(f64, f64, String, usize)> {
    let mut out: Vec<(f64, f64, String, usize)> = Vec::new();
    for e in eig
        .iter()
        .filter(|e| e.re.abs() < SLOW_RAD_S && e.im.abs() < SLOW_RAD_S)
    {
        if let Some(p) = out
            .iter_mut()
            .find(|p| (p.0 - e.re).abs() < SAME_RAD_S && (p.1 - e.im).abs() < SAME_RAD_S)
        {
            if !p.2.split(", ").any(|l| l == e.label) {
                p.2 = format!("{}, {}", p.2, e.label);
            }
            p.3 += 1;
        } else {
            out.push((e.re, e.im, e.label.clone(), 1));
        }
    }
    out
}

/// The s-plane plot of the slow eigenvalues (continuous equivalents ln(μ)/ts).
pub fn eigen_splane(eig: &[Eigen], png: &Path) -> Result<(), PlotError> {
    style::init_fonts();
    let slow = slow_eigenvalues(eig);
    let rows: Vec<Vec<Cell>> = eig
        .iter()
        .filter(|e| e.re.abs() < SLOW_RAD_S && e.im.abs() < SLOW_RAD_S)
        .map(|e| {
            vec![
                Cell::Num(e.re),
                Cell::Num(e.im),
                Cell::Num(e.freq_hz()),
                Cell::Num(e.damping()),
                Cell::from(e.label.as_str()),
                Cell::from(e.block.as_str()),
            ]
        })
        .collect();
    write_csv(
        &csv_path(png),
        &[
            "re_rad_s", "im_rad_s", "freq_hz", "damping", "label", "block",
        ],
        &rows,
    )?;

    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let lim = SLOW_RAD_S;
    // Fit the axes to the slow eigenvalues (origin included), room for the labels on the right.
    let (xlo, xhi) = style::range(slow.iter().map(|p| p.0).chain([0.0]), 0.1);
    let (xlo, xhi) = (xlo.max(-lim), (xhi + 0.35 * (xhi - xlo)).min(lim));
    let ymax = slow.iter().map(|p| p.1.abs()).fold(1.0, f64::max) * 1.6;
    let ymax = ymax.min(lim);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Eigenvalues of the sampled plant (continuous equivalents), |Re|, |Im| < {lim:.0} rad/s"
            ),
            style::title(),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(xlo..xhi, -ymax..ymax)?;
    chart
        .configure_mesh()
        .x_desc("Re λ (rad/s)")
        .y_desc("Im λ (rad/s)")
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    let grey = RGBColor(150, 150, 150);
    chart.draw_series(LineSeries::new(vec![(xlo, 0.0), (xhi, 0.0)], grey))?;
    chart.draw_series(LineSeries::new(
        vec![(0.0, -ymax), (0.0, ymax)],
        grey.stroke_width(2),
    ))?;
    let dy = 0.07 * ymax;
    let (stable, unstable) = (colour(0), RGBColor(220, 0, 0));
    let _ = lim;
    for (k, (re, im, label, mult)) in slow.iter().enumerate() {
        let col = if *re > 0.0 { unstable } else { stable };
        chart.draw_series(std::iter::once(Cross::new(
            (*re, *im),
            7,
            col.stroke_width(3),
        )))?;
        let label = label.replace("theta", "θ").replace("phi", "φ");
        let text = if *mult > 1 {
            format!("{label} (×{mult}): {re:.2}{:+.2}j rad/s", im)
        } else {
            format!("{label}: {re:.2}{:+.2}j rad/s", im)
        };
        // Stagger the labels of nearby eigenvalues (above, below, further above, …).
        let crowd = slow[..k]
            .iter()
            .filter(|p| (p.0 - re).abs() < 0.25 * (xhi - xlo) && (p.1 - im).abs() < 2.0 * dy)
            .count();
        let level = (crowd / 2 + 1) as f64 * if crowd % 2 == 0 { 1.0 } else { -1.0 };
        let side = if im.abs() > 1e-9 { im.signum() } else { 1.0 };
        let ty = *im + side * level * dy + if side * level > 0.0 { 0.5 * dy } else { 0.0 };
        chart.draw_series(std::iter::once(Text::new(
            text,
            (*re, ty),
            style::text(16).color(&col),
        )))?;
    }
    // legend entries
    chart
        .draw_series(Vec::<Cross<(f64, f64), i32>>::new())?
        .label("stable")
        .legend(move |(x, y)| Cross::new((x + 8, y), 6, stable.stroke_width(3)));
    chart
        .draw_series(Vec::<Cross<(f64, f64), i32>>::new())?
        .label("unstable (Re λ > 0)")
        .legend(move |(x, y)| Cross::new((x + 8, y), 6, unstable.stroke_width(3)));
    style::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
    root.present()?;
    Ok(())
}
