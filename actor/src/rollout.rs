//! Collecting T steps with one policy version, written straight into the sections of a
//! (shared-memory) rollout payload.

use crate::env::Env;
use crate::normalize::normalize_obs;
use crate::policy::PolicyRunner;
use crate::rng::Rng;
use protocol::RolloutViewMut;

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
}

impl Collector {
    pub fn new(mut env: Box<dyn Env>, mut rng: Rng) -> Self {
        let id = env.id();
        let mut obs = vec![0.0; id.obs_dim()];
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
        }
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
                self.env.reset(&mut self.rng, &mut self.obs);
            } else {
                std::mem::swap(&mut self.obs, &mut self.next_obs);
            }
        }
        Ok(summary)
    }
}
