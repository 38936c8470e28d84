//! The framed serial protocol between `levsim-serial` and a board's UART (version 1,
//! docs/deploying.md, "The serial protocol"): little-endian frames, each
//! `A5 5A | type | body | CRC-16`, the CRC-16/CCITT-FALSE (IBM-3740) of type and body.
//! ζ goes down as f32 (34 bytes, for a single-precision board: the host rounds exactly as
//! the board's own conversion would) or f64 (58); commands come back in the board's
//! precision, and a report of the instruction counts follows the end of a run.
use crc::{Crc, CRC_16_IBM_3740};

pub const SYNC: [u8; 2] = [0xA5, 0x5A];
pub const ZETA_F32: u8 = 0x01;
pub const ZETA_F64: u8 = 0x02;
pub const COMMAND_F32: u8 = 0x11;
pub const COMMAND_F64: u8 = 0x12;
pub const REPORT: u8 = 0x21;
/// Bit 0 of a ζ frame's flags: the last sample of the run.
pub const FRAME_END_OF_RUN: u8 = 1;

const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// The word length of ζ on the line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Words {
    F32,
    F64,
}

/// Bytes of a frame's body by its type; `None` for a type the host does not read.
fn body_len(kind: u8) -> Option<usize> {
    match kind {
        ZETA_F32 => Some(4 + 1 + 24),
        ZETA_F64 => Some(4 + 1 + 48),
        COMMAND_F32 => Some(4 + 16),
        COMMAND_F64 => Some(4 + 32),
        REPORT => Some(4 + 8 + 4 + 4 + 4 + 4),
        _ => None,
    }
}

fn frame(kind: u8, body: &[u8]) -> Vec<u8> {
    let mut f = Vec::with_capacity(body.len() + 5);
    f.extend_from_slice(&SYNC);
    f.push(kind);
    f.extend_from_slice(body);
    let crc = CRC16.checksum(&f[2..]);
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

/// A ζ frame: the low 32 bits of seq (runs are shorter than 2³² ticks, 9.9 days), the
/// end-of-run flag and ζ (V) in `words`.
pub fn zeta_frame(seq: u64, end_of_run: bool, zeta: &[f64; 6], words: Words) -> Vec<u8> {
    let mut body = Vec::with_capacity(53);
    body.extend_from_slice(&(seq as u32).to_le_bytes());
    body.push(if end_of_run { FRAME_END_OF_RUN } else { 0 });
    let kind = match words {
        Words::F32 => {
            zeta.iter()
                .for_each(|z| body.extend_from_slice(&(*z as f32).to_le_bytes()));
            ZETA_F32
        }
        Words::F64 => {
            zeta.iter()
                .for_each(|z| body.extend_from_slice(&z.to_le_bytes()));
            ZETA_F64
        }
    };
    frame(kind, &body)
}

/// What a board reports after answering the last sample of a run: the SysTick ticks spent
/// in the controller's steps (only those that stepped) and the frames it could not use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Report {
    pub steps: u32,
    pub tick_sum: u64,
    pub tick_min: u32,
    pub tick_max: u32,
    pub tick_hz: u32,
    pub bad_frames: u32,
}

/// A frame from the board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Frame {
    /// u (total DAC volts) for the ζ whose seq has these low 32 bits.
    Command {
        seq32: u32,
        u: [f64; 4],
    },
    Report(Report),
}

fn le<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut out = [0u8; N];
    out.copy_from_slice(&b[at..at + N]);
    out
}

fn decode(kind: u8, body: &[u8]) -> Option<Frame> {
    let u32_at = |at| u32::from_le_bytes(le(body, at));
    match kind {
        COMMAND_F32 => Some(Frame::Command {
            seq32: u32_at(0),
            u: std::array::from_fn(|i| f32::from_le_bytes(le(body, 4 + 4 * i)) as f64),
        }),
        COMMAND_F64 => Some(Frame::Command {
            seq32: u32_at(0),
            u: std::array::from_fn(|i| f64::from_le_bytes(le(body, 4 + 8 * i))),
        }),
        REPORT => Some(Frame::Report(Report {
            steps: u32_at(0),
            tick_sum: u64::from_le_bytes(le(body, 4)),
            tick_min: u32_at(12),
            tick_max: u32_at(16),
            tick_hz: u32_at(20),
            bad_frames: u32_at(24),
        })),
        // a ζ frame echoed back, or a type the host does not read
        _ => None,
    }
}

/// Finds frames in a byte stream: bytes before a sync are skipped, and a candidate with an
/// unknown type or a CRC that does not check is counted and the scan resumes one byte after
/// its sync (a real frame may start inside it).
#[derive(Debug, Default)]
pub struct Deframer {
    buf: Vec<u8>,
    /// Candidates refused (unknown type, CRC mismatch, a frame the host does not read).
    pub bad: u64,
    /// Bytes skipped while looking for a sync.
    pub skipped: u64,
}

impl Deframer {
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete frame, if the buffer holds one.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let start = self.buf.windows(2).position(|w| w == SYNC);
            let Some(start) = start else {
                // keep a trailing first sync byte
                let keep = usize::from(self.buf.last() == Some(&SYNC[0]));
                self.skipped += (self.buf.len() - keep) as u64;
                self.buf.drain(..self.buf.len() - keep);
                return None;
            };
            self.skipped += start as u64;
            self.buf.drain(..start);
            let kind = *self.buf.get(2)?;
            let Some(len) = body_len(kind) else {
                self.reject();
                continue;
            };
            if self.buf.len() < 3 + len + 2 {
                return None;
            }
            let crc = u16::from_le_bytes(le(&self.buf, 3 + len));
            if CRC16.checksum(&self.buf[2..3 + len]) != crc {
                self.reject();
                continue;
            }
            let f = decode(kind, &self.buf[3..3 + len]);
            self.buf.drain(..3 + len + 2);
            match f {
                Some(f) => return Some(f),
                None => self.bad += 1,
            }
        }
    }

    fn reject(&mut self) {
        self.bad += 1;
        self.buf.drain(..1);
    }
}

/// The full seq a board's 32-bit seq answers: the one nearest below or at `last` (the last ζ
/// sent) with those low bits.
pub fn widen_seq(seq32: u32, last: u64) -> u64 {
    let candidate = (last & !0xFFFF_FFFF) | seq32 as u64;
    if candidate > last {
        candidate.saturating_sub(1 << 32)
    } else {
        candidate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(kind: u8, seq32: u32, u: [f64; 4]) -> Vec<u8> {
        let mut body = seq32.to_le_bytes().to_vec();
        for v in u {
            match kind {
                COMMAND_F32 => body.extend_from_slice(&(v as f32).to_le_bytes()),
                _ => body.extend_from_slice(&v.to_le_bytes()),
            }
        }
        frame(kind, &body)
    }

    #[test]
    fn the_crc_is_ccitt_false_and_frames_have_the_documented_sizes() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
        let z = zeta_frame(7, true, &[0.1; 6], Words::F32);
        assert_eq!(z.len(), 34);
        assert_eq!(&z[..3], &[0xA5, 0x5A, ZETA_F32]);
        assert_eq!(&z[3..7], &7u32.to_le_bytes());
        assert_eq!(z[7], FRAME_END_OF_RUN);
        assert_eq!(&z[8..12], &0.1f32.to_le_bytes());
        assert_eq!(zeta_frame(7, false, &[0.1; 6], Words::F64).len(), 58);
        assert_eq!(command(COMMAND_F32, 1, [0.0; 4]).len(), 25);
        assert_eq!(command(COMMAND_F64, 1, [0.0; 4]).len(), 41);
    }

    #[test]
    fn frames_are_found_after_garbage_and_a_corrupted_frame_is_skipped() {
        let mut d = Deframer::default();
        let good = command(COMMAND_F32, 42, [1.5, -2.0, 0.25, 3.0]);
        let mut bad = command(COMMAND_F64, 41, [1.0; 4]);
        bad[10] ^= 0x40;
        let mut stream = b"boot banner\r\n\xA5".to_vec();
        stream.extend(&bad);
        stream.extend(&good);
        // byte by byte, as a UART delivers them
        let mut got = Vec::new();
        for b in &stream {
            d.push(&[*b]);
            while let Some(f) = d.next_frame() {
                got.push(f);
            }
        }
        assert_eq!(
            got,
            vec![Frame::Command {
                seq32: 42,
                u: [1.5, -2.0, 0.25, 3.0]
            }]
        );
        assert_eq!(d.bad, 1, "the corrupted frame");
    }

    #[test]
    fn a_32_bit_seq_widens_to_the_last_one_sent() {
        assert_eq!(widen_seq(5, 5), 5);
        assert_eq!(widen_seq(4, 5), 4);
        let last = (3u64 << 32) + 2;
        assert_eq!(widen_seq(2, last), last);
        assert_eq!(widen_seq(0xFFFF_FFFF, last), (2u64 << 32) + 0xFFFF_FFFF);
    }
}
