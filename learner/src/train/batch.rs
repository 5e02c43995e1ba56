//! Turning the N rollouts of one iteration into a training batch: normalized inputs, scaled
//! rewards, bootstrap values, advantages and returns.
//!
//! Order matters (PPO.md, "Normalization across actors"): the batch was collected with the
//! statistics of version v, so it is normalized with exactly those; only afterwards are the
//! statistics updated from its raw observations, and the result travels with version v+1.

use crate::ppo::math::{gae, rewards_to_go_advantages};
use candle_core::{Device, Result, Tensor};
use model::normalize::{normalize_obs, RewardScaler, RunningMeanStd};
use model::policy::ActorCritic;
use protocol::{RolloutLayout, RolloutView};

/// How advantages are estimated (PPO.md: GAE(λ), or the study's rewards-to-go).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AdvantageEstimator {
    Gae { lambda: f32 },
    RewardsToGo,
}

impl AdvantageEstimator {
    /// The estimator `ppo.advantage` names.
    pub fn from_config(config: &crate::config::ValidConfig) -> Self {
        let ppo = config.ppo();
        match ppo.advantage {
            crate::config::AdvantageKind::Gae => Self::Gae {
                lambda: ppo.gae_lambda as f32,
            },
            crate::config::AdvantageKind::RewardsToGo => Self::RewardsToGo,
        }
    }
}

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

/// Build the batch from the N rollouts (in actor order), then update the normalizers. An
/// actor's E lanes are E separate streams of T/E steps (each with its own episodes, bootstrap
/// and reward-scaling state), in lane order: the batch reads as N·E one-environment actors.
pub fn assemble(
    rollouts: &[(RolloutLayout, Vec<f32>)],
    model: &ActorCritic,
    norms: &mut Normalizers,
    gamma: f32,
    estimator: AdvantageEstimator,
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
    let (mean, var) = norms.obs_mean_var();
    let normalize = |raw: &[f32]| -> Vec<f32> {
        let mut out = vec![0.0; raw.len()];
        if norms.normalize_obs {
            normalize_obs(raw, &mean, &var, norms.eps, norms.obs_clip, &mut out);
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
        let (advantages, returns) = match estimator {
            AdvantageEstimator::Gae { lambda } => gae(
                &scaled[i],
                v.values,
                &next_values,
                &terminated,
                &truncated,
                gamma,
                lambda,
            ),
            AdvantageEstimator::RewardsToGo => rewards_to_go_advantages(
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
