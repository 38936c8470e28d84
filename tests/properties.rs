//! Property tests (proptest): random and mutated inputs into every parser a user or a network
//! peer can reach — plant and controller TOML, CLI durations, UDP datagrams in both
//! directions, protobuf messages, MCAP bytes into info, the reader, replay's run splitting and
//! plot. Each case
//! must give Ok or a one-line error, never a panic, and finish within a bound (README,
//! "Reliability"). Case counts are small so the file runs in seconds.
mod mcap_util;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use levsim::bridge::datagram::{CommandDatagram, SensorDatagram, COMMAND_LEN, SENSOR_LEN};
use levsim::control::config::ControllerConfig;
use levsim::ipc::messages::{PlantStatus, SensorSample, TruthSample};
use levsim::model::params::Params;
use levsim::model::system::CoupledSystem;
use levsim::record::proto::ProtoPayload;
use proptest::prelude::*;

/// Longest any single case may take.
const BOUND: Duration = Duration::from_secs(10);

/// Runs `f` on its own thread and waits at most [`BOUND`]: a case that hangs fails instead
/// of holding the test, and a panic in `f` (an assertion, or a panic of the code under test)
/// fails the case.
fn within_bound(f: impl FnOnce() + Send + 'static) -> Result<(), TestCaseError> {
    within(BOUND, f)
}

fn within(bound: Duration, f: impl FnOnce() + Send + 'static) -> Result<(), TestCaseError> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        f();
        let _ = tx.send(());
    });
    match rx.recv_timeout(bound) {
        Ok(()) => Ok(()),
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Err(TestCaseError::fail(format!(
            "did not finish within {bound:?}"
        ))),
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
            Err(TestCaseError::fail("panicked (see the message above)"))
        }
    }
}

#[test]
fn the_bound_catches_hangs_and_panics() {
    let short = Duration::from_millis(100);
    assert!(within(short, || std::thread::sleep(Duration::from_secs(1))).is_err());
    assert!(within(short, || panic!("deliberate panic of the bound's own test")).is_err());
    assert!(within(short, || ()).is_ok());
}

fn one_line(e: &dyn std::fmt::Display) -> String {
    let s = e.to_string();
    assert!(!s.is_empty() && !s.contains('\n'), "not one line: {s:?}");
    s
}

/// Values that broke parsers before, and random numbers.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(vec![
            "nan",
            "inf",
            "-inf",
            "1e308",
            "-1e308",
            "1e-320",
            "0",
            "-0.0",
            "-1",
            "1e12",
            "4000000000",
            "18446744073709551615",
            "\"abc\"",
            "[]",
            "[1.0, 2.0]",
            "{}",
            "true",
            "[{num = [], den = [1.0]}]",
            "[{num = [1.0], den = []}]",
            "\"z\"",
            "",
            "[[",
            "=",
        ])
        .prop_map(str::to_string),
        any::<f64>().prop_map(|v| format!("{v:e}")),
        any::<i64>().prop_map(|v| v.to_string()),
        "[ -~]{0,12}",
    ]
}

#[derive(Debug, Clone)]
enum Edit {
    /// Replace the value of line i (if it has one) by the token.
    Value(usize, String),
    /// Delete line i.
    Delete(usize),
    /// Insert the token as a line before line i.
    Insert(usize, String),
    /// Cut the text at this fraction of its length.
    Cut(f64),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<usize>(), token()).prop_map(|(i, t)| Edit::Value(i, t)),
        1 => any::<usize>().prop_map(Edit::Delete),
        1 => (any::<usize>(), token()).prop_map(|(i, t)| Edit::Insert(i, t)),
        1 => (0.0..1.0f64).prop_map(Edit::Cut),
    ]
}

fn mutate(text: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for e in edits {
        let n = lines.len().max(1);
        match e {
            Edit::Value(i, t) => {
                if let Some(l) = lines.get_mut(i % n) {
                    if let Some((k, _)) = l.split_once('=') {
                        *l = format!("{k}= {t}");
                    }
                }
            }
            Edit::Delete(i) => {
                if !lines.is_empty() {
                    lines.remove(i % n);
                }
            }
            Edit::Insert(i, t) => lines.insert(i % n, t.clone()),
            Edit::Cut(f) => {
                let all = lines.join("\n");
                let mut at = (all.len() as f64 * f) as usize;
                while !all.is_char_boundary(at) {
                    at -= 1;
                }
                lines = all[..at].lines().map(str::to_string).collect();
            }
        }
    }
    lines.join("\n")
}

fn plant_toml() -> &'static str {
    static T: OnceLock<String> = OnceLock::new();
    T.get_or_init(|| {
        let p = Params {
            faults: vec![
                toml::from_str("at_s = 1.0\nkind = \"stuck\"\nchannel = 2\nvalue = 0.5")
                    .expect("fault"),
            ],
            ..Params::default()
        };
        toml::to_string(&p).expect("plant toml")
    })
}

fn controller_toml() -> &'static str {
    static T: OnceLock<String> = OnceLock::new();
    T.get_or_init(|| {
        let c = ControllerConfig {
            liftoff: levsim::control::config::Liftoff {
                trim_start_v: Some(1.0),
                ..Default::default()
            },
            ..ControllerConfig::default()
        };
        toml::to_string(&c).expect("controller toml")
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn plant_toml_gives_a_valid_plant_or_one_line(edits in prop::collection::vec(edit(), 1..4)) {
        let text = mutate(plant_toml(), &edits);
        within_bound(move || match Params::from_toml_str(&text, "p.toml") {
            Ok(p) => {
                // what validation let through builds (or is refused in one line)
                if let Err(e) = CoupledSystem::new(&p) {
                    one_line(&e);
                }
                assert!(p.ts_s() > 0.0 && (p.ts_s() * 1e9).round() >= 1.0);
            }
            Err(e) => {
                one_line(&e);
            }
        })?;
    }

    #[test]
    fn controller_toml_gives_a_runnable_controller_or_one_line(edits in prop::collection::vec(edit(), 1..4)) {
        let text = mutate(controller_toml(), &edits);
        within_bound(move || match ControllerConfig::from_toml_str(&text, "c.toml") {
            Ok(c) => match c.check_sampling(200e-6) {
                Ok(()) => {
                    for g in [&c.loops.g_z, &c.loops.g_phi, &c.loops.g_theta] {
                        let mut d = g.state_space().tustin(200e-6);
                        for _ in 0..10 {
                            d.step(1.0);
                        }
                    }
                }
                Err(e) => {
                    one_line(&e);
                }
            },
            Err(e) => {
                one_line(&e);
            }
        })?;
    }

    #[test]
    fn cli_seconds_are_in_range_or_refused_in_one_line(s in prop_oneof![token(), any::<f64>().prop_map(|v| v.to_string())]) {
        for (open, p) in [
            (true, Box::new(levsim::cli::positive_seconds(levsim::cli::MAX_WAIT_S)) as Box<dyn Fn(&str) -> Result<f64, String>>),
            (false, Box::new(levsim::cli::seconds(levsim::cli::MAX_WAIT_S))),
        ] {
            match p(&s) {
                Ok(v) => {
                    prop_assert!(v.is_finite() && v <= levsim::cli::MAX_WAIT_S);
                    let above = if open { v > 0.0 } else { v >= 0.0 };
                    prop_assert!(above, "{} below the range", v);
                    // the Duration the binaries build from it
                    prop_assert!(levsim::cli::duration(v) <= Duration::from_secs(86_400));
                }
                Err(e) => {
                    one_line(&e);
                }
            }
        }
        let _ = levsim::cli::duration(s.parse().unwrap_or(f64::NAN));
    }

    #[test]
    fn sensor_datagrams_decode_or_are_refused(bytes in prop::collection::vec(any::<u8>(), 0..2 * SENSOR_LEN), keep_magic in any::<bool>()) {
        let mut bytes = bytes;
        if keep_magic && bytes.len() >= 4 {
            bytes[..4].copy_from_slice(&levsim::bridge::datagram::SENSOR_MAGIC.to_le_bytes());
        }
        match SensorDatagram::decode(&bytes) {
            Ok(d) => {
                prop_assert_eq!(bytes.len(), SENSOR_LEN);
                prop_assert!(d.zeta.iter().all(|v| v.is_finite()));
                prop_assert_eq!(SensorDatagram::decode(&d.encode()), Ok(d));
            }
            Err(e) => {
                one_line(&e);
            }
        }
    }

    #[test]
    fn command_datagrams_decode_or_are_refused(bytes in prop::collection::vec(any::<u8>(), 0..2 * COMMAND_LEN), keep_magic in any::<bool>()) {
        let mut bytes = bytes;
        if keep_magic && bytes.len() >= 4 {
            bytes[..4].copy_from_slice(&levsim::bridge::datagram::COMMAND_MAGIC.to_le_bytes());
        }
        match CommandDatagram::decode(&bytes) {
            Ok(d) => {
                prop_assert_eq!(bytes.len(), COMMAND_LEN);
                prop_assert!(d.u.iter().all(|v| v.is_finite()));
                prop_assert_eq!(CommandDatagram::decode(&d.encode()), Ok(d));
            }
            Err(e) => {
                one_line(&e);
            }
        }
    }

    #[test]
    fn encoded_datagrams_round_trip(seq in any::<u64>(), t in any::<u64>(), z in prop::array::uniform6(-1e6..1e6f64), u in prop::array::uniform4(-1e6..1e6f64), flags in any::<u32>()) {
        let s = SensorDatagram { seq, t_ns: t, zeta: z, flags };
        prop_assert_eq!(SensorDatagram::decode(&s.encode()), Ok(s));
        let c = CommandDatagram { seq, u };
        prop_assert_eq!(CommandDatagram::decode(&c.encode()), Ok(c));
    }

    /// Any bytes as a protobuf message of a recording: a payload or a one-line error.
    #[test]
    fn protobuf_messages_decode_or_are_refused(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        within_bound(move || {
            if let Err(e) = TruthSample::decode_proto(&bytes) {
                one_line(&e);
            }
            if let Err(e) = PlantStatus::decode_proto(&bytes) {
                one_line(&e);
            }
        })?;
    }

    /// Every bit of every value survives the protobuf round trip (NaN payloads included).
    #[test]
    fn protobuf_round_trip_is_bit_exact(seq in any::<u64>(), t in any::<u64>(), bits in prop::array::uniform6(any::<u64>()), flags in any::<u32>()) {
        let s = SensorSample { seq, t_ns: t, zeta: bits.map(f64::from_bits), flags };
        let mut buf = Vec::new();
        s.encode_proto(&mut buf);
        let back = SensorSample::decode_proto(&buf).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!((back.seq, back.t_ns, back.flags), (seq, t, flags));
        prop_assert_eq!(back.zeta.map(f64::to_bits), bits);
    }
}

/// A small real recording (4 KiB chunks) shared by the MCAP cases.
fn small_recording() -> &'static (PathBuf, Vec<u8>) {
    static R: OnceLock<(PathBuf, Vec<u8>)> = OnceLock::new();
    R.get_or_init(|| {
        let d = mcap_util::dir("props");
        let p = d.join("small.mcap");
        mcap_util::plain(&p, 300, 4096);
        let bytes = std::fs::read(&p).expect("read");
        (d, bytes)
    })
}

#[derive(Debug, Clone)]
enum Damage {
    Flip(usize, u8),
    Overwrite(usize, Vec<u8>),
    Truncate(usize),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        3 => (any::<usize>(), 1..=255u8).prop_map(|(i, b)| Damage::Flip(i, b)),
        2 => (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16)).prop_map(|(i, v)| Damage::Overwrite(i, v)),
        1 => any::<usize>().prop_map(Damage::Truncate),
    ]
}

fn damaged(bytes: &[u8], ds: &[Damage]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for d in ds {
        let n = b.len().max(1);
        match d {
            Damage::Flip(i, x) => {
                if let Some(v) = b.get_mut(i % n) {
                    *v ^= x;
                }
            }
            Damage::Overwrite(i, v) => {
                let at = i % n;
                for (k, x) in v.iter().enumerate() {
                    if let Some(slot) = b.get_mut(at + k) {
                        *slot = *x;
                    }
                }
            }
            Damage::Truncate(i) => b.truncate(i % n),
        }
    }
    b
}

fn write_case(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(format!("{name}-{:?}.mcap", std::thread::current().id()));
    std::fs::write(&p, bytes).expect("write case");
    p
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn damaged_mcap_gives_info_and_a_reading_or_one_line(ds in prop::collection::vec(damage(), 1..4)) {
        let (dir, bytes) = small_recording();
        let path = write_case(dir, "info", &damaged(bytes, &ds));
        within_bound(move || {
            match levsim::record::info::summarize(&path) {
                Ok(info) => {
                    let shown = info.to_string();
                    // never "complete" with anything missing
                    if info.total_messages() < 900 {
                        assert!(!shown.contains("state:     complete"), "{shown}");
                    }
                }
                Err(e) => {
                    one_line(&e);
                }
            }
            match levsim::record::reader::read_recording(&path) {
                Ok(rec) => {
                    if let Some(n) = rec.damage_notice() {
                        one_line(&n);
                    }
                    let runs = levsim::record::timeline::segments(&rec);
                    assert_eq!(runs.iter().map(|r| r.zeta.len()).sum::<usize>(), rec.zeta.len());
                }
                Err(e) => {
                    one_line(&e);
                }
            }
        })?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 8, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn damaged_mcap_plots_or_is_refused_in_one_line(ds in prop::collection::vec(damage(), 1..3)) {
        let (dir, bytes) = small_recording();
        let path = write_case(dir, "plot", &damaged(bytes, &ds));
        let out = path.with_extension("png");
        within_bound(move || {
            if let Err(e) = levsim::plot::timeseries::plot_recording(&path, &out) {
                one_line(&e);
            }
        })?;
    }
}
