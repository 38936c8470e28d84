//! The readable summary of `levsim explore`: one line per design.
use super::explore::{AxisValue, DesignResult, ExploreResult};
use std::fmt::Write;

fn value_text(v: &AxisValue) -> String {
    match v {
        AxisValue::Number(x) => format!("{x:.4e}"),
        AxisValue::File(f) => f.clone(),
    }
}

/// The fastest unstable pole of a design (rad/s).
pub fn fastest_pole(d: &DesignResult) -> Option<f64> {
    d.checks
        .as_ref()
        .map(|c| c.unstable_rad_s.iter().copied().fold(0.0, f64::max))
}

/// The design with the most control authority among those held stable, if any.
pub fn most_authority(r: &ExploreResult) -> Option<&DesignResult> {
    r.designs
        .iter()
        .filter(|d| d.checks.as_ref().is_some_and(|c| c.spectral_radius < 1.0))
        .max_by(|a, b| {
            let s = |d: &DesignResult| {
                d.checks
                    .as_ref()
                    .map_or(0.0, |c| c.authority.sigma_min_m_s2_per_v)
            };
            s(a).total_cmp(&s(b))
        })
}

/// The table of designs and the best one.
pub fn summary(r: &ExploreResult) -> String {
    let mut w = String::new();
    let keys: Vec<&str> = r.config.axes.iter().map(|a| a.key.as_str()).collect();
    let _ = writeln!(
        w,
        "levsim explore — {} designs over {}",
        r.designs.len(),
        keys.join(", ")
    );
    let _ = writeln!(
        w,
        "{:>5}  {:<40} {:>10} {:>8} {:>9} {:>8} {:>8} {:>7}  notes",
        "#", "values", "pole rad/s", "ū V", "σ_min", "K_z", "K_tilt", "DM"
    );
    for d in &r.designs {
        let vals: Vec<String> = d.values.iter().map(value_text).collect();
        let Some(c) = &d.checks else {
            let _ = writeln!(
                w,
                "{:>5}  {:<40} error: {}",
                d.index,
                vals.join(" "),
                d.error.as_deref().unwrap_or("not evaluated")
            );
            continue;
        };
        let (kz, kt) = d
            .retuned
            .as_ref()
            .map_or(("-".to_string(), "-".to_string()), |t| {
                (format!("{:.3}", t.k_z), format!("{:.3}", t.k_tilt))
            });
        let notes = if c.spectral_radius >= 1.0 {
            "no stable gains".to_string()
        } else {
            format!("{} warning(s)", c.warnings.len())
        };
        let _ = writeln!(
            w,
            "{:>5}  {:<40} {:>10.3} {:>8.4} {:>9.4} {:>8} {:>8} {:>7.3}  {}",
            d.index,
            vals.join(" "),
            fastest_pole(d).unwrap_or(0.0),
            c.u_bar_v,
            c.authority.sigma_min_m_s2_per_v,
            kz,
            kt,
            c.multi_loop_disk_margin,
            notes
        );
    }
    if let Some(b) = most_authority(r) {
        let _ = writeln!(
            w,
            "most authority held stable: design {} (σ_min {:.4} m/s² per V)",
            b.index,
            b.checks
                .as_ref()
                .map_or(0.0, |c| c.authority.sigma_min_m_s2_per_v)
        );
    }
    w
}
