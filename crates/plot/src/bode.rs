//! Frequency responses: Fig. 5 (the sampled plant P) and Fig. 7 (the decoupled plant P~
//! against the kinematic perturbations).
use std::f64::consts::PI;
use std::path::Path;

use nalgebra::{Complex, DMatrix};
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::{csv_path, write_columns};
use super::style::{self, colour};
use super::PlotError;
use levsim_analysis::{decoupled_plant, kinematic_response, Analysis};
use levsim_base::numerics::{discrete_response, SingularResponse};

/// Lowest frequency of the Bode plots (Hz).
pub const F_MIN_HZ: f64 = 0.01;
/// Points of the frequency grid (log-spaced; 1 Hz and 10 Hz are added exactly).
pub const N_FREQ: usize = 300;

/// One curve of a chart.
pub struct Curve<'a> {
    pub label: String,
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub colour: RGBColor,
    pub dashed: bool,
    /// Stroke width (px) and opacity of a solid curve.
    pub width: u32,
    pub alpha: f64,
}

/// The frequency grid of the Bode plots: [`F_MIN_HZ`] to the Nyquist frequency of `ts`.
pub fn frequency_grid(ts: f64) -> Vec<f64> {
    style::log_grid(F_MIN_HZ, 0.5 / ts, N_FREQ, &[1.0, 10.0])
}

/// A chart with a log frequency axis (Hz) on `area`.
#[allow(clippy::too_many_arguments)]
pub fn freq_panel<Y>(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    title: &str,
    y_desc: &str,
    x_range: (f64, f64),
    y: Y,
    y_lim: (f64, f64),
    y_fmt: &dyn Fn(&f64) -> String,
    log_y: bool,
    curves: &[Curve<'_>],
    legend: Option<SeriesLabelPosition>,
) -> Result<(), PlotError>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(title, style::title())
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((x_range.0..x_range.1).log_scale(), y)?;
    chart
        .configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc(y_desc)
        .x_label_formatter(&style::hz_label)
        .y_label_formatter(y_fmt)
        .label_style(style::tick())
        .axis_desc_style(style::axis())
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for c in curves {
        let col = c.colour;
        let mut first = true;
        let pts: Vec<(f64, f64)> = c.x.iter().copied().zip(c.y.iter().copied()).collect();
        for seg in style::clip_polyline(&pts, x_range, y_lim, true, log_y) {
            let s = if c.dashed {
                ShapeStyle::from(&col).stroke_width(2)
            } else {
                ShapeStyle::from(&col.mix(c.alpha)).stroke_width(c.width)
            };
            let anno = if c.dashed {
                chart.draw_series(DashedLineSeries::new(seg, 10, 6, s))?
            } else {
                chart.draw_series(LineSeries::new(seg, s))?
            };
            if first {
                let dashed = c.dashed;
                anno.label(c.label.clone()).legend(move |(x, y)| {
                    let end = if dashed { x + 10 } else { x + 24 };
                    PathElement::new(vec![(x, y), (end, y)], col.stroke_width(3))
                });
                first = false;
            }
        }
    }
    let Some(legend) = legend else {
        return Ok(());
    };
    style::legend(&mut chart, legend)?;
    Ok(())
}

/// The data of Fig. 5: |·| (V/V) and phase (°, unwrapped) of the plotted entries of P.
pub struct PlantCurves {
    pub f_hz: Vec<f64>,
    /// Names, in column order.
    pub names: [&'static str; 5],
    pub mag: Vec<Vec<f64>>,
    pub phase_deg: Vec<Vec<f64>>,
}

/// ζ1/u1, ζ1/u1 − feedthrough, ζ2/u1, ζ3/u1, ζ5/u1 of the sampled plant.
pub fn plant_curves(a: &Analysis) -> PlantCurves {
    let (p, ft) = (&a.plant, &a.ft);
    let f_hz = frequency_grid(p.ts);
    let mut vals: Vec<Vec<Complex<f64>>> = (0..5).map(|_| Vec::with_capacity(f_hz.len())).collect();
    for &f in &f_hz {
        let w = 2.0 * PI * f;
        let r = discrete_response(&p.phi, &p.gamma, &p.c, w, p.ts)
            .unwrap_or_else(SingularResponse::unbounded);
        let rf = discrete_response(&ft.phi, &ft.gamma, &ft.c, w, ft.ts)
            .unwrap_or_else(SingularResponse::unbounded);
        vals[0].push(r[(0, 0)]);
        vals[1].push(r[(0, 0)] - rf[(0, 0)]);
        vals[2].push(r[(1, 0)]);
        vals[3].push(r[(2, 0)]);
        vals[4].push(r[(4, 0)]);
    }
    let mag = vals
        .iter()
        .map(|v| v.iter().map(|c| c.norm()).collect())
        .collect();
    let phase_deg = vals
        .iter()
        .map(|v| style::unwrap_deg(&v.iter().map(|c| c.arg()).collect::<Vec<_>>()))
        .collect();
    PlantCurves {
        f_hz,
        names: [
            "zeta1/u1",
            "zeta1/u1 - feedthrough",
            "zeta2/u1",
            "zeta3/u1",
            "zeta5/u1",
        ],
        mag,
        phase_deg,
    }
}

const FIG5_LABELS: [&str; 5] = ["ζ1/u1", "ζ1/u1 − P_ft", "ζ2/u1", "ζ3/u1", "ζ5/u1"];

/// Fig. 5: magnitude (dB) and phase of the sampled plant, 0.01 Hz to Nyquist.
pub fn fig5_plant(a: &Analysis, png: &Path) -> Result<(), PlotError> {
    style::init_fonts();
    let d = plant_curves(a);
    let mut header = vec!["f_hz".to_string()];
    for n in d.names {
        header.push(format!("{n} |V/V|"));
        header.push(format!("{n} phase_deg"));
    }
    let mut cols: Vec<&[f64]> = vec![&d.f_hz];
    for i in 0..5 {
        cols.push(&d.mag[i]);
        cols.push(&d.phase_deg[i]);
    }
    let h: Vec<&str> = header.iter().map(String::as_str).collect();
    write_columns(&csv_path(png), &h, &cols)?;

    let db: Vec<Vec<f64>> = d
        .mag
        .iter()
        .map(|m| m.iter().map(|v| 20.0 * v.log10()).collect())
        .collect();
    let x_range = (d.f_hz[0], *d.f_hz.last().unwrap_or(&2500.0));
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(470);
    fn curves<'a>(f: &'a [f64], ys: &'a [Vec<f64>]) -> Vec<Curve<'a>> {
        (0..5)
            .map(|i| Curve {
                label: FIG5_LABELS[i].to_string(),
                x: f,
                y: &ys[i],
                colour: colour(i),
                dashed: i == 1,
                width: 2,
                alpha: 1.0,
            })
            .collect()
    }
    let (lo, hi) = style::range(db.iter().flatten().copied(), 0.05);
    let lo = lo.max(hi - 180.0);
    freq_panel(
        &top,
        "Fig. 5 analogue: sampled plant P, input u1",
        "magnitude (dB re 1 V/V)",
        x_range,
        lo..hi,
        (lo, hi),
        &|v| format!("{v:.0}"),
        false,
        &curves(&d.f_hz, &db),
        Some(SeriesLabelPosition::LowerLeft),
    )?;
    let (plo, phi) = style::range(d.phase_deg.iter().flatten().copied(), 0.05);
    freq_panel(
        &bottom,
        "",
        "phase (°)",
        x_range,
        plo..phi,
        (plo, phi),
        &|v| format!("{v:.0}"),
        false,
        &curves(&d.f_hz, &d.phase_deg),
        None,
    )?;
    root.present()?;
    Ok(())
}

/// The data of Fig. 7: |P~| entries and the scaled kinematic responses (V/V).
pub struct DecoupledCurves {
    pub f_hz: Vec<f64>,
    /// |vz/uz|, |vφ/uφ|, |vx/uφ|.
    pub plant: [Vec<f64>; 3],
    /// |δz/uz| / s_z, |δφ/uφ| / s_φ, |δx/uφ| / s_x.
    pub kinematic: [Vec<f64>; 3],
    /// s_z (m/V), s_φ (rad/V), s_x (m/V).
    pub scale: [f64; 3],
}

/// (row, column) of vz/uz, vφ/uφ, vx/uφ in P~ and of δz/uz, δφ/uφ, δx/uφ in the kinematic
/// response.
const FIG7_ENTRIES: [(usize, usize); 3] = [(0, 0), (1, 1), (3, 1)];

pub fn decoupled_curves(a: &Analysis) -> DecoupledCurves {
    let sf = &a.report.scale_factors;
    let scale = [
        sf.z_um_per_v * 1e-6,
        sf.phi_mrad_per_v * 1e-3,
        sf.x_mm_per_v * 1e-3,
    ];
    let f_hz = frequency_grid(a.plant.ts);
    let mut plant: [Vec<f64>; 3] = Default::default();
    let mut kinematic: [Vec<f64>; 3] = Default::default();
    for &f in &f_hz {
        let w = 2.0 * PI * f;
        let pt: DMatrix<Complex<f64>> = decoupled_plant(&a.plant, &a.ft, w);
        let kin = kinematic_response(&a.plant, w);
        for (i, &(r, c)) in FIG7_ENTRIES.iter().enumerate() {
            plant[i].push(pt[(r, c)].norm());
            kinematic[i].push(kin[(r, c)].norm() / scale[i]);
        }
    }
    DecoupledCurves {
        f_hz,
        plant,
        kinematic,
        scale,
    }
}

/// Fig. 7: |P~| (vz/uz, vφ/uφ, vx/uφ) against the kinematic δz/uz, δφ/uφ, δx/uφ divided by
/// the scale factors, log-log.
pub fn fig7_decoupled(a: &Analysis, png: &Path) -> Result<(), PlotError> {
    style::init_fonts();
    let d = decoupled_curves(a);
    let header = [
        "f_hz",
        "vz/uz |V/V|",
        "vphi/uphi |V/V|",
        "vx/uphi |V/V|",
        "dz/uz / s_z |V/V|",
        "dphi/uphi / s_phi |V/V|",
        "dx/uphi / s_x |V/V|",
    ];
    let cols: Vec<&[f64]> = vec![
        &d.f_hz,
        &d.plant[0],
        &d.plant[1],
        &d.plant[2],
        &d.kinematic[0],
        &d.kinematic[1],
        &d.kinematic[2],
    ];
    write_columns(&csv_path(png), &header, &cols)?;

    let names = ["vz/uz", "vφ/uφ", "vx/uφ"];
    let kin_names = [
        format!("δz/uz ÷ {:.3} µm/V", d.scale[0] * 1e6),
        format!("δφ/uφ ÷ {:.3} mrad/V", d.scale[1] * 1e3),
        format!("δx/uφ ÷ {:.3} mm/V", d.scale[2] * 1e3),
    ];
    let mut curves = Vec::new();
    for i in 0..3 {
        curves.push(Curve {
            label: format!("|P~| {}", names[i]),
            x: &d.f_hz,
            y: &d.plant[i],
            colour: colour(i),
            dashed: false,
            width: 5,
            alpha: 0.45,
        });
        curves.push(Curve {
            label: format!("|{}|", kin_names[i]),
            x: &d.f_hz,
            y: &d.kinematic[i],
            colour: colour(i),
            dashed: true,
            width: 2,
            alpha: 1.0,
        });
    }
    let (lo, hi) = style::log_range(
        d.plant
            .iter()
            .chain(d.kinematic.iter())
            .flatten()
            .copied()
            .filter(|v| *v > 0.0),
    );
    let lo = lo.max(hi * 1e-9);
    let x_range = (d.f_hz[0], *d.f_hz.last().unwrap_or(&2500.0));
    let root = BitMapBackend::new(png, style::SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    freq_panel(
        &root,
        "Fig. 7 analogue: decoupled plant P~ vs. kinematic variables (scaled)",
        "magnitude (V/V)",
        x_range,
        (lo..hi).log_scale(),
        (lo, hi),
        &style::pow10_label,
        true,
        &curves,
        Some(SeriesLabelPosition::LowerLeft),
    )?;
    root.present()?;
    Ok(())
}
