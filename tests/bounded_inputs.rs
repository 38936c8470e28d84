//! Total inputs: every case of the adversarial pass that used to panic, wrap or run forever
//! now ends with one line naming the flag or field, its value and the allowed range (exit 2),
//! and `levsim plot` finishes on telemetry near ±f64::MAX (README, "Reliability").
mod common;
mod mcap_util;

use std::time::{Duration, Instant};

use common::{bin, spawn, text, wait_output, TempFile};

/// Runs `name args…`, expects a refusal (exit 2 for argument and configuration errors of the
/// processes, 1 for `levsim`'s subcommands, never a panic's 101) and a single stderr line
/// containing every string of `want`.
fn refused(name: &str, args: &[&str], want: &[&str]) {
    let child = spawn(name, args);
    let out = wait_output(child, Duration::from_secs(30));
    let stderr = text(&out.stderr);
    let want_code = if name == "levsim" { 1 } else { 2 };
    let code = out.status.code();
    assert!(
        code == Some(want_code) || (name == "levsim" && code == Some(2)),
        "{name} {args:?}: exit {code:?}: {stderr}"
    );
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "{name} {args:?}: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    for w in want {
        assert!(
            stderr.contains(w),
            "{name} {args:?}: want {w:?} in {stderr}"
        );
    }
}

#[test]
fn durations_rates_and_counts_from_the_command_line_are_range_checked() {
    let wait = "(0, 86400]";
    refused(
        "levsim-plant",
        &["--liveness-timeout=-1"],
        &["--liveness-timeout", "'-1'", wait],
    );
    refused(
        "levsim-plant",
        &["--wait-controller", "nan"],
        &["--wait-controller", "nan", "[0, 86400]"],
    );
    refused(
        "levsim-plant",
        &["--wait-controller", "1e30"],
        &["--wait-controller", "1e30"],
    );
    refused(
        "levsim-plant",
        &["--deadline-us", "18446744073709551615"],
        &["--deadline-us", "18446744073709551615", "[1, 1000000]"],
    );
    // within the flag's range, but longer than the 200 µs sample period
    refused(
        "levsim-plant",
        &["--deadline-us", "500"],
        &["--deadline-us 500", "at most 200 µs"],
    );
    refused(
        "levsim-plant",
        &["--duration", "inf"],
        &["--duration", "inf"],
    );
    refused(
        "levsim-replay",
        &["x.mcap", "--drive-controller", "--timeout=-1"],
        &["--timeout", "'-1'", wait],
    );
    refused(
        "levsim-replay",
        &["x.mcap", "--resimulate", "--tolerance", "nan"],
        &["--tolerance", "nan"],
    );
    refused(
        "levsim-replay",
        &["x.mcap", "--publish", "--speed", "0"],
        &["--speed", "(0, 1000000]"],
    );
    refused(
        "levsim-bridge",
        &["--report", "1e30"],
        &["--report", "1e30", "[0, 86400]"],
    );
    refused("levsim-controller", &["--watchdog=0"], &["--watchdog"]);
    refused(
        "levsim-recorder",
        &["-o", "x.mcap", "--viz-rate-hz", "nan"],
        &["--viz-rate-hz"],
    );
    refused(
        "levsim",
        &["run", "--duration", "1e30"],
        &["--duration", "1e30"],
    );
    refused(
        "levsim",
        &["identify", "--taps", "100000000"],
        &["--taps", "[1, 10000]"],
    );
    // a negative number reaches the range check, not clap's "unexpected argument"
    for name in ["levsim-plant", "levsim"] {
        let args: &[&str] = if name == "levsim" {
            &["run", "--duration", "-1"]
        } else {
            &["--duration", "-1"]
        };
        refused(name, args, &["--duration", "'-1'", "(0, 31536000]"]);
    }
    // an initial condition beyond the gap, refused before anything starts
    refused(
        "levsim",
        &["run", "--lockstep", "--no-record", "--initial", "z=2e-3"],
        &["--initial z=2e-3", "2000.0 µm", "beyond the 134.0 µm gap"],
    );
    refused(
        "levsim-plant",
        &["--initial", "theta=5e-3"],
        &["--initial theta=5e-3", "beyond the 134.0 µm gap"],
    );
    // a missing file says whose it is, once
    refused(
        "levsim",
        &[
            "run",
            "--lockstep",
            "--controller-config",
            "/nonexistent/c.toml",
        ],
        &["cannot read the controller file /nonexistent/c.toml"],
    );
    refused(
        "levsim",
        &["run", "--lockstep", "--config", "/nonexistent/p.toml"],
        &["cannot read config /nonexistent/p.toml"],
    );
}

fn toml_file(test: &str, text: &str) -> TempFile {
    let f = TempFile(common::temp_path(test, "toml"));
    std::fs::write(&f.0, text).expect("write toml");
    f
}

#[test]
fn replay_refuses_options_of_another_mode_and_a_missing_mode() {
    for (args, want) in [
        (&["x.mcap", "--resimulate", "--speed", "2"][..], "--publish"),
        (
            &["x.mcap", "--drive-controller", "--with-commands"][..],
            "--publish",
        ),
        (
            &["x.mcap", "--publish", "--tolerance", "1e-9"][..],
            "--drive-controller|--resimulate",
        ),
        (
            &["x.mcap", "--resimulate", "--timeout", "3"][..],
            "--drive-controller",
        ),
        (
            &["x.mcap", "--publish", "--live-rate-hz", "10"][..],
            "--live",
        ),
        (&["x.mcap"][..], "--publish|--drive-controller|--resimulate"),
        (
            &["x.mcap", "--publish", "--resimulate"][..],
            "cannot be used with",
        ),
    ] {
        refused("levsim-replay", args, &[want]);
    }
}

#[test]
fn plant_and_controller_files_are_checked_at_load() {
    for (i, (text, want)) in [
        (
            "[electrodes]\ngap_m = \"abc\"\n",
            vec!["line 2, key electrodes.gap_m", "invalid type"],
        ),
        (
            "[transformers]\ncarrier_hz = 1e12\n",
            vec!["transformers.carrier_hz", "1e9"],
        ),
        (
            "[transformers]\ncarrier_hz = 3e8\n",
            vec!["transformers.carrier_hz", "whole, non-zero number of ns"],
        ),
        (
            "[realism.dac]\nrange_v = 1e308\n",
            vec!["realism.dac.range_v"],
        ),
        ("[disk]\nradius_m = 1e300\n", vec!["disk.radius_m"]),
        (
            "[numerics]\nmagnus_steps_per_carrier = 4000000000\n",
            vec!["numerics.magnus_steps_per_carrier", "4096"],
        ),
        (
            "[transformers]\nk_halves = 0.5\nk_secondary = 0.9\n",
            vec!["transformers.k_halves", "positive definite"],
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let f = toml_file(&format!("plant{i}"), text);
        let path = f.0.to_str().expect("utf-8");
        refused("levsim-plant", &["--config", path, "--lockstep"], &want);
        refused("levsim", &["model", "--config", path], &want);
    }
    for (i, (text, want)) in [
        (
            "[loops.g_z]\ngain = 1.0\nfactors = [{num = [], den = [1.0]}]\n",
            vec!["loops.g_z", "numerator is empty"],
        ),
        (
            "[liftoff]\ntrim_start_v = nan\n",
            vec!["liftoff.trim_start_v"],
        ),
        (
            "[feedthrough]\nmodel_taps = 100000000\n",
            vec!["feedthrough.model_taps", "10000"],
        ),
        // a pole at s = 2/ts = 10 000 rad/s (ts = 200 µs)
        (
            "[loops.g_z]\ngain = 1.0\nfactors = [{num = [1.0], den = [1.0, -10000.0]}]\n",
            vec!["loops.g_z", "Tustin"],
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let f = toml_file(&format!("ctrl{i}"), text);
        let path = f.0.to_str().expect("utf-8");
        refused("levsim-controller", &["--config", path], &want);
        refused("levsim", &["model", "--controller-config", path], &want);
    }
}

#[test]
fn plot_finishes_on_telemetry_near_f64_max() {
    let d = mcap_util::dir("plotmax");
    let f = d.join("max.mcap");
    mcap_util::write(
        &f,
        2000,
        1 << 16,
        |k| k,
        |k| k * 200_000,
        |k| match k % 3 {
            0 => f64::MAX,
            1 => -f64::MAX,
            _ => 1e300,
        },
    );
    let png = d.join("max.png");
    let t0 = Instant::now();
    let child = bin("levsim")
        .args(["plot", "-o"])
        .arg(&png)
        .arg(&f)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let out = wait_output(child, Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(t0.elapsed() < Duration::from_secs(60));
    assert!(std::fs::metadata(&png).expect("png").len() > 1000);
    let _ = std::fs::remove_dir_all(&d);
}
