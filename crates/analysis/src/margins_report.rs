//! The readable summary of `levsim margins`.
use std::fmt::Write;

use super::margins::{ChannelMargins, Margins, SideMargins};

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("none".into(), |x| format!("{x:.digits$}"))
}

fn channel_line(c: &ChannelMargins) -> String {
    format!(
        "  {:<8} GM {} (at {} Hz) / {} (at {} Hz)   PM {}° (at {} Hz)   disk α {:.3} at {:.3} Hz: gain [{:.3}, {}], phase ±{:.1}°",
        c.channel,
        opt(c.gain_margin_low, 3),
        opt(c.gain_margin_low_hz, 3),
        opt(c.gain_margin_high, 3),
        opt(c.gain_margin_high_hz, 2),
        opt(c.phase_margin_deg, 1),
        opt(c.phase_margin_hz, 3),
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
