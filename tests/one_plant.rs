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
    let first = spawn(
        "levsim-plant",
        &[
            "--instance",
            &inst,
            "--duration",
            "3",
            "--wait-controller",
            "0",
            "--no-fifo",
            "--quiet",
        ],
    );
    std::thread::sleep(Duration::from_millis(700));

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

    let out = wait_output(first, Duration::from_secs(30));
    assert!(out.status.success(), "{}", text(&out.stderr));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_killed_plant_does_not_block_its_successor() {
    let _g = common::serial();
    let inst = common::instance("killed_plant");
    let first = spawn(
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
    std::thread::sleep(Duration::from_millis(700));
    common::signal(&first, libc::SIGKILL);
    let out = wait_output(first, Duration::from_secs(10));
    assert!(!out.status.success());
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
