//! The keyed link's session (docs/writing-your-own-controller.md, "Authenticated datagrams"):
//! what makes a tagged datagram fresh, not only authentic.
//!
//! Each end draws a random 64-bit nonce: the bridge one per plant run, the controller one per
//! hello. Every tagged ζ and command carries both (`bridge`, `controller`) after its plain
//! bytes, and the tag covers them. The controller learns the bridge's nonce from a ζ and
//! answers with a hello (its own nonce and the bridge's, tagged); the bridge adopts the
//! controller's nonce only from a hello that names its current one. So:
//! - the bridge publishes only commands that carry its current nonce: a command recorded in an
//!   earlier run (or an earlier bridge) is stale, whatever its seq;
//! - the controller accepts only ζ that carry the nonce of its own latest hello: a ζ, an
//!   end-of-run or a new run recorded earlier is stale;
//! - within a session the seq only grows (a lower one is stale, an equal one a re-send); a new
//!   run is a new session, never a lower seq.
use super::auth::{Key, TAG_LEN};

/// Bytes of the two nonces after the plain datagram.
pub const SESSION_LEN: usize = 16;
/// Magic of a hello: the bytes "LVH1" read as a little-endian u32.
pub const HELLO_MAGIC: u32 = 0x3148_564C;
/// A hello, tagged: magic, the controller's nonce, the bridge's nonce, tag.
pub const HELLO_LEN: usize = 4 + 8 + 8 + TAG_LEN;

/// The two nonces a tagged datagram is bound to. 0 means "none yet".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SessionIds {
    pub bridge: u64,
    pub controller: u64,
}

impl SessionIds {
    fn to_bytes(self) -> [u8; SESSION_LEN] {
        let mut b = [0u8; SESSION_LEN];
        b[..8].copy_from_slice(&self.bridge.to_le_bytes());
        b[8..].copy_from_slice(&self.controller.to_le_bytes());
        b
    }
}

/// A random nonzero nonce from the kernel's generator.
pub fn fresh_nonce() -> std::io::Result<u64> {
    use std::io::Read;
    let mut f = std::fs::File::open("/dev/urandom")?;
    loop {
        let mut b = [0u8; 8];
        f.read_exact(&mut b)?;
        let n = u64::from_le_bytes(b);
        if n != 0 {
            return Ok(n);
        }
    }
}

/// `plain`, the session's nonces and the tag over both, into `out` (whose length must be
/// `plain.len() + SESSION_LEN + TAG_LEN`).
pub fn seal(key: &Key, ids: SessionIds, plain: &[u8], out: &mut [u8]) {
    let n = plain.len();
    out[..n].copy_from_slice(plain);
    out[n..n + SESSION_LEN].copy_from_slice(&ids.to_bytes());
    key.seal_in_place(out, n + SESSION_LEN);
}

/// The plain part and the nonces of a tagged datagram of `plain_len` plain bytes, if its
/// length is right and its tag checks.
pub fn open<'a>(key: &Key, datagram: &'a [u8], plain_len: usize) -> Option<(&'a [u8], SessionIds)> {
    let body = key.open(datagram, plain_len + SESSION_LEN)?;
    let (plain, ids) = body.split_at(plain_len);
    let word = |i: usize| {
        let mut w = [0u8; 8];
        w.copy_from_slice(&ids[i..i + 8]);
        u64::from_le_bytes(w)
    };
    Some((
        plain,
        SessionIds {
            bridge: word(0),
            controller: word(8),
        },
    ))
}

/// A tagged hello: the controller's `ids.controller` offered for the bridge's `ids.bridge`.
pub fn hello(key: &Key, ids: SessionIds) -> [u8; HELLO_LEN] {
    let mut out = [0u8; HELLO_LEN];
    out[..4].copy_from_slice(&HELLO_MAGIC.to_le_bytes());
    out[4..12].copy_from_slice(&ids.controller.to_le_bytes());
    out[12..20].copy_from_slice(&ids.bridge.to_le_bytes());
    key.seal_in_place(&mut out, 20);
    out
}

/// The nonces of a datagram that is a hello whose tag checks.
pub fn open_hello(key: &Key, datagram: &[u8]) -> Option<SessionIds> {
    if datagram.len() != HELLO_LEN || datagram[..4] != HELLO_MAGIC.to_le_bytes() {
        return None;
    }
    let body = key.open(datagram, HELLO_LEN - TAG_LEN)?;
    let word = |i: usize| {
        let mut w = [0u8; 8];
        w.copy_from_slice(&body[i..i + 8]);
        u64::from_le_bytes(w)
    };
    Some(SessionIds {
        controller: word(4),
        bridge: word(12),
    })
}

/// The bridge's side: its nonce for the current run and the controller nonce it adopted.
#[derive(Debug, Clone, Copy)]
pub struct BridgeSession {
    pub ids: SessionIds,
}

impl BridgeSession {
    pub fn new() -> std::io::Result<Self> {
        Ok(Self {
            ids: SessionIds {
                bridge: fresh_nonce()?,
                controller: 0,
            },
        })
    }

    /// A new plant run: a new nonce, no controller until it says hello again.
    pub fn new_run(&mut self) -> std::io::Result<()> {
        *self = Self::new()?;
        Ok(())
    }

    /// A hello: adopted if it names the current nonce (`true`); else stale.
    pub fn hello(&mut self, h: SessionIds) -> bool {
        let fresh = h.bridge == self.ids.bridge && h.controller != 0;
        if fresh {
            self.ids.controller = h.controller;
        }
        fresh
    }

    /// Whether a command bound to `ids` belongs to the current session.
    pub fn accepts(&self, ids: SessionIds) -> bool {
        self.ids.controller != 0 && ids == self.ids
    }
}

/// What the controller does with an authentic ζ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZetaVerdict {
    /// Of the current session: step (or answer again, for a re-send).
    Accept,
    /// Of a session whose hello this controller just sent: the first ζ of a new session
    /// (a new run for the controller).
    AcceptNew,
    /// Of the current session, with a lower seq than the last: a replay.
    Stale,
    /// Of another session (the bridge's before it adopted this controller, or a replay):
    /// not used; `hello` to send, if the controller should offer itself for it.
    Other { hello: Option<SessionIds> },
}

/// How long the current session may be silent before another one is offered (ns): a bridge
/// that restarted, or the next run after an end.
pub const SESSION_SILENCE_NS: u64 = 50_000_000;
/// How long a hello waits for its first ζ before another is sent (ns).
pub const HELLO_RETRY_NS: u64 = 20_000_000;

/// The controller's side: its current session and the hello it offered last.
#[derive(Debug, Default)]
pub struct ControllerSession {
    current: Option<SessionIds>,
    last_seq: Option<u64>,
    last_accept_ns: u64,
    ended: bool,
    pending: Option<(SessionIds, u64)>,
}

impl ControllerSession {
    /// The nonces the commands carry (the current session's).
    pub fn ids(&self) -> Option<SessionIds> {
        self.current
    }

    /// An authentic ζ bound to `ids`, seq `seq`, end of run `end`, at `now_ns`;
    /// `nonce` draws a fresh controller nonce when a hello is due.
    pub fn on_zeta(
        &mut self,
        ids: SessionIds,
        seq: u64,
        end: bool,
        now_ns: u64,
        nonce: impl FnOnce() -> u64,
    ) -> ZetaVerdict {
        if self.current == Some(ids) {
            if self.last_seq.is_some_and(|l| seq < l) {
                return ZetaVerdict::Stale;
            }
            self.accept(seq, end, now_ns);
            return ZetaVerdict::Accept;
        }
        if self.pending.is_some_and(|(p, _)| p == ids) {
            self.current = Some(ids);
            self.pending = None;
            self.last_seq = None;
            self.accept(seq, end, now_ns);
            return ZetaVerdict::AcceptNew;
        }
        let idle = self.current.is_none()
            || self.ended
            || now_ns.saturating_sub(self.last_accept_ns) > SESSION_SILENCE_NS;
        let retry = self.pending.is_none_or(|(p, at)| {
            p.bridge != ids.bridge || now_ns.saturating_sub(at) > HELLO_RETRY_NS
        });
        if !(idle && retry) || ids.bridge == 0 {
            return ZetaVerdict::Other { hello: None };
        }
        let offer = SessionIds {
            bridge: ids.bridge,
            controller: nonce(),
        };
        self.pending = Some((offer, now_ns));
        ZetaVerdict::Other { hello: Some(offer) }
    }

    fn accept(&mut self, seq: u64, end: bool, now_ns: u64) {
        self.last_seq = Some(seq);
        self.last_accept_ns = now_ns;
        self.ended = end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key() -> Key {
        Key::parse_hex(&"5a".repeat(32)).unwrap()
    }

    #[test]
    fn the_tag_covers_the_nonces() {
        let k = key();
        let ids = SessionIds {
            bridge: 7,
            controller: 9,
        };
        let mut out = [0u8; 44 + SESSION_LEN + TAG_LEN];
        seal(&k, ids, &[3u8; 44], &mut out);
        assert_eq!(open(&k, &out, 44), Some((&[3u8; 44][..], ids)));
        let mut other = out;
        other[44] ^= 1; // another bridge nonce, same tag
        assert_eq!(open(&k, &other, 44), None);
        let h = hello(&k, ids);
        assert_eq!(open_hello(&k, &h), Some(ids));
        let mut bad = h;
        bad[12] ^= 1;
        assert_eq!(open_hello(&k, &bad), None);
    }

    #[test]
    fn the_bridge_adopts_only_a_hello_for_its_current_nonce() {
        let mut b = BridgeSession::new().unwrap();
        let old = b.ids.bridge;
        assert!(
            !b.accepts(SessionIds {
                bridge: old,
                controller: 0
            }),
            "no controller yet"
        );
        assert!(b.hello(SessionIds {
            bridge: old,
            controller: 5
        }));
        assert!(b.accepts(SessionIds {
            bridge: old,
            controller: 5
        }));
        b.new_run().unwrap();
        assert_ne!(b.ids.bridge, old);
        // last run's hello and commands are stale
        assert!(!b.hello(SessionIds {
            bridge: old,
            controller: 5
        }));
        assert!(!b.accepts(SessionIds {
            bridge: old,
            controller: 5
        }));
    }

    #[test]
    fn the_controller_accepts_only_its_own_session_and_a_growing_seq() {
        let mut c = ControllerSession::default();
        let offered = SessionIds {
            bridge: 11,
            controller: 0,
        };
        // the bridge's first ζ (no controller adopted): a hello is due
        let ZetaVerdict::Other { hello: Some(mine) } = c.on_zeta(offered, 0, false, 0, || 42)
        else {
            panic!("a hello")
        };
        assert_eq!(
            mine,
            SessionIds {
                bridge: 11,
                controller: 42
            }
        );
        // not again at once
        assert_eq!(
            c.on_zeta(offered, 0, false, 1000, || 43),
            ZetaVerdict::Other { hello: None }
        );
        assert_eq!(
            c.on_zeta(mine, 0, false, 2000, || 0),
            ZetaVerdict::AcceptNew
        );
        assert_eq!(c.on_zeta(mine, 1, false, 3000, || 0), ZetaVerdict::Accept);
        assert_eq!(
            c.on_zeta(mine, 1, false, 4000, || 0),
            ZetaVerdict::Accept,
            "a re-send"
        );
        assert_eq!(
            c.on_zeta(mine, 0, true, 5000, || 0),
            ZetaVerdict::Stale,
            "a replayed lower seq"
        );
        // a replayed ζ of an earlier session while this one is live: ignored, no hello
        let old = SessionIds {
            bridge: 3,
            controller: 1,
        };
        assert_eq!(
            c.on_zeta(old, 0, true, 6000, || 44),
            ZetaVerdict::Other { hello: None }
        );
        // after the end of the run, the next run's ζ get a hello with a fresh nonce
        assert_eq!(c.on_zeta(mine, 2, true, 7000, || 0), ZetaVerdict::Accept);
        let next = SessionIds {
            bridge: 12,
            controller: 0,
        };
        assert_eq!(
            c.on_zeta(next, 0, false, 8000, || 45),
            ZetaVerdict::Other {
                hello: Some(SessionIds {
                    bridge: 12,
                    controller: 45
                })
            }
        );
    }
}
