//! The UDP datagrams between `levsim-bridge` and a controller: little-endian,
//! packed, no padding. Encoded and decoded field by field with `to_le_bytes`/`from_le_bytes`.
//!
//! ```text
//! SensorDatagram  { magic: u32 = 0x315A564C ("LVZ1"), seq: u64, t_ns: u64, zeta: [f64; 6], flags: u32 }  72 bytes
//! CommandDatagram { magic: u32 = 0x3155564C ("LVU1"), seq: u64, u: [f64; 4] }                             44 bytes
//! ```
use levsim_record::messages::{ActuatorCommand, SensorSample};

/// Magic of a [`SensorDatagram`]: the bytes "LVZ1" read as a little-endian u32.
pub const SENSOR_MAGIC: u32 = 0x315A_564C;
/// Magic of a [`CommandDatagram`]: the bytes "LVU1" read as a little-endian u32.
pub const COMMAND_MAGIC: u32 = 0x3155_564C;
/// Encoded size of a [`SensorDatagram`] (bytes).
pub const SENSOR_LEN: usize = 4 + 8 + 8 + 6 * 8 + 4;
/// Encoded size of a [`CommandDatagram`] (bytes).
pub const COMMAND_LEN: usize = 4 + 8 + 4 * 8;

/// Why a datagram was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("wrong size: {got} bytes, expected {expected}")]
    WrongSize { got: usize, expected: usize },
    #[error("wrong magic 0x{got:08X}, expected 0x{expected:08X}")]
    WrongMagic { got: u32, expected: u32 },
    #[error("non-finite value at index {index}")]
    NonFinite { index: usize },
}

/// ζ[k] as the bridge forwards it: the fields of [`SensorSample`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorDatagram {
    pub seq: u64,
    pub t_ns: u64,
    /// ζ1–ζ6 (V), offsets included.
    pub zeta: [f64; 6],
    /// `FLAG_*` bits of the sample.
    pub flags: u32,
}

/// u[k] as a controller sends it back: the fields of [`ActuatorCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CommandDatagram {
    /// The `SensorDatagram::seq` it answers.
    pub seq: u64,
    /// Total DAC voltages u1–u4 (V), trim included.
    pub u: [f64; 4],
}

/// Little-endian reader over a slice whose length was checked beforehand.
struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut b = [0u8; N];
        b.copy_from_slice(&self.buf[self.at..self.at + N]);
        self.at += N;
        b
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64s<const N: usize>(&mut self) -> Result<[f64; N], DecodeError> {
        let mut out = [0.0; N];
        for (index, o) in out.iter_mut().enumerate() {
            *o = f64::from_le_bytes(self.take());
            if !o.is_finite() {
                return Err(DecodeError::NonFinite { index });
            }
        }
        Ok(out)
    }
}

fn check_header(buf: &[u8], expected_len: usize, expected_magic: u32) -> Result<(), DecodeError> {
    if buf.len() != expected_len {
        return Err(DecodeError::WrongSize {
            got: buf.len(),
            expected: expected_len,
        });
    }
    let magic = u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]);
    if magic != expected_magic {
        return Err(DecodeError::WrongMagic {
            got: magic,
            expected: expected_magic,
        });
    }
    Ok(())
}

impl SensorDatagram {
    pub fn encode(&self) -> [u8; SENSOR_LEN] {
        let mut b = [0u8; SENSOR_LEN];
        b[0..4].copy_from_slice(&SENSOR_MAGIC.to_le_bytes());
        b[4..12].copy_from_slice(&self.seq.to_le_bytes());
        b[12..20].copy_from_slice(&self.t_ns.to_le_bytes());
        for (i, z) in self.zeta.iter().enumerate() {
            b[20 + 8 * i..28 + 8 * i].copy_from_slice(&z.to_le_bytes());
        }
        b[68..72].copy_from_slice(&self.flags.to_le_bytes());
        b
    }

    /// Decodes a datagram: exact size, magic, finite ζ.
    pub fn decode(buf: &[u8]) -> Result<Self, DecodeError> {
        check_header(buf, SENSOR_LEN, SENSOR_MAGIC)?;
        let mut r = Reader { buf, at: 4 };
        let seq = r.u64();
        let t_ns = r.u64();
        let zeta = r.f64s::<6>()?;
        let flags = r.u32();
        Ok(Self {
            seq,
            t_ns,
            zeta,
            flags,
        })
    }
}

impl From<&SensorSample> for SensorDatagram {
    fn from(s: &SensorSample) -> Self {
        Self {
            seq: s.seq,
            t_ns: s.t_ns,
            zeta: s.zeta,
            flags: s.flags,
        }
    }
}

impl From<&SensorDatagram> for SensorSample {
    fn from(d: &SensorDatagram) -> Self {
        Self {
            seq: d.seq,
            t_ns: d.t_ns,
            zeta: d.zeta,
            flags: d.flags,
        }
    }
}

impl CommandDatagram {
    pub fn encode(&self) -> [u8; COMMAND_LEN] {
        let mut b = [0u8; COMMAND_LEN];
        b[0..4].copy_from_slice(&COMMAND_MAGIC.to_le_bytes());
        b[4..12].copy_from_slice(&self.seq.to_le_bytes());
        for (i, u) in self.u.iter().enumerate() {
            b[12 + 8 * i..20 + 8 * i].copy_from_slice(&u.to_le_bytes());
        }
        b
    }

    /// Decodes a datagram: exact size, magic, finite u.
    pub fn decode(buf: &[u8]) -> Result<Self, DecodeError> {
        check_header(buf, COMMAND_LEN, COMMAND_MAGIC)?;
        let mut r = Reader { buf, at: 4 };
        let seq = r.u64();
        let u = r.f64s::<4>()?;
        Ok(Self { seq, u })
    }
}

impl From<&CommandDatagram> for ActuatorCommand {
    fn from(d: &CommandDatagram) -> Self {
        Self { seq: d.seq, u: d.u }
    }
}

impl From<&ActuatorCommand> for CommandDatagram {
    fn from(c: &ActuatorCommand) -> Self {
        Self { seq: c.seq, u: c.u }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use levsim_base::rng::Rng;

    /// Any finite f64, bit pattern drawn uniformly (subnormals, ±0, huge values).
    fn finite(rng: &mut Rng) -> f64 {
        loop {
            let v = f64::from_bits(rng.next_u64());
            if v.is_finite() {
                return v;
            }
        }
    }

    #[test]
    fn sizes_match_the_contract() {
        assert_eq!(SENSOR_LEN, 72);
        assert_eq!(COMMAND_LEN, 44);
        assert_eq!(&SENSOR_MAGIC.to_le_bytes(), b"LVZ1");
        assert_eq!(&COMMAND_MAGIC.to_le_bytes(), b"LVU1");
    }

    #[test]
    fn layout_is_little_endian_packed() {
        let s = SensorDatagram {
            seq: 0x0102_0304_0506_0708,
            t_ns: 9,
            zeta: [1.0, 2.0, 3.0, 4.0, 5.0, -0.5],
            flags: 0x20,
        };
        let b = s.encode();
        assert_eq!(&b[0..4], b"LVZ1");
        assert_eq!(b[4], 0x08);
        assert_eq!(b[11], 0x01);
        assert_eq!(&b[20..28], &1.0f64.to_le_bytes());
        assert_eq!(&b[60..68], &(-0.5f64).to_le_bytes());
        assert_eq!(&b[68..72], &[0x20, 0, 0, 0]);
        let c = CommandDatagram {
            seq: 7,
            u: [1.5, 0.0, -2.0, 10.0],
        };
        let b = c.encode();
        assert_eq!(&b[0..4], b"LVU1");
        assert_eq!(&b[4..12], &7u64.to_le_bytes());
        assert_eq!(&b[36..44], &10.0f64.to_le_bytes());
    }

    #[test]
    fn random_round_trips_are_bit_exact() {
        let mut rng = Rng::new(0x9E37_79B9_7F4A_7C15);
        for _ in 0..20_000 {
            let s = SensorDatagram {
                seq: rng.next_u64(),
                t_ns: rng.next_u64(),
                zeta: std::array::from_fn(|_| finite(&mut rng)),
                flags: rng.next_u64() as u32,
            };
            let d = SensorDatagram::decode(&s.encode()).unwrap();
            assert_eq!(d.seq, s.seq);
            assert_eq!(d.t_ns, s.t_ns);
            assert_eq!(d.flags, s.flags);
            assert_eq!(d.zeta.map(f64::to_bits), s.zeta.map(f64::to_bits));
            let c = CommandDatagram {
                seq: rng.next_u64(),
                u: std::array::from_fn(|_| finite(&mut rng)),
            };
            let d = CommandDatagram::decode(&c.encode()).unwrap();
            assert_eq!(d.seq, c.seq);
            assert_eq!(d.u.map(f64::to_bits), c.u.map(f64::to_bits));
        }
    }

    #[test]
    fn random_bytes_never_panic() {
        let mut rng = Rng::new(42);
        for len in 0..100 {
            for _ in 0..50 {
                let mut b: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
                let _ = SensorDatagram::decode(&b);
                let _ = CommandDatagram::decode(&b);
                if len >= 4 {
                    b[0..4].copy_from_slice(&COMMAND_MAGIC.to_le_bytes());
                    let _ = CommandDatagram::decode(&b);
                    b[0..4].copy_from_slice(&SENSOR_MAGIC.to_le_bytes());
                    let _ = SensorDatagram::decode(&b);
                }
            }
        }
    }

    #[test]
    fn malformed_datagrams_are_typed_errors() {
        let c = CommandDatagram {
            seq: 1,
            u: [1.0; 4],
        }
        .encode();
        assert_eq!(
            CommandDatagram::decode(&c[..43]),
            Err(DecodeError::WrongSize {
                got: 43,
                expected: 44
            })
        );
        assert_eq!(
            CommandDatagram::decode(&[]),
            Err(DecodeError::WrongSize {
                got: 0,
                expected: 44
            })
        );
        let mut bad = c;
        bad[0] ^= 1;
        assert!(matches!(
            CommandDatagram::decode(&bad),
            Err(DecodeError::WrongMagic { .. })
        ));
        // a sensor datagram is not a command (and vice versa)
        let s = SensorDatagram::default().encode();
        assert!(matches!(
            CommandDatagram::decode(&s),
            Err(DecodeError::WrongSize { .. })
        ));
        for (index, v) in [(0, f64::NAN), (3, f64::INFINITY), (2, f64::NEG_INFINITY)] {
            let mut u = [1.0; 4];
            u[index] = v;
            let b = CommandDatagram { seq: 1, u }.encode();
            assert_eq!(
                CommandDatagram::decode(&b),
                Err(DecodeError::NonFinite { index })
            );
            let mut zeta = [0.0; 6];
            zeta[index + 2] = v;
            let b = SensorDatagram {
                zeta,
                ..Default::default()
            }
            .encode();
            assert_eq!(
                SensorDatagram::decode(&b),
                Err(DecodeError::NonFinite { index: index + 2 })
            );
        }
    }
}
