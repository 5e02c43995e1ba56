//! Collecting T steps with one policy version, written straight into the sections of a
//! (shared-memory) rollout payload.

use envs::Env;
use model::normalize::ObsNormalization;
use model::policy::PolicyRunner;
use protocol::snapshot::{EpisodeSnapshot, RngState, SnapshotError};
use protocol::RolloutViewMut;
use rng::Rng;
use thiserror::Error;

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
    /// to rebuild the episode (see [`EpisodeSnapshot`]).
    episode_rng: Rng,
    /// Every action applied in this episode so far, `act_dim` each.
    episode_actions: Vec<f32>,
}

/// Why a collector cannot continue from a snapshot.
#[derive(Debug, Error, PartialEq)]
pub enum RestoreError {
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    /// The replay did not reproduce the recorded episode: another build or platform.
    #[error("replaying the episode did not reproduce it ({0}); was the snapshot written by another build?")]
    Diverged(String),
}

fn rng_state(rng: &Rng) -> RngState {
    let (state, spare_normal) = rng.to_parts();
    RngState {
        state,
        spare_normal,
    }
}

fn rng_from(state: &RngState) -> Rng {
    Rng::from_parts(state.state, state.spare_normal)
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
    pub fn snapshot(&self) -> EpisodeSnapshot {
        EpisodeSnapshot {
            format: EpisodeSnapshot::FORMAT,
            env: self.env.id(),
            rng: rng_state(&self.rng),
            episode_rng: rng_state(&self.episode_rng),
            episode_actions: self.episode_actions.clone(),
            episode_return: self.episode_return,
            episode_length: self.episode_length,
            obs: self.obs.clone(),
        }
    }

    /// A collector that continues exactly where the one that wrote `snapshot` stopped: the
    /// episode is replayed in `env` (a fresh one) and checked against the recorded state.
    pub fn restore(env: Box<dyn Env>, snapshot: &EpisodeSnapshot) -> Result<Self, RestoreError> {
        let id = env.id();
        snapshot.check(id)?;
        let act_dim = id.act_dim();
        let mut collector = Self::new(env, rng_from(&snapshot.episode_rng));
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
        collector.rng = rng_from(&snapshot.rng);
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
    use candle_core::Device;
    use model::policy::ActorCritic;
    use protocol::{EnvId, ParamLayout, RolloutLayout};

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
            let mut original = Collector::new(envs::make(id), Rng::new(5));
            let mut ended = 0;
            let mut batches = 0;
            while ended == 0 || original.episode_length() == 0 {
                ended += batch(&mut original, &runner, id).1;
                batches += 1;
                assert!(batches < 10, "{id}: no episode ended in {batches} batches");
            }
            let bytes = original.snapshot().encode();
            let snapshot = EpisodeSnapshot::decode(&bytes).unwrap();
            assert_eq!(snapshot.episode_length, original.episode_length());
            let mut restored = Collector::restore(envs::make(id), &snapshot).unwrap();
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
        let mut collector = Collector::new(envs::make(id), Rng::new(6));
        while collector.episode_length() < 20 {
            batch(&mut collector, &runner, id);
        }
        let good = collector.snapshot();
        assert!(Collector::restore(envs::make(id), &good).is_ok());

        let mut tampered = good.clone();
        // Flipped to the other end of the range, so it differs even after the env's clipping.
        let applied = tampered.episode_actions[3].clamp(-1.0, 1.0);
        tampered.episode_actions[3] = if applied > 0.0 { -1.0 } else { 1.0 };
        let err = Collector::restore(envs::make(id), &tampered).err().unwrap();
        assert!(matches!(err, RestoreError::Diverged(_)), "{err}");

        let mut rng_moved = good.clone();
        rng_moved.episode_rng = rng_state(&Rng::new(7));
        let err = Collector::restore(envs::make(id), &rng_moved)
            .err()
            .unwrap();
        assert!(matches!(err, RestoreError::Diverged(_)), "{err}");

        let mut short = good.clone();
        short.episode_actions.pop();
        let err = Collector::restore(envs::make(id), &short).err().unwrap();
        assert!(
            matches!(err, RestoreError::Snapshot(SnapshotError::Inconsistent(_))),
            "{err}"
        );

        let err = Collector::restore(envs::make(EnvId::PendulumSwingup), &good)
            .err()
            .unwrap();
        assert!(
            matches!(err, RestoreError::Snapshot(SnapshotError::WrongEnv { .. })),
            "{err}"
        );
    }
}
