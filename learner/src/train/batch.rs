//! Turning the N rollouts of one iteration into a training batch: normalized inputs, scaled
//! rewards, bootstrap values, advantages and returns.
//!
//! Order matters (PPO.md, "Normalization across actors"): the batch was collected with the
//! statistics of version v, so it is normalized with exactly those; only afterwards are the
//! statistics updated from its raw observations, and the result travels with version v+1.
//! Under pipelined collection the learner's statistics are a version ahead of the batch's, so
//! the caller passes the statistics the batch was collected with: the observations the update
//! reads must be the ones the recorded log-probabilities were computed from.

use crate::config::AdvantageKind;
use crate::ppo::math::{gae, rewards_to_go_advantages};
use candle_core::{Device, Result, Tensor};
use model::normalize::{normalize_obs, RewardScaler, RunningMeanStd};
use model::policy::ActorCritic;
use protocol::{RolloutLayout, RolloutView};

/// The learner-owned normalizer statistics.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalizers {
    pub normalize_obs: bool,
    pub normalize_reward: bool,
    pub obs_clip: f32,
    pub eps: f32,
    pub obs: RunningMeanStd,
    /// One return stream per actor.
    pub reward: RewardScaler,
}

impl Normalizers {
    pub fn obs_mean_var(&self) -> (Vec<f32>, Vec<f32>) {
        (self.obs.mean_f32(), self.obs.var_f32())
    }
}

/// One iteration's training data, flattened over actors and steps (N·T rows).
#[derive(Debug, Clone)]
pub struct TrainingBatch {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub old_log_probs: Vec<f32>,
    pub old_values: Vec<f32>,
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
    pub rows: usize,
}

/// What a batch was collected with: its policy's input normalization, and the networks whose
/// values it carries (under pipelined collection both are one update older than the learner's).
#[derive(Debug, Clone, Copy)]
pub struct CollectedWith<'a> {
    pub obs_mean: &'a [f32],
    pub obs_var: &'a [f32],
    pub model: &'a ActorCritic,
}

/// Build the batch from the N rollouts (in actor order), normalizing observations with the
/// statistics they were `collected_with` and bootstrapping with the critic they were collected
/// with (so every value in an advantage is the same network's), then update the normalizers.
/// Advantages are estimated as `advantage` says (PPO.md: GAE(λ) with `gae_lambda`, or the
/// study's rewards-to-go), discounted by `gamma`.
/// An actor's E lanes are E separate streams of T/E steps (each with its own episodes,
/// bootstrap and reward-scaling state), in lane order: the batch reads as N·E one-environment
/// actors.
pub fn assemble(
    rollouts: &[(RolloutLayout, Vec<f32>)],
    norms: &mut Normalizers,
    collected_with: CollectedWith<'_>,
    gamma: f32,
    advantage: AdvantageKind,
    gae_lambda: f32,
) -> Result<TrainingBatch> {
    let actor_views: Vec<RolloutView<'_>> = rollouts
        .iter()
        .map(|(layout, payload)| {
            layout
                .view(payload)
                .map_err(|e| candle_core::Error::Msg(e.to_string()))
        })
        .collect::<Result<_>>()?;
    let views: Vec<RolloutView<'_>> = rollouts
        .iter()
        .zip(&actor_views)
        .flat_map(|((layout, _), view)| (0..layout.envs).map(|k| view.lane(layout, k)))
        .collect();
    let Some((layout, _)) = rollouts.first() else {
        candle_core::bail!("no rollouts to assemble")
    };
    let (d, t_len) = (layout.obs_dim, layout.lane_steps());
    let CollectedWith {
        obs_mean: mean,
        obs_var: var,
        model,
    } = collected_with;
    let normalize = |raw: &[f32]| -> Vec<f32> {
        let mut out = vec![0.0; raw.len()];
        if norms.normalize_obs {
            normalize_obs(raw, mean, var, norms.eps, norms.obs_clip, &mut out);
        } else {
            out.copy_from_slice(raw);
        }
        out
    };

    // Rewards, scaled step by step across actors in lockstep, as VecNormalize does.
    let n = views.len();
    let mut scaled: Vec<Vec<f32>> = vec![vec![0.0; t_len]; n];
    if norms.normalize_reward {
        let (mut step_rewards, mut step_dones, mut step_scaled) =
            (vec![0.0; n], vec![false; n], vec![0.0; n]);
        for t in 0..t_len {
            for (i, v) in views.iter().enumerate() {
                step_rewards[i] = v.rewards[t];
                step_dones[i] = v.terminated[t] == 1.0 || v.truncated[t] == 1.0;
            }
            norms
                .reward
                .step(&step_rewards, &step_dones, &mut step_scaled);
            for (actor, value) in scaled.iter_mut().zip(&step_scaled) {
                actor[t] = *value;
            }
        }
    } else {
        for (i, v) in views.iter().enumerate() {
            scaled[i].copy_from_slice(v.rewards);
        }
    }

    let mut batch = TrainingBatch {
        obs: Vec::with_capacity(n * t_len * d),
        actions: Vec::new(),
        old_log_probs: Vec::new(),
        old_values: Vec::new(),
        advantages: Vec::new(),
        returns: Vec::new(),
        rows: n * t_len,
    };
    for (i, v) in views.iter().enumerate() {
        let terminated: Vec<bool> = v.terminated.iter().map(|f| *f == 1.0).collect();
        let truncated: Vec<bool> = v.truncated.iter().map(|f| *f == 1.0).collect();
        // V(s_{t+1}): the next row's value inside an episode; V(final observation) where the
        // time limit cut it and at the batch's last step, computed here in one batched forward.
        let bootstrap_rows: Vec<usize> = (0..t_len)
            .filter(|&t| truncated[t] || t + 1 == t_len)
            .collect();
        let mut final_obs = Vec::with_capacity(bootstrap_rows.len() * d);
        for &t in &bootstrap_rows {
            final_obs.extend_from_slice(&v.final_obs[t * d..(t + 1) * d]);
        }
        let final_input = Tensor::from_vec(
            normalize(&final_obs),
            (bootstrap_rows.len(), d),
            &Device::Cpu,
        )?;
        let final_values = model.value(&final_input)?.to_vec1::<f32>()?;
        let mut next_values: Vec<f32> = (0..t_len)
            .map(|t| if t + 1 < t_len { v.values[t + 1] } else { 0.0 })
            .collect();
        for (&t, value) in bootstrap_rows.iter().zip(&final_values) {
            next_values[t] = *value;
        }
        let (advantages, returns) = match advantage {
            AdvantageKind::Gae => gae(
                &scaled[i],
                v.values,
                &next_values,
                &terminated,
                &truncated,
                gamma,
                gae_lambda,
            ),
            AdvantageKind::RewardsToGo => rewards_to_go_advantages(
                &scaled[i],
                v.values,
                &next_values,
                &terminated,
                &truncated,
                gamma,
            ),
        };
        batch.obs.extend(normalize(v.obs));
        batch.actions.extend_from_slice(v.actions);
        batch.old_log_probs.extend_from_slice(v.log_probs);
        batch.old_values.extend_from_slice(v.values);
        batch.advantages.extend(advantages);
        batch.returns.extend(returns);
    }
    for v in &actor_views {
        norms.obs.update(v.obs);
    }
    Ok(batch)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the batch's observations, and the bootstrap states its values come from, are
    /// normalized with the statistics the batch was collected with, not the learner's newer ones
    /// (under pipelined collection the two differ by a batch), and the bootstrap values are the
    /// collecting critic's, not the learner's newer one; the learner's statistics then take in
    /// the batch's raw observations.
    #[test]
    fn batches_are_assembled_with_what_they_were_collected_with() {
        let (config, layout, mut state) = crate::train::state::default_fresh();
        let env = config.run().env;
        let (d, steps) = (env.obs_dim(), 8);
        // The learner has already seen another batch: its statistics are not the collector's.
        state
            .norms
            .obs
            .update(&(0..4 * d).map(|i| (i % 7) as f32 - 3.0).collect::<Vec<_>>());
        let learner_mean_var = state.norms.obs_mean_var();
        let count_before = state.norms.obs.count;

        let rollout = RolloutLayout::new(env, steps);
        let mut payload = vec![0.0; rollout.len()];
        let view = rollout.view_mut(&mut payload).unwrap();
        for (i, x) in view.obs.iter_mut().enumerate() {
            *x = (i % 5) as f32 * 0.4 - 0.8;
        }
        for (i, x) in view.final_obs[(steps - 1) * d..].iter_mut().enumerate() {
            *x = i as f32 * 0.3 - 1.0;
        }
        let raw_obs = rollout.view(&payload).unwrap().obs.to_vec();
        let raw_final = rollout.view(&payload).unwrap().final_obs[(steps - 1) * d..].to_vec();
        let (obs_mean, obs_var) = (vec![0.5; d], vec![4.0; d]);
        let tanh_mean = config.ppo().tanh_mean;
        let learner_model = state.learner.model(tanh_mean).unwrap();
        // The collector's networks: the learner's before an update changed them.
        let older: Vec<f32> = state
            .learner
            .flat_params()
            .unwrap()
            .iter()
            .map(|x| 0.5 * x + 0.01)
            .collect();
        let collector = ActorCritic::from_flat(&layout, &older, tanh_mean, &Device::Cpu).unwrap();
        let collected_with = CollectedWith {
            obs_mean: &obs_mean,
            obs_var: &obs_var,
            model: &collector,
        };
        let gamma = config.ppo().gamma as f32;
        // One rollout per actor of the default config.
        let actors = config.system().actors;
        let batch = assemble(
            &vec![(rollout, payload); actors],
            &mut state.norms,
            collected_with,
            gamma,
            AdvantageKind::Gae,
            0.95,
        )
        .unwrap();

        let normalized = |raw: &[f32], (mean, var): (&[f32], &[f32])| {
            let mut out = vec![0.0; raw.len()];
            normalize_obs(
                raw,
                mean,
                var,
                state.norms.eps,
                state.norms.obs_clip,
                &mut out,
            );
            out
        };
        let rows = steps * d;
        assert_eq!(
            batch.obs[..rows],
            normalized(&raw_obs, (&obs_mean, &obs_var))
        );
        assert_ne!(
            batch.obs[..rows],
            normalized(&raw_obs, (&learner_mean_var.0, &learner_mean_var.1))
        );
        // Zero rewards and values: the last row's return is γ·V(final state) alone.
        let final_input = Tensor::from_vec(
            normalized(&raw_final, (&obs_mean, &obs_var)),
            (1, d),
            &Device::Cpu,
        )
        .unwrap();
        let value_of =
            |m: &ActorCritic| m.value(&final_input).unwrap().to_vec1::<f32>().unwrap()[0];
        assert_eq!(batch.returns[steps - 1], gamma * value_of(&collector));
        assert_ne!(batch.returns[steps - 1], gamma * value_of(&learner_model));
        assert_eq!(
            state.norms.obs.count,
            count_before + (actors * steps) as f64
        );
    }
}
