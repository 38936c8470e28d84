//! The readable summary of `levsim margins`.
use std::fmt::Write;

use super::margins::{ChannelMargins, Margins, SideMargins};

/// A margin and where it is: "1.234 (at 0.56 Hz)" (`unit` after the value), or "—" when the
/// loop has no such crossing.
fn at(v: Option<f64>, hz: Option<f64>, (digits, unit, hz_digits): (usize, &str, usize)) -> String {
    match (v, hz) {
        (Some(v), Some(hz)) => format!("{v:.digits$}{unit} (at {hz:.hz_digits$} Hz)"),
        (Some(v), None) => format!("{v:.digits$}{unit}"),
        (None, _) => "—".into(),
    }
}

fn channel_line(c: &ChannelMargins) -> String {
    format!(
        "  {:<8} GM {} / {}   PM {}   disk α {:.3} at {:.3} Hz: gain [{:.3}, {}], phase ±{:.1}°",
        c.channel,
        at(c.gain_margin_low, c.gain_margin_low_hz, (3, "", 3)),
        at(c.gain_margin_high, c.gain_margin_high_hz, (3, "", 2)),
        at(c.phase_margin_deg, c.phase_margin_hz, (1, "°", 3)),
        c.disk_margin,
        c.disk_margin_hz,
        c.disk_gain_range[0],
        if c.disk_gain_range[1].is_finite() {
            format!("{:.3}", c.disk_gain_range[1])
        } else {
            "∞".into()
        },
        c.disk_phase_deg
    )
}

fn side(w: &mut String, s: &SideMargins, what: &str) {
    let _ = writeln!(w, "broken at the plant {what} (the other loops closed):");
    for c in &s.channels {
        let _ = writeln!(w, "{}", channel_line(c));
    }
    let m = &s.multi_loop;
    let s_peak = s.sigma.s_max.iter().copied().fold(0.0, f64::max);
    let t_peak = s.sigma.t_max.iter().copied().fold(0.0, f64::max);
    let _ = writeln!(
        w,
        "  all channels at once: disk α {}{:.3} at {:.3} Hz: gain [{:.3}, {}], phase ±{:.1}°;  max σ̄(S) {:.3}, max σ̄(T) {:.3}",
        if m.exact { "" } else { "≥ " },
        m.disk_margin,
        m.disk_margin_hz,
        m.disk_gain_range[0],
        if m.disk_gain_range[1].is_finite() {
            format!("{:.3}", m.disk_gain_range[1])
        } else {
            "∞".into()
        },
        m.disk_phase_deg,
        s_peak,
        t_peak
    );
}

/// The summary: loop-at-a-time and multi-loop margins at the input and the output.
pub fn summary(m: &Margins) -> String {
    let mut w = String::new();
    let _ = writeln!(
        w,
        "closed-loop spectral radius {:.6} ({}); disks of skew σ = {}",
        m.spectral_radius,
        if m.spectral_radius < 1.0 {
            "stable"
        } else {
            "UNSTABLE: the margins below do not apply"
        },
        m.skew
    );
    let _ = writeln!(
        w,
        "GM: the gain factors at the nearest −1 crossings below and above 1; PM: the smallest over the gain crossovers"
    );
    side(&mut w, &m.input, "input");
    side(&mut w, &m.output, "output");
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_crossing_that_does_not_exist_reads_as_a_dash() {
        let c = ChannelMargins {
            channel: "v_x".into(),
            gain_margin_low: None,
            gain_margin_low_hz: None,
            gain_margin_high: Some(5.55),
            gain_margin_high_hz: Some(0.9),
            phase_margin_deg: Some(18.1),
            phase_margin_hz: Some(0.36),
            disk_margin: 0.314,
            disk_margin_hz: 0.4,
            disk_gain_range: [0.728, 1.37],
            disk_phase_deg: 18.0,
        };
        let line = channel_line(&c);
        assert!(
            line.contains("GM — / 5.550 (at 0.90 Hz)   PM 18.1° (at 0.360 Hz)"),
            "{line}"
        );
        assert!(!line.contains("none"), "{line}");
    }
}
