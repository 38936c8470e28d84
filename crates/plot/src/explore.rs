//! The design charts of `levsim explore`: the fastest unstable pole, the trim ū, the control
//! authority and the retuned multi-loop disk margin over the first swept axis, one series per
//! value of the second (docs/design-space.md).
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::csv::{csv_path, write_csv, Cell};
use super::style::{self, colour};
use super::PlotError;
use levsim_analysis::explore::{AxisValue, DesignResult, ExploreResult};
use levsim_analysis::explore_report::fastest_pole;

/// The charted quantities: title, unit label, value of a design.
type Quantity = (&'static str, fn(&DesignResult) -> Option<f64>);

const QUANTITIES: [Quantity; 4] = [
    ("fastest unstable pole (rad/s)", fastest_pole),
    ("trim ū (V)", |d| d.checks.as_ref().map(|c| c.u_bar_v)),
    ("authority σ_min (m/s² per V)", |d| {
        d.checks.as_ref().map(|c| c.authority.sigma_min_m_s2_per_v)
    }),
    ("multi-loop disk margin, retuned", |d| {
        d.checks.as_ref().map(|c| c.multi_loop_disk_margin)
    }),
];

fn number(v: &AxisValue) -> Option<f64> {
    match v {
        AxisValue::Number(x) => Some(*x),
        AxisValue::File(_) => None,
    }
}

fn label(v: &AxisValue) -> String {
    match v {
        AxisValue::Number(x) => style::trim(*x),
        AxisValue::File(f) => f.clone(),
    }
}

/// x of a design: the first axis's number, or the design index for a layout axis.
fn x_of(d: &DesignResult) -> f64 {
    d.values.first().and_then(number).unwrap_or(d.index as f64)
}

/// Writes `design-space.png` (+ .csv) to `dir`.
pub fn figures(r: &ExploreResult, dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io {
        path: dir.display().to_string(),
        cause: e.to_string(),
    })?;
    let png = dir.join("design-space.png");
    write_table(r, &csv_path(&png))?;
    draw(r, &png)?;
    Ok(vec![png])
}

fn write_table(r: &ExploreResult, csv: &Path) -> Result<(), PlotError> {
    let mut header: Vec<&str> = vec!["index"];
    header.extend(r.config.axes.iter().map(|a| a.key.as_str()));
    header.extend(QUANTITIES.iter().map(|q| q.0));
    header.push("error");
    let rows: Vec<Vec<Cell>> = r
        .designs
        .iter()
        .map(|d| {
            let mut row = vec![Cell::Num(d.index as f64)];
            row.extend(d.values.iter().map(|v| match v {
                AxisValue::Number(x) => Cell::Num(*x),
                AxisValue::File(f) => Cell::Text(f.clone()),
            }));
            row.extend(
                QUANTITIES
                    .iter()
                    .map(|q| Cell::Num(q.1(d).unwrap_or(f64::NAN))),
            );
            row.push(Cell::Text(d.error.clone().unwrap_or_default()));
            row
        })
        .collect();
    write_csv(csv, &header, &rows)
}

/// The designs grouped by the second axis's value (one group without one).
fn series(r: &ExploreResult) -> Vec<(String, Vec<&DesignResult>)> {
    let mut groups: Vec<(String, Vec<&DesignResult>)> = Vec::new();
    for d in &r.designs {
        let name = d.values.get(1).map(label).unwrap_or_default();
        match groups.iter_mut().find(|g| g.0 == name) {
            Some(g) => g.1.push(d),
            None => groups.push((name, vec![d])),
        }
    }
    groups
}

fn draw(r: &ExploreResult, png: &Path) -> Result<(), PlotError> {
    style::init_fonts();
    let root = BitMapBackend::new(png, (1400, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((2, 2));
    let first = r.config.axes.first();
    let log_x = first.is_some_and(|a| a.log);
    let x_name = first.map_or("design", |a| a.key.as_str());
    let groups = series(r);
    let xs: Vec<f64> = r.designs.iter().map(x_of).collect();
    for (panel, (title, value)) in panels.iter().zip(QUANTITIES) {
        let ys: Vec<f64> = r.designs.iter().filter_map(value).collect();
        let (ylo, yhi) = style::range(ys.iter().copied(), 0.08);
        let mut b = ChartBuilder::on(panel);
        b.caption(title, style::title())
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70);
        if log_x {
            let (xlo, xhi) = style::log_range(xs.iter().copied());
            let mut chart = b.build_cartesian_2d((xlo..xhi).log_scale(), ylo..yhi)?;
            mesh_and_series(&mut chart, x_name, &groups, value)?;
        } else {
            let (xlo, xhi) = style::range(xs.iter().copied(), 0.05);
            let mut chart = b.build_cartesian_2d(xlo..xhi, ylo..yhi)?;
            mesh_and_series(&mut chart, x_name, &groups, value)?;
        }
    }
    root.present()?;
    Ok(())
}

fn mesh_and_series<'a, X>(
    chart: &mut ChartContext<
        'a,
        BitMapBackend<'a>,
        Cartesian2d<X, plotters::coord::types::RangedCoordf64>,
    >,
    x_name: &str,
    groups: &[(String, Vec<&DesignResult>)],
    value: fn(&DesignResult) -> Option<f64>,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(x_name)
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .draw()?;
    for (i, (name, designs)) in groups.iter().enumerate() {
        let col = colour(i);
        let pts: Vec<(f64, f64)> = designs
            .iter()
            .filter_map(|d| value(d).map(|y| (x_of(d), y)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3)));
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, col.filled())))?;
    }
    if groups.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(style::tick())
            .draw()?;
    }
    Ok(())
}
