//! The verdict of `levsim run`, printed last and in `--json`, and its exit code: a lockstep
//! run that ends well, a real-time run whose engine cannot keep the 200 µs period (said
//! without limits, failed with `--max-overruns`), and Ctrl-C mid-run and during start-up
//! (exit 130, an interruption rather than a failure), the verdict the recording keeps, and a
//! hand-started plant stopped mid-run (its controller and recorder end on its marker).
mod common;
use common::*;
use std::time::Duration;

/// `levsim run ARGS… --json` to its end: (exit code, the summary, stderr).
fn run_json(args: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let out = bin("levsim")
        .args(["run", "--no-record", "--json"])
        .args(args)
        .output()
        .unwrap();
    let summary = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {} {}", text(&out.stdout), text(&out.stderr)));
    (out.status.code(), summary, text(&out.stderr))
}

#[test]
fn a_lockstep_run_ends_with_its_verdict() {
    let _s = serial();
    let inst = instance("verdict_lockstep");
    let out = bin("levsim")
        .args([
            "run",
            "--lockstep",
            "--no-record",
            "--duration",
            "0.5",
            "--instance",
            &inst,
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s = text(&out.stdout);
    let last = s.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("verdict: lockstep (real time not asked;")
            && last.ends_with("ran to its end; levitation held"),
        "{s}"
    );
    let (code, j, _) = run_json(&["--lockstep", "--duration", "0.5", "--instance", &inst]);
    assert_eq!(code, Some(0));
    let v = &j["verdict"];
    assert_eq!(v["real_time"]["asked"], false, "{v}");
    assert_eq!(v["real_time"]["ticks"], 2500, "{v}");
    assert!(
        v["interrupted"].is_null() && v["levitation_held"] == true,
        "{v}"
    );
}

/// A carrier engine integrating 512 steps per carrier period (64 times the default) costs
/// far more than the 200 µs period on any machine: the run goes on (the plant skips the
/// ticks it cannot make) and its verdict says real time was not met; with
/// `--max-overruns` that is a failure, exit code 3, naming the limit.
#[test]
fn a_run_that_cannot_keep_time_says_so_and_a_limit_fails_it() {
    let _s = serial();
    let inst = instance("verdict_slow");
    let cfg = TempFile(temp_path("verdict_slow", "toml"));
    std::fs::write(
        &cfg.0,
        "[numerics]\ncarrier_engine_steps_per_carrier = 512\n",
    )
    .unwrap();
    let base = [
        "--engine",
        "carrier",
        "--duration",
        "0.2",
        "--no-machine-check",
        "--instance",
        &inst,
        "--config",
        cfg.0.to_str().unwrap(),
    ];
    let (code, j, err) = run_json(&base);
    // said at start-up, from the plant's probe of its engine, before any tick ran
    assert!(
        err.contains("levsim-plant: warning: the carrier engine steps in")
            && err.contains("this run cannot keep real time"),
        "{err}"
    );
    let v = &j["verdict"];
    println!("{v}");
    assert_eq!(
        code,
        Some(0),
        "no limit given: the verdict does not fail the run"
    );
    assert_eq!(v["real_time"]["asked"], true);
    assert_eq!(v["real_time"]["met"], false, "{v}");
    let step_us = v["real_time"]["step_p50_us"].as_f64().unwrap();
    assert!(step_us > 200.0, "the engine step {step_us} µs");
    assert!(
        v["real_time"]["overrun_fraction"].as_f64().unwrap() > 0.5,
        "{v}"
    );
    let mut limited = base.to_vec();
    limited.extend(["--max-overruns", "0.01"]);
    let (code, j, _) = run_json(&limited);
    let v = &j["verdict"];
    assert_eq!(code, Some(3), "{v}");
    let exceeded = v["exceeded"].as_array().unwrap();
    assert_eq!(exceeded.len(), 1, "{v}");
    assert!(
        exceeded[0]
            .as_str()
            .unwrap()
            .contains("--max-overruns 1.000 %"),
        "{v}"
    );
}

/// `levsim run` in real time on `inst` for `duration` s (no machine check; `extra` says
/// where to record, or `--no-record`), once the plant's status shows more than `ticks` ticks.
fn real_time_run(inst: &str, duration: &str, extra: &[&str], ticks: u64) -> std::process::Child {
    let mut args = vec!["run", "--no-machine-check", "--duration", duration];
    args.extend(["--instance", inst]);
    args.extend(extra);
    let mut run = spawn("levsim", &args);
    let mut watch = StatusWatch::open(inst);
    watch.wait_for(&mut run, "levsim run", &format!("{ticks} ticks"), |s| {
        s.tick > ticks
    });
    run
}

/// Ctrl-C half a second into a run: the launcher stops its children, prints the summary of
/// what ran, and exits 130 with the interruption (and when) in the verdict.
#[test]
fn ctrl_c_mid_run_exits_130_with_the_interruption_in_the_verdict() {
    let _s = serial();
    let inst = instance("verdict_sigint");
    let file = TempFile(temp_path("verdict_sigint", "mcap"));
    let record = file.0.to_str().unwrap();
    let run = real_time_run(&inst, "5", &["--json", "--record", record], 2500);
    signal(&run, libc::SIGINT);
    let out = wait_output(run, Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(130), "{}", text(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the summary");
    let i = &j["verdict"]["interrupted"];
    let at = i["at_s"].as_f64().unwrap_or_else(|| panic!("{i}"));
    assert!((0.5..5.0).contains(&at), "interrupted at {at} s");
    assert!(i["by"].as_str().unwrap().contains("SIGINT"), "{i}");
    let ticks = j["last_status"]["tick"].as_u64().unwrap();
    assert!(ticks < 25_000);
    // the recorder, stopped by the same Ctrl-C, waited for the plant's end: its levsim.end
    // holds the final status the summary shows, and the same verdict
    let r = levsim::record::reader::read_recording(&file.0).expect("the recording reads");
    let end = &r.metadata[levsim::record::META_END];
    assert_eq!(end["status.tick"], ticks.to_string(), "{end:?}");
    assert_eq!(r.truth.len() as u64, ticks, "a truth sample per tick run");
    assert!(
        end["verdict.run"].starts_with("interrupted at t = "),
        "{end:?}"
    );
    assert!(end["verdict"].contains("INTERRUPTED"), "{end:?}");
    // the recording names the configurations the user gave, not the run's temporary copies
    let start = &r.metadata[levsim::record::META_START];
    assert_eq!(
        start["controller_config_path"], "(built-in defaults)",
        "{start:?}"
    );
    assert_eq!(
        start["plant_config_path"], "(built-in defaults)",
        "{start:?}"
    );
}

/// SIGINT to a plant started by hand, mid-run: it publishes its end-of-run marker, so the
/// controller and the recorder started by hand beside it end too instead of waiting; all
/// three exit 130 (their run did not end as planned), and the recording's `levsim.end`
/// holds the plant's final counts and says the run was interrupted.
#[test]
fn a_hand_started_plant_stopped_mid_run_ends_its_controller_and_recorder() {
    let _s = serial();
    let inst = instance("verdict_by_hand");
    let file = TempFile(temp_path("verdict_by_hand", "mcap"));
    let rec = spawn_recorder(&inst, &file.0);
    let ctrl = spawn("levsim-controller", &["--instance", &inst]);
    let mut plant = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--lockstep",
            "--wait-recorder",
            "--min-subscribers",
            "2",
            "--duration",
            "600",
            "--json",
        ],
    );
    let mut watch = StatusWatch::open(&inst);
    watch.wait_for(&mut plant, "levsim-plant", "2500 ticks", |s| s.tick > 2500);
    signal(&plant, libc::SIGINT);
    let p = wait_output(plant, Duration::from_secs(30));
    assert_eq!(p.status.code(), Some(130), "{}", text(&p.stderr));
    assert!(text(&p.stderr).contains("end-of-run marker published"));
    let sum: serde_json::Value = serde_json::from_slice(&p.stdout).expect("the plant's JSON");
    assert_eq!(sum["interrupted"], true);
    let ticks = sum["counters"]["ticks"].as_u64().unwrap();
    assert!((2500..3_000_000).contains(&ticks), "{ticks}");
    let c = wait_output(ctrl, Duration::from_secs(10));
    assert_eq!(c.status.code(), Some(130), "{}", text(&c.stderr));
    assert!(text(&c.stderr).contains("the plant was interrupted at t = "));
    let r = wait_output(rec, Duration::from_secs(10));
    assert_eq!(r.status.code(), Some(130), "{}", text(&r.stderr));
    let rec = levsim::record::reader::read_recording(&file.0).expect("the recording reads");
    assert!(!rec.truncated);
    let end = &rec.metadata[levsim::record::META_END];
    assert_eq!(end["status.tick"], ticks.to_string(), "{end:?}");
    assert_eq!(rec.truth.len() as u64, ticks);
    assert!(
        rec.zeta
            .iter()
            .all(|z| z.flags & levsim::record::messages::FLAG_INTERRUPTED == 0),
        "the marker is not recorded as a sample"
    );
    assert_eq!(end["verdict.real_time"], "lockstep");
    assert!(
        end["verdict.run"].ends_with("by SIGINT or SIGTERM to the plant"),
        "{end:?}"
    );
    assert_eq!(end["verdict.levitation"], "held");
}

/// Ctrl-C once the plant and the controller are started but before the first tick (the
/// plant is still building its model): not "the plant failed (exit status: 130)" but an
/// interruption during start-up, exit 130.
#[test]
fn ctrl_c_during_start_up_is_an_interruption_not_a_failure() {
    let _s = serial();
    let inst = instance("verdict_startup");
    // a linearization 16 times finer makes the start-up seconds long: long enough to
    // interrupt in it for certain
    let cfg = TempFile(temp_path("verdict_startup", "toml"));
    std::fs::write(&cfg.0, "[numerics]\nmagnus_steps_per_carrier = 4096\n").unwrap();
    let mut run = spawn(
        "levsim",
        &[
            "run",
            "--no-record",
            "--no-machine-check",
            "--instance",
            &inst,
            "--config",
            cfg.0.to_str().unwrap(),
        ],
    );
    wait_for_signal_handler(&mut run, "levsim run", libc::SIGINT);
    // the plant is among the launcher's children (it is started last)
    let pid = run.id();
    wait_until(
        "levsim run to start its children",
        CONDITION_TIMEOUT,
        || {
            let kids = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).ok()?;
            (kids.split_whitespace().count() >= 2).then_some(())
        },
    );
    signal(&run, libc::SIGINT);
    let out = wait_output(run, Duration::from_secs(60));
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert_eq!(out.status.code(), Some(130), "{stdout} {stderr}");
    assert!(!stderr.contains("failed"), "{stderr}");
    let last = stdout.lines().last().unwrap_or_default();
    assert!(
        last.contains("INTERRUPTED during start-up by SIGINT"),
        "{stdout}"
    );
}

/// The pids of `pid`'s children (forked by its main thread).
fn children_of(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

/// Whether process `pid` still runs (exists and is not a zombie).
fn runs(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit(')')
                .next()
                .map(|r| r.trim_start().starts_with('Z'))
        })
        .is_some_and(|zombie| !zombie)
}

/// SIGKILL of `levsim run` mid-run (no handler can run): the plant and the controller get
/// SIGTERM from the kernel as their parent dies and end, and the private configuration
/// directory the killed launcher left is removed by the next `levsim run`.
#[test]
fn a_killed_launcher_takes_its_children_with_it_and_its_directory_is_swept() {
    let _s = serial();
    let inst = instance("verdict_sigkill");
    let mut run = real_time_run(&inst, "120", &["--no-record"], 1000);
    let kids = children_of(run.id());
    assert_eq!(kids.len(), 2, "the plant and the controller: {kids:?}");
    // the configuration directory, from a child's command line (`--config DIR/plant.toml`)
    let dir = kids
        .iter()
        .find_map(|k| {
            let cmdline = std::fs::read(format!("/proc/{k}/cmdline")).ok()?;
            let args: Vec<String> = cmdline
                .split(|&b| b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            let i = args
                .iter()
                .position(|a| a == "--config" || a == "--plant-config")?;
            std::path::Path::new(&args[i + 1])
                .parent()
                .map(|p| p.to_path_buf())
        })
        .expect("a child with a configuration file");
    assert!(
        dir.to_string_lossy().contains("levsim-run-"),
        "{}",
        dir.display()
    );
    signal(&run, libc::SIGKILL);
    let _ = run.wait();
    // at once (their SIGTERM handling), not when something else notices the launcher gone
    // nor at the end of the 120 s run
    wait_until(
        "the children to end with the launcher",
        Duration::from_secs(2),
        || kids.iter().all(|&k| !runs(k)).then_some(()),
    );
    assert!(
        dir.exists(),
        "a killed launcher cannot remove its directory"
    );
    let next = instance("verdict_sigkill_next");
    let out = bin("levsim")
        .args([
            "run",
            "--lockstep",
            "--no-record",
            "--duration",
            "0.1",
            "--instance",
            &next,
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(!dir.exists(), "the next run removed {}", dir.display());
}
