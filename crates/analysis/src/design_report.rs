//! The readable design checks of `levsim model` (docs/design-space.md, "Design checks").
use super::design::DesignChecks;
use std::fmt::Write;

/// `levsim model --json`'s document: the model report with the design checks as `design`.
pub fn model_document(
    report: &super::ModelReport,
    checks: &DesignChecks,
) -> serde_json::Result<serde_json::Value> {
    let mut doc = serde_json::to_value(report)?;
    doc["design"] = serde_json::to_value(checks)?;
    Ok(doc)
}

/// The "design checks" section of the summary.
pub fn summary(c: &DesignChecks) -> String {
    let mut w = String::new();
    let _ = writeln!(w, "\ndesign checks");
    let _ = writeln!(
        w,
        "  trim               ū {:.4} V of the DAC's ±{} V (headroom ×{:.2}); electrodes {:.0} V of {:.0} V allowed",
        c.u_bar_v, c.dac_range_v, c.dac_headroom, c.electrode_peak_v, c.voltage_limit_v
    );
    let _ = writeln!(
        w,
        "  lift-off           {:.0} V rms on the top electrodes alone; the DAC's range holds up to {:.2} g",
        c.lift_off_rms_v,
        c.liftable_mass_kg * 1e3
    );
    let _ = writeln!(
        w,
        "  unstable poles     {:?} rad/s; the fastest is {:.2e} of the Nyquist rate",
        c.unstable_rad_s
            .iter()
            .map(|v| (v * 1e3).round() / 1e3)
            .collect::<Vec<_>>(),
        c.fastest_unstable_over_nyquist
    );
    let a = &c.authority;
    let _ = writeln!(
        w,
        "  authority          σ_min {:.4} m/s² per V (z and the disk edge under tilt; σ = {:?})",
        a.sigma_min_m_s2_per_v,
        a.singular_values_m_s2_per_v
            .iter()
            .map(|v| (v * 1e4).round() / 1e4)
            .collect::<Vec<_>>()
    );
    match &c.pulse {
        Some(p) => {
            let _ = writeln!(
                w,
                "  recoverable pulse  {:.3} V on u_z for {} s (limited by {}; peak z {:.3} µm per V)",
                p.recoverable_v,
                p.width_s,
                p.limited_by,
                p.peak_z_m_per_v * 1e6
            );
        }
        None => {
            let _ = writeln!(w, "  recoverable pulse  none: the loop is unstable");
        }
    }
    let _ = writeln!(
        w,
        "  squeeze number     {:.2e} at {} (incompressible film below {})",
        c.squeeze_number,
        c.crossover_hz
            .map_or("the fastest unstable pole".to_string(), |f| format!(
                "the z crossover {f:.2} Hz"
            )),
        super::design::SQUEEZE_LIMIT
    );
    let _ = writeln!(
        w,
        "  feedthrough DC     ζ_k/u_k {:.4}; disk margins {:?}, multi-loop {:.3}",
        c.feedthrough_dc,
        c.disk_margins
            .iter()
            .map(|v| (v * 1e3).round() / 1e3)
            .collect::<Vec<_>>(),
        c.multi_loop_disk_margin
    );
    if let Some(s) = c.tilt_spread {
        let _ = writeln!(
            w,
            "  electrode spread   {s:.3} of r_c² about the centroids (layout)"
        );
    }
    for line in &c.warnings {
        let _ = writeln!(w, "  warning: {line}");
    }
    w
}
