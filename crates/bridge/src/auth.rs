//! Optional shared-key authentication of the UDP datagrams (docs/writing-your-own-controller.md,
//! "Authenticated datagrams"), for rigs on a shared network.
//!
//! The key and its tag: the first 16 bytes of the keyed BLAKE3 hash of the bytes before it
//! (a MAC: only a holder of the 32-byte key can make one). A receiver with a key accepts only
//! datagrams of the extended length whose tag checks; without a key, only the plain layout.
//! A tag proves who made a datagram, not when: freshness comes from the session nonces the
//! tag also covers (super::session).
use std::path::Path;

/// Tag length appended to an authenticated datagram (bytes).
pub const TAG_LEN: usize = 16;

/// Largest key file read (bytes): 64 digits and some whitespace, with room to spare.
pub const MAX_KEY_FILE_BYTES: u64 = 4096;

/// A 32-byte shared key.
#[derive(Clone)]
pub struct Key([u8; 32]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(…)")
    }
}

/// Why a key file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("cannot read key file {path}: {cause}")]
    Read { path: String, cause: String },
    #[error("key file {path}: {reason}")]
    Format { path: String, reason: &'static str },
}

impl Key {
    pub fn from_bytes(b: [u8; 32]) -> Self {
        Self(b)
    }

    /// Reads a key file: 64 hexadecimal digits (whitespace around them ignored).
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let shown = path.display().to_string();
        let text = levsim_base::files::read_text(path, MAX_KEY_FILE_BYTES).map_err(|e| {
            KeyError::Read {
                path: shown.clone(),
                cause: e.to_string(),
            }
        })?;
        Self::parse_hex(text.trim()).map_err(|reason| KeyError::Format {
            path: shown,
            reason,
        })
    }

    /// 64 hexadecimal digits.
    pub fn parse_hex(hex: &str) -> Result<Self, &'static str> {
        let digits = hex.as_bytes();
        if digits.len() != 64 {
            return Err("must hold exactly 64 hexadecimal digits (a 32-byte key)");
        }
        let nibble = |c: u8| match c {
            b'0'..=b'9' => Ok(c - b'0'),
            b'a'..=b'f' => Ok(c - b'a' + 10),
            b'A'..=b'F' => Ok(c - b'A' + 10),
            _ => Err("must hold only hexadecimal digits"),
        };
        let mut k = [0u8; 32];
        for (i, pair) in digits.chunks_exact(2).enumerate() {
            k[i] = nibble(pair[0])? << 4 | nibble(pair[1])?;
        }
        Ok(Self(k))
    }

    /// The tag of `plain`.
    pub fn tag(&self, plain: &[u8]) -> [u8; TAG_LEN] {
        let h = blake3::keyed_hash(&self.0, plain);
        let mut t = [0u8; TAG_LEN];
        t.copy_from_slice(&h.as_bytes()[..TAG_LEN]);
        t
    }

    /// Writes the tag of `buf[..n]` into `buf[n..n + TAG_LEN]`.
    pub fn seal_in_place(&self, buf: &mut [u8], n: usize) {
        let t = self.tag(&buf[..n]);
        buf[n..n + TAG_LEN].copy_from_slice(&t);
    }

    /// The plain part of an authenticated datagram of `plain_len` bytes, if its tag checks.
    pub fn open<'a>(&self, datagram: &'a [u8], plain_len: usize) -> Option<&'a [u8]> {
        if datagram.len() != plain_len + TAG_LEN {
            return None;
        }
        let (plain, tag) = datagram.split_at(plain_len);
        let want = self.tag(plain);
        // constant time: every byte is compared
        let diff = want.iter().zip(tag).fold(0u8, |d, (a, b)| d | (a ^ b));
        (diff == 0).then_some(plain)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sealed_datagram_opens_only_with_its_key_and_intact() {
        let k = Key::parse_hex(&"0f".repeat(32)).unwrap();
        let other = Key::parse_hex(&"f0".repeat(32)).unwrap();
        let plain = [7u8; 44];
        let mut sealed = [0u8; 44 + TAG_LEN];
        sealed[..44].copy_from_slice(&plain);
        k.seal_in_place(&mut sealed, 44);
        assert_eq!(k.open(&sealed, 44), Some(&plain[..]));
        assert_eq!(other.open(&sealed, 44), None, "another key");
        assert_eq!(k.open(&plain, 44), None, "no tag");
        for i in 0..sealed.len() {
            let mut bad = sealed;
            bad[i] ^= 1;
            assert_eq!(k.open(&bad, 44), None, "bit flipped in byte {i}");
        }
    }

    #[test]
    fn key_files_hold_64_hex_digits() {
        assert!(Key::parse_hex(&"a".repeat(64)).is_ok());
        assert!(Key::parse_hex(&"a".repeat(63)).unwrap_err().contains("64"));
        assert!(Key::parse_hex(&"g".repeat(64))
            .unwrap_err()
            .contains("hexadecimal"));
    }
}
