//! TRPO on the fused path: the policy step of the study's Algorithm 1 over the whole batch, then
//! the value network fitted by K epochs of M-sample minibatches with Adam, the value term of the
//! PPO update (c1·L_VF, clipped to `max_grad_norm`) on the value parameters alone. TRPO and the
//! PPO objectives differ only in the policy step.
//!
//! The Fisher-vector product is the Hessian of the mean KL at θ_old, in closed form. With μ_θ(s)
//! the mean network's output and ℓ the state-independent log-std (σ = e^ℓ),
//!
//! ```text
//! KL̄(θ) = mean_s Σ_j ℓ_j − ℓ_old,j + (σ_old,j² + (μ_old,j(s) − μ_j(s))²) / (2σ_j²) − ½
//! ```
//!
//! Its first derivatives in (μ, ℓ) vanish at θ_old, and its second derivatives there are
//! ∂²/∂μ_j² = 1/σ_j², ∂²/∂ℓ_j² = 2 and ∂²/∂μ_j∂ℓ_j = 0. By the chain rule the Hessian in θ is
//! mean_s J_sᵀ diag(1/σ²) J_s on the mean network's parameters (J_s = ∂μ(s)/∂θ; the term with
//! μ's second derivatives is multiplied by ∂KL/∂μ = 0), 2·I on the log-std, and 0 between them:
//! exactly the Fisher information of the Gaussian policy. So
//!
//! ```text
//! F·v = (mean_s J_sᵀ diag(1/σ²) J_s v_net, 2·v_ℓ) + damping·v
//! ```
//!
//! is one forward-mode pass (J·v, [`Mlp::jvp`]) and one backward pass (Jᵀ·u, [`Mlp::backward`])
//! through the activations of θ_old, without second derivatives of the network.

use super::flat_adam::{clip_grad_norm, FlatAdam};
use super::mlp::{Mlp, MlpBuffers, TangentBuffers};
use super::objective::{value_loss, LN_2PI};
use super::FusedUpdate;
use crate::config::LogStdMode;
use crate::ppo::loss::mean_diag_gaussian_kl;
use crate::ppo::math::normalize_advantages;
use crate::ppo::trpo::{self, Trial, TrpoSettings, TrpoStats};
use crate::ppo::update::UpdateStats;
use crate::train::batch::TrainingBatch;
use rng::Rng;

impl FusedUpdate<'_> {
    /// The TRPO update: the policy step, then the value fitting.
    pub(super) fn run_trpo(
        mut self,
        trpo: &TrpoSettings,
        params: &mut [f32],
        adam: &mut FlatAdam,
        batch: &TrainingBatch,
        lr: f64,
        rng: &mut Rng,
    ) -> UpdateStats {
        let step = self.policy_step(trpo, params, batch);
        let mut stats = UpdateStats::default();
        self.fit_value(params, adam, batch, lr, rng, &mut stats);
        stats.finish(batch);
        // The policy's terms are the step's (of the policy it ended with), not averages over the
        // value network's minibatch steps.
        stats.policy_loss = step.policy_loss;
        stats.entropy = step.entropy;
        stats.approx_kl = step.kl;
        stats.clipfrac = step.clipfrac;
        stats.trpo = Some(step.stats);
        stats
    }

    /// Steps the policy's part of `params` (the mean network and the log-std) from θ_old to the
    /// line search's accepted step, or leaves it at θ_old.
    fn policy_step(
        &self,
        trpo: &TrpoSettings,
        params: &mut [f32],
        batch: &TrainingBatch,
    ) -> PolicyStep {
        let settings = self.settings;
        // The policy step sees the whole batch as one minibatch, so both scopes normalize it once.
        let mut advantages = batch.advantages.clone();
        if settings.advantage_norm.is_some() {
            normalize_advantages(
                &mut advantages,
                settings.advantage_std,
                settings.advantage_norm_eps,
            );
        }
        let mut problem = PolicyProblem::new(
            &self.policy,
            batch,
            advantages,
            &params[..self.log_std.end],
            settings.log_std_mode == LogStdMode::Learned,
            settings.ent_coef,
        );
        let (surrogate_old, g) = problem.surrogate_and_gradient();

        // s ≈ F⁻¹g, and the full step β·s whose quadratic KL model is δ.
        let direction = trpo::conjugate_gradient(
            |v, out| problem.fisher_product(v, out, trpo.cg_damping),
            &g,
            trpo.cg_iterations,
        );
        let mut product = vec![0.0; direction.len()];
        problem.fisher_product(&direction, &mut product, trpo.cg_damping);
        let full_step: Vec<f64> =
            match trpo::full_step_scale(trpo::dot(&direction, &product), trpo.max_kl) {
                Some(beta) => direction.iter().map(|s| beta * s).collect(),
                None => vec![0.0; direction.len()],
            };
        let expected_full = trpo::dot(&g, &full_step);

        let search = trpo::line_search(trpo, expected_full, |fraction| {
            problem.trial(&full_step, fraction, surrogate_old)
        });
        let policy = &mut params[..self.log_std.end];
        let (kl, improvement) = match search.accepted {
            Some((fraction, trial)) => {
                problem.step(&full_step, fraction, policy);
                (trial.kl, trial.improvement)
            }
            None => (0.0, 0.0),
        };
        let end = problem.report(policy, self.settings.clip);
        PolicyStep {
            policy_loss: -end.surrogate,
            entropy: end.entropy,
            kl,
            clipfrac: end.clipfrac,
            stats: TrpoStats {
                backtracks: search.backtracks,
                rejected: search.accepted.is_none(),
                surrogate_improvement: improvement,
            },
        }
    }

    /// K epochs of the value loss over shuffled minibatches of M, each one clipped and Adam
    /// step on the value parameters; the policy's parameters and moments stay as they are.
    /// `target_kl` does not stop these epochs: the policy does not move in them.
    fn fit_value(
        &mut self,
        params: &mut [f32],
        adam: &mut FlatAdam,
        batch: &TrainingBatch,
        lr: f64,
        rng: &mut Rng,
        stats: &mut UpdateStats,
    ) {
        let settings = self.settings;
        let value = self.log_std.end..params.len();
        let value = std::slice::from_ref(&value);
        let max_norm = settings.max_grad_norm.unwrap_or(f64::INFINITY);
        let mut indices: Vec<u32> = (0..batch.rows as u32).collect();
        for _ in 0..settings.epochs {
            stats.epochs_run += 1;
            rng.shuffle(&mut indices);
            for chunk in indices.chunks(settings.minibatch_size) {
                let n = chunk.len();
                self.gather(chunk, batch, &batch.advantages, &[]);
                self.value
                    .forward(params, &self.obs, n, &mut self.value_buffers);
                let loss = value_loss(
                    settings,
                    self.value.output(&self.value_buffers, n),
                    &self.returns[..n],
                    &self.old_values[..n],
                    &mut self.d_values,
                );
                self.value.backward(
                    params,
                    &self.obs,
                    n,
                    &mut self.value_buffers,
                    &self.d_values,
                    &mut self.grad,
                );
                let grad_norm = clip_grad_norm(&mut self.grad, value, max_norm);
                if !grad_norm.is_finite() {
                    stats.skipped_steps += 1;
                    continue;
                }
                adam.step(params, &self.grad, value, lr);
                stats.value_loss += f64::from(loss);
                stats.grad_norm += grad_norm;
                stats.minibatch_steps += 1;
            }
        }
    }
}

/// What the policy step reports.
struct PolicyStep {
    policy_loss: f64,
    entropy: f64,
    /// Mean KL(π_old ‖ π_new) of the accepted step; 0 when θ_old was kept.
    kl: f64,
    clipfrac: f64,
    stats: TrpoStats,
}

/// The policy's terms at the policy the step ended with.
struct Report {
    /// mean(r·Â), without the entropy bonus.
    surrogate: f64,
    entropy: f64,
    clipfrac: f64,
}

/// One policy step's problem: the batch, θ_old and its forward pass over all rows, which every
/// Fisher-vector product goes through, and the buffers of the trial steps.
pub(super) struct PolicyProblem<'b> {
    policy: &'b Mlp,
    obs: &'b [f32],
    actions: &'b [f32],
    old_log_probs: &'b [f32],
    advantages: Vec<f32>,
    rows: usize,
    act_dim: usize,
    /// The mean network's parameters are `..net_len` of the policy vector, the log-std after.
    net_len: usize,
    train_log_std: bool,
    ent_coef: f64,
    /// The policy's parameters at θ_old (the mean network, then the log-std).
    theta_old: Vec<f32>,
    /// θ_old's activations over the batch.
    old: MlpBuffers,
    old_means: Vec<f32>,
    /// 1/σ_old² per action dimension.
    inverse_variance: Vec<f32>,
    tangents: TangentBuffers,
    /// A direction of the policy vector, in f32 for the networks.
    tangent: Vec<f32>,
    /// ∂/∂ of the means per row, fed to the backward pass.
    row_grads: Vec<f32>,
    /// The backward pass's output over the policy vector.
    grad: Vec<f32>,
    trial_params: Vec<f32>,
    trial: MlpBuffers,
    ratios: Vec<f64>,
}

impl<'b> PolicyProblem<'b> {
    /// The problem of stepping `theta_old` (the policy's part of the flat parameters) on `batch`
    /// with the normalized `advantages`.
    pub(super) fn new(
        policy: &'b Mlp,
        batch: &'b TrainingBatch,
        advantages: Vec<f32>,
        theta_old: &[f32],
        train_log_std: bool,
        ent_coef: f64,
    ) -> Self {
        let rows = batch.rows;
        let act_dim = policy.out_dim();
        let net_len = theta_old.len() - act_dim;
        let mut old = policy.buffers(rows);
        policy.forward(theta_old, &batch.obs, rows, &mut old);
        let old_means = policy.output(&old, rows).to_vec();
        let inverse_variance = theta_old[net_len..]
            .iter()
            .map(|&l| (-2.0 * l).exp())
            .collect();
        Self {
            policy,
            obs: &batch.obs,
            actions: &batch.actions,
            old_log_probs: &batch.old_log_probs,
            advantages,
            rows,
            act_dim,
            net_len,
            train_log_std,
            ent_coef,
            theta_old: theta_old.to_vec(),
            old,
            old_means,
            inverse_variance,
            tangents: policy.tangent_buffers(rows),
            tangent: vec![0.0; net_len],
            row_grads: vec![0.0; rows * act_dim],
            grad: vec![0.0; theta_old.len()],
            trial_params: theta_old.to_vec(),
            trial: policy.buffers(rows),
            ratios: vec![0.0; rows],
        }
    }

    /// mean(r·Â) of the ratios last filled.
    fn mean_ratio_advantage(&self) -> f64 {
        let sum: f64 = self
            .ratios
            .iter()
            .zip(&self.advantages)
            .map(|(r, &a)| r * f64::from(a))
            .sum();
        sum / self.rows as f64
    }

    /// L(θ) = mean(r·Â) + c2·Σℓ (the entropy bonus without its constant) of the ratios last
    /// filled and the log-std `log_std`.
    fn surrogate(&self, log_std: &[f32]) -> f64 {
        let entropy: f64 = log_std.iter().map(|&l| f64::from(l)).sum();
        self.mean_ratio_advantage() + self.ent_coef * entropy
    }

    /// L(θ_old) and g = ∇L(θ_old) over the policy vector: through the means by the backward pass,
    /// ∂L/∂μ_kj = Â_k·r_k·z_kj/σ_j / rows; on the log-std, Σ_k Â_k·r_k·(z_kj² − 1) / rows + c2.
    pub(super) fn surrogate_and_gradient(&mut self) -> (f64, Vec<f64>) {
        let (rows, act_dim, net_len) = (self.rows, self.act_dim, self.net_len);
        let log_std = &self.theta_old[net_len..];
        let means = &self.old_means;
        fill_ratios(
            self.actions,
            self.old_log_probs,
            means,
            log_std,
            &mut self.ratios,
        );
        let surrogate = self.surrogate(log_std);
        let mut g = vec![0.0; net_len + act_dim];
        let inverse_std: Vec<f64> = log_std.iter().map(|&l| (-f64::from(l)).exp()).collect();
        for k in 0..rows {
            let weight = self.ratios[k] * f64::from(self.advantages[k]) / rows as f64;
            for j in 0..act_dim {
                let i = k * act_dim + j;
                let z = (f64::from(self.actions[i]) - f64::from(means[i])) * inverse_std[j];
                self.row_grads[i] = (weight * z * inverse_std[j]) as f32;
                g[net_len + j] += weight * (z * z - 1.0);
            }
        }
        self.policy.backward(
            &self.theta_old,
            self.obs,
            rows,
            &mut self.old,
            &self.row_grads,
            &mut self.grad,
        );
        for (g, &d) in g[..net_len].iter_mut().zip(&self.grad) {
            *g = f64::from(d);
        }
        for g in &mut g[net_len..] {
            *g = if self.train_log_std {
                *g + self.ent_coef
            } else {
                0.0
            };
        }
        (surrogate, g)
    }

    /// out = (F + damping·I)·v, F the KL Hessian at θ_old (the module's closed form); a fixed
    /// log-std is not part of the step, so its block is 0.
    pub(super) fn fisher_product(&mut self, v: &[f64], out: &mut [f64], damping: f64) {
        let (rows, act_dim, net_len) = (self.rows, self.act_dim, self.net_len);
        for (t, &x) in self.tangent.iter_mut().zip(&v[..net_len]) {
            *t = x as f32;
        }
        let jv = self.policy.jvp(
            &self.theta_old,
            &self.tangent,
            self.obs,
            rows,
            &self.old,
            &mut self.tangents,
        );
        let inv_rows = 1.0 / rows as f32;
        for (grads, jv) in self
            .row_grads
            .chunks_exact_mut(act_dim)
            .zip(jv.chunks_exact(act_dim))
        {
            for ((g, &x), &precision) in grads.iter_mut().zip(jv).zip(&self.inverse_variance) {
                *g = x * precision * inv_rows;
            }
        }
        self.policy.backward(
            &self.theta_old,
            self.obs,
            rows,
            &mut self.old,
            &self.row_grads,
            &mut self.grad,
        );
        for ((o, &x), &jtu) in out[..net_len].iter_mut().zip(&v[..net_len]).zip(&self.grad) {
            *o = f64::from(jtu) + damping * x;
        }
        for (o, &x) in out[net_len..].iter_mut().zip(&v[net_len..]) {
            *o = if self.train_log_std {
                (2.0 + damping) * x
            } else {
                0.0
            };
        }
    }

    /// θ_old + fraction·step into `policy` (the policy vector).
    pub(super) fn step(&self, step: &[f64], fraction: f64, policy: &mut [f32]) {
        for ((p, &old), &s) in policy.iter_mut().zip(&self.theta_old).zip(step) {
            *p = (f64::from(old) + fraction * s) as f32;
        }
    }

    /// The mean KL from θ_old and the surrogate's improvement over `surrogate_old` of the trial
    /// step θ_old + fraction·step.
    fn trial(&mut self, step: &[f64], fraction: f64, surrogate_old: f64) -> Trial {
        let mut trial_params = std::mem::take(&mut self.trial_params);
        self.step(step, fraction, &mut trial_params);
        let (kl, surrogate) = self.evaluate(&trial_params);
        self.trial_params = trial_params;
        Trial {
            kl,
            improvement: surrogate - surrogate_old,
        }
    }

    /// The mean KL from θ_old and L of the policy vector `policy`; its means stay in `trial`.
    fn evaluate(&mut self, policy: &[f32]) -> (f64, f64) {
        let rows = self.rows;
        let log_std = &policy[self.net_len..];
        self.policy.forward(policy, self.obs, rows, &mut self.trial);
        let means = self.policy.output(&self.trial, rows);
        let old_log_std = &self.theta_old[self.net_len..];
        let kl = mean_diag_gaussian_kl(&self.old_means, old_log_std, means, log_std);
        fill_ratios(
            self.actions,
            self.old_log_probs,
            means,
            log_std,
            &mut self.ratios,
        );
        (kl, self.surrogate(log_std))
    }

    /// The policy's terms at the policy vector `policy`.
    fn report(&mut self, policy: &[f32], clip: f64) -> Report {
        self.evaluate(policy);
        let act_dim = self.act_dim as f64;
        let log_std_sum: f64 = policy[self.net_len..].iter().map(|&l| f64::from(l)).sum();
        let clipped = self
            .ratios
            .iter()
            .filter(|&&r| (r - 1.0).abs() > clip)
            .count();
        Report {
            surrogate: self.mean_ratio_advantage(),
            entropy: log_std_sum + act_dim * 0.5 * (1.0 + LN_2PI),
            clipfrac: clipped as f64 / self.rows as f64,
        }
    }
}

/// r = π_θ(a|s) / π_behaviour(a|s) of every row into `ratios`, for the policy with means `means`
/// and log-std `log_std`; in f64, so that the line search compares small improvements exactly.
fn fill_ratios(
    actions: &[f32],
    old_log_probs: &[f32],
    means: &[f32],
    log_std: &[f32],
    ratios: &mut [f64],
) {
    let act_dim = log_std.len();
    let constant: f64 = log_std.iter().map(|&l| -f64::from(l) - 0.5 * LN_2PI).sum();
    for (k, ratio) in ratios.iter_mut().enumerate() {
        let mut log_prob = constant;
        for (j, &l) in log_std.iter().enumerate() {
            let i = k * act_dim + j;
            let z = (f64::from(actions[i]) - f64::from(means[i])) * (-f64::from(l)).exp();
            log_prob -= 0.5 * z * z;
        }
        *ratio = (log_prob - f64::from(old_log_probs[k])).exp();
    }
}
