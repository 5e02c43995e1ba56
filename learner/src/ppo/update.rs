//! The PPO update of one iteration: K epochs over shuffled minibatches of the N·T samples,
//! in the order of the math (PPO paper §3–5, cleanrl's ppo_continuous_action).

use crate::config::{
    AdvantageNormScope, AdvantageStd, LogStdMode, Objective, ValidConfig, ValueClipStyle, ValueLoss,
};
use crate::ppo::loss;
use crate::ppo::math::{explained_variance, normalize_advantages};
use crate::ppo::optim::{clip_grad_norm, Adam};
use crate::ppo::trpo::{TrpoSettings, TrpoStats};
use crate::train::batch::TrainingBatch;
use candle_core::{bail, Device, Result, Tensor, Var};
use model::policy::ActorCritic;
use protocol::ParamLayout;
use rng::Rng;

/// Everything the update needs from the config, resolved once: the config's own values (its
/// enums say which way, the numbers beside them how far), and M from its derived values.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateSettings {
    pub epochs: usize,
    pub minibatch_size: usize,
    /// The surrogate objective the policy climbs.
    pub objective: Objective,
    /// d_targ: the KL the adaptive penalty's β is steered towards ([`Objective::KlPenalty`]).
    pub kl_target: f64,
    /// β of the fixed penalty ([`Objective::KlPenaltyFixed`]); the adaptive one starts from it
    /// too, in the train state.
    pub kl_beta_init: f64,
    /// TRPO's policy step ([`Objective::Trpo`]).
    pub trpo: TrpoSettings,
    /// ε: L_CLIP's clip range, and for every objective the bound beyond which the clip
    /// fraction counts a ratio.
    pub clip: f64,
    pub value_loss: ValueLoss,
    /// δ of the Huber value loss ([`ValueLoss::Huber`]).
    pub huber_delta: f64,
    /// Value clipping range around the old values.
    pub value_clip: Option<f64>,
    /// How `value_clip` bounds the value loss.
    pub value_clip_style: ValueClipStyle,
    pub vf_coef: f64,
    pub ent_coef: f64,
    pub max_grad_norm: Option<f64>,
    /// Where advantages are normalized; `None` leaves them as estimated.
    pub advantage_norm: Option<AdvantageNormScope>,
    /// Which std the normalization divides by, in either scope.
    pub advantage_std: AdvantageStd,
    /// Added to that std before dividing.
    pub advantage_norm_eps: f64,
    /// Skip the remaining epochs once an epoch's last minibatch saw an approx_kl above this
    /// (CleanRL's check).
    pub target_kl: Option<f64>,
    /// Whether the log-std is trained or kept a constant.
    pub log_std_mode: LogStdMode,
    pub tanh_mean: bool,
}

impl UpdateSettings {
    /// The update's settings, resolved once from the config.
    pub fn from_config(config: &ValidConfig) -> Self {
        let ppo = config.ppo();
        UpdateSettings {
            epochs: ppo.epochs,
            minibatch_size: config.derived().minibatch_size,
            objective: ppo.objective,
            kl_target: ppo.kl_target,
            kl_beta_init: ppo.kl_beta_init,
            trpo: TrpoSettings::from_config(ppo),
            clip: ppo.clip,
            value_loss: ppo.value_loss,
            huber_delta: ppo.huber_delta,
            value_clip: ppo.value_clip,
            value_clip_style: ppo.value_clip_style,
            vf_coef: ppo.vf_coef,
            ent_coef: ppo.ent_coef,
            max_grad_norm: ppo.max_grad_norm,
            advantage_norm: ppo.normalize_advantage.then_some(ppo.advantage_norm_scope),
            advantage_std: ppo.advantage_std,
            advantage_norm_eps: ppo.advantage_norm_eps,
            target_kl: ppo.target_kl,
            log_std_mode: ppo.log_std_mode,
            tanh_mean: ppo.tanh_mean,
        }
    }

    /// The KL penalty's β for an update: the fixed one, else `adaptive`, the β carried between
    /// updates (reported even where no penalty is used).
    pub(crate) fn kl_beta(&self, adaptive: f64) -> f64 {
        match self.objective {
            Objective::KlPenaltyFixed => self.kl_beta_init,
            _ => adaptive,
        }
    }

    /// Whether the objective is one of the KL penalties, which need θ_old's means.
    pub(crate) fn kl_penalty(&self) -> bool {
        matches!(
            self.objective,
            Objective::KlPenalty | Objective::KlPenaltyFixed
        )
    }

    /// Normalizes `advantages` in place when `scope` is where these settings normalize them.
    pub(crate) fn normalize_in(&self, scope: AdvantageNormScope, advantages: &mut [f32]) {
        if self.advantage_norm == Some(scope) {
            normalize_advantages(advantages, self.advantage_std, self.advantage_norm_eps);
        }
    }
}

/// Diagnostics of one update, averaged over its minibatch steps (PPO.md's names). A TRPO update
/// reports its policy step's instead (see [`crate::ppo::fused`]): the policy terms once, the
/// value terms over the value network's minibatch steps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clipfrac: f64,
    pub explained_variance: f64,
    pub grad_norm: f64,
    pub kl_beta: f64,
    pub minibatch_steps: usize,
    pub epochs_run: usize,
    /// Steps skipped because the gradient norm was not finite.
    pub skipped_steps: usize,
    /// The TRPO policy step's line search; None for the PPO objectives.
    pub trpo: Option<TrpoStats>,
}

/// The trainable state: parameters in [`ParamLayout::specs`] order and their optimizer.
pub struct Learner {
    pub layout: ParamLayout,
    pub vars: Vec<Var>,
    pub adam: Adam,
    pub kl_beta: f64,
}

impl Learner {
    pub fn model(&self, tanh_mean: bool) -> Result<ActorCritic> {
        let tensors: Vec<Tensor> = self.vars.iter().map(|v| v.as_tensor().clone()).collect();
        ActorCritic::from_tensors(&self.layout, &tensors, tanh_mean)
    }

    /// What of the networks went non-finite, or `None`: the first parameter holding a NaN or an
    /// infinity (as `name[index]`), else the outputs on `obs` (normalized, row-major): finite
    /// but huge weights overflow there, and the actors would then send back only non-finite
    /// actions, which the learner discards.
    pub fn non_finite(&self, obs: &[f32], tanh_mean: bool) -> Result<Option<String>> {
        for (spec, var) in self.layout.specs().iter().zip(&self.vars) {
            let values = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            if let Some(index) = values.iter().position(|x| !x.is_finite()) {
                return Ok(Some(format!("{}[{index}]", spec.name)));
            }
        }
        let model = self.model(tanh_mean)?;
        let rows = obs.len() / self.layout.obs_dim;
        let obs = Tensor::from_slice(obs, (rows, self.layout.obs_dim), &Device::Cpu)?;
        let outputs = [
            ("the policy's mean", model.mean(&obs)?),
            ("the policy's std", model.log_std.exp()?),
            ("the value", model.value(&obs)?),
        ];
        for (what, output) in outputs {
            let values = output.flatten_all()?.to_vec1::<f32>()?;
            if values.iter().any(|x| !x.is_finite()) {
                return Ok(Some(format!("{what} (its weights overflow f32 there)")));
            }
        }
        Ok(None)
    }

    /// Run the K epochs on `batch`. `lr` is this iteration's learning rate.
    pub fn update(
        &mut self,
        batch: &TrainingBatch,
        settings: &UpdateSettings,
        lr: f64,
        rng: &mut Rng,
    ) -> Result<UpdateStats> {
        let device = Device::Cpu;
        let rows = batch.rows;
        let obs_dim = self.layout.obs_dim;
        let act_dim = self.layout.act_dim;

        // Advantages: normalized once here, or per minibatch below.
        let mut advantages = batch.advantages.clone();
        settings.normalize_in(AdvantageNormScope::Batch, &mut advantages);
        let obs = Tensor::from_slice(&batch.obs, (rows, obs_dim), &device)?;
        let actions = Tensor::from_slice(&batch.actions, (rows, act_dim), &device)?;
        let old_log_probs = Tensor::from_slice(&batch.old_log_probs, rows, &device)?;
        let old_values = Tensor::from_slice(&batch.old_values, rows, &device)?;
        let returns = Tensor::from_slice(&batch.returns, rows, &device)?;

        // θ_old's distribution, needed by the KL penalty.
        let old_model = self.model(settings.tanh_mean)?;
        let old_means = old_model.mean(&obs)?.detach();
        let old_log_std = frozen(&old_model.log_std)?;

        let log_std_index = 2 * (self.layout.hidden.len() + 1);
        let trained: Vec<Var> = if settings.log_std_mode == LogStdMode::Fixed {
            self.vars
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != log_std_index)
                .map(|(_, v)| v.clone())
                .collect()
        } else {
            self.vars.clone()
        };

        let kl_beta = settings.kl_beta(self.kl_beta);
        let mut stats = UpdateStats {
            kl_beta,
            ..Default::default()
        };
        let mut indices: Vec<u32> = (0..rows as u32).collect();
        for _ in 0..settings.epochs {
            stats.epochs_run += 1;
            let mut last_kl = None;
            rng.shuffle(&mut indices);
            for chunk in indices.chunks(settings.minibatch_size) {
                let idx = Tensor::from_slice(chunk, chunk.len(), &device)?;
                let mb_obs = obs.index_select(&idx, 0)?;
                let mb_actions = actions.index_select(&idx, 0)?;
                let mb_old_log_probs = old_log_probs.index_select(&idx, 0)?;
                let mb_returns = returns.index_select(&idx, 0)?;
                let mut mb_adv: Vec<f32> = chunk.iter().map(|&i| advantages[i as usize]).collect();
                settings.normalize_in(AdvantageNormScope::Minibatch, &mut mb_adv);
                let mb_adv = Tensor::from_vec(mb_adv, chunk.len(), &device)?;

                // Policy: probability ratio r_t(θ) = π_θ(a|s) / π_θold(a|s).
                let model = self.model(settings.tanh_mean)?;
                let (mean, log_std) = model.distribution(&mb_obs)?;
                let log_probs = loss::log_prob(&mean, &log_std, &mb_actions)?;
                let log_ratio = log_probs.sub(&mb_old_log_probs)?;
                let ratio = log_ratio.exp()?;
                let policy_loss = match settings.objective {
                    Objective::Clip => {
                        loss::clipped_surrogate_loss(&ratio, &mb_adv, settings.clip)?
                    }
                    Objective::Cpi => loss::cpi_loss(&ratio, &mb_adv)?,
                    Objective::Trpo => bail!(
                        "TRPO runs on the fused update only: its Fisher-vector products need a \
                         forward-mode derivative, which candle's autograd does not have"
                    ),
                    Objective::KlPenalty | Objective::KlPenaltyFixed => {
                        let mb_old_means = old_means.index_select(&idx, 0)?;
                        let kl = loss::diag_gaussian_kl(
                            &mb_old_means,
                            &old_log_std,
                            &mean,
                            &model.log_std,
                        )?;
                        loss::kl_penalty_loss(&ratio, &mb_adv, &kl, kl_beta)?
                    }
                };

                // Value: regression on the returns, optionally clipped around V_old.
                let values = model.value(&mb_obs)?;
                let value_loss = match settings.value_clip {
                    Some(clip) => {
                        let mb_old_values = old_values.index_select(&idx, 0)?;
                        loss::clipped_value_loss(
                            &values,
                            &mb_old_values,
                            &mb_returns,
                            clip,
                            settings.value_loss,
                            settings.huber_delta,
                            settings.value_clip_style,
                        )?
                    }
                    None => loss::value_loss(
                        &values,
                        &mb_returns,
                        settings.value_loss,
                        settings.huber_delta,
                    )?,
                };

                // Entropy bonus (c2) and the combined loss L = −L_policy + c1·L_VF − c2·S.
                let entropy = loss::entropy(&log_std, chunk.len())?.mean_all()?;
                let total = policy_loss
                    .add(&value_loss.affine(settings.vf_coef, 0.0)?)?
                    .sub(&entropy.affine(settings.ent_coef, 0.0)?)?;

                let mut grads = total.backward()?;
                if settings.log_std_mode == LogStdMode::Fixed {
                    grads.remove(self.vars[log_std_index].as_tensor());
                }
                let grad_norm = match settings.max_grad_norm {
                    Some(max) => clip_grad_norm(&mut grads, &trained, max)?,
                    None => clip_grad_norm(&mut grads, &trained, f64::INFINITY)?,
                };
                if !grad_norm.is_finite() {
                    stats.skipped_steps += 1;
                    continue;
                }
                self.adam.step(&grads, lr)?;

                let kl = f64::from(loss::approx_kl(&log_ratio)?);
                last_kl = Some(kl);
                stats.policy_loss += f64::from(policy_loss.to_scalar::<f32>()?);
                stats.value_loss += f64::from(value_loss.to_scalar::<f32>()?);
                stats.entropy += f64::from(entropy.to_scalar::<f32>()?);
                stats.approx_kl += kl;
                stats.clipfrac += f64::from(loss::clip_fraction(&ratio, settings.clip)?);
                stats.grad_norm += grad_norm;
                stats.minibatch_steps += 1;
            }
            if stop_early(settings, last_kl) {
                break;
            }
        }

        // β, from the exact KL of the policy the update ended with.
        if settings.objective == Objective::KlPenalty {
            let model = self.model(settings.tanh_mean)?;
            let kl = loss::mean_diag_gaussian_kl(
                &old_means.flatten_all()?.to_vec1::<f32>()?,
                &old_log_std.to_vec1::<f32>()?,
                &model.mean(&obs)?.flatten_all()?.to_vec1::<f32>()?,
                &model.log_std.to_vec1::<f32>()?,
            );
            self.kl_beta = loss::adapt_kl_beta(self.kl_beta, kl, settings.kl_target);
        }
        stats.finish(batch);
        Ok(stats)
    }
}

impl UpdateStats {
    /// Sums over the minibatch steps become means; the batch's explained variance is added.
    pub(crate) fn finish(&mut self, batch: &TrainingBatch) {
        let steps = self.minibatch_steps.max(1) as f64;
        self.policy_loss /= steps;
        self.value_loss /= steps;
        self.entropy /= steps;
        self.approx_kl /= steps;
        self.clipfrac /= steps;
        self.grad_norm /= steps;
        self.explained_variance = f64::from(explained_variance(&batch.old_values, &batch.returns));
    }
}

/// Whether the remaining epochs are skipped after one whose last step saw approx-KL `last_kl`
/// before it (none when every step was skipped): CleanRL's `target_kl` check, after each epoch
/// on its last minibatch.
pub(crate) fn stop_early(settings: &UpdateSettings, last_kl: Option<f64>) -> bool {
    settings
        .target_kl
        .zip(last_kl)
        .is_some_and(|(target, kl)| kl > target)
}

/// A copy of `tensor` with storage of its own, detached from the graph.
///
/// NOTE: `detach()` of a `Var`'s tensor shares the Var's storage, and Adam writes its steps into
/// that storage: a "θ_old" taken that way would follow every step (the KL penalty would compare
/// the policy with itself). θ_old must be frozen at the start of the update.
fn frozen(tensor: &Tensor) -> Result<Tensor> {
    Ok(tensor.copy()?.detach())
}

#[cfg(test)]
mod tests {
    use super::*;
    use model::init::initial_params;
    use model::policy::{gaussian_log_prob, PolicyRunner};

    fn learner_vars(layout: &ParamLayout, seed: u64) -> (Vec<f32>, Vec<Var>) {
        let flat = initial_params(layout, false, -0.35, &mut Rng::new(seed));
        let vars = model::policy::split_flat(layout, &flat, &Device::Cpu)
            .unwrap()
            .iter()
            .map(|t| Var::from_tensor(t).unwrap())
            .collect();
        (flat, vars)
    }

    /// Invariant: the actor's batch-1 forward (built from the flat weights message) and the
    /// learner's batched forward (built from its `Var`s) agree on means, values and log-probs.
    #[test]
    fn actor_forward_equals_learner_forward() {
        let layout = ParamLayout::new(5, 1, &[64, 64]);
        let (flat, vars) = learner_vars(&layout, 3);
        let tensors: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let learner_model = ActorCritic::from_tensors(&layout, &tensors, true).unwrap();
        let actor_model = ActorCritic::from_flat(&layout, &flat, true, &Device::Cpu).unwrap();
        let runner = PolicyRunner::new(actor_model, 5).unwrap();

        let mut rng = Rng::new(11);
        let rows = 16;
        let obs: Vec<f32> = (0..rows * 5).map(|_| rng.normal() as f32).collect();
        let obs_t = Tensor::from_slice(&obs, (rows, 5), &Device::Cpu).unwrap();
        let means = learner_model
            .mean(&obs_t)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let values = learner_model
            .value(&obs_t)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let log_std = learner_model.log_std.to_vec1::<f32>().unwrap();
        let actions: Vec<f32> = (0..rows).map(|_| rng.normal() as f32).collect();
        let actions_t = Tensor::from_slice(&actions, (rows, 1), &Device::Cpu).unwrap();
        let mean_t = learner_model.mean(&obs_t).unwrap();
        let learner_logp = loss::log_prob(&mean_t, &learner_model.log_std, &actions_t)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for r in 0..rows {
            let row = &obs[r * 5..(r + 1) * 5];
            let mut action = [0.0f32];
            runner.mean_action(row, &mut action).unwrap();
            assert!(
                (action[0] - means[r]).abs() < 1e-5,
                "mean row {r}: {} vs {}",
                action[0],
                means[r]
            );
            let value = runner.value(row).unwrap();
            assert!(
                (value - values[r]).abs() < 1e-5,
                "value row {r}: {value} vs {}",
                values[r]
            );
            let actor_logp = gaussian_log_prob(&[means[r]], &log_std, &actions[r..r + 1]);
            assert!(
                (actor_logp - learner_logp[r]).abs() < 1e-4,
                "log-prob row {r}"
            );
        }
    }

    /// gSDE: the actor's sampled action is mean + z·θ and the log-probability it reports is the
    /// learner's `distribution` + `log_prob` of that action; the noise matrices' draws have
    /// σ's scale (their sample std per element over many draws); draws happen at step 0 and
    /// every `sde_sample_freq` steps only.
    #[test]
    fn state_dependent_noise_agrees_between_actor_and_learner() {
        let layout = ParamLayout::new(6, 3, &[16, 8])
            .with_activation(protocol::Activation::Relu)
            .with_state_dependent_noise(true);
        let mut rng = Rng::new(4);
        let mut flat = model::init::initial_params(&layout, true, -1.0, &mut rng);
        let log_std_start = layout.policy_len() - 8 * 3;
        for (k, p) in flat[log_std_start..layout.policy_len()]
            .iter_mut()
            .enumerate()
        {
            *p = -1.5 + 0.1 * k as f32;
        }
        let model = ActorCritic::from_flat(&layout, &flat, false, &Device::Cpu).unwrap();
        let runner = PolicyRunner::new(model.clone(), 6)
            .unwrap()
            .with_sde_sample_freq(4);
        assert!(runner.state_dependent_noise());
        let drawn: Vec<usize> = (0..10).filter(|&t| runner.draws_noise_at(t)).collect();
        assert_eq!(drawn, [0, 4, 8]);

        let rows = 12;
        let obs: Vec<f32> = (0..rows * 6).map(|_| rng.normal() as f32).collect();
        let (means, _, features) = runner.forward_with_features(&obs, rows).unwrap();
        let mut noise = Vec::new();
        let mut actions = vec![0.0f32; rows * 3];
        let mut actor_logp = Vec::new();
        for r in 0..rows {
            runner.draw_noise(&mut rng, &mut noise);
            let (mean, z) = (&means[r * 3..(r + 1) * 3], &features[r * 8..(r + 1) * 8]);
            let action = &mut actions[r * 3..(r + 1) * 3];
            actor_logp.push(runner.sample_state_dependent(mean, z, &noise, action));
            for j in 0..3 {
                let offset: f32 = (0..8).map(|i| z[i] * noise[i * 3 + j]).sum();
                assert!((action[j] - mean[j] - offset).abs() < 1e-5);
            }
        }
        let obs_t = Tensor::from_slice(&obs, (rows, 6), &Device::Cpu).unwrap();
        let actions_t = Tensor::from_slice(&actions, (rows, 3), &Device::Cpu).unwrap();
        let (mean_t, log_std_t) = model.distribution(&obs_t).unwrap();
        assert_eq!(log_std_t.dims(), [rows, 3]);
        let learner_logp = loss::log_prob(&mean_t, &log_std_t, &actions_t)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for r in 0..rows {
            assert!(
                (actor_logp[r] - learner_logp[r]).abs() < 1e-4,
                "row {r}: actor {} learner {}",
                actor_logp[r],
                learner_logp[r]
            );
        }

        let draws = 4000;
        let mut sum_sq = [0.0f64; 24];
        for _ in 0..draws {
            runner.draw_noise(&mut rng, &mut noise);
            for (s, &x) in sum_sq.iter_mut().zip(&noise) {
                *s += f64::from(x) * f64::from(x);
            }
        }
        for (k, s) in sum_sq.iter().enumerate() {
            let (std, sigma) = ((s / draws as f64).sqrt(), (-1.5 + 0.1 * k as f64).exp());
            assert!(
                (std / sigma - 1.0).abs() < 0.05,
                "element {k}: std {std} vs σ {sigma}"
            );
        }
    }

    fn synthetic_batch(rows: usize, rng: &mut Rng) -> TrainingBatch {
        TrainingBatch {
            obs: (0..rows * 5).map(|_| rng.normal() as f32).collect(),
            actions: (0..rows).map(|_| rng.normal() as f32).collect(),
            old_log_probs: vec![-1.0; rows],
            old_values: vec![0.0; rows],
            advantages: (0..rows).map(|_| rng.normal() as f32).collect(),
            returns: (0..rows).map(|_| rng.normal() as f32).collect(),
            rows,
        }
    }

    fn settings() -> UpdateSettings {
        UpdateSettings {
            epochs: 2,
            minibatch_size: 32,
            objective: Objective::Clip,
            kl_target: 0.01,
            kl_beta_init: 1.0,
            trpo: TrpoSettings::default(),
            clip: 0.2,
            value_loss: ValueLoss::Huber,
            huber_delta: 1.0,
            value_clip: None,
            value_clip_style: ValueClipStyle::Sb3,
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: Some(0.5),
            advantage_norm: Some(AdvantageNormScope::Minibatch),
            advantage_std: AdvantageStd::Sample,
            advantage_norm_eps: 1e-8,
            target_kl: None,
            log_std_mode: LogStdMode::Learned,
            tanh_mean: true,
        }
    }

    fn learner(seed: u64) -> Learner {
        let layout = ParamLayout::new(5, 1, &[16, 16]);
        let (_, vars) = learner_vars(&layout, seed);
        let adam = Adam::new(vars.clone(), crate::ppo::optim::AdamConfig::default()).unwrap();
        Learner {
            layout,
            vars,
            adam,
            kl_beta: 1.0,
        }
    }

    /// Invariant: healthy networks pass; a NaN parameter is named with its index, and finite
    /// weights whose outputs overflow f32 (what a learning rate of 1e30 leaves) are caught too.
    #[test]
    fn non_finite_networks_are_named() {
        let obs = vec![0.5f32; 2 * 5];
        let healthy = learner(1);
        assert_eq!(healthy.non_finite(&obs, true).unwrap(), None);

        let nan = learner(1);
        let mut values = nan.vars[0]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        values[3] = f32::NAN;
        let shape = nan.vars[0].as_tensor().shape().clone();
        nan.vars[0]
            .set(&Tensor::from_vec(values, shape, &Device::Cpu).unwrap())
            .unwrap();
        let name = &nan.layout.specs()[0].name;
        assert_eq!(
            nan.non_finite(&obs, true).unwrap(),
            Some(format!("{name}[3]"))
        );

        let huge = learner(1);
        let log_std = &huge.vars[2 * (huge.layout.hidden.len() + 1)];
        log_std
            .set(&(log_std.as_tensor().ones_like().unwrap() * 100.0).unwrap())
            .unwrap();
        let found = huge.non_finite(&obs, true).unwrap().unwrap_or_default();
        assert_eq!(found, "the policy's std (its weights overflow f32 there)");
    }

    /// Invariant: an update runs K·(N·T/M) minibatch steps, changes the parameters, and the
    /// same seed gives bit-identical parameters.
    #[test]
    fn update_is_deterministic_and_moves_parameters() {
        let run = || {
            let mut l = learner(1);
            let batch = synthetic_batch(128, &mut Rng::new(2));
            let stats = l
                .update(&batch, &settings(), 1e-3, &mut Rng::new(3))
                .unwrap();
            let flat = model::policy::flatten(
                &l.vars
                    .iter()
                    .map(|v| v.as_tensor().clone())
                    .collect::<Vec<_>>(),
            )
            .unwrap();
            (stats, flat)
        };
        let (stats, a) = run();
        let (_, b) = run();
        assert_eq!(stats.minibatch_steps, 2 * 128 / 32);
        assert_eq!(a, b);
        let before = model::policy::flatten(
            &learner(1)
                .vars
                .iter()
                .map(|v| v.as_tensor().clone())
                .collect::<Vec<_>>(),
        )
        .unwrap();
        assert_ne!(a, before);
        assert!(stats.grad_norm.is_finite() && stats.grad_norm > 0.0);
    }

    /// Invariant: with a fixed log-std, the update leaves the log-std untouched.
    #[test]
    fn fixed_log_std_stays_fixed() {
        let mut l = learner(4);
        let log_std_before = l.model(true).unwrap().log_std.to_vec1::<f32>().unwrap();
        let batch = synthetic_batch(64, &mut Rng::new(5));
        let s = UpdateSettings {
            log_std_mode: LogStdMode::Fixed,
            ..settings()
        };
        l.update(&batch, &s, 1e-2, &mut Rng::new(6)).unwrap();
        assert_eq!(
            l.model(true).unwrap().log_std.to_vec1::<f32>().unwrap(),
            log_std_before
        );
    }

    /// Invariant: the KL-penalty objective adapts β after the update (halved when the policy
    /// barely moved).
    #[test]
    fn kl_penalty_adapts_beta() {
        let mut l = learner(7);
        let batch = synthetic_batch(64, &mut Rng::new(8));
        let s = UpdateSettings {
            objective: Objective::KlPenalty,
            kl_target: 10.0,
            ..settings()
        };
        l.update(&batch, &s, 1e-5, &mut Rng::new(9)).unwrap();
        assert_eq!(l.kl_beta, 0.5);
    }

    /// The update takes the config's values: TRPO's from its settings, the fixed penalty's β
    /// from kl_beta_init, and advantages unnormalized where normalize_advantage is off, whatever
    /// the scope.
    #[test]
    fn settings_from_config() {
        use crate::config::{Config, Preset};
        let mut config = Config::preset(Preset::Study);
        config.ppo.objective = Objective::Trpo;
        config.ppo.max_kl = 0.02;
        config.ppo.cg_iterations = 15;
        config.ppo.cg_damping = 0.01;
        config.ppo.line_search_steps = 8;
        config.ppo.line_search_shrink = 0.8;
        config.ppo.line_search_accept_ratio = 0.0;
        config.ppo.kl_beta_init = 3.0;
        config.ppo.advantage_norm_scope = AdvantageNormScope::Batch;
        let settings = UpdateSettings::from_config(&config.clone().validate().unwrap());
        assert_eq!(
            settings.trpo,
            TrpoSettings {
                max_kl: 0.02,
                cg_iterations: 15,
                cg_damping: 0.01,
                line_search_steps: 8,
                line_search_shrink: 0.8,
                line_search_accept_ratio: 0.0,
            }
        );
        assert_eq!(settings.advantage_norm, Some(AdvantageNormScope::Batch));
        assert_eq!(settings.kl_beta(0.5), 0.5);
        config.ppo.objective = Objective::KlPenaltyFixed;
        config.ppo.normalize_advantage = false;
        let settings = UpdateSettings::from_config(&config.validate().unwrap());
        assert_eq!(settings.kl_beta(0.5), 3.0);
        assert_eq!(settings.advantage_norm, None);
    }

    /// The candle reference refuses TRPO (validation refuses the combination before a run) and
    /// leaves the parameters as they were.
    #[test]
    fn candle_refuses_trpo() {
        let mut l = learner(2);
        let before = l.model(true).unwrap().log_std.to_vec1::<f32>().unwrap();
        let s = UpdateSettings {
            objective: Objective::Trpo,
            ..settings()
        };
        let batch = synthetic_batch(64, &mut Rng::new(3));
        let error = l.update(&batch, &s, 1e-3, &mut Rng::new(4)).unwrap_err();
        assert!(error.to_string().contains("fused"), "{error}");
        assert_eq!(
            l.model(true).unwrap().log_std.to_vec1::<f32>().unwrap(),
            before
        );
    }

    /// Invariant: θ_old stays what it was when the update began, while the live parameters
    /// move (a plain `detach()` would move with them).
    #[test]
    fn frozen_theta_old_does_not_follow_the_parameters() {
        let var = Var::from_tensor(&Tensor::new(&[0.5f32, -0.5], &Device::Cpu).unwrap()).unwrap();
        let old = frozen(var.as_tensor()).unwrap();
        let shared = var.as_tensor().detach();
        var.set(&Tensor::new(&[2.0f32, 3.0], &Device::Cpu).unwrap())
            .unwrap();
        assert_eq!(old.to_vec1::<f32>().unwrap(), [0.5, -0.5]);
        assert_eq!(
            shared.to_vec1::<f32>().unwrap(),
            [2.0, 3.0],
            "detach() shares storage"
        );
    }
}
