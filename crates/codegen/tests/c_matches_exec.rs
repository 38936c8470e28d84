//! The generated C computes what the Rust executor computes, bit for bit, in both
//! precisions and every realization (the reference loops and a `[state_space]` law), and it
//! compiles warning-free with the strict flags of docs/deploying.md. The host's gcc is the
//! compiler; an input sequence with a repeated and a restarted seq is replayed through both.
use levsim_codegen::emit_c::{emit, CType};
use levsim_codegen::exec::{Answer, Exec};
use levsim_codegen::plan::Plan;
use levsim_codegen::real::Real;
use levsim_codegen::realization::Realization;
use levsim_control::config::ControllerConfig;
use levsim_control::controller::PlantTrim;
use levsim_control::feedthrough::FirTaps;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The strict flags every generated file must pass.
pub const STRICT: &[&str] = &[
    "-std=c99",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Werror",
    "-ffp-contract=off",
];

const REPLAY_MAIN: &str = r#"#include <stdio.h>
#include "levsim_controller.h"
/* stdin: (u64 seq, f64 zeta[6]) records; stdout: (f64 u[4], f64 answer) records */
int main(void)
{
    static levsim_controller c;
    unsigned long long seq;
    double z[6];
    levsim_controller_init(&c);
    while (fread(&seq, 8, 1, stdin) == 1 && fread(z, 8, 6, stdin) == 6) {
        levsim_real zr[6], u[4];
        double out[5];
        int i;
        for (i = 0; i < 6; ++i)
            zr[i] = (levsim_real)z[i];
        out[4] = levsim_controller_step(&c, seq, zr, u);
        for (i = 0; i < 4; ++i)
            out[i] = u[i];
        fwrite(out, 8, 5, stdout);
    }
    return 0;
}
"#;

fn setup() -> (PlantTrim, FirTaps) {
    let ts = 200e-6;
    let taps = FirTaps {
        ts,
        taps: (0..40)
            .map(|i| {
                std::array::from_fn(|r| {
                    std::array::from_fn(|c| 1e-3 * ((i * 24 + r * 4 + c) as f64).sin())
                })
            })
            .collect(),
        source: "test".into(),
    };
    let trim = PlantTrim {
        u_bar_v: 1.77,
        zeta_trim_v: [0.1, -0.2, 0.3, 0.05, -0.02, 0.01],
        ts,
    };
    (trim, taps)
}

/// seq 0…2999 (through the first pulse), 1500 again (a re-send), then 0…999 (a new run).
fn inputs() -> Vec<(u64, [f64; 6])> {
    let z = |k: u64| std::array::from_fn(|i| 1e-3 * ((k as f64) * 0.013 * (i + 1) as f64).sin());
    let mut v: Vec<_> = (0..3000).map(|k| (k, z(k))).collect();
    v.push((2999, z(7)));
    v.extend((0..1000).map(|k| (k, z(k))));
    v
}

fn compile(dir: &Path) -> PathBuf {
    std::fs::write(dir.join("replay.c"), REPLAY_MAIN).unwrap();
    let exe = dir.join("replay");
    let out = Command::new("gcc")
        .args(STRICT)
        .arg("-I")
        .arg(dir)
        .arg(dir.join("replay.c"))
        .arg(dir.join("levsim_controller.c"))
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("gcc runs");
    assert!(
        out.status.success(),
        "gcc {}:\n{}",
        dir.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

fn run_c(exe: &Path, inputs: &[(u64, [f64; 6])]) -> Vec<[f64; 5]> {
    let mut child = Command::new(exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut bytes = Vec::new();
    for (seq, z) in inputs {
        bytes.extend(seq.to_le_bytes());
        z.iter().for_each(|v| bytes.extend(v.to_le_bytes()));
    }
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&bytes));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    out.stdout
        .chunks_exact(40)
        .map(|r| {
            std::array::from_fn(|i| f64::from_le_bytes(r[i * 8..i * 8 + 8].try_into().unwrap()))
        })
        .collect()
}

fn run_exec<R: Real>(plan: &Plan, inputs: &[(u64, [f64; 6])]) -> Vec<[f64; 5]> {
    let mut e = Exec::<R>::new(plan);
    inputs
        .iter()
        .map(|(seq, z)| {
            let (u, how) = e.answer(*seq, &z.map(R::from_f64));
            let code = match how {
                Answer::Repeated => 0.0,
                Answer::Stepped => 1.0,
                Answer::Restarted => 2.0,
            };
            [
                u[0].to_f64(),
                u[1].to_f64(),
                u[2].to_f64(),
                u[3].to_f64(),
                code,
            ]
        })
        .collect()
}

fn check(cfg: &ControllerConfig, name: &str, realizations: &[Realization]) {
    let (trim, taps) = setup();
    let input = inputs();
    for &r in realizations {
        let plan = Plan::new(cfg, &trim, &taps, r).unwrap();
        for t in [CType::Double, CType::Float] {
            let dir = std::env::temp_dir().join(format!(
                "levsim-codegen-{}-{name}-{}-{t:?}",
                std::process::id(),
                r.name()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            let src = emit(&plan, t, name);
            std::fs::write(dir.join("levsim_controller.h"), &src.header).unwrap();
            std::fs::write(dir.join("levsim_controller.c"), &src.source).unwrap();
            let got = run_c(&compile(&dir), &input);
            let want = match t {
                CType::Double => run_exec::<f64>(&plan, &input),
                CType::Float => run_exec::<f32>(&plan, &input),
            };
            assert_eq!(got.len(), want.len(), "{name} {r:?} {t:?}");
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    g.map(f64::to_bits),
                    w.map(f64::to_bits),
                    "{name} {r:?} {t:?} record {k}: C {g:?}, Rust {w:?}"
                );
            }
            assert_eq!(
                got[3000][4], 0.0,
                "the re-sent seq is answered without a step"
            );
            assert_eq!(got[3001][4], 2.0, "the lower seq restarts");
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

#[test]
fn the_reference_loops_in_c_are_the_executor_bit_for_bit() {
    check(&ControllerConfig::default(), "reference", &Realization::ALL);
}

#[test]
fn a_state_space_law_in_c_is_the_executor_bit_for_bit() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/controller-lqg.toml");
    let cfg = ControllerConfig::load(Some(&root)).unwrap();
    check(&cfg, "lqg", &[Realization::Ss, Realization::Delta]);
}

/// A lateral compensator with states (`levsim tune --lateral`): its x and y copies keep
/// their own states in the C as in the executor.
#[test]
fn a_lateral_compensator_in_c_is_the_executor_bit_for_bit() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/controller-tuned.toml");
    let cfg = ControllerConfig::load(Some(&root)).unwrap();
    assert!(
        !cfg.loops.lateral.factors.is_empty(),
        "a compensator with states"
    );
    check(&cfg, "tuned", &Realization::ALL);
}
