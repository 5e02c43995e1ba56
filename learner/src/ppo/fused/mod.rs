//! The fused PPO update: the same K epochs × minibatches as [`Learner::update`] (the candle
//! reference), with the forward and backward of the two Tanh MLPs written out over one flat f32
//! parameter buffer in [`protocol::ParamLayout::specs`] order, and global clipping and Adam over
//! flat buffers. Every buffer is allocated once per update; a minibatch step allocates nothing.
//!
//! It agrees with the reference up to float rounding (its tanh, its sums and its GEMMs round
//! differently), uses the RNG the same way, so both see the same minibatches, and reports the
//! same [`UpdateStats`]. The [`Learner`]'s candle `Var`s and `Adam` stay the state (checkpoints
//! save them, a run resumes across backends): parameters, moments and step count are copied in
//! at the start and written back at the end.
//!
//! - [`mlp`]: one network's forward and backward (GEMMs by `matrixmultiply`).
//! - [`objective`]: the minibatch loss and its gradient with respect to the networks' outputs.
//! - [`flat_adam`]: gradient-norm clipping and Adam on the flat buffers.
//! - [`trpo`]: the TRPO objective's update (its policy step, then the value fitting), which has
//!   no candle reference.

pub mod flat_adam;
pub mod mlp;
pub mod objective;
#[cfg(test)]
mod tests;
pub mod trpo;
#[cfg(test)]
mod trpo_tests;

use crate::ppo::loss;
use crate::ppo::math::normalize_advantages;
use crate::ppo::optim::AdamState;
use crate::ppo::update::{
    stop_early, AdvantageNorm, Learner, Objective, UpdateSettings, UpdateStats,
};
use crate::train::batch::TrainingBatch;
use candle_core::{Device, Result, Tensor};
use flat_adam::{clip_grad_norm, FlatAdam};
use mlp::{Mlp, MlpBuffers};
use objective::{minibatch_loss, Minibatch, OutputGrads, Scratch};
use rng::Rng;
use std::ops::Range;

impl Learner {
    /// [`Learner::update`] on the fused path: K epochs on `batch` at learning rate `lr`.
    pub fn update_fused(
        &mut self,
        batch: &TrainingBatch,
        settings: &UpdateSettings,
        lr: f64,
        rng: &mut Rng,
    ) -> Result<UpdateStats> {
        let mut params = self.flat_params()?;
        let mut adam = self.flat_adam()?;
        let mut kl_beta = self.kl_beta;
        let stats = FusedUpdate::new(self, settings, batch.rows).run(
            &mut params,
            &mut adam,
            &mut kl_beta,
            batch,
            lr,
            rng,
        );
        self.store_flat(&params, &adam)?;
        self.kl_beta = kl_beta;
        Ok(stats)
    }

    /// The parameters as one vector in `specs` order.
    pub fn flat_params(&self) -> Result<Vec<f32>> {
        let tensors: Vec<Tensor> = self.vars.iter().map(|v| v.as_tensor().clone()).collect();
        model::policy::flatten(&tensors)
    }

    /// The optimizer's state over the flat buffer.
    pub fn flat_adam(&self) -> Result<FlatAdam> {
        let state = self.adam.state()?;
        let flatten = |moments: &[Vec<f64>]| -> Vec<f32> {
            moments.iter().flatten().map(|&x| x as f32).collect()
        };
        Ok(FlatAdam {
            config: self.adam.config(),
            first_moments: flatten(&state.first_moments),
            second_moments: flatten(&state.second_moments),
            step: state.step,
        })
    }

    /// Writes flat parameters and optimizer state back into the `Var`s and `Adam`.
    pub fn store_flat(&mut self, params: &[f32], adam: &FlatAdam) -> Result<()> {
        let specs = self.layout.specs();
        let mut offset = 0;
        let mut first = Vec::with_capacity(specs.len());
        let mut second = Vec::with_capacity(specs.len());
        for (spec, var) in specs.iter().zip(&self.vars) {
            let range = offset..offset + spec.len();
            offset = range.end;
            var.set(&Tensor::from_slice(
                &params[range.clone()],
                spec.shape.as_slice(),
                &Device::Cpu,
            )?)?;
            let widen = |m: &[f32]| m.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
            first.push(widen(&adam.first_moments[range.clone()]));
            second.push(widen(&adam.second_moments[range]));
        }
        self.adam.load_state(&AdamState {
            step: adam.step,
            first_moments: first,
            second_moments: second,
        })
    }
}

/// What an update needs besides the state it changes: the networks, the trained ranges and
/// every buffer, allocated once.
struct FusedUpdate<'s> {
    settings: &'s UpdateSettings,
    policy: Mlp,
    value: Mlp,
    obs_dim: usize,
    act_dim: usize,
    log_std: Range<usize>,
    /// The parts of the flat buffer that are trained: all of it, or all but a fixed log-std.
    trained: Vec<Range<usize>>,
    policy_buffers: MlpBuffers,
    value_buffers: MlpBuffers,
    scratch: Scratch,
    grad: Vec<f32>,
    /// The minibatch's rows of the batch, gathered.
    obs: Vec<f32>,
    actions: Vec<f32>,
    old_log_probs: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    old_values: Vec<f32>,
    old_means: Vec<f32>,
    d_means: Vec<f32>,
    d_values: Vec<f32>,
}

impl<'s> FusedUpdate<'s> {
    fn new(learner: &Learner, settings: &'s UpdateSettings, rows: usize) -> Self {
        let layout = &learner.layout;
        let (obs_dim, act_dim) = (layout.obs_dim, layout.act_dim);
        let policy_len = layout.policy_len();
        let total = layout.total_len();
        let log_std = policy_len - act_dim..policy_len;
        let trained = if settings.fixed_log_std {
            vec![0..log_std.start, log_std.end..total]
        } else {
            std::iter::once(0..total).collect()
        };
        let policy = Mlp::policy(layout, settings.tanh_mean);
        let value = Mlp::value(layout);
        let mb = settings.minibatch_size.min(rows).max(1);
        Self {
            settings,
            policy_buffers: policy.buffers(mb),
            value_buffers: value.buffers(mb),
            policy,
            value,
            obs_dim,
            act_dim,
            log_std,
            trained,
            scratch: Scratch::new(mb, act_dim),
            grad: vec![0.0; total],
            obs: vec![0.0; mb * obs_dim],
            actions: vec![0.0; mb * act_dim],
            old_log_probs: vec![0.0; mb],
            advantages: vec![0.0; mb],
            returns: vec![0.0; mb],
            old_values: vec![0.0; mb],
            old_means: vec![0.0; mb * act_dim],
            d_means: vec![0.0; mb * act_dim],
            d_values: vec![0.0; mb],
        }
    }

    /// The update's loop, in the order of [`Learner::update`].
    fn run(
        mut self,
        params: &mut [f32],
        adam: &mut FlatAdam,
        kl_beta: &mut f64,
        batch: &TrainingBatch,
        lr: f64,
        rng: &mut Rng,
    ) -> UpdateStats {
        let settings = self.settings;
        if let Objective::Trpo(trpo) = &settings.objective {
            // β only reported: TRPO has no penalty to adapt.
            let beta = settings.kl_beta(*kl_beta);
            return UpdateStats {
                kl_beta: beta,
                ..self.run_trpo(trpo, params, adam, batch, lr, rng)
            };
        }
        let rows = batch.rows;
        let act_dim = self.act_dim;

        // Advantages: normalized once here, or per minibatch below.
        let mut advantages = batch.advantages.clone();
        if let AdvantageNorm::Batch { std, eps } = settings.advantage_norm {
            normalize_advantages(&mut advantages, std, eps);
        }

        // θ_old's means, needed by the KL penalty.
        let kl_penalty = matches!(
            settings.objective,
            Objective::KlPenalty { .. } | Objective::FixedKlPenalty { .. }
        );
        let old_means = if kl_penalty {
            self.all_means(params, &batch.obs, rows)
        } else {
            Vec::new()
        };
        let old_log_std = params[self.log_std.clone()].to_vec();

        let beta = settings.kl_beta(*kl_beta);
        let mut stats = UpdateStats {
            kl_beta: beta,
            ..Default::default()
        };
        let mut indices: Vec<u32> = (0..rows as u32).collect();
        for _ in 0..settings.epochs {
            stats.epochs_run += 1;
            let mut last_kl = None;
            rng.shuffle(&mut indices);
            for chunk in indices.chunks(settings.minibatch_size) {
                let n = chunk.len();
                self.gather(chunk, batch, &advantages, &old_means);
                if let AdvantageNorm::Minibatch { std, eps } = settings.advantage_norm {
                    normalize_advantages(&mut self.advantages[..n], std, eps);
                }

                // Forward both networks, the loss, and back through both.
                self.policy
                    .forward(params, &self.obs, n, &mut self.policy_buffers);
                self.value
                    .forward(params, &self.obs, n, &mut self.value_buffers);
                let (log_std_grad, _) = self.grad[self.log_std.clone()].split_at_mut(act_dim);
                let losses = minibatch_loss(
                    settings,
                    beta,
                    &Minibatch {
                        rows: n,
                        means: self.policy.output(&self.policy_buffers, n),
                        log_std: &params[self.log_std.clone()],
                        actions: &self.actions,
                        old_log_probs: &self.old_log_probs,
                        advantages: &self.advantages,
                        values: self.value.output(&self.value_buffers, n),
                        returns: &self.returns,
                        old_values: &self.old_values,
                        old_means: &self.old_means,
                        // θ_old's σ as the update began, as the reference's `frozen` copy.
                        old_log_std: &old_log_std,
                    },
                    &mut self.scratch,
                    OutputGrads {
                        means: &mut self.d_means,
                        log_std: log_std_grad,
                        values: &mut self.d_values,
                    },
                );
                self.policy.backward(
                    params,
                    &self.obs,
                    n,
                    &mut self.policy_buffers,
                    &self.d_means,
                    &mut self.grad,
                );
                self.value.backward(
                    params,
                    &self.obs,
                    n,
                    &mut self.value_buffers,
                    &self.d_values,
                    &mut self.grad,
                );

                // Global clipping over the trained parameters, then Adam.
                let max_norm = settings.max_grad_norm.unwrap_or(f64::INFINITY);
                let grad_norm = clip_grad_norm(&mut self.grad, &self.trained, max_norm);
                if !grad_norm.is_finite() {
                    stats.skipped_steps += 1;
                    continue;
                }
                adam.step(params, &self.grad, &self.trained, lr);

                let kl = f64::from(losses.approx_kl);
                last_kl = Some(kl);
                stats.policy_loss += f64::from(losses.policy_loss);
                stats.value_loss += f64::from(losses.value_loss);
                stats.entropy += f64::from(losses.entropy);
                stats.approx_kl += kl;
                stats.clipfrac += f64::from(losses.clipfrac);
                stats.grad_norm += grad_norm;
                stats.minibatch_steps += 1;
            }
            if stop_early(settings, last_kl) {
                break;
            }
        }

        // β, from the exact KL of the policy the update ended with.
        if let Objective::KlPenalty { d_targ } = settings.objective {
            let means = self.all_means(params, &batch.obs, rows);
            let log_std = &params[self.log_std.clone()];
            let kl = loss::mean_diag_gaussian_kl(&old_means, &old_log_std, &means, log_std);
            *kl_beta = loss::adapt_kl_beta(*kl_beta, kl, d_targ);
        }
        stats.finish(batch);
        stats
    }

    /// Copies the rows `chunk` of `batch` (its advantages `advantages`, θ_old's means
    /// `old_means` where given) into the minibatch buffers.
    fn gather(
        &mut self,
        chunk: &[u32],
        batch: &TrainingBatch,
        advantages: &[f32],
        old_means: &[f32],
    ) {
        let (obs_dim, act_dim) = (self.obs_dim, self.act_dim);
        for (slot, &index) in chunk.iter().enumerate() {
            let i = index as usize;
            self.obs[slot * obs_dim..(slot + 1) * obs_dim]
                .copy_from_slice(&batch.obs[i * obs_dim..(i + 1) * obs_dim]);
            self.actions[slot * act_dim..(slot + 1) * act_dim]
                .copy_from_slice(&batch.actions[i * act_dim..(i + 1) * act_dim]);
            if !old_means.is_empty() {
                self.old_means[slot * act_dim..(slot + 1) * act_dim]
                    .copy_from_slice(&old_means[i * act_dim..(i + 1) * act_dim]);
            }
            self.old_log_probs[slot] = batch.old_log_probs[i];
            self.advantages[slot] = advantages[i];
            self.returns[slot] = batch.returns[i];
            self.old_values[slot] = batch.old_values[i];
        }
    }

    /// The policy's means for all `rows` of `obs`, a minibatch-sized block at a time.
    fn all_means(&mut self, params: &[f32], obs: &[f32], rows: usize) -> Vec<f32> {
        let (obs_dim, act_dim) = (self.obs_dim, self.act_dim);
        let block = self.obs.len() / obs_dim.max(1);
        let mut means = vec![0.0; rows * act_dim];
        for start in (0..rows).step_by(block.max(1)) {
            let n = block.min(rows - start);
            self.policy.forward(
                params,
                &obs[start * obs_dim..(start + n) * obs_dim],
                n,
                &mut self.policy_buffers,
            );
            means[start * act_dim..(start + n) * act_dim]
                .copy_from_slice(self.policy.output(&self.policy_buffers, n));
        }
        means
    }
}
