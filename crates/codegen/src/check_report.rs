//! The word-length table of `levsim codegen --check`.
use std::fmt::Write;

use super::check::{Check, Flight, DEFAULT_MARGIN_TOLERANCE};
use super::real::Precision;

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or("-".into(), f)
}

fn flight_cell(f: Option<&Flight>) -> String {
    match f {
        None => "-".into(),
        Some(f) if !f.levitated => format!("lost at {:.3} s", f.lost_at_s.unwrap_or(f64::NAN)),
        Some(f) => format!(
            "yes: z {:.3} µm, φ {:.2} θ {:.2} µrad, x {:.3} y {:.3} µm{}",
            f.peaks[0] * 1e6,
            f.peaks[1] * 1e6,
            f.peaks[2] * 1e6,
            f.peaks[3] * 1e6,
            f.peaks[4] * 1e6,
            match (f.peak_change, f.command_deviation) {
                (Some(p), Some(u)) => format!(" (peaks {:.1e} rel., u {:.1e} rel. of f64)", p, u),
                _ => String::new(),
            }
        ),
    }
}

/// The table: one row per realization and precision.
pub fn table(c: &Check) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Word lengths: each realization's coefficients rounded (the law's and the closed loop's poles, the multi-loop disk margins, against the f64 law levsim-controller runs), and the pulse experiment flown in this process with the arithmetic in that precision ({} engine, {} s, lockstep).\n",
        c.engine, c.duration_s
    );
    let _ = writeln!(
        s,
        "{:<7} {:<5} {:>11} {:>11} {:>13} {:>11} {:>9} {:>9} {:>9}  flown (peaks)",
        "form",
        "words",
        "law |Δz|",
        "law max|z|",
        "loop radius",
        "loop |Δλ|",
        "α_in",
        "α_out",
        "Δα"
    );
    for r in &c.rounding {
        let flight = c
            .flights
            .iter()
            .find(|f| f.realization == r.realization && f.precision == r.precision);
        let _ = writeln!(
            s,
            "{:<7} {:<5} {:>11.2e} {:>11.9} {:>13.9} {:>11.2e} {:>9} {:>9} {:>9}  {}",
            r.realization.name(),
            r.precision.name(),
            r.law_pole_shift,
            r.law_radius,
            r.closed_loop_radius,
            r.closed_loop_pole_shift,
            opt(r.input_margin, |v| format!("{v:.4}")),
            opt(r.output_margin, |v| format!("{v:.4}")),
            opt(r.margin_change, |v| format!("{:.2e}", v)),
            if r.precision == Precision::Q31 {
                "(analysis only)".into()
            } else {
                flight_cell(flight)
            }
        );
    }
    let _ = writeln!(s);
    for f in c.flights.iter().filter(|f| f.precision == Precision::F64) {
        let r = &f.ranges;
        let states: Vec<String> = r
            .states
            .iter()
            .map(|(n, v)| format!("{n} {v:.2e}"))
            .collect();
        let _ = writeln!(
            s,
            "ranges ({}, f64 flight): states {}; |ζ| {:.3e}, |ζ − ζ_trim − ft| {:.3e}, |v| {:.3e}, |u − ū| {:.3e} V",
            f.realization.name(),
            states.join(", "),
            r.zeta_v,
            r.cleaned_v,
            r.decoupled_v,
            r.command_v
        );
    }
    let _ = match c.default_realization {
        Some(r) => writeln!(
            s,
            "\ndefault realization: {} (the first, fewest operations first, whose f32 margins are within {} % of f64)",
            r.name(),
            DEFAULT_MARGIN_TOLERANCE * 100.0
        ),
        None => writeln!(
            s,
            "\nno realization keeps its f32 margins within {} % of f64: generate in f64",
            DEFAULT_MARGIN_TOLERANCE * 100.0
        ),
    };
    s
}
