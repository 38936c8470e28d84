//! Processor in the loop (docs/deploying.md): the generated f32 controller cross-compiled
//! for a Cortex-M4F (arm-none-eabi-gcc) runs on QEMU's MPS2-AN386 board and answers each ζ
//! over the emulated UART (serial protocol v1 through `levsim-serial`); in lockstep on the
//! carrier engine it flies the pulse experiment with the same commands, bit for bit, as the
//! hosted f32 build (the executor's prediction, which tests/codegen.rs shows the hosted build
//! computes), and it reports its instructions per step from QEMU's `-icount`.
mod codegen_util;
mod common;

use codegen_util::*;
use common::*;
use levsim::codegen::check::{fly, Experiment};
use levsim::codegen::realization::Realization;
use levsim::engine::EngineKind;
use levsim::model::params::Params;
use std::process::{Command, Stdio};
use std::time::Duration;

/// `-icount shift=6`: one instruction is 64 ns of virtual time, so a 25 MHz SysTick tick is
/// 0.625 instructions (exact counts).
const ICOUNT_SHIFT: &str = "6";

fn have(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn free_tcp_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a free port");
    l.local_addr().unwrap().port()
}

/// Kills QEMU when the test ends, however it ends.
struct Qemu(std::process::Child);

impl Drop for Qemu {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn the_generated_controller_on_an_emulated_cortex_m4f_flies_as_the_hosted_build() {
    let _serial = serial();
    if !["arm-none-eabi-gcc", "qemu-system-arm", "make"]
        .iter()
        .all(|t| have(t))
    {
        return oracle_missing(
            "arm-none-eabi-gcc, qemu-system-arm and make",
            "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm make",
        );
    }
    let dir = generate(
        "pil",
        &["--precision", "f32", "--realization", "delta"],
        "pil",
    );
    let port = free_tcp_port();
    let line = format!("127.0.0.1:{port}");
    let qemu = Qemu(
        Command::new("qemu-system-arm")
            .args([
                "-M",
                "mps2-an386",
                "-nographic",
                "-monitor",
                "none",
                "-kernel",
            ])
            .arg(dir.join("pil/pil.elf"))
            .args([
                "-icount",
                &format!("shift={ICOUNT_SHIFT},align=off,sleep=on"),
            ])
            .args([
                "-serial",
                &format!("tcp:{line},server=on,wait=on,nodelay=on"),
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("qemu-system-arm starts"),
    );
    let run = BridgedPlant::start(
        "pil",
        &["--lockstep", "--duration", "6", "--engine", "carrier"],
    );
    let link = spawn(
        "levsim-serial",
        &[
            "--bind",
            &run.peer.to_string(),
            "--bridge",
            &run.bind.to_string(),
            "--line",
            &line,
            "--icount-shift",
            ICOUNT_SHIFT,
            "--json",
        ],
    );
    // ~440 round trips a second through QEMU's UART: a minute idle, several loaded
    let landed = run.land(Duration::from_secs(900));
    let l_out = wait_output(link, Duration::from_secs(30));
    let l = json_of(&l_out, "levsim-serial");
    drop(qemu);
    println!("link: {l}\n{}", text(&l_out.stderr));
    let (p, recording) = (landed.plant, landed.recording);
    assert_eq!(p["levitation_lost_at_s"], serde_json::Value::Null);
    assert_eq!(p["touched"], false);
    assert_eq!(l["end_of_run"], true);
    assert_eq!(l["bad_frames"], 0, "no frame from the board refused");
    let report = &l["reports"][0];
    assert_eq!(report["steps"], 30_000, "the board stepped once per tick");
    assert_eq!(report["bad_frames"], 0, "no frame refused on the board");
    let ipc = &report["instructions_per_step"];
    let mean = ipc["mean"].as_f64().expect("instructions per step");
    println!(
        "Cortex-M4F (QEMU mps2-an386, -icount shift={ICOUNT_SHIFT}): {mean:.1} instructions per step (min {}, max {})",
        ipc["min"], ipc["max"]
    );
    assert!(mean > 100.0, "a step of the whole controller: {mean}");
    // the same commands, to the bit, as the f32 prediction the hosted build computes
    let params = Params::default();
    let e = Experiment {
        params: &params,
        engine: EngineKind::Carrier,
        duration_s: 6.0,
    };
    let (_, predicted) = fly::<f32>(&e, &plan(Realization::Delta)).unwrap();
    let got = commands(&recording, 30_000);
    let differing = differing_ticks(&got, &predicted);
    assert_eq!(
        differing, 0,
        "ticks whose command differs from the hosted f32 build"
    );
}

/// The board's receiver against `pil/fake_bridge.py` (the harness's own protocol driver):
/// bytes before the first frame, a sync with an unknown type, a CRC-valid frame with a NaN ζ
/// (never answered), a corrupted frame (counted, skipped, then sent intact), f32 and f64 ζ
/// frames mixed, a re-sent seq answered with the same u, two runs back to back, and each
/// run's report checked against a model of the receiver.
#[test]
fn the_boards_receiver_skips_garbage_counts_bad_frames_and_answers_re_sends() {
    let _serial = serial();
    if !["arm-none-eabi-gcc", "qemu-system-arm", "make", "python3"]
        .iter()
        .all(|t| have(t))
    {
        return oracle_missing(
            "arm-none-eabi-gcc, qemu-system-arm, make and python3",
            "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm make",
        );
    }
    let dir = generate("pil_frames", &["--realization", "delta"], "pil");
    let port = free_tcp_port().to_string();
    let out = Command::new("python3")
        .arg(dir.join("pil/fake_bridge.py"))
        .arg("--spawn-uart")
        .arg(dir.join("pil/pil.elf"))
        .args(["--port", &port, "-n", "300", "--runs", "2", "--zeta", "mix"])
        .output()
        .expect("python3 runs");
    println!("{}{}", text(&out.stdout), text(&out.stderr));
    assert!(
        out.status.success(),
        "fake_bridge.py against the firmware failed"
    );
}
