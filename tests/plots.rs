//! The figures: `levsim model --plots DIR` and `levsim plot FILE.mcap` write PNGs of the
//! expected size with the data behind them as CSV, and the CSV values are the model's.
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use levsim::analysis::decoupled_plant;
use levsim::ipc::messages::{ControllerTelemetry, PlantStatus, SensorSample, TruthSample};
use levsim::model::linearize::{carrier_sampled, SampledModel};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::numerics::discrete_response;
use levsim::record::writer::{RecordWriter, WriterOptions};

const BIN: &str = env!("CARGO_BIN_EXE_levsim");

fn dir(test: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plots-{test}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// (width, height) from the IHDR chunk of a PNG (bytes 16..24, big-endian).
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        b.len() > 10_000,
        "{} is only {} bytes",
        path.display(),
        b.len()
    );
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    let be = |s: &[u8]| u32::from_be_bytes([s[0], s[1], s[2], s[3]]);
    (be(&b[16..20]), be(&b[20..24]))
}

/// A CSV as its header and numeric rows (empty or text cells are NaN).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|c| c.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    (header, rows)
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run levsim")
}

/// `levsim model --plots` once for all tests of this file.
fn model_dir() -> &'static PathBuf {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| {
        let d = dir("model");
        let out = run(&[
            "model",
            "--no-gain-intervals",
            "--plots",
            d.to_str().expect("utf-8 path"),
        ]);
        assert!(
            out.status.success(),
            "levsim model --plots failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        d
    })
}

/// The carrier-level plant and feedthrough models, built here independently of the command.
fn models() -> &'static (SampledModel, SampledModel) {
    static M: OnceLock<(SampledModel, SampledModel)> = OnceLock::new();
    M.get_or_init(|| {
        let sys = CoupledSystem::new(&Params::default()).expect("model");
        let steps = sys.params.numerics.magnus_steps_per_carrier as usize;
        (
            carrier_sampled(&sys, steps, false),
            carrier_sampled(&sys, steps, true),
        )
    })
}

/// The CSV row whose first column (frequency) is `f` exactly.
fn row_at(rows: &[Vec<f64>], f: f64) -> &Vec<f64> {
    rows.iter()
        .find(|r| r[0] == f)
        .unwrap_or_else(|| panic!("no row at {f} Hz"))
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

#[test]
fn model_plots_are_pngs_of_the_expected_size_with_csv() {
    let d = model_dir();
    for (name, size) in [
        ("fig5_plant", (1200, 800)),
        ("fig7_decoupled", (1200, 800)),
        ("fig9_nyquist", (1200, 1000)),
        ("eigen_splane", (1200, 800)),
    ] {
        let png = d.join(format!("{name}.png"));
        assert_eq!(png_size(&png), size, "{name}");
        let (header, rows) = read_csv(&png.with_extension("csv"));
        assert!(header.len() >= 3 && !rows.is_empty(), "{name}.csv is empty");
    }
}

#[test]
fn fig5_csv_is_the_sampled_plant_response() {
    let (header, rows) = read_csv(&model_dir().join("fig5_plant.csv"));
    assert_eq!(header[0], "f_hz");
    assert_eq!(header[1], "zeta1/u1 |V/V|");
    assert_eq!(header[3], "zeta1/u1 - feedthrough |V/V|");
    assert!(rows.len() >= 300);
    let (p, ft) = models();
    // 0.01 Hz to the Nyquist frequency
    assert_eq!(rows[0][0], 0.01);
    let nyq = 0.5 / p.ts;
    assert!(rel(rows.last().expect("rows")[0], nyq) < 1e-12);
    for f in [1.0, 10.0] {
        let w = 2.0 * PI * f;
        let r =
            discrete_response(&p.phi, &p.gamma, &p.c, w, p.ts).expect("no pole on the unit circle");
        let rf = discrete_response(&ft.phi, &ft.gamma, &ft.c, w, ft.ts)
            .expect("no pole on the unit circle");
        let row = row_at(&rows, f);
        let checks = [
            (1, r[(0, 0)].norm()),
            (3, (r[(0, 0)] - rf[(0, 0)]).norm()),
            (5, r[(1, 0)].norm()),
            (7, r[(2, 0)].norm()),
            (9, r[(4, 0)].norm()),
        ];
        for (col, want) in checks {
            assert!(
                rel(row[col], want) < 1e-6,
                "{} at {f} Hz: csv {} model {want}",
                header[col],
                row[col]
            );
        }
    }
}

#[test]
fn fig7_scaled_kinematics_overlay_the_decoupled_plant() {
    let (header, rows) = read_csv(&model_dir().join("fig7_decoupled.csv"));
    assert_eq!(header.len(), 7);
    let (p, ft) = models();
    let row = row_at(&rows, 1.0);
    let pt = decoupled_plant(p, ft, 2.0 * PI);
    for (col, (r, c)) in [(1, (0, 0)), (2, (1, 1)), (3, (3, 1))] {
        assert!(rel(row[col], pt[(r, c)].norm()) < 1e-6, "{}", header[col]);
        // the kinematic curve divided by its scale factor sits on the measurement
        assert!(
            rel(row[col + 3], row[col]) < 0.02,
            "{} = {} vs {} = {}",
            header[col + 3],
            row[col + 3],
            header[col],
            row[col]
        );
    }
    // vz/uz and its kinematic proxy agree to 2 % over the control band (0.01–100 Hz)
    for r in rows.iter().filter(|r| r[0] <= 100.0) {
        assert!(rel(r[4], r[1]) < 0.02, "z overlay off at {} Hz", r[0]);
    }
}

/// Net counter-clockwise turns of the closed curve around −1.
fn winding(re: &[f64], im: &[f64]) -> i64 {
    let mut pts: Vec<(f64, f64)> = re.iter().copied().zip(im.iter().copied()).collect();
    let mirror: Vec<(f64, f64)> = pts.iter().rev().map(|&(a, b)| (a, -b)).collect();
    pts.extend(mirror);
    let mut total = 0.0;
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
        let (a0, a1, b0, b1) = (a.0 + 1.0, a.1, b.0 + 1.0, b.1);
        total += (a0 * b1 - a1 * b0).atan2(a0 * b0 + a1 * b1);
    }
    (total / (2.0 * PI)).round() as i64
}

#[test]
fn fig9_nyquist_encircles_minus_one_once_per_unstable_pole() {
    let (header, rows) = read_csv(&model_dir().join("fig9_nyquist.csv"));
    assert_eq!(header, ["f_hz", "Lz_re", "Lz_im", "Lphi_re", "Lphi_im"]);
    assert_eq!(rows[0][0], 0.001);
    let col = |i: usize| rows.iter().map(|r| r[i]).collect::<Vec<f64>>();
    // z: the z-instability; tilt: the tilt-instability and G_φ's pole at +3 rad/s.
    assert_eq!(winding(&col(1), &col(2)), 1, "z loop");
    assert_eq!(winding(&col(3), &col(4)), 2, "tilt loop");
}

#[test]
fn eigen_csv_has_the_three_instabilities() {
    let text = std::fs::read_to_string(model_dir().join("eigen_splane.csv")).expect("csv");
    let unstable: Vec<(f64, String)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            let re: f64 = c[0].parse().ok()?;
            (re > 0.0).then(|| (re, c[4].to_string()))
        })
        .collect();
    assert_eq!(unstable.len(), 3, "{unstable:?}");
    assert!(unstable
        .iter()
        .any(|(re, l)| l == "z" && (re - 6.4).abs() < 0.15));
    assert_eq!(
        unstable
            .iter()
            .filter(|(re, l)| l.contains("phi") && (re - 7.0).abs() < 0.15)
            .count(),
        2
    );
}

/// A synthetic 2 s recording at 5 kHz: pulses on u_z, u_φ, u_θ and damped responses.
fn synthetic_recording(path: &Path, with_status: bool) {
    let opts = WriterOptions {
        chunk_size: 64 * 1024,
        ..WriterOptions::default()
    };
    let mut w = RecordWriter::create(path, &opts, &BTreeMap::new(), &[]).expect("create");
    let pulses = [(0.2, 0), (0.8, 1), (1.4, 2)];
    for k in 0..10_000u64 {
        let t = k as f64 * 2e-4;
        let t_ns = k * 200_000;
        let mut d = [0.0; 3];
        let mut v = [0.0; 5];
        for &(t0, ch) in &pulses {
            if t >= t0 && t < t0 + 0.05 {
                d[ch] = 0.2;
            }
            if t >= t0 {
                let s = t - t0;
                v[ch] += 0.05 * (-s / 0.1).exp() * (2.0 * PI * 5.0 * s).sin();
            }
        }
        w.write_zeta(&SensorSample {
            seq: k,
            t_ns,
            zeta: [0.1; 6],
            flags: 0,
        })
        .expect("zeta");
        w.write_controller(&ControllerTelemetry {
            seq: k,
            t_ns,
            v,
            disturbance_v: d,
            ..ControllerTelemetry::default()
        })
        .expect("controller");
        w.write_truth(&TruthSample {
            seq: k,
            t_ns,
            q: [
                v[1] * 2.87e-3,
                v[2] * 2.87e-3,
                v[0] * 16.5e-6,
                v[2] * 1.03e-3,
                v[1] * 1.03e-3,
            ],
            ..TruthSample::default()
        })
        .expect("truth");
        if with_status && k % 500 == 0 {
            w.write_status(&PlantStatus {
                tick: k,
                t_ns,
                rtt_p50_ns: 20_000 + k,
                rtt_p99_ns: 60_000 + 3 * k,
                rtt_p999_ns: 90_000 + 4 * k,
                rtt_max_ns: 150_000 + 5 * k,
                // the last one is the final status, over the whole run
                flags: if k == 9_500 {
                    levsim::record::messages::FLAG_END_OF_RUN
                } else {
                    0
                },
                ..PlantStatus::default()
            })
            .expect("status");
        }
        w.maybe_flush().expect("flush");
    }
    w.finish(BTreeMap::new()).expect("finish");
}

#[test]
fn plot_draws_a_recording_and_its_latency() {
    let d = dir("rec");
    let mcap = d.join("pulse.mcap");
    synthetic_recording(&mcap, true);
    let out = d.join("fig10.png");
    let o = run(&[
        "plot",
        mcap.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("3 pulses"), "{err}");
    assert_eq!(png_size(&out), (1200, 1000));
    let lat = d.join("fig10_latency.png");
    assert_eq!(png_size(&lat), (1200, 800));
    // the data behind the plots
    let text = std::fs::read_to_string(d.join("fig10.csv")).expect("csv");
    assert_eq!(text.lines().next(), Some("series,unit,t_s,value"));
    let vz = text.lines().filter(|l| l.starts_with("vz,")).count();
    assert!(vz > 1000 && vz <= 5000, "vz points {vz}");
    let pulses: Vec<&str> = text.lines().filter(|l| l.starts_with("pulse")).collect();
    assert_eq!(pulses.len(), 3, "{pulses:?}");
    assert!(pulses[0].starts_with("pulse uz,") && pulses[0].contains(",0.2,"));
    let (h, rows) = read_csv(&d.join("fig10_latency.csv"));
    assert_eq!(h[0], "t_s");
    assert_eq!(h[5], "whole_run");
    assert_eq!(rows.len(), 20);
    assert!((rows[1][2] - 61.5).abs() < 1e-9, "{:?}", rows[1]);
    // the final status is marked (the figure says it in its caption, not as a window)
    let marked: Vec<f64> = rows.iter().map(|r| r[5]).collect();
    assert_eq!(marked[19], 1.0);
    assert!(marked[..19].iter().all(|&m| m == 0.0), "{marked:?}");
}

#[test]
fn plot_of_a_truncated_recording_plots_what_was_recovered() {
    let d = dir("cut");
    let mcap = d.join("full.mcap");
    synthetic_recording(&mcap, false);
    let bytes = std::fs::read(&mcap).expect("read");
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write");
    let out = d.join("cut.png");
    let o = run(&[
        "plot",
        cut.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("truncated"), "{err}");
    assert_eq!(png_size(&out), (1200, 1000));
    assert_eq!(png_size(&d.join("cut_latency.png")), (1200, 800));
    let _ = std::fs::remove_dir_all(&d);
}

/// A failed `levsim plot`: non-zero exit and one line on stderr, no panic.
fn fails_with_one_line(file: &Path, out: &Path) -> String {
    let o = run(&[
        "plot",
        file.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!o.status.success(), "{} should fail", file.display());
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.starts_with("levsim: "), "{err}");
    assert!(!out.exists(), "no figure for a failed plot");
    err
}

#[test]
fn plot_fails_cleanly_on_garbage_empty_and_missing_files() {
    let d = dir("bad");
    let out = d.join("x.png");
    let garbage = d.join("garbage.mcap");
    std::fs::write(
        &garbage,
        b"this is not an MCAP file at all, just text\n".repeat(100),
    )
    .expect("write");
    let e = fails_with_one_line(&garbage, &out);
    assert!(e.contains("garbage.mcap"), "{e}");
    let empty = d.join("empty.mcap");
    std::fs::write(&empty, b"").expect("write");
    fails_with_one_line(&empty, &out);
    let e = fails_with_one_line(&d.join("missing.mcap"), &out);
    assert!(e.contains("missing.mcap"), "{e}");
    // a valid recording without /controller or /truth
    let zeta_only = d.join("zeta.mcap");
    let mut w = RecordWriter::create(&zeta_only, &WriterOptions::default(), &BTreeMap::new(), &[])
        .expect("create");
    w.write_zeta(&SensorSample::default()).expect("zeta");
    w.finish(BTreeMap::new()).expect("finish");
    let e = fails_with_one_line(&zeta_only, &out);
    assert!(e.contains("nothing to plot"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}
