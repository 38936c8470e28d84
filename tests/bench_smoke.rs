//! `levsim bench` as a smoke test: it completes and prints every figure. Speed is not
//! asserted here (figures are measured by the benchmark itself, see the README).
mod common;
use common::*;

#[test]
fn bench_completes_and_prints_every_figure() {
    let inst = instance("bench");
    let out = bin("levsim")
        .args([
            "bench",
            "--instance",
            &inst,
            "--ticks",
            "2500",
            "--lockstep-ticks",
            "2500",
            "--engine-steps",
            "200",
            "--baseline",
            "--json",
        ])
        .output()
        .unwrap();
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
}
