//! Control messages from actors to the learner, bincode-encoded on a `[u8]` channel.
//!
//! These are rare (one hello per actor start, one goodbye per exit, one episode snapshot per
//! batch), so a versionable encoding is worth more here than zero-copy.

use crate::{EnvId, ProtocolError};
use serde::{Deserialize, Serialize};

/// The slice a control or restore publisher starts with: an [`ActorMessage::Snapshot`] of one
/// full-length Ant episode (1000 steps × 8 actions × 4 bytes). Larger messages (an actor with E
/// environments sends E episodes) grow the publisher's memory as needed.
pub const MAX_CONTROL_BYTES: usize = 48 * 1024;

/// Largest encoded control message accepted; anything bigger is malformed. Room for the
/// full-length Ant episodes of 1024 environments, the most an actor may step.
pub const MAX_CONTROL_MESSAGE_BYTES: usize = 40 * 1024 * 1024;

/// An actor introduces itself; the learner admits it only if everything matches the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorHello {
    /// The actor's [`crate::PROTOCOL_VERSION`]; another than the learner's is refused.
    pub protocol_version: u32,
    /// The run the actor was started for (its `--run-id`).
    pub run_id: String,
    /// The id it asks to be admitted as, 0..N.
    pub actor_id: u32,
    /// How many times this actor id was started before, as the actor was told.
    pub incarnation: u32,
    /// The environment the actor steps.
    pub env: EnvId,
    /// Its observation length, checked against the run's.
    pub obs_dim: u32,
    /// Its action length, checked against the run's.
    pub act_dim: u32,
    /// The actor's process id in its own PID namespace, for the logs and for signals.
    pub pid: u32,
    /// The actor's iceoryx2 node id: which process it is even across PID namespaces, and how
    /// the learner tells whether it is still alive.
    pub node_id: u128,
    /// The inode of the actor's PID namespace (0 if unknown): only when it is the learner's does
    /// `pid` name the same process there, so the learner may signal it.
    pub pid_namespace: u64,
}

/// Why an actor leaves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum GoodbyeReason {
    /// The learner sent `Stop` or `Suspend`.
    Stopped,
    /// A termination signal arrived.
    Signal,
    /// The actor hit an error it cannot recover from.
    Error(String),
}

/// What an actor tells the learner on the control service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ActorMessage {
    /// The actor asks to be admitted (repeated until its first batch).
    Hello(ActorHello),
    /// The actor leaves: the learner counts it as disconnected at once.
    Goodbye {
        /// The id of the actor that leaves.
        actor_id: u32,
        /// Its incarnation, so a replacement's goodbye is told from its predecessor's.
        incarnation: u32,
        /// Why it leaves.
        reason: GoodbyeReason,
    },
    /// The actor's state right after collecting batch `batch` (sent just before that batch): what a resumed run needs to continue this actor's episode exactly. `state`
    /// is opaque here; the actor crate encodes and decodes it.
    Snapshot {
        /// The id of the actor whose episode it is.
        actor_id: u32,
        /// Its incarnation when it took the snapshot.
        incarnation: u32,
        /// The sender's iceoryx2 node id (see [`ActorHello::node_id`]).
        node_id: u128,
        /// The batch ([`crate::WeightsHeader::batch`]) it was taken after.
        batch: u64,
        /// The encoded episode snapshots of the actor's lanes
        /// ([`crate::snapshot::encode_lanes`]).
        state: Vec<u8>,
    },
}

/// From a resumed learner to one actor, on that actor's restore service: continue from this
/// snapshot (an [`ActorMessage::Snapshot`]'s `state`) when collecting batch `batch`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RestoreMessage {
    /// The actor id whose episode it continues.
    pub actor_id: u32,
    /// The iceoryx2 node id of the admitted process it is meant for.
    pub node_id: u128,
    /// The batch the process continues the episode for; one meant for another is ignored.
    pub batch: u64,
    /// The [`ActorMessage::Snapshot`]'s `state`, as the actor sent it.
    pub state: Vec<u8>,
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_CONTROL_MESSAGE_BYTES>()
}

impl ActorMessage {
    /// The encoded message; `Malformed` when it exceeds [`MAX_CONTROL_MESSAGE_BYTES`].
    pub fn encode(&self) -> Result<Vec<u8>, ProtocolError> {
        encode_limited(self)
    }

    /// The message `bytes` encode, every byte used; `Malformed` otherwise.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        decode_exact(bytes)
    }
}

impl RestoreMessage {
    /// The encoded message; `Malformed` when it exceeds [`MAX_CONTROL_MESSAGE_BYTES`].
    pub fn encode(&self) -> Result<Vec<u8>, ProtocolError> {
        encode_limited(self)
    }

    /// The message `bytes` encode, every byte used; `Malformed` otherwise.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        decode_exact(bytes)
    }
}

fn encode_limited(value: &impl Serialize) -> Result<Vec<u8>, ProtocolError> {
    let bytes = bincode::serde::encode_to_vec(value, bincode_config())
        .map_err(|e| ProtocolError::Malformed(format!("message not encodable: {e}")))?;
    if bytes.len() > MAX_CONTROL_MESSAGE_BYTES {
        return Err(ProtocolError::Malformed(format!(
            "message of {} bytes exceeds the limit of {MAX_CONTROL_MESSAGE_BYTES}",
            bytes.len()
        )));
    }
    Ok(bytes)
}

fn decode_exact<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, ProtocolError> {
    let (message, read) = bincode::serde::decode_from_slice(bytes, bincode_config())
        .map_err(|e| ProtocolError::Malformed(e.to_string()))?;
    if read != bytes.len() {
        return Err(ProtocolError::Malformed(format!(
            "{} trailing bytes after the message",
            bytes.len() - read
        )));
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hello() -> ActorMessage {
        ActorMessage::Hello(ActorHello {
            protocol_version: crate::PROTOCOL_VERSION,
            run_id: "run-1".into(),
            actor_id: 3,
            incarnation: 1,
            env: EnvId::Ant,
            obs_dim: 28,
            act_dim: 8,
            pid: 1234,
            node_id: u128::MAX - 5,
            pid_namespace: 4_026_531_836,
        })
    }

    /// Invariant: every control message decodes to what was encoded.
    #[test]
    fn messages_round_trip() {
        for message in [
            hello(),
            ActorMessage::Goodbye {
                actor_id: 1,
                incarnation: 0,
                reason: GoodbyeReason::Error("boom".into()),
            },
            ActorMessage::Goodbye {
                actor_id: 0,
                incarnation: 2,
                reason: GoodbyeReason::Stopped,
            },
            ActorMessage::Snapshot {
                actor_id: 1,
                incarnation: 0,
                node_id: 77,
                batch: 12,
                state: vec![7; 1000 * 8 * 4 + 256],
            },
        ] {
            assert_eq!(
                ActorMessage::decode(&message.encode().unwrap()).unwrap(),
                message
            );
        }
    }

    /// Invariant: a restore message decodes to what was encoded; garbage is `Malformed`.
    #[test]
    fn restore_messages_round_trip() {
        let message = RestoreMessage {
            actor_id: 2,
            node_id: 99,
            batch: 10,
            state: vec![3; 1000 * 8 * 4 + 256],
        };
        assert_eq!(
            RestoreMessage::decode(&message.encode().unwrap()).unwrap(),
            message
        );
        assert!(matches!(
            RestoreMessage::decode(&[0xff; 9]),
            Err(ProtocolError::Malformed(_))
        ));
    }

    /// Invariant: a message over the size limit is refused at encoding, not sent truncated.
    #[test]
    fn oversized_messages_are_refused() {
        let message = ActorMessage::Snapshot {
            actor_id: 0,
            incarnation: 0,
            node_id: 1,
            batch: 0,
            state: vec![0; MAX_CONTROL_MESSAGE_BYTES],
        };
        assert!(matches!(message.encode(), Err(ProtocolError::Malformed(_))));
    }

    /// Invariant: truncated, padded or garbage bytes are a `Malformed` error, never a panic.
    #[test]
    fn malformed_bytes_are_rejected() {
        let bytes = hello().encode().unwrap();
        assert!(matches!(
            ActorMessage::decode(&bytes[..bytes.len() - 2]),
            Err(ProtocolError::Malformed(_))
        ));
        let mut padded = bytes.clone();
        padded.push(0);
        assert!(matches!(
            ActorMessage::decode(&padded),
            Err(ProtocolError::Malformed(_))
        ));
        assert!(matches!(
            ActorMessage::decode(&[0xff; 16]),
            Err(ProtocolError::Malformed(_))
        ));
        assert!(matches!(
            ActorMessage::decode(&[]),
            Err(ProtocolError::Malformed(_))
        ));
    }
}
