//! One message over zenoh: what a shared-memory channel of the run carries, framed and
//! authenticated with the run's key.
//!
//! Layout (little-endian): `"PPOZ"` | protocol version `u32` | kind `u8` | 3 zero bytes |
//! actor id `u32` | run tag `u64` | sender's session `u128` | receiver's session `u128` |
//! sequence number `u64` | body | HMAC-SHA256 (32 bytes) of everything before it.
//!
//! NOTE: authentication is an HMAC with a key derived from a shared key file and the run id,
//! rather than zenoh's TLS or user/password: it needs no certificates, it covers every message
//! (not only the link's set-up), it binds each message to its run (another run's key, or the same
//! file used for another run, does not verify), and the refusal is ours to log with a reason. It
//! does not encrypt: rollouts and weights are not secret, only who may send them matters.
//!
//! The [`Address`] under the tag makes an authentic frame good once: each bridge process draws a
//! fresh random session, numbers what it sends, and names the session it sends to (the
//! [`crate::session`] rules): a frame recorded and sent again, held back, or addressed to a
//! learner process that has ended is told apart from the fresh one and discarded.

use hmac::{Hmac, Mac};
use protocol::PROTOCOL_VERSION;
use sha2::Sha256;
use thiserror::Error;

type HmacSha256 = Hmac<Sha256>;

const MAGIC: [u8; 4] = *b"PPOZ";
const HEADER_LEN: usize = 4 + 4 + 1 + 3 + 4 + 8 + 16 + 16 + 8;
const TAG_LEN: usize = 32;

/// Largest frame accepted: a control message at its limit, or a rollout batch of the largest
/// layout (1024 environments' Ant steps stay below it), plus the framing.
pub const MAX_FRAME_BYTES: usize = 64 << 20;

/// What a frame carries: the channel it stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Actor → learner: a rollout header and its payload.
    Rollout = 1,
    /// Actor → learner: a bincode [`protocol::ActorMessage`].
    Control = 2,
    /// Learner → actors: a weights header and its payload.
    Weights = 3,
    /// Learner → one actor: a bincode [`protocol::RestoreMessage`].
    Restore = 4,
    /// Learner → one actor's bridge, no body: "address your frames to my session": the proof,
    /// addressed to the bridge's own fresh session, that this learner process is live.
    Welcome = 5,
}

impl Kind {
    fn from_code(code: u8) -> Option<Self> {
        [
            Self::Rollout,
            Self::Control,
            Self::Weights,
            Self::Restore,
            Self::Welcome,
        ]
        .into_iter()
        .find(|k| *k as u8 == code)
    }
}

/// Why a frame was discarded.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum FrameError {
    #[error("{0} bytes: shorter than a frame's header and tag")]
    TooShort(usize),
    #[error("{0} bytes: larger than the {MAX_FRAME_BYTES} a frame may have")]
    TooLarge(usize),
    #[error("not a frame of this protocol (no PPOZ magic)")]
    BadMagic,
    #[error("protocol version {got}, this process speaks {PROTOCOL_VERSION}")]
    Version { got: u32 },
    #[error("a frame of another run (run tag {got:#018x})")]
    AnotherRun { got: u64 },
    #[error("authentication failed: the sender does not hold this run's key")]
    BadTag,
    #[error("unknown frame kind {0}")]
    UnknownKind(u8),
    #[error("malformed body: {0}")]
    Body(String),
}

/// Who sends a frame to whom, and its place in what the sender sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Address {
    /// The sending bridge's session: a random number it drew at its start.
    pub from: u128,
    /// The receiving session, or [`Address::ANYONE`] (the learner's broadcast weights, and an
    /// actor's hellos before a learner welcomed it).
    pub to: u128,
    /// 1 for the sender's first frame, one more for each next (whoever it was to).
    pub seq: u64,
}

impl Address {
    pub const ANYONE: u128 = 0;
}

/// The run's message key: HMAC-SHA256 keyed with a key derived from the shared secret and the
/// run id, so one key file used for two runs still gives each its own key.
#[derive(Clone)]
pub struct RunKey {
    mac: HmacSha256,
    run_tag: u64,
}

impl RunKey {
    pub fn derive(secret: &[u8], run_id: &str) -> Self {
        let mut derivation =
            HmacSha256::new_from_slice(secret).expect("HMAC accepts keys of any length");
        derivation.update(b"ppo-remote-run-key\0");
        derivation.update(run_id.as_bytes());
        let run_key = derivation.finalize().into_bytes();
        Self {
            mac: HmacSha256::new_from_slice(&run_key).expect("HMAC accepts keys of any length"),
            run_tag: protocol::services::run_tag(run_id),
        }
    }

    pub fn run_tag(&self) -> u64 {
        self.run_tag
    }

    /// A frame of `kind` from or to `actor_id`, whose body is `parts` one after the other.
    pub fn encode(&self, kind: Kind, actor_id: u32, address: Address, parts: &[&[u8]]) -> Vec<u8> {
        let body_len: usize = parts.iter().map(|p| p.len()).sum();
        let mut frame = Vec::with_capacity(HEADER_LEN + body_len + TAG_LEN);
        frame.extend_from_slice(&MAGIC);
        frame.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
        frame.extend_from_slice(&[kind as u8, 0, 0, 0]);
        frame.extend_from_slice(&actor_id.to_le_bytes());
        frame.extend_from_slice(&self.run_tag.to_le_bytes());
        frame.extend_from_slice(&address.from.to_le_bytes());
        frame.extend_from_slice(&address.to.to_le_bytes());
        frame.extend_from_slice(&address.seq.to_le_bytes());
        for part in parts {
            frame.extend_from_slice(part);
        }
        let mut mac = self.mac.clone();
        mac.update(&frame);
        frame.extend_from_slice(&mac.finalize().into_bytes());
        frame
    }

    /// The frame in `bytes`, once its size, magic, version, run and tag are checked (the tag in
    /// constant time).
    pub fn decode<'a>(&self, bytes: &'a [u8]) -> Result<Frame<'a>, FrameError> {
        if bytes.len() > MAX_FRAME_BYTES {
            return Err(FrameError::TooLarge(bytes.len()));
        }
        if bytes.len() < HEADER_LEN + TAG_LEN {
            return Err(FrameError::TooShort(bytes.len()));
        }
        if bytes[..4] != MAGIC {
            return Err(FrameError::BadMagic);
        }
        let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
        let version = word(4);
        if version != PROTOCOL_VERSION {
            return Err(FrameError::Version { got: version });
        }
        let run_tag = u64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
        if run_tag != self.run_tag {
            return Err(FrameError::AnotherRun { got: run_tag });
        }
        let (signed, tag) = bytes.split_at(bytes.len() - TAG_LEN);
        let mut mac = self.mac.clone();
        mac.update(signed);
        mac.verify_slice(tag).map_err(|_| FrameError::BadTag)?;
        let kind = Kind::from_code(bytes[8]).ok_or(FrameError::UnknownKind(bytes[8]))?;
        let session = |at: usize| u128::from_le_bytes(bytes[at..at + 16].try_into().expect("16"));
        Ok(Frame {
            kind,
            actor_id: word(12),
            address: Address {
                from: session(24),
                to: session(40),
                seq: u64::from_le_bytes(bytes[56..64].try_into().expect("8 bytes")),
            },
            body: &signed[HEADER_LEN..],
        })
    }
}

/// A frame whose tag verified.
#[derive(Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    pub kind: Kind,
    pub actor_id: u32,
    pub address: Address,
    pub body: &'a [u8],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key() -> RunKey {
        RunKey::derive(b"a shared secret of the run", "run-a")
    }

    const ADDRESS: Address = Address {
        from: 0x0123_4567_89ab_cdef_fedc_ba98_7654_3210,
        to: u128::MAX - 5,
        seq: 1 << 40 | 3,
    };

    /// Invariant: what is encoded decodes to the same kind, actor, address and body.
    #[test]
    fn frames_round_trip() {
        let frame = key().encode(Kind::Rollout, 7, ADDRESS, &[b"head", b"payload"]);
        let decoded = key().decode(&frame).unwrap();
        assert_eq!(
            decoded,
            Frame {
                kind: Kind::Rollout,
                actor_id: 7,
                address: ADDRESS,
                body: b"headpayload"
            }
        );
        let welcome = key().encode(Kind::Welcome, 2, ADDRESS, &[]);
        assert_eq!(key().decode(&welcome).unwrap().kind, Kind::Welcome);
    }

    /// Invariant: a frame made with another key does not verify, nor does the same secret
    /// used for another run; each is refused with its reason.
    #[test]
    fn another_key_or_run_is_refused() {
        let frame =
            RunKey::derive(b"another secret", "run-a").encode(Kind::Control, 0, ADDRESS, &[b"x"]);
        assert_eq!(key().decode(&frame), Err(FrameError::BadTag));
        let frame = RunKey::derive(b"a shared secret of the run", "run-b").encode(
            Kind::Control,
            0,
            ADDRESS,
            &[b"x"],
        );
        assert!(matches!(
            key().decode(&frame),
            Err(FrameError::AnotherRun { .. })
        ));
    }

    /// Invariant: any changed byte (header, body or tag) fails verification or a header
    /// check; truncation, garbage and oversize are refused without a panic.
    #[test]
    fn tampered_and_malformed_frames_are_refused() {
        let frame = key().encode(Kind::Weights, 1, ADDRESS, &[&[9u8; 40]]);
        for i in 0..frame.len() {
            let mut bad = frame.clone();
            bad[i] ^= 0x01;
            assert!(key().decode(&bad).is_err(), "byte {i} flipped went through");
        }
        for len in [0, 3, HEADER_LEN + TAG_LEN - 1] {
            assert_eq!(key().decode(&frame[..len]), Err(FrameError::TooShort(len)));
        }
        assert_eq!(
            key().decode(&[0u8; 120]),
            Err(FrameError::BadMagic),
            "garbage"
        );
        let huge = vec![0u8; MAX_FRAME_BYTES + 1];
        assert_eq!(
            key().decode(&huge),
            Err(FrameError::TooLarge(MAX_FRAME_BYTES + 1))
        );
    }
}
