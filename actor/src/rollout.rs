//! Collecting T steps with one policy version, written straight into the sections of a
//! (shared-memory) rollout payload.

use crate::env::Env;
use crate::normalize::normalize_obs;
use crate::policy::PolicyRunner;
use crate::rng::Rng;
use protocol::{EnvId, RolloutViewMut};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How observations are normalized for the policy (the learner's statistics of this version).
#[derive(Debug, Clone)]
pub struct ObsNormalization {
    pub enabled: bool,
    pub mean: Vec<f32>,
    pub var: Vec<f32>,
    pub eps: f32,
    pub clip: f32,
}

impl ObsNormalization {
    pub fn apply(&self, raw: &[f32], out: &mut [f32]) {
        if self.enabled {
            normalize_obs(raw, &self.mean, &self.var, self.eps, self.clip, out);
        } else {
            out.copy_from_slice(raw);
        }
    }
}

/// Totals of one collected batch.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BatchSummary {
    pub episodes_finished: u32,
    pub non_finite_steps: u32,
}

/// One environment and the episode in progress; persists across batches (an episode may span
/// several).
pub struct Collector {
    env: Box<dyn Env>,
    rng: Rng,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    obs_norm: Vec<f32>,
    action: Vec<f32>,
    mean: Vec<f32>,
    episode_return: f64,
    episode_length: u32,
    /// The RNG as it was just before this episode's reset: with the actions below, all it takes
    /// to rebuild the episode (see [`CollectorSnapshot`]).
    episode_rng: Rng,
    /// Every action applied in this episode so far, `act_dim` each.
    episode_actions: Vec<f32>,
}

/// What a collector needs to continue in another process exactly where it stopped: its RNG, its
/// accumulators, and the episode in progress as its reset draw and its actions.
///
/// NOTE: the episode is replayed rather than the simulator serialized. An env's episode is a
/// pure function of the reset's draws and the actions (each reset builds a fresh world), so the
/// replay rebuilds every piece of rapier's state, contact warm-starts included, with nothing
/// to keep in sync with rapier's internals; at most one episode (1000 steps) is replayed, and
/// the replayed observation and return are checked bit for bit against the recorded ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectorSnapshot {
    pub format: u32,
    pub env: EnvId,
    /// The stream the next batch continues with.
    pub rng: Rng,
    pub episode_rng: Rng,
    pub episode_actions: Vec<f32>,
    pub episode_return: f64,
    pub episode_length: u32,
    /// The observation the next step acts on, to check the replay against.
    pub obs: Vec<f32>,
}

/// Why a snapshot cannot be continued.
#[derive(Debug, Error, PartialEq)]
pub enum RestoreError {
    #[error("not a valid episode snapshot: {0}")]
    Malformed(String),
    #[error("the snapshot is of format {found}; this actor reads format {expected}")]
    Format { found: u32, expected: u32 },
    #[error("the snapshot is of environment {found}, this actor runs {expected}")]
    WrongEnv { found: EnvId, expected: EnvId },
    #[error("the snapshot is inconsistent: {0}")]
    Inconsistent(String),
    /// The replay did not reproduce the recorded episode: another build or platform.
    #[error("replaying the episode did not reproduce it ({0}); was the snapshot written by another build?")]
    Diverged(String),
}

impl CollectorSnapshot {
    /// Bump when the fields or their meaning change.
    pub const FORMAT: u32 = 1;

    pub fn encode(&self) -> Vec<u8> {
        // Plain data with no maps or limits: encoding into a Vec cannot fail.
        bincode::serde::encode_to_vec(self, bincode::config::standard()).unwrap_or_default()
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, RestoreError> {
        let (snapshot, read): (Self, usize) =
            bincode::serde::decode_from_slice(bytes, bincode::config::standard())
                .map_err(|e| RestoreError::Malformed(e.to_string()))?;
        if read != bytes.len() {
            return Err(RestoreError::Malformed(format!(
                "{} trailing bytes",
                bytes.len() - read
            )));
        }
        if snapshot.format != Self::FORMAT {
            return Err(RestoreError::Format {
                found: snapshot.format,
                expected: Self::FORMAT,
            });
        }
        Ok(snapshot)
    }
}

impl Collector {
    pub fn new(mut env: Box<dyn Env>, mut rng: Rng) -> Self {
        let id = env.id();
        let mut obs = vec![0.0; id.obs_dim()];
        let episode_rng = rng.clone();
        env.reset(&mut rng, &mut obs);
        Self {
            env,
            rng,
            next_obs: obs.clone(),
            obs_norm: obs.clone(),
            obs,
            action: vec![0.0; id.act_dim()],
            mean: vec![0.0; id.act_dim()],
            episode_return: 0.0,
            episode_length: 0,
            episode_rng,
            episode_actions: Vec::new(),
        }
    }

    /// The state to continue from elsewhere with [`Collector::restore`].
    pub fn snapshot(&self) -> CollectorSnapshot {
        CollectorSnapshot {
            format: CollectorSnapshot::FORMAT,
            env: self.env.id(),
            rng: self.rng.clone(),
            episode_rng: self.episode_rng.clone(),
            episode_actions: self.episode_actions.clone(),
            episode_return: self.episode_return,
            episode_length: self.episode_length,
            obs: self.obs.clone(),
        }
    }

    /// A collector that continues exactly where the one that wrote `snapshot` stopped: the
    /// episode is replayed in `env` (a fresh one) and checked against the recorded state.
    pub fn restore(env: Box<dyn Env>, snapshot: &CollectorSnapshot) -> Result<Self, RestoreError> {
        let id = env.id();
        if snapshot.env != id {
            return Err(RestoreError::WrongEnv {
                found: snapshot.env,
                expected: id,
            });
        }
        let act_dim = id.act_dim();
        if snapshot.obs.len() != id.obs_dim()
            || snapshot.episode_actions.len() != snapshot.episode_length as usize * act_dim
        {
            return Err(RestoreError::Inconsistent(format!(
                "{} observation entries and {} action entries for an episode of {} steps (obs_dim {}, act_dim {act_dim})",
                snapshot.obs.len(),
                snapshot.episode_actions.len(),
                snapshot.episode_length,
                id.obs_dim()
            )));
        }
        let mut collector = Self::new(env, snapshot.episode_rng.clone());
        for (step, action) in snapshot.episode_actions.chunks_exact(act_dim).enumerate() {
            let result = collector.env.step(action, &mut collector.next_obs);
            if result.terminated || result.truncated {
                return Err(RestoreError::Diverged(format!(
                    "the episode ended at step {} of {}",
                    step + 1,
                    snapshot.episode_length
                )));
            }
            collector.episode_return += f64::from(result.reward);
            std::mem::swap(&mut collector.obs, &mut collector.next_obs);
        }
        let same_obs = collector
            .obs
            .iter()
            .zip(&snapshot.obs)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if !same_obs || collector.episode_return.to_bits() != snapshot.episode_return.to_bits() {
            return Err(RestoreError::Diverged(format!(
                "after {} steps: return {} instead of {}, observation {}",
                snapshot.episode_length,
                collector.episode_return,
                snapshot.episode_return,
                if same_obs { "equal" } else { "different" }
            )));
        }
        collector.episode_length = snapshot.episode_length;
        collector
            .episode_actions
            .extend_from_slice(&snapshot.episode_actions);
        collector.rng = snapshot.rng.clone();
        Ok(collector)
    }

    /// Steps taken in the episode in progress.
    pub fn episode_length(&self) -> u32 {
        self.episode_length
    }

    /// Step T times (T = `out.log_probs.len()`), filling every section of `out`.
    pub fn collect(
        &mut self,
        policy: &PolicyRunner,
        norm: &ObsNormalization,
        out: RolloutViewMut<'_>,
    ) -> candle_core::Result<BatchSummary> {
        let steps = out.log_probs.len();
        let d = self.obs.len();
        let a = self.action.len();
        let mut summary = BatchSummary::default();
        out.final_obs.fill(0.0);
        for t in 0..steps {
            out.obs[t * d..(t + 1) * d].copy_from_slice(&self.obs);
            norm.apply(&self.obs, &mut self.obs_norm);
            let decision = policy.act(
                &self.obs_norm,
                &mut self.rng,
                &mut self.action,
                &mut self.mean,
            )?;
            out.actions[t * a..(t + 1) * a].copy_from_slice(&self.action);
            out.log_probs[t] = decision.log_prob;
            out.values[t] = decision.value;

            let step = self.env.step(&self.action, &mut self.next_obs);
            self.episode_actions.extend_from_slice(&self.action);
            out.rewards[t] = step.reward;
            out.terminated[t] = f32::from(u8::from(step.terminated));
            out.truncated[t] = f32::from(u8::from(step.truncated && !step.terminated));
            summary.non_finite_steps += u32::from(step.non_finite);
            self.episode_return += f64::from(step.reward);
            self.episode_length += 1;

            let ended = step.terminated || step.truncated;
            if (step.truncated && !step.terminated) || t + 1 == steps {
                out.final_obs[t * d..(t + 1) * d].copy_from_slice(&self.next_obs);
            }
            if ended {
                let k = summary.episodes_finished as usize;
                out.episode_returns[k] = self.episode_return as f32;
                out.episode_lengths[k] = self.episode_length as f32;
                summary.episodes_finished += 1;
                self.episode_return = 0.0;
                self.episode_length = 0;
                self.episode_actions.clear();
                self.episode_rng.clone_from(&self.rng);
                self.env.reset(&mut self.rng, &mut self.obs);
            } else {
                std::mem::swap(&mut self.obs, &mut self.next_obs);
            }
        }
        Ok(summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env;
    use crate::policy::ActorCritic;
    use candle_core::Device;
    use protocol::{ParamLayout, RolloutLayout};

    const STEPS: usize = 600;

    fn policy(id: EnvId) -> PolicyRunner {
        let layout = ParamLayout::new(id.obs_dim(), id.act_dim(), &[64, 64]);
        let mut rng = Rng::new(99);
        let flat: Vec<f32> = (0..layout.total_len())
            .map(|_| (0.3 * rng.normal()) as f32)
            .collect();
        let model = ActorCritic::from_flat(&layout, &flat, false, &Device::Cpu).unwrap();
        PolicyRunner::new(model, id.obs_dim()).unwrap()
    }

    fn no_norm(id: EnvId) -> ObsNormalization {
        ObsNormalization {
            enabled: false,
            mean: vec![0.0; id.obs_dim()],
            var: vec![1.0; id.obs_dim()],
            eps: 1e-8,
            clip: 10.0,
        }
    }

    fn batch(collector: &mut Collector, runner: &PolicyRunner, id: EnvId) -> (Vec<f32>, u32) {
        let layout = RolloutLayout::new(id, STEPS);
        let mut payload = vec![0.0; layout.len()];
        let summary = collector
            .collect(runner, &no_norm(id), layout.view_mut(&mut payload).unwrap())
            .unwrap();
        (payload, summary.episodes_finished)
    }

    fn bits(values: &[f32]) -> Vec<u32> {
        values.iter().map(|v| v.to_bits()).collect()
    }

    /// Invariant: a collector restored from a snapshot (encoded and decoded, in a fresh env)
    /// produces bit for bit the batches the original produces next, even when the snapshot
    /// falls mid-episode after earlier episodes ended (so nothing of an ended episode may
    /// linger in the simulator).
    #[test]
    fn restored_collector_continues_identically() {
        for id in EnvId::ALL {
            let runner = policy(id);
            let mut original = Collector::new(env::make(id), Rng::new(5));
            let mut ended = 0;
            let mut batches = 0;
            while ended == 0 || original.episode_length() == 0 {
                ended += batch(&mut original, &runner, id).1;
                batches += 1;
                assert!(batches < 10, "{id}: no episode ended in {batches} batches");
            }
            let bytes = original.snapshot().encode();
            let snapshot = CollectorSnapshot::decode(&bytes).unwrap();
            assert_eq!(snapshot.episode_length, original.episode_length());
            let mut restored = Collector::restore(env::make(id), &snapshot).unwrap();
            for k in 0..2 {
                let (a, _) = batch(&mut original, &runner, id);
                let (b, _) = batch(&mut restored, &runner, id);
                assert_eq!(
                    bits(&a),
                    bits(&b),
                    "{id}: batch {k} after the restore differs"
                );
            }
            assert_eq!(original.snapshot(), restored.snapshot());
        }
    }

    /// Invariant: a snapshot that does not describe a reachable state of this env is refused
    /// with the reason, never continued from.
    #[test]
    fn bad_snapshots_are_refused() {
        let id = EnvId::Ant;
        let runner = policy(id);
        let mut collector = Collector::new(env::make(id), Rng::new(6));
        while collector.episode_length() < 20 {
            batch(&mut collector, &runner, id);
        }
        let good = collector.snapshot();
        assert!(Collector::restore(env::make(id), &good).is_ok());

        let mut tampered = good.clone();
        // Flipped to the other end of the range, so it differs even after the env's clipping.
        let applied = tampered.episode_actions[3].clamp(-1.0, 1.0);
        tampered.episode_actions[3] = if applied > 0.0 { -1.0 } else { 1.0 };
        let err = Collector::restore(env::make(id), &tampered).err().unwrap();
        assert!(matches!(err, RestoreError::Diverged(_)), "{err}");

        let mut rng_moved = good.clone();
        rng_moved.episode_rng = Rng::new(7);
        let err = Collector::restore(env::make(id), &rng_moved).err().unwrap();
        assert!(matches!(err, RestoreError::Diverged(_)), "{err}");

        let mut short = good.clone();
        short.episode_actions.pop();
        let err = Collector::restore(env::make(id), &short).err().unwrap();
        assert!(matches!(err, RestoreError::Inconsistent(_)), "{err}");

        let err = Collector::restore(env::make(EnvId::PendulumSwingup), &good)
            .err()
            .unwrap();
        assert!(matches!(err, RestoreError::WrongEnv { .. }), "{err}");

        let bytes = good.encode();
        let err = CollectorSnapshot::decode(&bytes[..bytes.len() - 3]).unwrap_err();
        assert!(matches!(err, RestoreError::Malformed(_)), "{err}");
        let mut future = good.clone();
        future.format = CollectorSnapshot::FORMAT + 1;
        let err = CollectorSnapshot::decode(&future.encode()).unwrap_err();
        assert!(matches!(err, RestoreError::Format { .. }), "{err}");
    }

    /// Invariant: the longest episode's snapshot fits a control message.
    #[test]
    fn full_episode_snapshot_fits_a_control_message() {
        let id = EnvId::Ant;
        let mut snapshot = Collector::new(env::make(id), Rng::new(1)).snapshot();
        snapshot.episode_length = 1000;
        snapshot.episode_actions = vec![0.5; 1000 * id.act_dim()];
        let message = protocol::ActorMessage::Snapshot {
            actor_id: 63,
            incarnation: u32::MAX,
            node_id: u128::MAX,
            policy_version: u64::MAX,
            state: snapshot.encode(),
        };
        assert!(message.encode().is_ok());
    }
}
