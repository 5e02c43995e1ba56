//! Episode snapshots across a checkpoint: each actor's snapshot of the batch the learner trained
//! on is kept; after a resume each usable one is handed to the first process admitted under its
//! id, so the actor continues its episode exactly.

use super::Fleet;
use protocol::snapshot::decode_lanes;
use protocol::EnvId;
use tracing::warn;

impl Fleet {
    /// Hand `snapshots[id]` to the first process admitted as actor `id`, to continue from when
    /// collecting batch `batch`.
    pub fn hand_out_on_admission(&mut self, batch: u64, snapshots: Vec<Option<Vec<u8>>>) {
        self.restore_batch = batch;
        self.pending_restores = snapshots;
    }

    /// Each actor's snapshot taken right after its batch `batch`, which the process with node
    /// id `nodes[id]` produced; `None` where that snapshot did not arrive.
    pub fn take_snapshots(&mut self, batch: u64, nodes: &[u128]) -> Vec<Option<Vec<u8>>> {
        (0..self.run.actors as u32)
            .map(|id| {
                self.snapshots
                    .remove(&id)
                    .filter(|s| s.batch == batch && nodes.get(id as usize) == Some(&s.node_id))
                    .map(|s| s.state)
            })
            .collect()
    }
}

/// The checkpoint's snapshots that a resumed actor can continue from, by actor id. An actor
/// without a usable one starts a fresh episode, and the log says so (the run then departs from
/// an uninterrupted one).
pub fn usable_snapshots(env: EnvId, snapshots: &[Option<Vec<u8>>]) -> Vec<Option<Vec<u8>>> {
    snapshots
        .iter()
        .enumerate()
        .map(|(id, snapshot)| {
            let Some(bytes) = snapshot else {
                warn!(actor = id, "the checkpoint has no episode snapshot; the actor starts a fresh episode");
                return None;
            };
            let checked = decode_lanes(bytes)
                .and_then(|lanes| lanes.iter().try_for_each(|lane| lane.check(env)));
            match checked {
                Ok(()) => Some(bytes.clone()),
                Err(e) => {
                    warn!(actor = id, "the checkpoint's episode snapshot is unusable ({e}); the actor starts a fresh episode");
                    None
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::snapshot::{encode_lanes, RngState};
    use protocol::EpisodeSnapshot;

    fn snapshot_bytes(env: EnvId, seed: u64) -> Vec<u8> {
        snapshot(env, seed).encode()
    }

    fn snapshot(env: EnvId, seed: u64) -> EpisodeSnapshot {
        let rng = RngState {
            state: [seed, 1],
            spare_normal: None,
        };
        EpisodeSnapshot {
            format: EpisodeSnapshot::FORMAT,
            env,
            rng,
            episode_rng: rng,
            episode_actions: vec![0.5; 3 * env.act_dim()],
            episode_return: 1.5,
            episode_length: 3,
            obs: vec![0.0; env.obs_dim()],
        }
    }

    /// Invariant: a resumed run hands each actor exactly its own usable snapshot; a garbled,
    /// foreign-environment or missing one makes that actor start fresh instead of failing the
    /// resume.
    #[test]
    fn only_usable_snapshots_are_handed_out() {
        let good = snapshot_bytes(EnvId::PendulumSwingup, 1);
        let other = snapshot_bytes(EnvId::PendulumSwingup, 2);
        let lanes = encode_lanes(&[
            snapshot(EnvId::PendulumSwingup, 3),
            snapshot(EnvId::PendulumSwingup, 4),
        ]);
        let one_foreign_lane =
            encode_lanes(&[snapshot(EnvId::PendulumSwingup, 3), snapshot(EnvId::Ant, 4)]);
        let snapshots = vec![
            Some(good.clone()),
            Some(b"garbage".to_vec()),
            None,
            Some(snapshot_bytes(EnvId::Ant, 1)),
            Some(other.clone()),
            Some(lanes.clone()),
            Some(one_foreign_lane),
        ];
        let usable = usable_snapshots(EnvId::PendulumSwingup, &snapshots);
        assert_eq!(
            usable,
            vec![Some(good), None, None, None, Some(other), Some(lanes), None]
        );
    }
}
