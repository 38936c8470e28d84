//! `levsim bench` as a smoke test: it completes and prints every figure. Speed is not
//! asserted here (figures are measured by the benchmark itself, see the README).
mod common;
use common::*;

/// `levsim bench` on a unique instance with `ticks` real-time ticks, `lockstep` lockstep
/// ticks and `steps` engine steps, and `extra` options, printing JSON.
fn bench(
    test: &str,
    ticks: &str,
    lockstep: &str,
    steps: &str,
    extra: &[&str],
) -> std::process::Output {
    let inst = instance(test);
    bin("levsim")
        .args([
            "bench",
            "--instance",
            &inst,
            "--ticks",
            ticks,
            "--lockstep-ticks",
            lockstep,
        ])
        .args(["--engine-steps", steps, "--json"])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn bench_completes_and_prints_every_figure() {
    let _serial = serial();
    let out = bench("bench", "2500", "2500", "200", &["--baseline"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert_eq!(r["ticks"], 2500);
    for k in ["p50", "p99", "p999", "max"] {
        assert!(
            r["turnaround_us"][k].as_f64().is_some_and(|v| v > 0.0),
            "turnaround {k}"
        );
        assert!(r["lateness_us"][k].as_f64().is_some(), "lateness {k}");
    }
    assert!(r["missed"].as_u64().is_some() && r["overruns"].as_u64().is_some());
    for p in ["plant", "controller", "recorder"] {
        assert!(
            r["cpu_percent"][p].as_f64().is_some_and(|v| v > 0.0),
            "cpu {p}: {r}"
        );
    }
    for e in ["sampled", "averaged", "carrier"] {
        assert!(
            r["engines"][e]["step_us"].as_f64().is_some_and(|v| v > 0.0),
            "engine {e}"
        );
        assert!(r["engines"][e]["realtime_factor"]
            .as_f64()
            .is_some_and(|v| v > 0.0));
    }
    for m in ["ipc", "in_process"] {
        assert!(
            r["lockstep_realtime_factor"][m]
                .as_f64()
                .is_some_and(|v| v > 0.0),
            "lockstep {m}"
        );
    }
    assert!(
        r["recorder"]["drops"].as_u64().is_some()
            && r["recorder"]["mb_per_s"].as_f64().is_some_and(|v| v > 0.0)
    );
    // the machine's share: steal time (Linux has /proc/stat) and the bare sleeper
    assert!(r["steal_ms"].as_f64().is_some_and(|v| v >= 0.0), "steal");
    let b = &r["baseline"];
    assert_eq!(b["ticks"], 2500);
    assert!(b["lateness_us"]["max"].as_f64().is_some_and(|v| v >= 0.0));
    assert!(b["later_than_deadline"].as_u64() <= b["ticks"].as_u64());
    // the machine is named, and the main run is set against the bare sleeper's floor
    assert!(r["cpu_model"].as_str().is_some_and(|m| !m.is_empty()));
    assert!(r["misses_over_baseline"].as_f64().is_some_and(|v| v >= 0.0));
    // the default strategy is the adaptive wake-up, and it says what it chose
    let main = &r["runs"][0];
    assert_eq!(main["strategy"], "default");
    for w in ["plant_wake", "controller_wake"] {
        assert!(
            main[w]["margin_us"].as_f64().is_some_and(|m| m > 0.0),
            "{w}: {main}"
        );
        assert!(main[w]["budget"]
            .as_f64()
            .is_some_and(|b| (b - 0.2).abs() < 1e-12));
    }
    assert_eq!(
        main["answered"].as_u64().unwrap() + main["missed"].as_u64().unwrap(),
        2500,
        "every tick answered or missed"
    );
}

#[test]
fn idle_polling_is_measured_against_the_plain_sleeper_or_refused_in_one_line() {
    let _serial = serial();
    let out = bench("bench_idle_poll", "2500", "500", "100", &["--idle-poll"]);
    let writable = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_ok();
    if !writable {
        // without root the mode is refused, naming the device and the cause
        let err = text(&out.stderr);
        assert!(!out.status.success(), "{err}");
        assert!(err.contains("/dev/cpu_dma_latency"), "{err}");
        assert_eq!(
            err.trim().lines().last().map(|l| l.contains("cannot hold")),
            Some(true)
        );
        return;
    }
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ip = &r["idle_poll"];
    for s in ["plain_sleeper", "held_sleeper"] {
        assert_eq!(ip[s]["ticks"], 2500, "{s}");
        assert!(ip[s]["lateness_us"]["p99"]
            .as_f64()
            .is_some_and(|v| v >= 0.0));
    }
    assert!(ip["p99_ratio"].as_f64().is_some_and(|v| v > 0.0));
    let run = &ip["held_run"];
    assert_eq!(run["strategy"], "default-idle-poll");
    assert_eq!(
        run["answered"].as_u64().unwrap() + run["missed"].as_u64().unwrap(),
        2500,
        "every tick answered or missed"
    );
    // with cpuidle, the held CPUs spend at least as much of their time polling
    if let (Some(plain), Some(held)) = (
        ip["plain_poll_share"].as_f64(),
        ip["held_poll_share"].as_f64(),
    ) {
        assert!(
            (0.0..=1.01).contains(&held) && held + 0.01 >= plain,
            "{plain} → {held}"
        );
    }
}
