//! Common look of the figures: the embedded font, colours, sizes, axis helpers.
use std::sync::Once;

use plotters::style::{FontFamily, FontStyle, RGBColor, TextStyle};

/// DejaVu Sans (Bitstream Vera licence, see `crates/plot/assets/fonts/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// Family name the font is registered under (plotters' default family).
pub const FAMILY: &str = "sans-serif";

/// Size of the single-chart figures (px).
pub const SIZE: (u32, u32) = (1200, 800);

/// Size of the multi-panel figures (Fig. 9, the recording plot) (px).
pub const TALL: (u32, u32) = (1200, 1000);

/// Registers the embedded font with plotters (once per process).
pub fn init_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // The font is a valid TTF compiled into the binary; failure is a build defect.
            if plotters::style::register_font(FAMILY, style, FONT).is_err() {
                panic!("embedded font DejaVuSans.ttf is not a valid font");
            }
        }
    });
}

/// Text in the embedded font at `size` px.
pub fn text(size: u32) -> TextStyle<'static> {
    TextStyle::from((FontFamily::Name(FAMILY), size as f64))
}

/// Chart titles.
pub fn title() -> TextStyle<'static> {
    text(24)
}

/// Tick labels.
pub fn tick() -> TextStyle<'static> {
    text(16)
}

/// Axis descriptions.
pub fn axis() -> TextStyle<'static> {
    text(18)
}

/// Series colours (Okabe–Ito, distinguishable with colour-vision deficiencies).
pub const COLOURS: [RGBColor; 7] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(213, 94, 0),    // vermillion
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(230, 159, 0),   // orange
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(0, 0, 0),       // black
];

/// The legend of every levsim chart: tick-sized labels on a translucent white box with a
/// black border, at `position`.
pub fn legend<'a, 'b: 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut plotters::chart::ChartContext<'a, plotters::prelude::BitMapBackend<'b>, CT>,
    position: plotters::chart::SeriesLabelPosition,
) -> Result<(), super::PlotError> {
    use plotters::prelude::*;
    chart
        .configure_series_labels()
        .position(position)
        .label_font(tick())
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Colour of series `i` (wraps).
pub fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

/// `n` log-spaced points from `lo` to `hi` (both included), with `extra` points merged in
/// (sorted, duplicates within 1e-12 relative removed).
pub fn log_grid(lo: f64, hi: f64, n: usize, extra: &[f64]) -> Vec<f64> {
    let (a, b) = (lo.log10(), hi.log10());
    let mut f: Vec<f64> = (0..n)
        .map(|i| 10f64.powf(a + (b - a) * i as f64 / (n.max(2) - 1) as f64))
        .collect();
    f.extend(extra.iter().copied().filter(|&x| x >= lo && x <= hi));
    f.sort_by(f64::total_cmp);
    f.dedup_by(|x, y| (*x - *y).abs() <= 1e-12 * y.abs());
    f
}

/// Tick label of a log frequency axis: 0.01, 0.1, 1, 10, 100, 1k.
pub fn hz_label(v: &f64) -> String {
    let v = *v;
    if v >= 1000.0 {
        format!("{}k", trim(v / 1000.0))
    } else {
        trim(v)
    }
}

/// A number with up to 3 significant decimals and no trailing zeros.
pub fn trim(v: f64) -> String {
    let s = if v.abs() >= 1.0 || v == 0.0 {
        format!("{v:.2}")
    } else {
        format!("{:.*}", (2.0 - v.abs().log10().floor()) as usize, v)
    };
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

/// Tick label of a log magnitude axis: powers of ten as 1e-3 etc.
pub fn pow10_label(v: &f64) -> String {
    let e = v.log10();
    if (e - e.round()).abs() < 1e-6 {
        format!("1e{}", e.round() as i32)
    } else {
        format!("{v:.1e}")
    }
}

/// Phase in degrees, unwrapped along the sequence (jumps > 180° removed).
pub fn unwrap_deg(rad: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(rad.len());
    let mut offset = 0.0;
    let mut prev: Option<f64> = None;
    for &p in rad {
        if let Some(q) = prev {
            let d = p - q;
            if d > std::f64::consts::PI {
                offset -= 2.0 * std::f64::consts::PI;
            } else if d < -std::f64::consts::PI {
                offset += 2.0 * std::f64::consts::PI;
            }
        }
        prev = Some(p);
        out.push((p + offset).to_degrees());
    }
    out
}

/// Largest axis end (absolute) [`range`] returns: values near ±f64::MAX (a stuck-at fault
/// can record them) are clamped here, so the span and its padding stay finite and the axis
/// can be drawn.
pub const AXIS_LIMIT: f64 = 1e300;

/// (min, max) of the finite values, clamped to ±[`AXIS_LIMIT`], padded by `pad` (at most 1)
/// of the span (or ±1 for a flat set). Always finite with lo < hi.
pub fn range(values: impl IntoIterator<Item = f64>, pad: f64) -> (f64, f64) {
    let pad = if pad.is_finite() {
        pad.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        if v.is_finite() {
            let v = v.clamp(-AXIS_LIMIT, AXIS_LIMIT);
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-300 || span <= 1e-12 * hi.abs().max(lo.abs()) {
        let d = if lo.abs() > 0.0 { 0.1 * lo.abs() } else { 1.0 };
        return (lo - d, hi + d);
    }
    (lo - pad * span, hi + pad * span)
}

/// (min, max) of the positive finite values for a log axis, widened to whole decades.
pub fn log_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values {
        if v.is_finite() && v > 0.0 {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    let a = 10f64.powf(lo.log10().floor());
    let b = 10f64.powf(hi.log10().ceil());
    if b <= a {
        (a / 10.0, a * 10.0)
    } else {
        (a, b)
    }
}

/// The part of segment a→b inside the box (Liang–Barsky); the ends are `a`/`b` exactly
/// where they are inside.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    x: (f64, f64),
    y: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x.0),
        (dx, x.1 - a.0),
        (-dy, a.1 - y.0),
        (dy, y.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                if r > t1 {
                    return None;
                }
                t0 = t0.max(r);
            } else {
                if r < t0 {
                    return None;
                }
                t1 = t1.min(r);
            }
        }
    }
    let at = |t: f64| (a.0 + t * dx, a.1 + t * dy);
    let p = if t0 == 0.0 { a } else { at(t0) };
    let q = if t1 == 1.0 { b } else { at(t1) };
    Some((p, q))
}

/// Clips a polyline to the box x × y: the pieces inside, cut exactly at the border
/// (plotters would clamp points outside onto the border instead). Non-finite points break
/// the line. With `log_x`/`log_y` the clipping is done in log coordinates (where the line is
/// drawn straight) and points ≤ 0 on a log axis break the line.
pub fn clip_polyline(
    pts: &[(f64, f64)],
    x: (f64, f64),
    y: (f64, f64),
    log_x: bool,
    log_y: bool,
) -> Vec<Vec<(f64, f64)>> {
    let fwd = |v: f64, log: bool| if log { v.log10() } else { v };
    let back = |v: f64, log: bool| if log { 10f64.powf(v) } else { v };
    let map = |p: (f64, f64)| {
        let q = (fwd(p.0, log_x), fwd(p.1, log_y));
        (q.0.is_finite() && q.1.is_finite()).then_some(q)
    };
    let (bx, by) = (
        (fwd(x.0, log_x), fwd(x.1, log_x)),
        (fwd(y.0, log_y), fwd(y.1, log_y)),
    );
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut flush = |cur: &mut Vec<(f64, f64)>| {
        if cur.len() >= 2 {
            out.push(std::mem::take(cur));
        } else {
            cur.clear();
        }
    };
    for w in pts.windows(2) {
        let (Some(a), Some(b)) = (map(w[0]), map(w[1])) else {
            flush(&mut cur);
            continue;
        };
        match clip_segment(a, b, bx, by) {
            Some((p, q)) => {
                if cur.last() != Some(&p) {
                    flush(&mut cur);
                    cur.push(p);
                }
                cur.push(q);
                if q != b {
                    flush(&mut cur);
                }
            }
            None => flush(&mut cur),
        }
    }
    flush(&mut cur);
    out.into_iter()
        .map(|s| {
            s.into_iter()
                .map(|p| (back(p.0, log_x), back(p.1, log_y)))
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_near_f64_max_are_finite() {
        for vals in [
            vec![f64::MAX, -f64::MAX],
            vec![f64::MAX, f64::MAX],
            vec![-f64::MAX, 0.0, f64::NAN, f64::INFINITY],
        ] {
            let (lo, hi) = range(vals.iter().copied(), 0.08);
            assert!(
                lo.is_finite() && hi.is_finite() && lo < hi,
                "{vals:?}: {lo} {hi}"
            );
            assert!((hi - lo).is_finite(), "{vals:?}");
        }
    }

    #[test]
    fn clipping_cuts_at_the_border() {
        let pts = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.5, 0.5), (0.5, -0.5)];
        let s = clip_polyline(&pts, (-1.0, 1.0), (-1.0, 1.0), false, false);
        assert_eq!(s.len(), 2, "{s:?}");
        assert_eq!(s[0], vec![(0.0, 0.0), (1.0, 0.0)]);
        assert_eq!(s[1], vec![(1.0, 1.0), (0.5, 0.5), (0.5, -0.5)]);
        let l = clip_polyline(
            &[(1.0, 1.0), (100.0, 1e-4)],
            (1.0, 100.0),
            (1e-2, 10.0),
            true,
            true,
        );
        assert!(
            (l[0][1].0 - 10.0).abs() < 1e-9 && (l[0][1].1 - 1e-2).abs() < 1e-12,
            "{l:?}"
        );
    }

    #[test]
    fn grid_includes_extra_points_once() {
        let g = log_grid(0.01, 100.0, 5, &[1.0, 3.0, 1000.0]);
        let want = [0.01, 0.1, 1.0, 3.0, 10.0, 100.0];
        assert_eq!(g.len(), want.len(), "{g:?}");
        for (a, b) in g.iter().zip(want) {
            assert!((a - b).abs() <= 1e-12 * b, "{g:?}");
        }
    }

    #[test]
    fn labels_and_unwrap() {
        assert_eq!(hz_label(&1000.0), "1k");
        assert_eq!(hz_label(&0.01), "0.01");
        assert_eq!(hz_label(&2500.0), "2.5k");
        assert_eq!(pow10_label(&1e-3), "1e-3");
        let u = unwrap_deg(&[3.0, -3.0]);
        assert!((u[1] - (2.0 * std::f64::consts::PI - 3.0).to_degrees()).abs() < 1e-9);
    }
}
