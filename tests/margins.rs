//! `levsim margins` against computations that share none of its code: the gain margins
//! against the closed loop's eigenvalues (the stability intervals of `levsim model`), the
//! multi-loop disk margin against a lower bound on μ found by brute force, and the
//! loop-at-a-time disk margins against a direct frequency sweep in numpy from
//! `levsim model --export`.
mod common;
use common::*;
use levsim::analysis::margins::{self, Grid, LoopModel, Margins, Side};
use levsim::analysis::{self, Analysis};
use levsim::control::closed_loop::{closed_loop_radius, MimoController};
use levsim::control::config::Loops;
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use nalgebra::{Complex, DMatrix};
use std::sync::OnceLock;

fn nominal() -> &'static (Analysis, Margins) {
    static M: OnceLock<(Analysis, Margins)> = OnceLock::new();
    M.get_or_init(|| {
        let sys = CoupledSystem::new(&Params::default()).unwrap();
        let loops = Loops::default();
        let k = MimoController::new(&loops, sys.ts);
        let a = analysis::analyse(&sys, &k, Some(&loops), true);
        let m = margins::margins(&a.plant, &a.ft, &k, 0.0, Grid::default());
        (a, m)
    })
}

fn stable(a: &Analysis, loops: &Loops) -> bool {
    closed_loop_radius(&a.plant, &a.ft, &MimoController::new(loops, a.plant.ts)) < 1.0
}

#[test]
fn gain_margins_are_where_the_closed_loop_eigenvalues_cross_the_unit_circle() {
    let (a, m) = nominal();
    let loops = Loops::default();
    // u_z alone is G_z's gain; u_φ alone is G_φ's gain
    let scaled = |j: usize, k: f64| {
        let mut l = loops.clone();
        match j {
            0 => l.g_z.gain *= k,
            1 => l.g_phi.gain *= k,
            _ => l.g_theta.gain *= k,
        }
        l
    };
    for j in 0..3 {
        let c = &m.input.channels[j];
        let lo = c
            .gain_margin_low
            .expect("a lower gain margin (open-loop unstable)");
        let hi = c.gain_margin_high.expect("an upper gain margin");
        assert!(lo < 1.0 && hi > 1.0, "{c:?}");
        for (k, want) in [
            (lo * 1.01, true),
            (lo * 0.99, false),
            (hi * 0.99, true),
            (hi * 1.01, false),
        ] {
            assert_eq!(
                stable(a, &scaled(j, k)),
                want,
                "{}: gain ×{k} (margins {lo}, {hi})",
                c.channel
            );
        }
    }
    // and the stability intervals `levsim model` reports (both tilt loops scaled together,
    // bisected to 0.1 %): K_tilt,min / K_tilt = 2.163 / 5
    let gi = &a.report.gain_intervals;
    let kz = gi.k_z.unwrap();
    let kt = gi.k_tilt.unwrap();
    let (z, phi) = (&m.input.channels[0], &m.input.channels[1]);
    let rel = |x: f64, y: f64| (x / y - 1.0).abs();
    assert!(
        rel(z.gain_margin_low.unwrap() * loops.g_z.gain, kz[0]) < 2e-3,
        "{z:?} {kz:?}"
    );
    assert!(
        rel(z.gain_margin_high.unwrap() * loops.g_z.gain, kz[1]) < 2e-3,
        "{z:?} {kz:?}"
    );
    assert!(
        rel(phi.gain_margin_low.unwrap() * loops.g_phi.gain, kt[0]) < 2e-3,
        "{phi:?} {kt:?}"
    );
    assert!(
        rel(phi.gain_margin_high.unwrap() * loops.g_phi.gain, kt[1]) < 2e-3,
        "{phi:?} {kt:?}"
    );
}

#[test]
fn each_disk_margin_is_reported_where_the_loop_touches_the_edge_of_its_disk() {
    // a complex gain f on the edge of channel j's disk, at the worst frequency, puts a
    // closed-loop pole on the unit circle: f·l_j(ω0) = −1 for some f with |δ| = α.
    let (a, m) = nominal();
    let lm = LoopModel::new(
        &a.plant,
        &a.ft,
        &MimoController::new(&Loops::default(), a.plant.ts),
    );
    for c in &m.input.channels {
        let j = margins::INPUT_NAMES
            .iter()
            .position(|n| *n == c.channel)
            .unwrap();
        let w = 2.0 * std::f64::consts::PI * c.disk_margin_hz;
        let s = lm.at(w).sensitivity(Side::Input).unwrap();
        let l = Complex::new(1.0, 0.0) / s[(j, j)] - 1.0;
        // f = −1/l must be on the disk's edge: δ = 2(f − 1)/(f + 1), |δ| = α (σ = 0)
        let f = -Complex::new(1.0, 0.0) / l;
        let delta = (f - 1.0) * 2.0 / (f + 1.0);
        assert!(
            (delta.norm() / c.disk_margin - 1.0).abs() < 1e-6,
            "{}: |δ| {} vs α {}",
            c.channel,
            delta.norm(),
            c.disk_margin
        );
    }
}

#[test]
fn the_multi_loop_input_margin_is_mu_exactly_with_three_channels() {
    // a lower bound on μ by brute force: max over diagonal unitary phases of the spectral
    // radius of diag(e^{iθ}) (S − I/2) at the worst frequency equals μ for complex
    // diagonal structures; with three channels the D-scaled upper bound is μ too
    let (a, m) = nominal();
    let lm = LoopModel::new(
        &a.plant,
        &a.ft,
        &MimoController::new(&Loops::default(), a.plant.ts),
    );
    let w = 2.0 * std::f64::consts::PI * m.input.multi_loop.disk_margin_hz;
    let s = lm.at(w).sensitivity(Side::Input).unwrap();
    let x = s - DMatrix::identity(3, 3) * Complex::new(0.5, 0.0);
    let mut lower = 0.0f64;
    let n = 180;
    for p in 0..n {
        for q in 0..n {
            let th = [
                0.0,
                2.0 * std::f64::consts::PI * p as f64 / n as f64,
                2.0 * std::f64::consts::PI * q as f64 / n as f64,
            ];
            let d = DMatrix::from_fn(3, 3, |i, j| {
                if i == j {
                    Complex::from_polar(1.0, th[i])
                } else {
                    Complex::new(0.0, 0.0)
                }
            });
            let rho = (&d * &x)
                .schur()
                .eigenvalues()
                .expect("eigenvalues of a 3×3 matrix")
                .iter()
                .map(|e| e.norm())
                .fold(0.0, f64::max);
            lower = lower.max(rho);
        }
    }
    let upper = 1.0 / m.input.multi_loop.disk_margin;
    assert!(m.input.multi_loop.exact);
    assert!(
        lower <= upper * (1.0 + 1e-9),
        "lower {lower} > upper {upper}"
    );
    assert!(
        lower >= upper * (1.0 - 1e-3),
        "μ lower {lower} vs upper {upper}"
    );
    // no channel alone is worse than all together
    for c in &m.input.channels {
        assert!(
            c.disk_margin >= m.input.multi_loop.disk_margin * (1.0 - 1e-9),
            "{c:?}"
        );
    }
}

#[test]
fn disk_margins_agree_with_a_direct_sweep_in_numpy_from_the_export() {
    let _s = serial();
    let have = std::process::Command::new("python3")
        .args(["-c", "import numpy"])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        return oracle_missing("numpy", "python3 -m pip install numpy");
    }
    let export = TempFile(temp_path("margins_export", "json"));
    let out = bin("levsim")
        .args(["model", "--no-gain-intervals", "--export"])
        .arg(&export.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let figs = std::env::temp_dir().join(format!("levsim-margins-figs-{}", std::process::id()));
    let out = bin("levsim")
        .args(["margins", "--json", "--plots"])
        .arg(&figs)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let ours: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for f in [
        "margins_nyquist.png",
        "margins_nyquist.csv",
        "margins_bode.png",
        "margins_bode.csv",
        "margins_sigma.png",
        "margins_sigma.csv",
    ] {
        let len = std::fs::metadata(figs.join(f)).map_or(0, |m| m.len());
        assert!(len > 1000, "{f}: {len} bytes");
    }
    // the Bode data crosses 0 dB where the reported phase margin of u_z is read, at the
    // phase −180° + PM
    let pm = ours["input"]["channels"][0]["phase_margin_deg"]
        .as_f64()
        .unwrap();
    let pm_hz = ours["input"]["channels"][0]["phase_margin_hz"]
        .as_f64()
        .unwrap();
    let csv = std::fs::read_to_string(figs.join("margins_bode.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let k = rows.iter().position(|r| r[0] >= pm_hz).unwrap();
    let (a, b) = (&rows[k - 1], &rows[k]);
    let t = (pm_hz.ln() - a[0].ln()) / (b[0].ln() - a[0].ln());
    let db = a[1] + t * (b[1] - a[1]);
    let deg = a[2] + t * (b[2] - a[2]);
    assert!(db.abs() < 0.2, "|l_z| {db} dB at the crossover {pm_hz} Hz");
    assert!(
        (deg.abs() - (180.0 - pm)).abs() < 1.0,
        "∠l_z {deg}° vs PM {pm}°"
    );
    let _ = std::fs::remove_dir_all(&figs);
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/disk_margin_sweep.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(&export.0)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let theirs: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for side in ["input", "output"] {
        let t = theirs[side].as_array().unwrap();
        let o = ours[side]["channels"].as_array().unwrap();
        assert_eq!(t.len(), o.len());
        for (t, o) in t.iter().zip(o) {
            let (t, a) = (t.as_f64().unwrap(), o["disk_margin"].as_f64().unwrap());
            assert!(
                (a / t - 1.0).abs() < 1e-3,
                "{side} {}: levsim α {a}, numpy sweep α {t}",
                o["channel"]
            );
        }
    }
}
