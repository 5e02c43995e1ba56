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
//! - [`value_side`]: the value network's half of each minibatch step, on the update's thread or
//!   on a second one.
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
pub mod value_side;

use crate::config::{AdvantageNormScope, LogStdMode, Objective};
use crate::ppo::loss;
use crate::ppo::optim::{AdamConfig, AdamState};
use crate::ppo::update::{stop_early, Learner, UpdateSettings, UpdateStats};
use crate::train::batch::TrainingBatch;
use candle_core::{Device, Result, Tensor};
use flat_adam::{clip_scale, grad_norm, scale_gradients, AdamStep, FlatAdam};
use mlp::{Mlp, MlpBuffers};
use objective::{policy_terms, Minibatch, MinibatchLoss, Scratch};
use protocol::ParamLayout;
use rng::Rng;
use std::ops::Range;
use value_side::{Link, ValueSide, ValueStep, ValueWork};

impl Learner {
    /// [`Learner::update`] on the fused path: K epochs on `batch` at learning rate `lr`, on
    /// this thread.
    pub fn update_fused(
        &mut self,
        batch: &TrainingBatch,
        settings: &UpdateSettings,
        lr: f64,
        rng: &mut Rng,
    ) -> Result<UpdateStats> {
        self.update_fused_on(batch, settings, lr, rng, 1)
    }

    /// [`Learner::update_fused`] with the value network's half of each minibatch step on a
    /// second thread when `threads` ≥ 2: the same result, bit for bit.
    pub fn update_fused_on(
        &mut self,
        batch: &TrainingBatch,
        settings: &UpdateSettings,
        lr: f64,
        rng: &mut Rng,
        threads: usize,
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
            threads,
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

/// The policy's part of the optimizer's state, and the step count both networks share.
struct PolicyAdam<'a> {
    config: AdamConfig,
    first_moments: &'a mut [f32],
    second_moments: &'a mut [f32],
    step: &'a mut u64,
}

/// What an update needs besides the state it changes: the networks, the trained ranges and
/// every buffer, allocated once.
struct FusedUpdate<'s> {
    settings: &'s UpdateSettings,
    layout: ParamLayout,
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
    /// gSDE: σ² of the noise matrix at this step's parameters, the minibatch's per-row log-std
    /// ½ ln(z²·σ² + ε), and the loss's gradient on it.
    sigma_sq: Vec<f32>,
    row_log_std: Vec<f32>,
    d_row_log_std: Vec<f32>,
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
        let log_std_len: usize = layout.log_std_shape().iter().product();
        let log_std = policy_len - log_std_len..policy_len;
        let trained = if settings.log_std_mode == LogStdMode::Fixed {
            vec![0..log_std.start, log_std.end..total]
        } else {
            std::iter::once(0..total).collect()
        };
        let policy = Mlp::policy(layout, settings.tanh_mean);
        let value = Mlp::value(layout);
        let mb = settings.minibatch_size.min(rows).max(1);
        Self {
            settings,
            layout: layout.clone(),
            policy_buffers: policy.buffers(mb),
            value_buffers: value.buffers(mb),
            policy,
            value,
            obs_dim,
            act_dim,
            log_std,
            trained,
            scratch: Scratch::new(mb, act_dim),
            sigma_sq: vec![0.0; log_std_len],
            row_log_std: vec![0.0; mb * act_dim],
            d_row_log_std: vec![0.0; mb * act_dim],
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

    /// The update's loop, in the order of [`Learner::update`], the value network's half of
    /// each minibatch step on a second thread if `threads` ≥ 2.
    #[allow(clippy::too_many_arguments)]
    fn run(
        mut self,
        params: &mut [f32],
        adam: &mut FlatAdam,
        kl_beta: &mut f64,
        batch: &TrainingBatch,
        lr: f64,
        rng: &mut Rng,
        threads: usize,
    ) -> UpdateStats {
        let settings = self.settings;
        if settings.objective == Objective::Trpo {
            // β only reported: TRPO has no penalty to adapt.
            let beta = settings.kl_beta(*kl_beta);
            return UpdateStats {
                kl_beta: beta,
                ..self.run_trpo(&settings.trpo, params, adam, batch, lr, rng)
            };
        }
        let policy_len = self.log_std.end;
        let (policy_params, value_params) = params.split_at_mut(policy_len);
        let (policy_first, value_first) = adam.first_moments.split_at_mut(policy_len);
        let (policy_second, value_second) = adam.second_moments.split_at_mut(policy_len);
        let value = ValueWork::new(
            &self.layout,
            settings,
            batch,
            self.obs.len() / self.obs_dim.max(1),
            value_params,
            value_first,
            value_second,
        );
        let policy_adam = PolicyAdam {
            config: adam.config,
            first_moments: policy_first,
            second_moments: policy_second,
            step: &mut adam.step,
        };
        let epochs = |side: &mut ValueSide<'_, '_>| {
            self.epochs(policy_params, policy_adam, kl_beta, batch, lr, rng, side)
        };
        if threads < 2 {
            return epochs(&mut ValueSide::Here(Box::new(value)));
        }
        let link = Link::default();
        std::thread::scope(|scope| {
            scope.spawn(|| link.serve(value));
            let _going = link.policy_side();
            let stats = epochs(&mut ValueSide::Beside(&link));
            link.finish();
            stats
        })
    }

    /// The K epochs of minibatch steps: the policy's half here on `params` (the policy's part
    /// of the flat buffer), the value network's by `value`.
    #[allow(clippy::too_many_arguments)]
    fn epochs(
        &mut self,
        params: &mut [f32],
        adam: PolicyAdam<'_>,
        kl_beta: &mut f64,
        batch: &TrainingBatch,
        lr: f64,
        rng: &mut Rng,
        value: &mut ValueSide<'_, '_>,
    ) -> UpdateStats {
        let settings = self.settings;
        let rows = batch.rows;
        let act_dim = self.act_dim;
        let policy_len = params.len();
        // The trained ranges within the policy's part (the value network is always trained).
        let policy_trained: Vec<Range<usize>> = self
            .trained
            .iter()
            .filter(|range| range.start < policy_len)
            .map(|range| range.start..range.end.min(policy_len))
            .collect();

        // Advantages: normalized once here, or per minibatch below.
        let mut advantages = batch.advantages.clone();
        settings.normalize_in(AdvantageNormScope::Batch, &mut advantages);

        // θ_old's means, needed by the KL penalty.
        let old_means = if settings.kl_penalty() {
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
            value.begin_epoch(&indices);
            for (number, chunk) in indices.chunks(settings.minibatch_size).enumerate() {
                let n = chunk.len();
                let first = number * settings.minibatch_size;
                value.start(first..first + n);
                self.gather(chunk, batch, &advantages, &old_means);
                settings.normalize_in(AdvantageNormScope::Minibatch, &mut self.advantages[..n]);

                // Forward the policy, its loss terms, and back through it.
                self.policy
                    .forward(params, &self.obs, n, &mut self.policy_buffers);
                let (policy_grad, value_grad) = self.grad.split_at_mut(policy_len);
                let log_std_grad = &mut policy_grad[self.log_std.clone()];
                let per_row = self.layout.state_dependent_noise;
                let features = self.policy.features(&self.policy_buffers, &self.obs, n);
                if per_row {
                    for (s, &ls) in self.sigma_sq.iter_mut().zip(&params[self.log_std.clone()]) {
                        *s = (2.0 * ls).exp();
                    }
                    row_log_std(
                        features,
                        &self.sigma_sq,
                        act_dim,
                        &mut self.row_log_std[..n * act_dim],
                    );
                }
                let policy_losses = policy_terms(
                    settings,
                    beta,
                    &Minibatch {
                        rows: n,
                        means: self.policy.output(&self.policy_buffers, n),
                        log_std: if per_row {
                            &self.row_log_std[..n * act_dim]
                        } else {
                            &params[self.log_std.clone()]
                        },
                        per_row_log_std: per_row,
                        actions: &self.actions,
                        old_log_probs: &self.old_log_probs,
                        advantages: &self.advantages,
                        old_means: &self.old_means,
                        // θ_old's σ as the update began, as the reference's `frozen` copy.
                        old_log_std: &old_log_std,
                    },
                    &mut self.scratch,
                    &mut self.d_means,
                    if per_row {
                        &mut self.d_row_log_std[..n * act_dim]
                    } else {
                        log_std_grad
                    },
                );
                if per_row {
                    chain_row_log_std(
                        features,
                        &self.sigma_sq,
                        act_dim,
                        &self.row_log_std[..n * act_dim],
                        &self.d_row_log_std[..n * act_dim],
                        log_std_grad,
                    );
                }
                self.policy.backward(
                    params,
                    &self.obs,
                    n,
                    &mut self.policy_buffers,
                    &self.d_means,
                    policy_grad,
                );
                let losses = MinibatchLoss {
                    value_loss: value.finish(value_grad),
                    ..policy_losses
                };

                // Global clipping over the trained parameters, then Adam, each network on its
                // own part.
                let max_norm = settings.max_grad_norm.unwrap_or(f64::INFINITY);
                let grad_norm = grad_norm(&self.grad, &self.trained);
                if !grad_norm.is_finite() {
                    value.apply(None);
                    stats.skipped_steps += 1;
                    continue;
                }
                let clip_scale = clip_scale(grad_norm, max_norm);
                *adam.step += 1;
                let adam_step = AdamStep::new(adam.config, *adam.step, lr);
                value.apply(Some(ValueStep {
                    clip_scale,
                    adam: adam_step,
                }));
                for range in &policy_trained {
                    let grad = &mut self.grad[range.clone()];
                    if let Some(scale) = clip_scale {
                        scale_gradients(grad, scale);
                    }
                    adam_step.apply(
                        &mut params[range.clone()],
                        &mut adam.first_moments[range.clone()],
                        &mut adam.second_moments[range.clone()],
                        grad,
                    );
                }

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
        if settings.objective == Objective::KlPenalty {
            let means = self.all_means(params, &batch.obs, rows);
            let log_std = &params[self.log_std.clone()];
            let kl = loss::mean_diag_gaussian_kl(&old_means, &old_log_std, &means, log_std);
            *kl_beta = loss::adapt_kl_beta(*kl_beta, kl, settings.kl_target);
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

/// gSDE's per-row log-std `[rows, act_dim]`: ½ ln(Σ_i z_ri² σ_ij² + ε) for the features `z`
/// (`[rows, features]`) and `sigma_sq` (σ², `[features, act_dim]`), as the reference's
/// `ActorCritic::distribution`.
fn row_log_std(features: &[f32], sigma_sq: &[f32], act_dim: usize, out: &mut [f32]) {
    let width = sigma_sq.len() / act_dim.max(1);
    let rows = out.len() / act_dim.max(1);
    for r in 0..rows {
        let z = &features[r * width..(r + 1) * width];
        for j in 0..act_dim {
            let variance: f32 = z
                .iter()
                .enumerate()
                .map(|(i, &z)| z * z * sigma_sq[i * act_dim + j])
                .sum();
            out[r * act_dim + j] = 0.5 * (variance + model::policy::GSDE_EPSILON).ln();
        }
    }
}

/// The gradient on gSDE's log σ from the one on each row's log-std (`d_row`): since
/// ∂ log s_rj / ∂ log σ_ij = z_ri² σ_ij² / s_rj², it is Σ_r d_row_rj · z_ri² σ_ij² / s_rj²
/// (`sigma_sq` holds σ²); the features get none (detached, as the reference's).
fn chain_row_log_std(
    features: &[f32],
    sigma_sq: &[f32],
    act_dim: usize,
    row_log_std: &[f32],
    d_row: &[f32],
    grad: &mut [f32],
) {
    let width = sigma_sq.len() / act_dim.max(1);
    let rows = d_row.len() / act_dim.max(1);
    grad.fill(0.0);
    for r in 0..rows {
        let z = &features[r * width..(r + 1) * width];
        for j in 0..act_dim {
            let k = r * act_dim + j;
            let scale = d_row[k] * (-2.0 * row_log_std[k]).exp();
            for (i, &z) in z.iter().enumerate() {
                grad[i * act_dim + j] += scale * z * z * sigma_sq[i * act_dim + j];
            }
        }
    }
}
