//! The IPC service API: round trip, the single-controller rule, stale-resource cleanup.
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use iceoryx2::prelude::{Config, FileName, SemanticString};
use levsim::ipc::messages::{ActuatorCommand, SensorSample};
use levsim::ipc::services::{
    event_service_name, service_name, Ipc, IpcError, Status, Topic, Zeta, U,
};

fn instance(test: &str) -> String {
    format!("t{}_{test}", std::process::id())
}

#[test]
fn names_follow_the_contract() {
    assert_eq!(service_name("lab", "zeta"), "levsim/lab/zeta");
    assert_eq!(event_service_name("lab", "u"), "levsim/lab/u/event");
    assert_eq!(U::settings().max_publishers, 1);
    assert!(Zeta::settings().subscriber_max_buffer_size >= 500); // ≥100 ms at 5 kHz
    assert!(Status::settings().history_size >= 1);
}

#[test]
fn invalid_instance_is_refused() {
    let e = Ipc::new("bad/name", "t").expect_err("must fail");
    assert!(matches!(e, IpcError::InvalidInstance(_)), "{e}");
}

#[test]
fn pub_sub_round_trip() {
    let ipc = Ipc::new(&instance("roundtrip"), "t_roundtrip").expect("node");
    let publisher = ipc.publisher::<Zeta>().expect("publisher");
    let sub = ipc.subscriber::<Zeta>().expect("subscriber");
    assert_eq!(publisher.subscriber_count(), 1);
    assert_eq!(sub.publisher_count(), 1);
    publisher.update_connections().expect("connect");
    let sent: Vec<SensorSample> = (0..300u64)
        .map(|k| SensorSample {
            seq: k,
            t_ns: k * 200_000,
            zeta: [k as f64; 6],
            flags: 0,
        })
        .collect();
    for s in &sent {
        assert_eq!(publisher.send(s).expect("send"), 1);
    }
    assert!(sub.wait(Duration::from_millis(500)).expect("wait"));
    let mut got = Vec::new();
    assert_eq!(sub.drain_into(&mut got).expect("drain"), 300);
    assert_eq!(got, sent);
    assert_eq!(sub.try_recv().expect("recv"), None);
    // Nothing pending: wait times out.
    assert!(!sub.wait(Duration::from_millis(20)).expect("wait"));
}

#[test]
fn second_controller_is_refused() {
    let inst = instance("second_u");
    let a = Ipc::new(&inst, "t_ctrl_a").expect("node a");
    let b = Ipc::new(&inst, "t_ctrl_b").expect("node b");
    let plant_side = a.subscriber::<U>().expect("plant's u subscriber");
    assert_eq!(plant_side.publisher_count(), 0);
    let first = a.publisher::<U>().expect("first controller");
    assert!(plant_side
        .wait_for_publishers(1, Duration::from_secs(1), || false)
        .expect("wait"));
    let err = b.publisher::<U>().expect_err("second must be refused");
    assert!(
        matches!(err, IpcError::ControllerAlreadyConnected { .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(msg.contains(&service_name(&inst, "u")), "{msg}");
    assert!(!msg.contains('\n'));
    first
        .send(&ActuatorCommand {
            seq: 0,
            u: [0.0; 4],
        })
        .expect("send");
    drop(first);
    b.publisher::<U>()
        .expect("after the first left, a new controller may connect");
}

/// A unique iceoryx2 prefix so cleanup of this test's dead node is not raced by other tests.
fn isolated_config(tag: &str) -> Config {
    let mut cfg = Config::global_config().clone();
    cfg.global.prefix = FileName::new(tag.as_bytes()).expect("prefix");
    cfg
}

/// Helper run in a child process by `stale_resources_of_a_killed_controller_are_removed`.
#[test]
#[ignore = "helper, run by another test in a child process"]
fn helper_controller_child() {
    let (Ok(prefix), Ok(inst)) = (
        std::env::var("LEVSIM_TEST_PREFIX"),
        std::env::var("LEVSIM_TEST_INSTANCE"),
    ) else {
        return;
    };
    let ipc = Ipc::with_iceoryx_config(&inst, "t_child", &isolated_config(&prefix)).expect("node");
    let _u = ipc.publisher::<U>().expect("publisher");
    println!("READY");
    std::thread::sleep(Duration::from_secs(30));
}

#[test]
fn stale_resources_of_a_killed_controller_are_removed() {
    let prefix = format!("lvt{}_", std::process::id());
    let inst = instance("stale");
    let parent =
        Ipc::with_iceoryx_config(&inst, "t_parent", &isolated_config(&prefix)).expect("node");
    let mut child = Command::new(std::env::current_exe().expect("exe"))
        .args([
            "--exact",
            "helper_controller_child",
            "--ignored",
            "--nocapture",
        ])
        .env("LEVSIM_TEST_PREFIX", &prefix)
        .env("LEVSIM_TEST_INSTANCE", &inst)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn child");
    let out = child.stdout.take().expect("stdout");
    let ready = BufReader::new(out)
        .lines()
        .map_while(Result::ok)
        .any(|l| l.contains("READY"));
    assert!(ready, "child did not start");
    child.kill().expect("SIGKILL child");
    child.wait().expect("reap child");
    let removed = parent.cleanup_stale().expect("cleanup");
    assert!(removed >= 1, "expected the killed node to be removed");
    assert_eq!(parent.cleanup_stale().expect("cleanup again"), 0);
    parent
        .publisher::<U>()
        .expect("a new controller connects after the killed one was cleaned up");
    drop(parent);
    // iceoryx2 keeps one small management segment per prefix; remove this test's.
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

#[test]
fn a_subscriber_may_lag_100_ms_at_5_khz_without_loss() {
    let ipc = Ipc::new(&instance("lag"), "t_lag").expect("node");
    let publisher = ipc.publisher::<Zeta>().expect("publisher");
    let sub = ipc.subscriber::<Zeta>().expect("subscriber");
    publisher.update_connections().expect("connect");
    for k in 0..1000u64 {
        let s = SensorSample {
            seq: k,
            ..SensorSample::default()
        };
        publisher.send(&s).expect("send");
    }
    let mut got = Vec::new();
    sub.drain_into(&mut got).expect("drain");
    assert_eq!(got.len(), 1000, "samples lost while the subscriber lagged");
    assert!(got.iter().enumerate().all(|(i, s)| s.seq == i as u64));
}

#[test]
fn a_late_status_subscriber_gets_the_latest_status() {
    use levsim::ipc::messages::PlantStatus;
    let ipc = Ipc::new(&instance("history"), "t_history").expect("node");
    let publisher = ipc.publisher::<Status>().expect("publisher");
    for tick in [500u64, 1000] {
        let s = PlantStatus {
            tick,
            ..PlantStatus::default()
        };
        publisher.send(&s).expect("send");
    }
    let sub = ipc.subscriber::<Status>().expect("late subscriber");
    publisher.update_connections().expect("deliver history");
    let got = sub.try_recv().expect("recv").expect("history sample");
    assert_eq!(got.tick, 1000);
}

#[test]
fn a_foreign_service_with_another_payload_type_is_explained() {
    use iceoryx2::prelude::{ipc, NodeBuilder, ServiceName};
    let inst = instance("foreign");
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .expect("raw node");
    let name = ServiceName::new(&service_name(&inst, "zeta")).expect("name");
    let _foreign = node
        .service_builder(&name)
        .publish_subscribe::<u64>()
        .create()
        .expect("foreign service");
    let ipc = Ipc::new(&inst, "t_foreign").expect("node");
    let err = ipc.subscriber::<Zeta>().expect_err("type mismatch");
    let msg = err.to_string();
    assert!(msg.contains(&service_name(&inst, "zeta")), "{msg}");
    assert!(msg.contains("payload type"), "{msg}");
}
