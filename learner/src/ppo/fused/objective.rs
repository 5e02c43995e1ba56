//! The combined PPO loss of one minibatch, `L = −L_policy + c1·L_VF − c2·S`, and its gradient
//! with respect to the networks' outputs (means, log-std, values), written out by hand from the
//! reference's candle expressions in [`crate::ppo::loss`]. The log-std is the policy's
//! state-independent one or, with gSDE, one per row (the caller chains its gradient on to σ).
//!
//! Where the reference takes a `minimum`/`maximum` (the clips), the gradient goes where candle's
//! autograd sends it: to the operand equal to the result, half to each on a tie.

use crate::config::{Objective, ValueClipStyle, ValueLoss};
use crate::ppo::update::UpdateSettings;

/// ln(2π), the Gaussian normalising constant's logarithm.
pub(super) const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// One minibatch's inputs to the policy's terms, row `i` of every slice the same sample.
pub struct Minibatch<'a> {
    pub rows: usize,
    /// μ_θ(s), `[rows, act_dim]`.
    pub means: &'a [f32],
    /// log σ_θ: `[act_dim]`, or `[rows, act_dim]` where `per_row_log_std`.
    pub log_std: &'a [f32],
    /// Whether `log_std` (and the gradient written for it) has a row per sample (gSDE).
    pub per_row_log_std: bool,
    pub actions: &'a [f32],
    pub old_log_probs: &'a [f32],
    /// Â, already normalized where the settings ask for it.
    pub advantages: &'a [f32],
    /// μ_θold(s), `[rows, act_dim]`; read only by the KL penalty.
    pub old_means: &'a [f32],
    /// log σ_θold, `[act_dim]`; read only by the KL penalty (never per row: gSDE runs with the
    /// clip and CPI objectives only).
    pub old_log_std: &'a [f32],
}

/// The loss terms and diagnostics of one minibatch, as the reference reports them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinibatchLoss {
    pub policy_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub approx_kl: f32,
    pub clipfrac: f32,
}

/// Per-row scratch, allocated once per update.
pub struct Scratch {
    log_ratio: Vec<f32>,
    ratio: Vec<f32>,
    /// ∂L/∂ log π(a|s) per row.
    grad_log_prob: Vec<f32>,
    /// σ = exp(log σ) per action dimension (and per row with gSDE).
    sigma: Vec<f32>,
}

impl Scratch {
    pub fn new(rows: usize, act_dim: usize) -> Self {
        Self {
            log_ratio: vec![0.0; rows],
            ratio: vec![0.0; rows],
            grad_log_prob: vec![0.0; rows],
            sigma: vec![0.0; rows * act_dim],
        }
    }
}

/// The share of a `minimum`/`maximum`'s gradient that candle gives `operand` when the result
/// is `result` and the other operand `other`.
fn share(result: f32, operand: f32, other: f32) -> f32 {
    let hit = f32::from(u8::from(result == operand));
    let tie = f32::from(u8::from(result == other));
    hit / (tie + 1.0)
}

/// `clamp(x, lo, hi)` as candle computes it (`maximum(lo)` then `minimum(hi)`), with its
/// derivative.
fn clamp_with_grad(x: f32, lo: f32, hi: f32) -> (f32, f32) {
    let floored = x.max(lo);
    let clamped = floored.min(hi);
    (clamped, share(clamped, floored, hi) * share(floored, x, lo))
}

/// The policy's terms of the loss of `settings` on `batch`: every term but the value loss
/// (reported as 0; [`value_loss`] is the rest, computed beside it on the value network's
/// side), and the gradients with respect to the means and the log-std (`[act_dim]`, or
/// `[rows, act_dim]` where the batch's log-std is per row).
pub fn policy_terms(
    settings: &UpdateSettings,
    kl_beta: f64,
    batch: &Minibatch<'_>,
    scratch: &mut Scratch,
    grad_means: &mut [f32],
    grad_log_std: &mut [f32],
) -> MinibatchLoss {
    let rows = batch.rows;
    let per_row = batch.per_row_log_std;
    let act_dim = if per_row {
        batch.log_std.len() / rows.max(1)
    } else {
        batch.log_std.len()
    };
    // Where row i's log σ_j (and its σ and gradient) lies.
    let at = |i: usize, j: usize| if per_row { i * act_dim + j } else { j };
    let inv_rows = 1.0 / rows as f32;

    // Policy: log π_θ(a|s) and the ratio r = π_θ / π_θold.
    for (sigma, log_std) in scratch.sigma.iter_mut().zip(batch.log_std) {
        *sigma = log_std.exp();
    }
    let sigma = &scratch.sigma[..batch.log_std.len()];
    let half_ln_2pi = (-0.5 * LN_2PI) as f32;
    for i in 0..rows {
        let mut log_prob = 0.0f32;
        for j in 0..act_dim {
            let k = i * act_dim + j;
            let z = (batch.actions[k] - batch.means[k]) / sigma[at(i, j)];
            log_prob += z * z * -0.5 + half_ln_2pi - batch.log_std[at(i, j)];
        }
        let log_ratio = log_prob - batch.old_log_probs[i];
        scratch.log_ratio[i] = log_ratio;
        scratch.ratio[i] = log_ratio.exp();
    }

    // The surrogate and ∂L/∂r, then ∂L/∂ log π = ∂L/∂r · r.
    let mut surrogate_sum = 0.0f32;
    let advantages = &batch.advantages[..rows];
    let ratio = &scratch.ratio[..rows];
    match settings.objective {
        Objective::Clip => {
            let (lo, hi) = ((1.0 - settings.clip) as f32, (1.0 + settings.clip) as f32);
            for i in 0..rows {
                let (r, a) = (ratio[i], advantages[i]);
                let (clipped, d_clipped) = clamp_with_grad(r, lo, hi);
                let (unclipped_term, clipped_term) = (r * a, clipped * a);
                let term = unclipped_term.min(clipped_term);
                surrogate_sum += term;
                let d_term = share(term, unclipped_term, clipped_term) * a
                    + share(term, clipped_term, unclipped_term) * a * d_clipped;
                scratch.grad_log_prob[i] = -inv_rows * d_term * r;
            }
        }
        Objective::Cpi | Objective::KlPenalty | Objective::KlPenaltyFixed | Objective::Trpo => {
            for i in 0..rows {
                surrogate_sum += ratio[i] * advantages[i];
                scratch.grad_log_prob[i] = -inv_rows * advantages[i] * ratio[i];
            }
        }
    }
    let surrogate = surrogate_sum * inv_rows;

    // ∂ log π/∂μ = z/σ, ∂ log π/∂ log σ = z² − 1.
    grad_log_std.fill(0.0);
    for i in 0..rows {
        let g = scratch.grad_log_prob[i];
        for j in 0..act_dim {
            let k = i * act_dim + j;
            let sigma = sigma[at(i, j)];
            let z = (batch.actions[k] - batch.means[k]) / sigma;
            grad_means[k] = g * z / sigma;
            grad_log_std[at(i, j)] += g * (z * z - 1.0);
        }
    }

    let policy_loss = match settings.objective {
        // TRPO's surrogate is L^CPI (its policy step is `super::trpo`'s, not this loss's).
        Objective::Clip | Objective::Cpi | Objective::Trpo => -surrogate,
        Objective::KlPenalty | Objective::KlPenaltyFixed => {
            // KL(π_old ‖ π_θ) = Σ_j log σ − log σ_old + (σ_old² + (μ_old − μ)²)/(2σ²) − ½.
            let coef = kl_beta as f32 * inv_rows;
            let mut kl_sum = 0.0f32;
            for i in 0..rows {
                let mut kl = 0.0f32;
                for (j, d_log_std) in grad_log_std.iter_mut().enumerate() {
                    let k = i * act_dim + j;
                    let variance_old = (batch.old_log_std[j] * 2.0).exp();
                    let variance = (batch.log_std[j] * 2.0).exp();
                    let gap = batch.old_means[k] - batch.means[k];
                    let spread = variance_old + gap * gap;
                    kl +=
                        spread / (variance * 2.0) + (batch.log_std[j] - batch.old_log_std[j]) - 0.5;
                    grad_means[k] += coef * (-gap / variance);
                    *d_log_std += coef * (1.0 - spread / variance);
                }
                kl_sum += kl;
            }
            (kl_sum * inv_rows) * kl_beta as f32 - surrogate
        }
    };

    // Entropy of the diagonal Gaussian, its mean over rows: ∂S/∂ log σ_j = 1, or 1/rows for
    // each row's own.
    let constant = (act_dim as f64 * 0.5 * (1.0 + LN_2PI)) as f32;
    let ent_coef = settings.ent_coef as f32;
    let entropy = if per_row {
        for g in grad_log_std.iter_mut() {
            *g -= ent_coef * inv_rows;
        }
        batch.log_std.iter().sum::<f32>() * inv_rows + constant
    } else {
        for g in grad_log_std.iter_mut() {
            *g -= ent_coef;
        }
        batch.log_std.iter().sum::<f32>() + constant
    };

    let approx_kl = scratch.log_ratio[..rows]
        .iter()
        .map(|&x| f64::from(x).exp_m1() - f64::from(x))
        .sum::<f64>()
        / rows as f64;
    let clipped = ratio
        .iter()
        .filter(|&&r| (f64::from(r) - 1.0).abs() > settings.clip)
        .count();
    MinibatchLoss {
        policy_loss,
        value_loss: 0.0,
        entropy,
        approx_kl: approx_kl as f32,
        clipfrac: (clipped as f64 / rows as f64) as f32,
    }
}

/// The value loss of the predictions `values` against `returns` (`old_values`, the rollout's,
/// for clipping), writing c1·∂L_VF/∂V into `grad_values`.
pub fn value_loss(
    settings: &UpdateSettings,
    values: &[f32],
    returns: &[f32],
    old_values: &[f32],
    grad_values: &mut [f32],
) -> f32 {
    let rows = values.len();
    let inv_rows = 1.0 / rows as f32;
    let vf_coef = settings.vf_coef as f32;
    let delta = settings.huber_delta as f32;
    let mut sum = 0.0f32;
    for (i, grad) in grad_values[..rows].iter_mut().enumerate() {
        let (v, target) = (values[i], returns[i]);
        let (loss, d_loss) = match settings.value_clip {
            None => match settings.value_loss {
                ValueLoss::Mse => {
                    let e = v - target;
                    (e * e, 2.0 * e)
                }
                ValueLoss::Huber => huber(v - target, delta),
            },
            Some(clip) if settings.value_clip_style == ValueClipStyle::Sb3 => {
                // SB3: the plain loss of V_old + clamp(V − V_old, −clip, clip).
                let clip = clip as f32;
                let old = old_values[i];
                let (step, d_step) = clamp_with_grad(v - old, -clip, clip);
                let e = old + step - target;
                let (loss, d_loss) = match settings.value_loss {
                    ValueLoss::Mse => (e * e, 2.0 * e),
                    ValueLoss::Huber => huber(e, delta),
                };
                (loss, d_loss * d_step)
            }
            Some(clip) => {
                // CleanRL: max(error(V), error(V_old + clamp(V − V_old, −clip, clip))).
                let clip = clip as f32;
                let old = old_values[i];
                let (step, d_step) = clamp_with_grad(v - old, -clip, clip);
                let error = |residual: f32| match settings.value_loss {
                    ValueLoss::Mse => (residual * residual * 0.5, residual),
                    ValueLoss::Huber => huber(residual, delta),
                };
                let (plain, d_plain) = error(v - target);
                let (clipped, d_clipped) = error(old + step - target);
                let worst = plain.max(clipped);
                let d = share(worst, plain, clipped) * d_plain
                    + share(worst, clipped, plain) * d_clipped * d_step;
                (worst, d)
            }
        };
        sum += loss;
        *grad = vf_coef * d_loss * inv_rows;
    }
    sum * inv_rows
}

/// Huber of the error `e` and its derivative, as the reference's `½q² + δ(|e| − q)` with
/// `q = min(|e|, δ)`.
fn huber(e: f32, delta: f32) -> (f32, f32) {
    let magnitude = e.abs();
    let quadratic = magnitude.min(delta);
    let linear = magnitude - quadratic;
    let value = quadratic * quadratic * 0.5 + linear * delta;
    let d_quadratic = share(quadratic, magnitude, delta);
    let d_magnitude = delta + (quadratic - delta) * d_quadratic;
    let sign = if e >= 0.0 { 1.0 } else { -1.0 };
    (value, d_magnitude * sign)
}
