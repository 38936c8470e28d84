//! The readable summary of `levsim robust`.
use std::fmt::Write;

use super::robust::StudyResult;

/// The summary of a whole study (or what a shard holds).
pub fn summary(r: &StudyResult) -> String {
    let mut w = String::new();
    let c = &r.config;
    let _ = writeln!(
        w,
        "robustness study: {} samples, seed {}, {}, {} uncertain parameters",
        c.samples,
        c.seed,
        match (c.k_z, c.k_tilt) {
            (Some(kz), Some(kt)) => format!("K_z = {kz}, K_tilt = {kt}"),
            _ => "a state-space law".to_string(),
        },
        c.uncertainty.len()
    );
    let Some(s) = &r.summary else {
        let _ = writeln!(
            w,
            "shard {}/{}: {} samples evaluated; merge the shards with `levsim robust merge`",
            r.shard.map_or(1, |s| s.k),
            r.shard.map_or(1, |s| s.n),
            r.samples.len()
        );
        return w;
    };
    let _ = writeln!(
        w,
        "stable: {} of {} evaluated ({:.2} %, Wilson 95 % [{:.2}, {:.2}] %); {} rejected by validation",
        s.stable,
        s.evaluated,
        100.0 * s.stable_fraction,
        100.0 * s.stable_fraction_wilson95[0],
        100.0 * s.stable_fraction_wilson95[1],
        s.rejected
    );
    let q = &s.disk_margin_quantiles;
    let _ = writeln!(
        w,
        "input disk margin (all channels, balanced; 0 when unstable): nominal {:.3}; p1 {:.3}, p5 {:.3}, p25 {:.3}, p50 {:.3}, p75 {:.3}, p95 {:.3}, p99 {:.3}",
        s.nominal_disk_margin, q[0], q[1], q[2], q[3], q[4], q[5], q[6]
    );
    let _ = writeln!(
        w,
        "most influential (Spearman ρ with the margin; one at a time at −/+ the limit):"
    );
    for x in s.sensitivity.iter().take(6) {
        let f = |v: Option<f64>| v.map_or("rejected".to_string(), |a| format!("{a:.3}"));
        let oat = format!("  α {} / {}", f(x.one_at_a_time[0]), f(x.one_at_a_time[1]));
        let _ = writeln!(w, "  {:<22} ρ {:+.3}{oat}", x.parameter, x.rank_correlation);
    }
    let _ = writeln!(w, "worst samples:");
    for x in &s.worst {
        let _ = writeln!(
            w,
            "  #{:<8} α {:.3} radius {:.6}{}",
            x.index,
            x.disk_margin,
            x.spectral_radius,
            if x.stable { "" } else { " UNSTABLE" }
        );
    }
    if !s.gain_grid.is_empty() {
        let _ = writeln!(w, "stable fraction over the gain plane (Wilson 95 %):");
        for c in &s.gain_grid {
            let _ = writeln!(
                w,
                "  K_z {:>8} K_tilt {:>8}: {:>6.2} % [{:.2}, {:.2}]",
                c.k_z,
                c.k_tilt,
                100.0 * c.stable as f64 / c.evaluated.max(1) as f64,
                100.0 * c.stable_fraction_wilson95[0],
                100.0 * c.stable_fraction_wilson95[1]
            );
        }
    }
    if s.carrier_checks > 0 {
        let _ = writeln!(
            w,
            "averaged vs carrier-level linearization on {} samples: |Δ radius| ≤ {:.2e}, |Δ margin| ≤ {:.2e}",
            s.carrier_checks, s.carrier_max_radius_diff, s.carrier_max_margin_diff
        );
    }
    if let Some(t) = &s.time_domain {
        let peaks = if t.held > 0 {
            format!(
                "; held: peak |z| p50 {:.3} µm p99 {:.3} µm max {:.3} µm, peak tilt p50 {:.3} µrad max {:.3} µrad",
                1e6 * t.peak_z_m[0],
                1e6 * t.peak_z_m[2],
                1e6 * t.peak_z_m[3],
                1e6 * t.peak_tilt_rad[0],
                1e6 * t.peak_tilt_rad[3]
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            w,
            "time domain ({} engine, {} s pulse experiment, in process): levitation held on {} of {}, lost on {}, touched down on {}{peaks}",
            t.engine.name(),
            t.duration_s,
            t.held,
            t.evaluated,
            t.lost,
            t.touched_down,
        );
        let _ = writeln!(
            w,
            "  agreement with the linear verdict: {} of {}{}",
            t.evaluated - t.disagree.len() as u64,
            t.evaluated,
            if t.disagree.is_empty() {
                String::new()
            } else {
                format!("; disagree: samples {:?}", t.disagree)
            }
        );
    }
    w
}
