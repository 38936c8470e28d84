//! One plant per instance: a second plant, or a `levsim-replay --publish` standing in for
//! one, on a live instance is refused with one line naming the running plant, the way a
//! second controller is (README, "Reliability").
mod common;
mod mcap_util;

use std::time::Duration;

use common::{spawn, text, wait_output};
use levsim::ipc::services::{Ipc, IpcError, Zeta};

#[test]
fn a_second_zeta_publisher_is_refused_and_the_first_is_named() {
    let inst = common::instance("second_zeta");
    let a = Ipc::new(&inst, "first-plant").expect("node a");
    let _first = a.publisher::<Zeta>().expect("first plant");
    let b = Ipc::new(&inst, "second-plant").expect("node b");
    let err = b
        .publisher::<Zeta>()
        .expect_err("a second plant must be refused");
    assert!(matches!(err, IpcError::PlantAlreadyRunning { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("first-plant"), "{msg}");
    assert!(
        msg.contains(&format!("pid {}", std::process::id())),
        "{msg}"
    );
    assert_eq!(msg.lines().count(), 1, "{msg}");
    drop(_first);
    // once the first plant is gone, a new one is accepted
    b.publisher::<Zeta>().expect("the instance is free again");
}

#[test]
fn a_second_plant_process_and_a_replay_publish_are_refused() {
    let _g = common::serial();
    let inst = common::instance("second_plant");
    // the first plant runs until the test stops it (SIGINT), so it is surely running while
    // the second plant and the replay try to start, however slow their setup is
    let mut first = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "600",
            "--wait-controller",
            "0",
            "--no-fifo",
            "--quiet",
        ],
    );
    // the first plant is running: it published a status after its first ticks (so it holds
    // the ζ publisher)
    let mut watch = common::StatusWatch::open(&inst);
    watch.wait_for(&mut first, "the first plant", "ticks > 0", |s| s.tick > 0);

    let second = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "1",
            "--no-fifo",
            "--quiet",
        ],
    );
    let out = wait_output(second, Duration::from_secs(20));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("another plant is already running"),
        "{stderr}"
    );
    assert!(stderr.contains("levsim-plant (pid "), "{stderr}");
    assert!(
        stderr.contains(&format!("levsim-plant (pid {}", first.id())),
        "the running plant is named: {stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");

    let d = mcap_util::dir("second_plant");
    let f = d.join("r.mcap");
    mcap_util::plain(&f, 100, 8192);
    let replay = spawn(
        "levsim-replay",
        &[f.to_str().expect("utf-8"), "--publish", "--instance", &inst],
    );
    let out = wait_output(replay, Duration::from_secs(20));
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("another plant is already running"),
        "{stderr}"
    );

    // both were refused while the first plant was running, and it still is
    common::assert_running(&mut first, "the first plant", "the refusals");
    let before = watch.poll().expect("a status").tick;
    watch.wait_for(
        &mut first,
        "the first plant",
        "more ticks after the refusals",
        |s| s.tick > before,
    );
    drop(watch);
    common::signal(&first, libc::SIGINT);
    let out = wait_output(first, Duration::from_secs(30));
    assert_eq!(
        out.status.code(),
        Some(130),
        "stopped mid-run: {}",
        text(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_killed_plant_does_not_block_its_successor() {
    let _g = common::serial();
    let inst = common::instance("killed_plant");
    let mut first = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "30",
            "--wait-controller",
            "0",
            "--no-fifo",
            "--quiet",
        ],
    );
    // the plant is running before it is killed: it publishes its status after its first
    // ticks, so its iceoryx2 node, services and ports all exist
    let mut watch = common::StatusWatch::open(&inst);
    watch.wait_for(&mut first, "the first plant", "ticks > 0", |s| s.tick > 0);
    drop(watch);
    assert!(
        common::iceoryx2_files(&inst) > 0,
        "the plant's iceoryx2 resources exist before the kill"
    );
    common::signal(&first, libc::SIGKILL);
    let out = wait_output(first, Duration::from_secs(10));
    assert!(!out.status.success());
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&out.status),
        Some(libc::SIGKILL),
        "the first plant died of the SIGKILL"
    );
    assert!(
        common::iceoryx2_files(&inst) > 0,
        "the killed plant left its iceoryx2 resources behind"
    );
    let next = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "0.2",
            "--wait-controller",
            "0",
            "--no-fifo",
            "--quiet",
        ],
    );
    let out = wait_output(next, Duration::from_secs(20));
    assert!(out.status.success(), "{}", text(&out.stderr));
}
