//! The reader on damaged input: cut at any length or corrupted, it never panics; a cut file
//! yields a prefix of the messages and says it is truncated.
use std::collections::BTreeMap;
use std::path::PathBuf;

use levsim::ipc::messages::{ActuatorCommand, SensorSample};
use levsim::record::reader::read_recording;
use levsim::record::writer::{AttachmentData, RecordWriter, WriterOptions};
use levsim::record::RecordError;

fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("levsim-rd-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A finished recording of `n` ζ/u pairs in small (4 KiB) chunks.
fn small_recording(path: &std::path::Path, n: u64) {
    let opts = WriterOptions {
        chunk_size: 4096,
        ..WriterOptions::default()
    };
    let meta = BTreeMap::from([("instance".to_string(), "x".to_string())]);
    let att = [AttachmentData {
        name: "plant-config.toml".into(),
        media_type: "application/toml".into(),
        data: b"a = 1\n".to_vec(),
    }];
    let mut w = RecordWriter::create(path, &opts, &meta, &att).expect("create");
    for k in 0..n {
        w.write_zeta(&SensorSample {
            seq: k,
            t_ns: k * 200_000,
            zeta: [k as f64; 6],
            flags: 0,
        })
        .expect("zeta");
        w.write_u(&ActuatorCommand {
            seq: k,
            u: [1.0; 4],
        })
        .expect("u");
    }
    let s = w.finish(BTreeMap::new()).expect("finish");
    assert_eq!(s.total_gaps(), 0);
}

#[test]
fn u_is_stamped_with_the_time_of_the_zeta_it_answers() {
    let d = dir("utime");
    let path = d.join("a.mcap");
    small_recording(&path, 100);
    let r = read_recording(&path).expect("read");
    assert!(!r.truncated);
    assert_eq!((r.zeta.len(), r.u.len()), (100, 100));
    let info = levsim::record::info::summarize(&path).expect("info");
    assert_eq!(info.topics["/u"].first_log_time, 0);
    assert_eq!(info.topics["/u"].last_log_time, 99 * 200_000);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn cut_files_give_a_prefix_and_never_panic() {
    let d = dir("cut");
    let full = d.join("full.mcap");
    small_recording(&full, 2_000);
    let bytes = std::fs::read(&full).expect("read");
    let complete = read_recording(&full).expect("complete");
    let cut = d.join("cut.mcap");
    let mut last_count = 0;
    let step = (bytes.len() / 97).max(1);
    for len in (0..bytes.len()).step_by(step) {
        std::fs::write(&cut, &bytes[..len]).expect("write");
        match read_recording(&cut) {
            Ok(r) => {
                // Cut inside the summary section, after the data end, loses nothing.
                assert!(
                    r.truncated || r.zeta.len() == complete.zeta.len(),
                    "len {len}"
                );
                assert!(
                    r.zeta.len() >= last_count,
                    "len {len}: fewer messages than before"
                );
                assert_eq!(r.zeta[..], complete.zeta[..r.zeta.len()], "len {len}");
                last_count = r.zeta.len();
            }
            Err(RecordError::NotMcap { .. }) => assert!(len < 100, "len {len}"),
            Err(e) => panic!("len {len}: {e}"),
        }
    }
    assert!(last_count > 1_000);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn garbage_and_flipped_bytes_give_errors_not_panics() {
    let d = dir("garbage");
    let p = d.join("g.mcap");
    std::fs::write(&p, b"this is not an mcap file at all").expect("write");
    let e = read_recording(&p).expect_err("garbage must fail");
    assert!(e.to_string().contains("g.mcap"), "{e}");
    std::fs::write(&p, b"").expect("write");
    assert!(read_recording(&p).is_err());
    assert!(read_recording(&d.join("missing.mcap")).is_err());

    let full = d.join("full.mcap");
    small_recording(&full, 2_000);
    let bytes = std::fs::read(&full).expect("read");
    for i in (64..bytes.len()).step_by(bytes.len() / 41) {
        let mut b = bytes.clone();
        b[i] ^= 0x5a;
        std::fs::write(&p, &b).expect("write");
        let _ = read_recording(&p); // any Ok/Err, but no panic
        let _ = levsim::record::info::summarize(&p);
    }
    let _ = std::fs::remove_dir_all(&d);
}
