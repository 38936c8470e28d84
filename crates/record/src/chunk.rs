//! One MCAP chunk opened and checked before any of its records is used: the declared
//! `uncompressed_size` is bounded and must equal what the compressed data decompresses to,
//! the `uncompressed_crc` (when the writer set one: 0 means none was computed) must match,
//! and every record inside must parse and fit. A chunk that fails any check is damaged as a
//! whole: none of its records is delivered (README, "Reliability").
use std::borrow::Cow;
use std::io::Read;

use mcap::records::{op, ChunkHeader, Record};

/// Largest decompressed chunk read (bytes): 32 MiB, 32 times the 1 MiB chunks levsim's
/// writer makes. A chunk declaring more is damaged, before anything is allocated, and one
/// that decompresses to more than it declares is stopped one byte past its declaration, so
/// a small file cannot make a reader allocate or work without bound (a "zip bomb").
pub const MAX_CHUNK_BYTES: usize = 32 << 20;

/// Bytes of an MCAP record's opcode (u8) and length (u64) prefix.
const OPCODE_LEN: usize = 9;

/// Why a chunk is damaged (one line, e.g. `CRC mismatch (saved …, calculated …)`).
#[derive(Debug, thiserror::Error)]
pub(crate) enum ChunkError {
    #[error("declares {declared} uncompressed bytes, more than the {limit} allowed")]
    TooLarge { declared: u64, limit: usize },
    #[error("zstd: {0}")]
    Zstd(#[source] std::io::Error),
    #[error("lz4: {0}")]
    Lz4(#[source] std::io::Error),
    #[error("unsupported compression {0:?}")]
    Compression(String),
    #[error("its header declares {declared} uncompressed bytes, it decompresses to more")]
    Longer { declared: u64 },
    #[error("its header declares {declared} uncompressed bytes, it holds {holds}")]
    Shorter { declared: u64, holds: usize },
    #[error("CRC mismatch (saved {saved:#010x}, calculated {calculated:#010x})")]
    Crc { saved: u32, calculated: u32 },
    #[error("{0} stray bytes after its last record")]
    Stray(usize),
    #[error("a record (opcode {opcode:#04x}) of {len} bytes overruns it")]
    Overrun { opcode: u8, len: u64 },
    #[error(
        "out of order: its first /zeta sequence {first} follows {prev} (a chunk moved or copied)"
    )]
    OutOfOrder { first: u32, prev: u32 },
    #[error("a record of opcode {0:#04x}, which a chunk cannot hold")]
    NotInAChunk(u8),
    #[error("bad record (opcode {opcode:#04x}): {source}")]
    BadRecord {
        opcode: u8,
        #[source]
        source: mcap::McapError,
    },
}

/// The decompressed, CRC-checked bytes of one chunk, every record of which was checked.
pub(crate) struct OpenChunk<'a> {
    bytes: &'a [u8],
}

impl<'a> OpenChunk<'a> {
    /// The chunk's records, in order (each was checked by [`parse`]).
    pub fn records(&self) -> impl Iterator<Item = Record<'a>> + 'a {
        let mut rest = self.bytes;
        std::iter::from_fn(move || {
            let (record, after) = next_record(rest).ok()??;
            rest = after;
            Some(record)
        })
    }
}

/// Decompresses `data` (the chunk's `records` field) into at most `limit` bytes and checks
/// size and CRC. Returns the chunk's bytes, or why it is damaged.
pub(crate) fn decompress<'a>(
    header: &ChunkHeader,
    data: &'a [u8],
    limit: usize,
) -> Result<Cow<'a, [u8]>, ChunkError> {
    let declared = header.uncompressed_size;
    let declared_len = usize::try_from(declared)
        .ok()
        .filter(|&n| n <= limit)
        .ok_or(ChunkError::TooLarge { declared, limit })?;
    let bytes: Cow<'a, [u8]> = match header.compression.as_str() {
        "" => Cow::Borrowed(data),
        "zstd" => {
            let dec = zstd::stream::read::Decoder::with_buffer(data).map_err(ChunkError::Zstd)?;
            Cow::Owned(read_bounded(dec, declared_len).map_err(ChunkError::Zstd)?)
        }
        "lz4" => {
            let dec = lz4::Decoder::new(data).map_err(ChunkError::Lz4)?;
            Cow::Owned(read_bounded(dec, declared_len).map_err(ChunkError::Lz4)?)
        }
        other => return Err(ChunkError::Compression(other.into())),
    };
    if bytes.len() > declared_len {
        return Err(ChunkError::Longer { declared });
    }
    if bytes.len() < declared_len {
        return Err(ChunkError::Shorter {
            declared,
            holds: bytes.len(),
        });
    }
    if header.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(&bytes);
        if calculated != header.uncompressed_crc {
            return Err(ChunkError::Crc {
                saved: header.uncompressed_crc,
                calculated,
            });
        }
    }
    Ok(bytes)
}

/// Reads at most `declared + 1` bytes, so a chunk that decompresses to more than it declares
/// is seen without decompressing all of it.
fn read_bounded(r: impl Read, declared: usize) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::with_capacity(declared.min(64 << 20));
    r.take(declared as u64 + 1).read_to_end(&mut out)?;
    Ok(out)
}

/// The record at the start of `rest` and what follows it; `Ok(None)` at the end.
fn next_record(rest: &[u8]) -> Result<Option<(Record<'_>, &[u8])>, ChunkError> {
    if rest.is_empty() {
        return Ok(None);
    }
    if rest.len() < OPCODE_LEN {
        return Err(ChunkError::Stray(rest.len()));
    }
    let opcode = rest[0];
    let mut len_le = [0u8; 8];
    len_le.copy_from_slice(&rest[1..OPCODE_LEN]);
    let len = u64::from_le_bytes(len_le);
    let body_end = usize::try_from(len)
        .ok()
        .and_then(|l| l.checked_add(OPCODE_LEN))
        .filter(|&e| e <= rest.len())
        .ok_or(ChunkError::Overrun { opcode, len })?;
    // MCAP chunks hold schemas, channels and messages only
    if ![op::SCHEMA, op::CHANNEL, op::MESSAGE].contains(&opcode) {
        return Err(ChunkError::NotInAChunk(opcode));
    }
    let record = mcap::parse_record(opcode, &rest[OPCODE_LEN..body_end])
        .map_err(|source| ChunkError::BadRecord { opcode, source })?;
    Ok(Some((record, &rest[body_end..])))
}

/// Checks a chunk's bytes: every record must fit, parse and be one a chunk may hold. Nothing
/// is kept but the bytes (so a chunk of many tiny records costs no memory beyond itself).
pub(crate) fn parse(bytes: &[u8]) -> Result<OpenChunk<'_>, ChunkError> {
    let mut rest = bytes;
    while let Some((_, after)) = next_record(rest)? {
        rest = after;
    }
    Ok(OpenChunk { bytes })
}
