//! The episode snapshot an actor sends with every batch: what a process needs to continue that
//! actor's episode exactly where it stopped (the learner keeps it in checkpoints and hands it
//! back after a resume).
//!
//! NOTE: the episode is replayed rather than the simulator serialized. An env's episode is a
//! pure function of the reset's draws and the actions (each reset builds a fresh world), so the
//! replay rebuilds every piece of rapier's state, contact warm-starts included, with nothing
//! to keep in sync with rapier's internals; at most one episode (1000 steps) is replayed, and
//! the replayed observation and return are checked bit for bit against the recorded ones.

use crate::EnvId;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The full state of the run's seeded generator (`rng::Rng`), field for field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// The xorshift128+ state.
    pub state: [u64; 2],
    /// The bits of the second normal deviate of the last Box–Muller draw, if not used yet.
    pub spare_normal: Option<u64>,
}

/// An actor's random stream, accumulators and the episode in progress as its reset draw and its
/// actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSnapshot {
    /// [`EpisodeSnapshot::FORMAT`] of the actor that took it.
    pub format: u32,
    /// The environment of the episode.
    pub env: EnvId,
    /// The stream the next batch continues with.
    pub rng: RngState,
    /// The stream as it was just before this episode's reset.
    pub episode_rng: RngState,
    /// Every action applied in this episode so far, `act_dim` each.
    pub episode_actions: Vec<f32>,
    /// Undiscounted raw return of the episode so far, to check the replay against.
    pub episode_return: f64,
    /// Steps of the episode so far.
    pub episode_length: u32,
    /// The observation the next step acts on, to check the replay against.
    pub obs: Vec<f32>,
}

/// Why a snapshot cannot be continued.
#[derive(Debug, Error, PartialEq)]
pub enum SnapshotError {
    /// The bytes do not decode to a snapshot.
    #[error("not a valid episode snapshot: {0}")]
    Malformed(String),
    /// Written by a build with another snapshot format.
    #[error("the snapshot is of format {found}; this actor reads format {expected}")]
    Format {
        /// The snapshot's format.
        found: u32,
        /// [`EpisodeSnapshot::FORMAT`] of this build.
        expected: u32,
    },
    /// The snapshot is of another environment than the one it is meant to continue.
    #[error("the snapshot is of environment {found}, this actor runs {expected}")]
    WrongEnv {
        /// The snapshot's environment.
        found: EnvId,
        /// The environment of the actor that would continue it.
        expected: EnvId,
    },
    /// Its lengths do not fit its environment and episode length.
    #[error("the snapshot is inconsistent: {0}")]
    Inconsistent(String),
}

impl EpisodeSnapshot {
    /// Bump when the fields or their meaning change.
    pub const FORMAT: u32 = 1;

    /// The bincode bytes of the snapshot.
    pub fn encode(&self) -> Vec<u8> {
        // Plain data with no maps or limits: encoding into a Vec cannot fail.
        bincode::serde::encode_to_vec(self, bincode::config::standard()).unwrap_or_default()
    }

    /// The snapshot `bytes` encode, every byte used, of this [`Self::FORMAT`].
    pub fn decode(bytes: &[u8]) -> Result<Self, SnapshotError> {
        let snapshot: Self = decode_whole(bytes)?;
        if snapshot.format != Self::FORMAT {
            return Err(SnapshotError::Format {
                found: snapshot.format,
                expected: Self::FORMAT,
            });
        }
        Ok(snapshot)
    }

    /// Whether this snapshot can describe an episode of `env`: the environment and every length.
    pub fn check(&self, env: EnvId) -> Result<(), SnapshotError> {
        if self.env != env {
            return Err(SnapshotError::WrongEnv {
                found: self.env,
                expected: env,
            });
        }
        let act_dim = env.act_dim();
        if self.obs.len() != env.obs_dim()
            || self.episode_actions.len() != self.episode_length as usize * act_dim
        {
            return Err(SnapshotError::Inconsistent(format!(
                "{} observation entries and {} action entries for an episode of {} steps (obs_dim {}, act_dim {act_dim})",
                self.obs.len(),
                self.episode_actions.len(),
                self.episode_length,
                env.obs_dim()
            )));
        }
        Ok(())
    }
}

/// The snapshots of an actor's lanes (its environments), in lane order, as one message.
///
/// NOTE: one lane encodes as a plain [`EpisodeSnapshot`] (format 1), so a one-environment
/// actor's snapshot, and the checkpoints that keep it, are byte for byte what they were before
/// actors had lanes; two or more as [`LANES_FORMAT`], a list of them.
pub fn encode_lanes(lanes: &[EpisodeSnapshot]) -> Vec<u8> {
    match lanes {
        [one] => one.encode(),
        _ => bincode::serde::encode_to_vec((LANES_FORMAT, lanes), bincode::config::standard())
            .unwrap_or_default(),
    }
}

/// `bytes` as one `T`, every byte used.
fn decode_whole<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, SnapshotError> {
    let (value, read): (T, usize) =
        bincode::serde::decode_from_slice(bytes, bincode::config::standard())
            .map_err(|e| SnapshotError::Malformed(e.to_string()))?;
    if read != bytes.len() {
        return Err(SnapshotError::Malformed(format!(
            "{} trailing bytes",
            bytes.len() - read
        )));
    }
    Ok(value)
}

/// Format tag of a multi-lane snapshot; a single lane is an [`EpisodeSnapshot`].
pub const LANES_FORMAT: u32 = 2;

/// The lanes [`encode_lanes`] wrote.
pub fn decode_lanes(bytes: &[u8]) -> Result<Vec<EpisodeSnapshot>, SnapshotError> {
    let (format, _): (u32, usize) = bincode::decode_from_slice(bytes, bincode::config::standard())
        .map_err(|e| SnapshotError::Malformed(e.to_string()))?;
    if format != LANES_FORMAT {
        return EpisodeSnapshot::decode(bytes).map(|one| vec![one]);
    }
    let (_, lanes): (u32, Vec<EpisodeSnapshot>) = decode_whole(bytes)?;
    if let Some(lane) = lanes.iter().find(|l| l.format != EpisodeSnapshot::FORMAT) {
        return Err(SnapshotError::Format {
            found: lane.format,
            expected: EpisodeSnapshot::FORMAT,
        });
    }
    Ok(lanes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snapshot(env: EnvId, steps: u32) -> EpisodeSnapshot {
        let rng = RngState {
            state: [1, 2],
            spare_normal: Some(0.5f64.to_bits()),
        };
        EpisodeSnapshot {
            format: EpisodeSnapshot::FORMAT,
            env,
            rng,
            episode_rng: RngState {
                spare_normal: None,
                ..rng
            },
            episode_actions: vec![0.25; steps as usize * env.act_dim()],
            episode_return: 12.5,
            episode_length: steps,
            obs: vec![0.1; env.obs_dim()],
        }
    }

    #[test]
    fn snapshot_round_trips() {
        let good = snapshot(EnvId::Ant, 7);
        assert_eq!(EpisodeSnapshot::decode(&good.encode()), Ok(good.clone()));
        assert_eq!(good.check(EnvId::Ant), Ok(()));
    }

    /// Invariant: bytes that are not a snapshot of this format, or a snapshot that does not fit
    /// the environment, are refused with the reason.
    #[test]
    fn bad_snapshots_are_refused() {
        let good = snapshot(EnvId::Ant, 7);
        let bytes = good.encode();
        let err = EpisodeSnapshot::decode(&bytes[..bytes.len() - 3]).unwrap_err();
        assert!(matches!(err, SnapshotError::Malformed(_)), "{err}");
        let mut longer = bytes.clone();
        longer.push(0);
        let err = EpisodeSnapshot::decode(&longer).unwrap_err();
        assert!(matches!(err, SnapshotError::Malformed(_)), "{err}");
        let future = EpisodeSnapshot {
            format: EpisodeSnapshot::FORMAT + 1,
            ..good.clone()
        };
        let err = EpisodeSnapshot::decode(&future.encode()).unwrap_err();
        assert!(matches!(err, SnapshotError::Format { .. }), "{err}");

        let err = good.check(EnvId::PendulumSwingup).unwrap_err();
        assert!(matches!(err, SnapshotError::WrongEnv { .. }), "{err}");
        let mut short = good.clone();
        short.episode_actions.pop();
        let err = short.check(EnvId::Ant).unwrap_err();
        assert!(matches!(err, SnapshotError::Inconsistent(_)), "{err}");
    }

    /// Invariant: one lane encodes exactly as a plain snapshot (older checkpoints stay
    /// readable, single-environment ones unchanged), several round-trip in order, and garbage
    /// is refused.
    #[test]
    fn lanes_round_trip_and_one_lane_is_a_plain_snapshot() {
        let one = snapshot(EnvId::Ant, 3);
        assert_eq!(encode_lanes(std::slice::from_ref(&one)), one.encode());
        assert_eq!(decode_lanes(&one.encode()), Ok(vec![one.clone()]));
        let lanes = vec![one, snapshot(EnvId::Ant, 5), snapshot(EnvId::Ant, 0)];
        let bytes = encode_lanes(&lanes);
        assert_eq!(decode_lanes(&bytes), Ok(lanes));
        let err = decode_lanes(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(matches!(err, SnapshotError::Malformed(_)), "{err}");
        assert!(decode_lanes(&[]).is_err());
    }

    /// Invariant: the longest episode's snapshot fits a control message.
    #[test]
    fn full_episode_snapshot_fits_a_control_message() {
        let message = crate::ActorMessage::Snapshot {
            actor_id: 63,
            incarnation: u32::MAX,
            node_id: u128::MAX,
            batch: u64::MAX,
            state: snapshot(EnvId::Ant, 1000).encode(),
        };
        assert!(message.encode().is_ok());
    }
}
