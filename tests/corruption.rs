//! Damaged recordings are detected and reported, never read silently: a flipped bit in a
//! chunk, a chunk whose uncompressed_size was zeroed, a damaged attachment. And a recording
//! whose time goes backwards (a plant restarted under a running recorder) replays as runs,
//! ends, and a stop request always ends it (README, "Reliability").
mod common;
mod mcap_util;

use std::time::{Duration, Instant};

use common::{bin, spawn, text, wait_output};
use levsim::record::info::summarize;
use levsim::record::reader::read_recording;

const TICKS: u64 = 3000;

/// A recording of TICKS ticks in ~8 KiB chunks, and its bytes.
fn recording(d: &std::path::Path) -> (std::path::PathBuf, Vec<u8>) {
    let path = d.join("good.mcap");
    mcap_util::plain(&path, TICKS, 8192);
    let bytes = std::fs::read(&path).expect("read");
    (path, bytes)
}

/// Reads every message of `path` with the official Python reader (mcap 1.6, CRCs validated):
/// `Some(true)` if it succeeds, `Some(false)` if it fails, `None` if Python or mcap is missing.
fn python_reads(path: &std::path::Path) -> Option<bool> {
    const SCRIPT: &str = "import sys\n\
try:\n    from mcap.reader import make_reader\n\
except ImportError:\n    sys.exit(2)\n\
try:\n    with open(sys.argv[1], 'rb') as f:\n        for _ in make_reader(f, validate_crcs=True).iter_messages():\n            pass\n\
except Exception:\n    sys.exit(1)\n";
    let out = std::process::Command::new("python3")
        .args(["-c", SCRIPT])
        .arg(path)
        .output()
        .ok()?;
    match out.status.code() {
        Some(0) => Some(true),
        Some(1) => Some(false),
        _ => None,
    }
}

/// What every damaged file must give: the damage named by `info` (library and CLI), never
/// "complete"; the lost messages counted; the reader skipping exactly them; plot warning.
fn assert_reported(d: &std::path::Path, bad: &std::path::Path, reason: &str) {
    let info = summarize(bad).expect("summarize");
    assert!(!info.is_complete());
    assert_eq!(info.damaged.len(), 1, "{:?}", info.damaged);
    assert!(
        info.damaged[0].reason.contains(reason),
        "{:?}",
        info.damaged
    );
    let lost_zeta = info.damaged[0].lost.get("/zeta").copied().unwrap_or(0);
    assert!(lost_zeta > 0, "{:?}", info.damaged);
    assert_eq!(info.topics["/zeta"].messages + lost_zeta, TICKS);
    let shown = info.to_string();
    assert!(shown.contains("DAMAGED"), "{shown}");
    assert!(!shown.contains("complete"), "{shown}");

    let rec = read_recording(bad).expect("read");
    assert_eq!(rec.damaged.len(), 1);
    assert_eq!(rec.zeta.len() as u64 + lost_zeta, TICKS);
    assert_eq!(rec.messages_lost(), info.messages_lost());
    let notice = rec.damage_notice().expect("notice");
    assert!(notice.contains("skipped 1 damaged chunk"), "{notice}");

    let out = bin("levsim")
        .arg("info")
        .arg(bad)
        .output()
        .expect("levsim info");
    assert!(out.status.success());
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("DAMAGED") && !stdout.contains("complete"),
        "{stdout}"
    );

    // the official reader agrees that the file is damaged
    if let Some(ok) = python_reads(bad) {
        assert!(
            !ok,
            "the Python reader read {} without error",
            bad.display()
        );
    }

    let png = d.join("bad.png");
    let out = bin("levsim")
        .args(["plot", "-o"])
        .arg(&png)
        .arg(bad)
        .output()
        .expect("levsim plot");
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let warning: Vec<&str> = stderr.lines().filter(|l| l.contains("damaged")).collect();
    assert_eq!(warning.len(), 1, "{stderr}");
    assert!(warning[0].contains("warning"), "{stderr}");
}

#[test]
fn a_flipped_bit_in_a_chunk_is_reported_and_its_messages_skipped() {
    let d = mcap_util::dir("bitflip");
    let (good, mut bytes) = recording(&d);
    assert!(summarize(&good).expect("good").is_complete());
    assert_ne!(
        python_reads(&good),
        Some(false),
        "the Python reader fails on the good file"
    );
    let chunks = mcap_util::chunks(&bytes);
    assert!(chunks.len() >= 4, "{} chunks", chunks.len());
    let c = chunks[2];
    let at = c.records + (c.body + c.len - c.records) / 2;
    bytes[at] ^= 0x10;
    let bad = d.join("bitflip.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    // zstd may notice the flip itself; otherwise the CRC does
    let info = summarize(&bad).expect("summarize");
    let reason = &info.damaged.first().expect("damaged").reason;
    let expected = if reason.contains("zstd") {
        "zstd"
    } else {
        "CRC mismatch"
    };
    assert_reported(&d, &bad, expected);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_damaged_first_chunk_loses_only_its_own_messages() {
    // the first chunk holds the channel records; later messages find their topics in the
    // summary section
    let d = mcap_util::dir("firstchunk");
    let (_, mut bytes) = recording(&d);
    let c = mcap_util::chunks(&bytes)[0];
    bytes[c.records + 40] ^= 0x01;
    let bad = d.join("first.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let info = summarize(&bad).expect("summarize");
    assert_eq!(info.damaged.len(), 1, "{info}");
    assert!(!info.is_complete());
    assert!(!info.topics.contains_key("?"), "{info}");
    let lost_zeta = info.damaged[0].lost.get("/zeta").copied().unwrap_or(0);
    let rec = read_recording(&bad).expect("read");
    assert!(!rec.zeta.is_empty() && !rec.u.is_empty() && !rec.controller.is_empty());
    assert_eq!(rec.zeta.len() as u64 + lost_zeta, TICKS);
    assert_eq!(info.topics["/zeta"].messages + lost_zeta, TICKS);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_chunk_with_an_impossible_compressed_size_is_damaged_and_counted() {
    let d = mcap_util::dir("csize");
    let (_, mut bytes) = recording(&d);
    let c = mcap_util::chunks(&bytes)[2];
    // compressed_size sits just before the records
    bytes[c.records - 8..c.records].copy_from_slice(&u64::MAX.to_le_bytes());
    let bad = d.join("csize.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let info = summarize(&bad).expect("summarize");
    assert_eq!(info.damaged.len(), 1, "{info}");
    assert!(info.damaged[0].what.starts_with("chunk 3"), "{info}");
    assert!(info.messages_lost() > 0, "{info}");
    assert!(!info.is_complete());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_chunk_declaring_zero_uncompressed_bytes_is_damaged() {
    let d = mcap_util::dir("zerosize");
    let (_, mut bytes) = recording(&d);
    let c = mcap_util::chunks(&bytes)[1];
    bytes[c.body + 16..c.body + 24].copy_from_slice(&0u64.to_le_bytes());
    let bad = d.join("zero.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    assert_reported(&d, &bad, "declares 0");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_damaged_attachment_is_reported_not_used() {
    let d = mcap_util::dir("attach");
    let (_, mut bytes) = recording(&d);
    let needle = b"radius_m = 41e-3";
    let at = bytes
        .windows(needle.len())
        .position(|w| w == needle)
        .expect("attachment text");
    bytes[at + 11] = b'9'; // 41e-3 → 91e-3
    let bad = d.join("attach.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let rec = read_recording(&bad).expect("read");
    assert!(rec.attachment("plant-config.toml").is_none());
    assert_eq!(rec.damaged.len(), 1);
    assert!(
        rec.damaged[0].what.contains("attachment"),
        "{:?}",
        rec.damaged
    );
    assert!(
        rec.damaged[0].reason.to_lowercase().contains("crc"),
        "{:?}",
        rec.damaged
    );
    assert_eq!(rec.zeta.len() as u64, TICKS);
    assert!(!summarize(&bad).expect("info").is_complete());
    let _ = std::fs::remove_dir_all(&d);
}

/// A recorder that started at tick 500 of a run kept recording when the plant restarted:
/// seq and t_ns go back to 0 after 1000 ticks.
fn restarted(path: &std::path::Path, first_run: u64, second_run: u64) {
    mcap_util::write(
        path,
        first_run + second_run,
        8192,
        |k| {
            if k < first_run {
                k + 500
            } else {
                k - first_run
            }
        },
        |k| {
            let s = if k < first_run {
                k + 500
            } else {
                k - first_run
            };
            s * 200_000
        },
        |k| k as f64 * 1e-4,
    );
}

#[test]
fn backwards_time_replays_as_runs_at_speed_2_and_ends() {
    let _g = common::serial();
    let d = mcap_util::dir("backwards");
    let f = d.join("restarted.mcap");
    restarted(&f, 1000, 1000);
    let info = summarize(&f).expect("info");
    assert!(info.is_complete(), "{info}");
    assert_eq!(info.topics["/zeta"].time_restarts, 1);
    assert!(info.to_string().contains("runs:      2"), "{info}");
    let inst = common::instance("backwards");
    let t0 = Instant::now();
    let child = spawn(
        "levsim-replay",
        &[
            f.to_str().expect("utf-8"),
            "--publish",
            "--speed",
            "2",
            "--min-subscribers",
            "0",
            "--instance",
            &inst,
        ],
    );
    let out = wait_output(child, Duration::from_secs(30));
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    // 2 × 1000 ticks of 200 µs at speed 2: about 0.2 s
    assert!(t0.elapsed() < Duration::from_secs(20));
    assert!(stderr.contains("replaying 2 runs"), "{stderr}");
    let lines: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("republished 1000 ζ"))
        .collect();
    assert_eq!(lines.len(), 2, "{stdout}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sigterm_ends_a_replay_paused_on_a_huge_time_jump() {
    let _g = common::serial();
    let d = mcap_util::dir("jump");
    let f = d.join("jump.mcap");
    // the third sample is 10⁹ s after the second: the pacing sleep would last 16 years
    mcap_util::write(
        &f,
        10,
        8192,
        |k| k,
        |k| {
            if k < 2 {
                k * 200_000
            } else {
                1_000_000_000_000_000_000 + k
            }
        },
        |_| 0.0,
    );
    let inst = common::instance("jump");
    // the test's ζ subscriber sees what the replay publishes before the jump
    let ipc = levsim::ipc::services::Ipc::new(&inst, "test-zeta").expect("test node");
    let zeta = ipc
        .subscriber::<levsim::ipc::services::Zeta>()
        .expect("zeta subscriber");
    let mut child = spawn(
        "levsim-replay",
        &[
            f.to_str().expect("utf-8"),
            "--publish",
            "--speed",
            "2",
            "--min-subscribers",
            "0",
            "--instance",
            &inst,
        ],
    );
    // the replay published the two samples before the jump and is now pacing towards the
    // third, 10⁹ s away
    let mut seqs = Vec::new();
    common::wait_until(
        "the replay to publish the 2 ζ before the jump",
        common::CONDITION_TIMEOUT,
        || {
            common::assert_running(&mut child, "the replay", "its first 2 ζ");
            zeta.drain(|z| seqs.push(z.seq)).expect("drain ζ");
            (seqs.len() >= 2).then_some(())
        },
    );
    assert_eq!(seqs, [0, 1], "the samples before the jump");
    common::assert_running(&mut child, "the replay", "the SIGTERM");
    common::signal(&child, libc::SIGTERM);
    let t0 = Instant::now();
    let out = wait_output(child, Duration::from_secs(10));
    assert!(t0.elapsed() < Duration::from_secs(5));
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("republished 2 ζ"),
        "{}",
        text(&out.stdout)
    );
    zeta.drain(|z| seqs.push(z.seq)).expect("drain ζ");
    assert_eq!(seqs, [0, 1], "nothing after the jump was published");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_zstd_bomb_is_refused_in_little_memory_and_time() {
    let d = mcap_util::dir("bomb");
    let bomb = d.join("bomb.mcap");
    let size = mcap_util::zstd_bomb(&bomb, 256 << 20);
    assert!(size < 16 << 10, "the bomb is small: {size} bytes");
    // the library: damaged, nothing allocated for it
    let rec = read_recording(&bomb).expect("read");
    assert_eq!(rec.damaged.len(), 1, "{:?}", rec.damaged);
    assert!(
        rec.damaged[0]
            .reason
            .contains("more than the 33554432 allowed"),
        "{:?}",
        rec.damaged
    );
    // every reading command, as a process: peak memory and time bounded, the damage said
    let png = d.join("bomb.png");
    let runs: [(&str, &[&std::ffi::OsStr]); 4] = [
        ("levsim", &["info".as_ref(), bomb.as_os_str()]),
        (
            "levsim",
            &[
                "plot".as_ref(),
                "-o".as_ref(),
                png.as_os_str(),
                bomb.as_os_str(),
            ],
        ),
        (
            "levsim",
            &[
                "identify".as_ref(),
                "--closed-loop".as_ref(),
                bomb.as_os_str(),
            ],
        ),
        (
            "levsim-replay",
            &["--resimulate".as_ref(), bomb.as_os_str()],
        ),
    ];
    for (program, args) in runs {
        let exe = common::bin_path(program);
        let cost = common::run_measured(&exe, args);
        println!(
            "{program} {args:?}: rc {:?}, {} MiB, {:?}: {}",
            cost.code,
            cost.max_rss_bytes >> 20,
            cost.elapsed,
            cost.stderr.trim()
        );
        assert!(cost.max_rss_bytes < 100 << 20, "{program} {args:?}");
        // (a bound on a hang, not a speed figure: the refusal itself takes milliseconds)
        assert!(cost.elapsed < Duration::from_secs(10), "{program} {args:?}");
        assert!(!cost.stderr.contains("panicked"), "{}", cost.stderr);
        let said = format!("{}{}", cost.stdout, cost.stderr);
        assert!(
            said.to_lowercase().contains("damaged"),
            "{program} {args:?}: {said}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// The byte range of chunk `k`'s record together with the message index records after it
/// (up to the next chunk record, or the data end).
fn chunk_unit(bytes: &[u8], chunks: &[mcap_util::ChunkAt], k: usize) -> std::ops::Range<usize> {
    let start = chunks[k].body - 9;
    let end = chunks.get(k + 1).map_or_else(
        || {
            // the data-end record (opcode 0x0F) follows the last unit
            let mut at = chunks[k].body + chunks[k].len;
            while bytes[at] == 0x07 {
                let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
                at += 9 + len;
            }
            at
        },
        |c| c.body - 9,
    );
    start..end
}

/// What a reordered or copied file must give: damage named by the library and by `levsim
/// info`, never "complete", never read as a plant restart; the ζ read are strictly in order.
fn assert_order_damage(bad: &std::path::Path, reason: &str) -> levsim::record::reader::Recording {
    let info = summarize(bad).expect("summarize");
    assert!(!info.is_complete(), "{info}");
    assert!(
        info.damaged.iter().any(|d| d.reason.contains(reason)),
        "{:?}",
        info.damaged
    );
    let out = bin("levsim").arg("info").arg(bad).output().expect("info");
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("DAMAGED") && !stdout.contains("complete"),
        "{stdout}"
    );
    let rec = read_recording(bad).expect("read");
    assert!(
        rec.zeta.windows(2).all(|w| w[1].seq > w[0].seq),
        "ζ read out of order: the damage was not caught"
    );
    let out = bin("levsim-replay")
        .arg("--resimulate")
        .arg(bad)
        .output()
        .expect("replay");
    let stderr = text(&out.stderr);
    assert!(!stderr.contains("restarted"), "{stderr}");
    rec
}

#[test]
fn swapped_or_copied_chunks_are_damage_not_a_restart() {
    let d = mcap_util::dir("reorder");
    let (_, bytes) = recording(&d);
    let chunks = mcap_util::chunks(&bytes);
    let (a, b) = (
        chunk_unit(&bytes, &chunks, 2),
        chunk_unit(&bytes, &chunks, 3),
    );
    // two chunks (with their message indexes) swapped
    let mut swapped = bytes[..a.start].to_vec();
    swapped.extend_from_slice(&bytes[b.clone()]);
    swapped.extend_from_slice(&bytes[a.clone()]);
    swapped.extend_from_slice(&bytes[b.end..]);
    let bad = d.join("swapped.mcap");
    std::fs::write(&bad, &swapped).expect("write");
    let rec = assert_order_damage(&bad, "the index lists it");
    assert!(rec.zeta.len() < TICKS as usize);
    // one chunk copied after itself: the copy is damage, nothing is read twice
    let mut copied = bytes[..a.end].to_vec();
    copied.extend_from_slice(&bytes[a.clone()]);
    copied.extend_from_slice(&bytes[a.end..]);
    let bad = d.join("copied.mcap");
    std::fs::write(&bad, &copied).expect("write");
    // (the copy shifts the summary, so the footer no longer finds it: the /zeta order tells)
    let rec = assert_order_damage(&bad, "out of order");
    assert_eq!(rec.zeta.len() as u64, TICKS, "every ζ once");
    // the same without a summary (a truncated file): the /zeta sequence tells
    let cut = &copied[..chunk_unit(&copied, &mcap_util::chunks(&copied), 5).end];
    let bad = d.join("copied-cut.mcap");
    std::fs::write(&bad, cut).expect("write");
    assert_order_damage(&bad, "out of order");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_corrupted_length_field_loses_one_chunk_not_the_rest_of_the_file() {
    let d = mcap_util::dir("length");
    let (_, bytes) = recording(&d);
    let chunks = mcap_util::chunks(&bytes);
    let k = chunks.len() / 3;
    let len_at = chunks[k].body - 8;
    let true_len = chunks[k].len as u64;
    for (name, len) in [
        ("huge", u64::MAX / 2),
        ("short", true_len - 40),
        ("long", true_len + 300),
    ] {
        let mut bad_bytes = bytes.clone();
        bad_bytes[len_at..len_at + 8].copy_from_slice(&len.to_le_bytes());
        let bad = d.join(format!("{name}.mcap"));
        std::fs::write(&bad, &bad_bytes).expect("write");
        let info = summarize(&bad).expect("summarize");
        println!("{name}: {:?}", info.damaged);
        assert!(!info.is_complete());
        let rec = read_recording(&bad).expect("read");
        let lost = rec.messages_lost();
        // the chunks after the bad one are read again from the chunk index
        assert!(
            rec.zeta.len() as u64 > TICKS * 3 / 4,
            "{name}: only {} of {TICKS} ζ recovered",
            rec.zeta.len()
        );
        assert_eq!(
            rec.total_messages() + lost,
            3 * TICKS,
            "{name}: every message read or counted lost: {:?}",
            rec.damaged
        );
        assert!(rec.zeta.windows(2).all(|w| w[1].seq > w[0].seq));
        assert!(
            rec.metadata.contains_key("levsim.end")
                || !bytes.windows(10).any(|w| w == b"levsim.end"),
            "{name}: the end metadata after the chunks is still read"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn identify_and_resimulate_refuse_a_damaged_recording_unless_told() {
    let d = mcap_util::dir("refuse");
    let (_, mut bytes) = recording(&d);
    let chunks = mcap_util::chunks(&bytes);
    let c = chunks[2];
    bytes[c.records + (c.body + c.len - c.records) / 2] ^= 0x10;
    let bad = d.join("bad.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let out = bin("levsim")
        .args(["identify", "--closed-loop"])
        .arg(&bad)
        .output()
        .expect("identify");
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("damaged") && stderr.contains("--allow-damaged"),
        "{stderr}"
    );
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    let out = bin("levsim-replay")
        .arg("--resimulate")
        .arg(&bad)
        .output()
        .expect("replay");
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--allow-damaged"), "{stderr}");
    let _ = std::fs::remove_dir_all(&d);
}
