//! `levsim robust`: shards merge to exactly one run's result, the printed tilt gain is
//! found (near) never stable while the reference gain is, samples that fail validation are
//! counted, and a bad `[uncertainty]` is refused by name.
mod common;
use common::*;
use levsim::control::config::ControllerConfig;

fn robust(args: &[&str], out: &std::path::Path) -> serde_json::Value {
    robust_with_env(args, &[], out)
}

/// `levsim robust ARGS -o OUT` with the scheduler variables `env` (and no inherited ones).
fn robust_with_env(
    args: &[&str],
    env: &[(&str, &str)],
    out: &std::path::Path,
) -> serde_json::Value {
    let mut cmd = bin("levsim");
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_STEP",
        "SLURM_ARRAY_TASK_COUNT",
        "JOB_COMPLETION_INDEX",
    ] {
        cmd.env_remove(v);
    }
    let o = cmd
        .envs(env.iter().copied())
        .arg("robust")
        .args(args)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap()
}

#[test]
fn shards_merge_to_exactly_the_result_of_one_run() {
    let full = TempFile(temp_path("robust_full", "json"));
    let figs = std::env::temp_dir().join(format!("levsim-robust-figs-{}", std::process::id()));
    let study = [
        "--samples",
        "12",
        "--seed",
        "5",
        "--validate-every",
        "5",
        "--kz",
        "4,8",
        "--ktilt",
        "5",
    ];
    let mut args: Vec<&str> = study.to_vec();
    args.extend(["--plots", figs.to_str().unwrap()]);
    let one = robust(&args, &full.0);
    for f in [
        "robust_margin_histogram.png",
        "robust_scatter.png",
        "robust_scatter.csv",
    ] {
        let len = std::fs::metadata(figs.join(f)).map_or(0, |m| m.len());
        assert!(len > 100, "{f}: {len} bytes");
    }
    let _ = std::fs::remove_dir_all(&figs);
    // the carrier-level check ran on samples 0, 5 and 10 and agrees with the averaged model
    let s = &one["summary"];
    assert_eq!(s["carrier_checks"], 3);
    assert!(s["carrier_max_radius_diff"].as_f64().unwrap() < 1e-6, "{s}");
    assert!(s["carrier_max_margin_diff"].as_f64().unwrap() < 1e-3, "{s}");
    assert_eq!(s["gain_grid"].as_array().unwrap().len(), 2);
    // shard 1 given, shard 2 as task 1 of a Slurm array 0-2, shard 3 as index 2 of a
    // Kubernetes Indexed Job of 3 completions
    let slurm = [
        ("SLURM_ARRAY_TASK_ID", "1"),
        ("SLURM_ARRAY_TASK_MIN", "0"),
        ("SLURM_ARRAY_TASK_COUNT", "3"),
    ];
    let k8s = [("JOB_COMPLETION_INDEX", "2")];
    let parts: Vec<TempFile> = (1..=3)
        .map(|k| {
            let p = TempFile(temp_path(&format!("robust_part{k}"), "json"));
            let (shard, env): (&str, &[(&str, &str)]) = match k {
                1 => ("1/3", &[]),
                2 => ("auto", &slurm),
                _ => ("auto/3", &k8s),
            };
            let mut args: Vec<&str> = study.to_vec();
            args.extend(["--shard", shard]);
            let v = robust_with_env(&args, env, &p.0);
            assert_eq!(v["shard"]["k"], k, "{shard} with {env:?}");
            assert!(v["summary"].is_null(), "a shard has no summary");
            assert_eq!(v["samples"].as_array().unwrap().len(), 4);
            p
        })
        .collect();
    let merged = TempFile(temp_path("robust_merged", "json"));
    // given out of order: the merge sorts by sample index
    let o = bin("levsim")
        .args(["robust", "merge"])
        .arg(&parts[2].0)
        .arg(&parts[0].0)
        .arg(&parts[1].0)
        .arg("-o")
        .arg(&merged.0)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&merged.0).unwrap()).unwrap();
    assert_eq!(m, one, "merged shards differ from one run");
    assert_eq!(one["summary"]["evaluated"], 12);
    // a missing shard is an error naming the gap, not a silently smaller study
    let o = bin("levsim")
        .args(["robust", "merge"])
        .arg(&parts[0].0)
        .arg(&parts[2].0)
        .arg("-o")
        .arg(&merged.0)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("missing"), "{}", text(&o.stderr));
    // and a shard of another study (another seed) is refused, not mixed in
    let other = TempFile(temp_path("robust_other", "json"));
    let mut args: Vec<&str> = study.to_vec();
    args[3] = "6";
    args.extend(["--shard", "2/3"]);
    robust(&args, &other.0);
    let o = bin("levsim")
        .args(["robust", "merge"])
        .arg(&parts[0].0)
        .arg(&other.0)
        .arg(&parts[2].0)
        .arg("-o")
        .arg(&merged.0)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("different studies"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn the_printed_tilt_gain_is_not_robustly_stable_and_the_reference_gain_is() {
    let mut c = ControllerConfig::default();
    c.loops.g_phi.gain = 1.0;
    c.loops.g_theta.gain = 1.0;
    let cfg = TempFile(temp_path("robust_ktilt1", "toml"));
    std::fs::write(&cfg.0, toml::to_string(&c).unwrap()).unwrap();
    let out = TempFile(temp_path("robust_ktilt1", "json"));
    let k1 = robust(
        &[
            "--samples",
            "40",
            "--validate-every",
            "0",
            "--controller-config",
            cfg.0.to_str().unwrap(),
        ],
        &out.0,
    );
    let f1 = k1["summary"]["stable_fraction"].as_f64().unwrap();
    assert!(f1 <= 0.05, "K_tilt = 1: stable fraction {f1}");
    let k5 = robust(
        &[
            "--samples",
            "40",
            "--validate-every",
            "0",
            "--kz",
            "4",
            "--ktilt",
            "1,5",
        ],
        &out.0,
    );
    let f5 = k5["summary"]["stable_fraction"].as_f64().unwrap();
    assert!(f5 >= 0.9, "K_tilt = 5: stable fraction {f5}");
    // the gain plane says the same of the same samples: K_tilt = 1 never, K_tilt = 5 as above
    let grid = k5["summary"]["gain_grid"].as_array().unwrap();
    assert_eq!(grid.len(), 2);
    assert_eq!(grid[0]["k_tilt"], 1.0);
    assert!(
        grid[0]["stable"].as_u64().unwrap() as f64 <= 0.05 * 40.0,
        "{grid:?}"
    );
    assert_eq!(
        grid[1]["stable"].as_u64().unwrap(),
        k5["summary"]["stable"].as_u64().unwrap(),
        "{grid:?}"
    );
    let w = k5["summary"]["stable_fraction_wilson95"]
        .as_array()
        .unwrap();
    assert!(w[0].as_f64().unwrap() <= f5 && f5 <= w[1].as_f64().unwrap());
}

#[test]
fn samples_that_fail_validation_are_counted_and_a_bad_entry_is_refused_by_name() {
    let cfg = TempFile(temp_path("robust_reject", "toml"));
    // k_halves = 0.998 ± 1 %: about 40 % of the draws pass 1
    std::fs::write(
        &cfg.0,
        "[uncertainty]\nk_halves = { dist = \"uniform\", width = 0.01 }\n",
    )
    .unwrap();
    let out = TempFile(temp_path("robust_reject", "json"));
    let v = robust(
        &[
            "--samples",
            "30",
            "--validate-every",
            "0",
            "--config",
            cfg.0.to_str().unwrap(),
        ],
        &out.0,
    );
    let s = &v["summary"];
    let (ev, rej) = (
        s["evaluated"].as_u64().unwrap(),
        s["rejected"].as_u64().unwrap(),
    );
    assert_eq!(ev + rej, 30);
    assert!(rej > 0 && ev > 0, "{s}");
    let rejected: Vec<_> = v["samples"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|x| !x["rejected"].is_null())
        .collect();
    assert!(rejected
        .iter()
        .all(|x| x["rejected"].as_str().unwrap().contains("k_halves")));
    std::fs::write(
        &cfg.0,
        "[uncertainty]\ngapp = { dist = \"uniform\", width = 0.01 }\n",
    )
    .unwrap();
    let o = bin("levsim")
        .args(["robust", "--samples", "2", "--config"])
        .arg(&cfg.0)
        .arg("-o")
        .arg(&out.0)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("gapp") && e.contains("unknown parameter") && e.lines().count() == 1,
        "{e}"
    );
}

/// Draws 4517 and 7937 of seed 1 close loops (171 states, with the LQG controller file) on
/// which the QR iteration stalls at machine-epsilon deflation: they are judged stable, with
/// their margins, not counted unstable because an eigenvalue solver gave up.
#[test]
fn a_closed_loop_whose_eigenvalues_are_hard_to_converge_is_still_judged() {
    let out = TempFile(temp_path("robust_stall", "json"));
    let lqg = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/controller-lqg.toml");
    // shard 1098/3420 of 10 000 samples is exactly i = 1097, 4517, 7937
    let r = robust(
        &[
            "--samples",
            "10000",
            "--shard",
            "1098/3420",
            "--controller-config",
            lqg,
        ],
        &out.0,
    );
    let samples = r["samples"].as_array().expect("samples");
    let index: Vec<u64> = samples
        .iter()
        .map(|s| s["index"].as_u64().unwrap())
        .collect();
    assert_eq!(index, [1097, 4517, 7937]);
    for s in samples {
        assert_eq!(s["stable"], true, "{s}");
        let radius = s["spectral_radius"].as_f64().expect("a finite radius");
        assert!(radius < 1.0, "{s}");
        assert!(s["disk_margin"].as_f64().unwrap() > 1.0, "{s}");
    }
}

/// `levsim tune --evaluate --worst-of` builds its plant set from a study's worst draws: the
/// worst input margin it finds over them is the study's worst (two implementations, the
/// study's μ and the tuning's cheaper bound, on their own grids), and a study whose
/// file is not one is refused in one line.
#[test]
fn the_tuning_set_can_be_a_studys_worst_samples() {
    let hinf = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/controller-hinf.toml");
    let out = TempFile(temp_path("robust_worst_of", "json"));
    let r = robust(&["--samples", "30", "--controller-config", hinf], &out.0);
    let worst = r["summary"]["worst"][0]["disk_margin"].as_f64().unwrap();
    let o = bin("levsim")
        .args([
            "tune",
            "--evaluate",
            "--samples",
            "3",
            "--controller-config",
            hinf,
        ])
        .arg("--worst-of")
        .arg(&out.0)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(
        text(&o.stderr).contains("the 3 worst of 30 samples of seed 1"),
        "{}",
        text(&o.stderr)
    );
    let found: f64 = stdout
        .split("worst input disk margin ")
        .nth(1)
        .and_then(|t| t.split(',').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        (found - worst).abs() < 5e-3,
        "{found} vs the study's {worst}"
    );
    let o = bin("levsim")
        .args(["tune", "--evaluate", "--worst-of", hinf])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("is not a `levsim robust` result"), "{err}");
}

/// `--time-domain`: each sample's pulse experiment in process on the carrier engine. With
/// the printed tilt gain (K_tilt = 1, unstable in the linear study) every sample loses
/// levitation; with the reference gains (stable) every sample keeps it, with finite peaks
/// and no touchdown. Shards merge to exactly the whole run, time-domain outcomes included.
#[test]
fn the_time_domain_study_agrees_with_the_linear_verdict() {
    let _s = serial();
    let out = TempFile(temp_path("robust_td_k1", "json"));
    let k1 = robust(
        &[
            "--samples",
            "2",
            "--validate-every",
            "0",
            "--time-domain",
            "--controller-config",
            "configs/controller-ktilt1.toml",
        ],
        &out.0,
    );
    for s in k1["samples"].as_array().unwrap() {
        assert_eq!(s["stable"], false, "{s}");
        let t = &s["time_domain"];
        assert!(t["lost_at_s"].as_f64().unwrap() < 6.0, "{t}");
        assert_eq!(t["agrees_with_linear"], true, "{t}");
    }
    assert_eq!(k1["summary"]["time_domain"]["lost"], 2);
    let whole = TempFile(temp_path("robust_td_ref", "json"));
    let r = robust(
        &["--samples", "3", "--validate-every", "0", "--time-domain"],
        &whole.0,
    );
    for s in r["samples"].as_array().unwrap() {
        assert_eq!(s["stable"], true, "{s}");
        let t = &s["time_domain"];
        assert!(t["lost_at_s"].is_null() && t["touchdown"] == false, "{t}");
        let z = t["peak_z_m"].as_f64().unwrap();
        // the 0.2 V pulses move the disk by a fraction of a micrometre, far inside the gap
        assert!(z > 1e-8 && z < 13.4e-6, "peak z {z}");
        assert_eq!(t["agrees_with_linear"], true, "{t}");
    }
    let summary = &r["summary"]["time_domain"];
    assert_eq!(summary["held"], 3, "{summary}");
    assert!(summary["disagree"].as_array().unwrap().is_empty());
    // two shards, merged: the same samples and summary as the whole run
    let parts: Vec<TempFile> = (1..=2)
        .map(|k| {
            let p = TempFile(temp_path(&format!("robust_td_part{k}"), "json"));
            robust(
                &[
                    "--samples",
                    "3",
                    "--validate-every",
                    "0",
                    "--time-domain",
                    "--shard",
                    &format!("{k}/2"),
                ],
                &p.0,
            );
            p
        })
        .collect();
    let merged = TempFile(temp_path("robust_td_merged", "json"));
    let o = bin("levsim")
        .args(["robust", "merge"])
        .args(parts.iter().map(|p| &p.0))
        .arg("-o")
        .arg(&merged.0)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&merged.0).unwrap()).unwrap();
    assert_eq!(m["samples"], r["samples"]);
    assert_eq!(m["summary"]["time_domain"], r["summary"]["time_domain"]);
    // the averaged engine: the same verdict, peaks of the same size as the carrier engine's
    let av = TempFile(temp_path("robust_td_averaged", "json"));
    let a = robust(
        &[
            "--samples",
            "1",
            "--validate-every",
            "0",
            "--time-domain",
            "--engine",
            "averaged",
        ],
        &av.0,
    );
    let (ta, tc) = (
        &a["samples"][0]["time_domain"],
        &r["samples"][0]["time_domain"],
    );
    assert!(
        ta["lost_at_s"].is_null() && ta["agrees_with_linear"] == true,
        "{ta}"
    );
    let (za, zc) = (
        ta["peak_z_m"].as_f64().unwrap(),
        tc["peak_z_m"].as_f64().unwrap(),
    );
    assert!(
        (za - zc).abs() <= 0.1 * zc,
        "peak z: averaged {za}, carrier {zc}"
    );
    // the sampled engine is the linear study's own model: refused, one line
    let o = bin("levsim")
        .args([
            "robust",
            "--samples",
            "1",
            "--time-domain",
            "--engine",
            "sampled",
            "-o",
        ])
        .arg(&av.0)
        .output()
        .unwrap();
    let err = text(&o.stderr);
    assert!(
        !o.status.success() && err.contains("nonlinear engines"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}
