//! Small real recordings written with the library, and the byte offsets of their chunks, for
//! the corruption tests and the MCAP property tests.
#![allow(dead_code)]
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use levsim::ipc::messages::{ActuatorCommand, ControllerTelemetry, SensorSample};
use levsim::record::writer::{AttachmentData, RecordWriter, WriterOptions};

/// A fresh directory under the system temp dir for one test.
pub fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("levsim-integrity-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// One ζ/u/controller triple per tick; `t_ns(k)` gives the time of tick k, `seq(k)` its seq.
pub fn write(
    path: &Path,
    n: u64,
    chunk_size: u64,
    seq: impl Fn(u64) -> u64,
    t_ns: impl Fn(u64) -> u64,
    value: impl Fn(u64) -> f64,
) {
    let opts = WriterOptions {
        chunk_size,
        ..WriterOptions::default()
    };
    let meta = BTreeMap::from([("instance".to_string(), "x".to_string())]);
    let att = [AttachmentData {
        name: "plant-config.toml".into(),
        media_type: "application/toml".into(),
        data: b"[disk]\nradius_m = 41e-3\n".to_vec(),
    }];
    let mut w = RecordWriter::create(path, &opts, &meta, &att).expect("create");
    for k in 0..n {
        let (s, t, v) = (seq(k), t_ns(k), value(k));
        w.write_zeta(&SensorSample {
            seq: s,
            t_ns: t,
            zeta: [v; 6],
            flags: 0,
        })
        .expect("zeta");
        w.write_u(&ActuatorCommand { seq: s, u: [v; 4] })
            .expect("u");
        w.write_controller(&ControllerTelemetry {
            seq: s,
            t_ns: t,
            v: [v; 5],
            feedthrough_v: [0.0; 5],
            loop_out_v: [v; 3],
            reference_v: [0.0; 5],
            disturbance_v: [0.0; 3],
            u_v: [v; 4],
            flags: 0,
            ..Default::default()
        })
        .expect("controller");
    }
    w.finish(BTreeMap::new()).expect("finish");
}

/// `n` ticks at 5 kHz, ζ = k·1e-3 V, in chunks of about `chunk_size` bytes.
pub fn plain(path: &Path, n: u64, chunk_size: u64) {
    write(
        path,
        n,
        chunk_size,
        |k| k,
        |k| k * 200_000,
        |k| k as f64 * 1e-3,
    );
}

/// A chunk record in a file: where its body starts and how long it is.
#[derive(Debug, Clone, Copy)]
pub struct ChunkAt {
    /// Offset of the chunk record's body (just after opcode and length).
    pub body: usize,
    pub len: usize,
    /// Offset of the compressed records inside the body.
    pub records: usize,
}

/// The chunk records of an MCAP file (walks the top-level records after the magic).
pub fn chunks(bytes: &[u8]) -> Vec<ChunkAt> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes")) as usize;
        let body = at + 9;
        if body + len > bytes.len() {
            break;
        }
        if op == 0x06 {
            // start, end, uncompressed size (u64 each), CRC (u32), compression string,
            // compressed size (u64), records
            let clen =
                u32::from_le_bytes(bytes[body + 28..body + 32].try_into().expect("4")) as usize;
            out.push(ChunkAt {
                body,
                len,
                records: body + 32 + clen + 8,
            });
        }
        at = body + len;
    }
    out
}

/// One MCAP record: opcode, length, body.
fn record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

/// A length-prefixed MCAP string.
fn string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// A "zip bomb": a small, well-formed MCAP file whose one zstd chunk decompresses to
/// `decompressed` zero bytes (and says so in its header). Returns the file's size.
pub fn zstd_bomb(path: &Path, decompressed: u64) -> u64 {
    let mut compressed = Vec::new();
    zstd::stream::copy_encode(std::io::repeat(0).take(decompressed), &mut compressed, 19)
        .expect("compress");
    let mut f = b"\x89MCAP0\r\n".to_vec();
    let mut header = Vec::new();
    string(&mut header, "");
    string(&mut header, "bomb");
    record(&mut f, 0x01, &header);
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0u64.to_le_bytes());
    chunk.extend_from_slice(&0u64.to_le_bytes());
    chunk.extend_from_slice(&decompressed.to_le_bytes());
    chunk.extend_from_slice(&0u32.to_le_bytes()); // no CRC
    string(&mut chunk, "zstd");
    chunk.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    chunk.extend_from_slice(&compressed);
    record(&mut f, 0x06, &chunk);
    record(&mut f, 0x0F, &0u32.to_le_bytes());
    let mut footer = Vec::new();
    footer.extend_from_slice(&0u64.to_le_bytes());
    footer.extend_from_slice(&0u64.to_le_bytes());
    footer.extend_from_slice(&0u32.to_le_bytes());
    record(&mut f, 0x02, &footer);
    f.extend_from_slice(b"\x89MCAP0\r\n");
    std::fs::write(path, &f).expect("write bomb");
    f.len() as u64
}
