//! PPO's objectives and the diagonal-Gaussian policy's densities, as differentiable candle
//! tensor functions (used inside the training step), plus plain-number diagnostics.
//!
//! Shapes: `[batch, act_dim]` for means and actions, `[act_dim]` for a state-independent
//! log-std (a `[batch, act_dim]` one broadcasts too), `[batch]` for ratios, advantages, values
//! and returns. Element-wise pairs must have the same shape: a `[batch, 1]` against a `[batch]`
//! is an error rather than a silent `[batch, batch]` broadcast. Every loss is a scalar to
//! minimise.

use crate::config::{ValueClipStyle, ValueLoss};
use candle_core::{DType, Result, Tensor, D};

/// ln(2π), the Gaussian normalising constant's logarithm.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Log-density of `actions` under N(mean, diag(exp(log_std)²)), summed over action dimensions:
/// `Σ_i −½((a_i − μ_i)/σ_i)² − log σ_i − ½ ln 2π`. Shape `[batch]`.
pub fn log_prob(mean: &Tensor, log_std: &Tensor, actions: &Tensor) -> Result<Tensor> {
    let standardized = actions.sub(mean)?.broadcast_div(&log_std.exp()?)?;
    standardized
        .sqr()?
        .affine(-0.5, -0.5 * LN_2PI)?
        .broadcast_sub(log_std)?
        .sum(D::Minus1)
}

/// Entropy of the diagonal Gaussian, `Σ_i ½ + ½ ln 2π + log σ_i` per sample, shape `[batch]`:
/// for a state-independent `log_std` (`[act_dim]`) the same for each of the `batch` samples, for
/// gSDE's per-sample one (`[batch, act_dim]`) row by row.
pub fn entropy(log_std: &Tensor, batch: usize) -> Result<Tensor> {
    if let Ok((rows, act_dim)) = log_std.dims2() {
        if rows != batch {
            candle_core::bail!("{rows} rows of log-std for a batch of {batch}");
        }
        return log_std
            .sum(D::Minus1)?
            .affine(1.0, act_dim as f64 * 0.5 * (1.0 + LN_2PI));
    }
    let act_dim = log_std.dims1()?;
    log_std
        .sum_all()?
        .affine(1.0, act_dim as f64 * 0.5 * (1.0 + LN_2PI))?
        .broadcast_as(batch)
}

/// KL(π_old ‖ π_new) of two diagonal Gaussians, in closed form, summed over action dimensions:
/// `Σ_i log σ_new − log σ_old + (σ_old² + (μ_old − μ_new)²) / (2σ_new²) − ½`. Shape `[batch]`.
///
/// This is the direction of the PPO paper's L_KLPEN (expectation under the old policy).
/// Detach the old policy's tensors; gradients flow into the new one.
pub fn diag_gaussian_kl(
    mean_old: &Tensor,
    log_std_old: &Tensor,
    mean_new: &Tensor,
    log_std_new: &Tensor,
) -> Result<Tensor> {
    let variance_old = log_std_old.affine(2.0, 0.0)?.exp()?;
    let twice_variance_new = log_std_new.affine(2.0, 0.0)?.exp()?.affine(2.0, 0.0)?;
    let spread = mean_old
        .sub(mean_new)?
        .sqr()?
        .broadcast_add(&variance_old)?
        .broadcast_div(&twice_variance_new)?;
    spread
        .broadcast_add(&log_std_new.broadcast_sub(log_std_old)?)?
        .affine(1.0, -0.5)?
        .sum(D::Minus1)
}

/// PPO's clipped surrogate L_CLIP (eq. 7 of the paper), negated to be minimised:
/// `−mean(min(r·A, clip(r, 1 − ε, 1 + ε)·A))`.
pub fn clipped_surrogate_loss(ratio: &Tensor, advantages: &Tensor, clip: f64) -> Result<Tensor> {
    let unclipped = ratio.mul(advantages)?;
    let clipped = ratio.clamp(1.0 - clip, 1.0 + clip)?.mul(advantages)?;
    unclipped.minimum(&clipped)?.mean_all()?.neg()
}

/// The unclipped conservative-policy-iteration surrogate L_CPI (eq. 6), negated:
/// `−mean(r·A)`. The paper's "no clipping or penalty" baseline.
pub fn cpi_loss(ratio: &Tensor, advantages: &Tensor) -> Result<Tensor> {
    ratio.mul(advantages)?.mean_all()?.neg()
}

/// The KL-penalised surrogate L_KLPEN (eq. 8), negated: `−mean(r·A − β·KL)` where `kl` is the
/// per-sample KL(π_old ‖ π_new) from [`diag_gaussian_kl`]. Adapt `beta` between iterations with
/// [`adapt_kl_beta`] from [`mean_diag_gaussian_kl`] of the updated policy.
pub fn kl_penalty_loss(
    ratio: &Tensor,
    advantages: &Tensor,
    kl: &Tensor,
    beta: f64,
) -> Result<Tensor> {
    let surrogate = ratio.mul(advantages)?.mean_all()?;
    let penalty = kl.mean_all()?.affine(beta, 0.0)?;
    penalty.sub(&surrogate)
}

/// The mean over the batch of KL(π_old ‖ π_new) for a diagonal Gaussian policy with a
/// state-independent log-std, in closed form as [`diag_gaussian_kl`] and in f64: the KL of
/// the policy an update ended with, which [`adapt_kl_beta`] reads. `old_means` and `means`
/// are `[batch, act_dim]` row-major; an empty batch has KL 0.
///
/// # Panics
/// If the shapes disagree.
pub fn mean_diag_gaussian_kl(
    old_means: &[f32],
    old_log_std: &[f32],
    means: &[f32],
    log_std: &[f32],
) -> f64 {
    let act_dim = log_std.len();
    assert_eq!(old_log_std.len(), act_dim, "old log-std length");
    assert_eq!(old_means.len(), means.len(), "means length");
    assert!(
        act_dim > 0 && means.len().is_multiple_of(act_dim),
        "means shape"
    );
    let rows = means.len() / act_dim;
    if rows == 0 {
        return 0.0;
    }
    // Σ_j log σ_new − log σ_old − ½, and 1/(2σ_new²), the same for every row.
    let (mut constant, mut old_variance, mut half_precision) = (0.0, Vec::new(), Vec::new());
    for (&old, &new) in old_log_std.iter().zip(log_std) {
        let (old, new) = (f64::from(old), f64::from(new));
        constant += new - old - 0.5;
        old_variance.push((2.0 * old).exp());
        half_precision.push(0.5 * (-2.0 * new).exp());
    }
    let mut sum = 0.0;
    for (old_row, row) in old_means.chunks(act_dim).zip(means.chunks(act_dim)) {
        for j in 0..act_dim {
            let gap = f64::from(old_row[j]) - f64::from(row[j]);
            sum += (old_variance[j] + gap * gap) * half_precision[j];
        }
    }
    sum / rows as f64 + constant
}

/// The PPO paper's adaptive-β rule (§4): after an update whose policy ended at mean KL `kl` from
/// θ_old, halve β when the policy moved too little (`kl < d_targ / 1.5`), double it when it moved too much
/// (`kl > 1.5·d_targ`), keep it otherwise.
pub fn adapt_kl_beta(beta: f64, kl: f64, d_targ: f64) -> f64 {
    if kl < d_targ / 1.5 {
        beta / 2.0
    } else if kl > d_targ * 1.5 {
        beta * 2.0
    } else {
        beta
    }
}

/// Mean squared error `mean((pred − target)²)`, without a ½ (torch's `mse_loss`, as SB3 uses).
pub fn mse_value_loss(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    pred.sub(target)?.sqr()?.mean_all()
}

/// Mean Huber loss: `½e²` where `|e| ≤ δ`, `δ(|e| − ½δ)` beyond (torch's `HuberLoss(delta)`).
/// At δ = 1, the study's setting, it equals torch's `smooth_l1_loss`; for other δ smooth L1 is
/// this divided by δ.
pub fn huber_value_loss(pred: &Tensor, target: &Tensor, delta: f64) -> Result<Tensor> {
    huber_elementwise(&pred.sub(target)?, delta)?.mean_all()
}

/// Element-wise Huber written as `½q² + δ(|e| − q)` with `q = min(|e|, δ)`, which is smooth
/// and needs no branch-selecting mask.
fn huber_elementwise(error: &Tensor, delta: f64) -> Result<Tensor> {
    let magnitude = error.abs()?;
    let quadratic = magnitude.minimum(delta)?;
    let linear = magnitude.sub(&quadratic)?;
    quadratic
        .sqr()?
        .affine(0.5, 0.0)?
        .add(&linear.affine(delta, 0.0)?)
}

/// The value loss of `kind` without clipping: [`mse_value_loss`] or [`huber_value_loss`] (with
/// threshold `huber_delta`).
pub fn value_loss(
    pred: &Tensor,
    target: &Tensor,
    kind: ValueLoss,
    huber_delta: f64,
) -> Result<Tensor> {
    match kind {
        ValueLoss::Mse => mse_value_loss(pred, target),
        ValueLoss::Huber => huber_value_loss(pred, target, huber_delta),
    }
}

/// Value loss with value clipping of `style`: the prediction may move at most `clip` from
/// `old_values`, the values recorded at collection time.
///
/// [`ValueClipStyle::Sb3`] is the plain loss of `kind` on the clipped prediction;
/// [`ValueClipStyle::CleanRl`] the element-wise maximum of the clipped and unclipped errors
/// (pessimistic, like L_CLIP), and for `Mse` the error is `½(v − target)²`, CleanRL's ½ (half
/// of [`mse_value_loss`] when nothing is clipped; with CleanRL's `vf_coef` 0.5 the squared
/// error is weighted by 0.25). Huber's quadratic branch already carries that ½.
pub fn clipped_value_loss(
    pred: &Tensor,
    old_values: &Tensor,
    target: &Tensor,
    clip: f64,
    kind: ValueLoss,
    huber_delta: f64,
    style: ValueClipStyle,
) -> Result<Tensor> {
    let clipped_pred = old_values.add(&pred.sub(old_values)?.clamp(-clip, clip)?)?;
    if style == ValueClipStyle::Sb3 {
        return value_loss(&clipped_pred, target, kind, huber_delta);
    }
    let error = |prediction: &Tensor| -> Result<Tensor> {
        let residual = prediction.sub(target)?;
        match kind {
            ValueLoss::Mse => residual.sqr()?.affine(0.5, 0.0),
            ValueLoss::Huber => huber_elementwise(&residual, huber_delta),
        }
    };
    error(pred)?.maximum(&error(&clipped_pred)?)?.mean_all()
}

/// The "k3" estimator of KL(π_old ‖ π_new) from `log_ratio = log π_new − log π_old` of samples
/// drawn from π_old: `mean((r − 1) − log r)`. Non-negative, unbiased; CleanRL's `approx_kl`.
/// A diagnostic (not differentiated); computed in f64.
pub fn approx_kl(log_ratio: &Tensor) -> Result<f32> {
    let log_ratio = to_f64_vec(log_ratio)?;
    let sum: f64 = log_ratio.iter().map(|&x| x.exp_m1() - x).sum();
    Ok((sum / log_ratio.len() as f64) as f32)
}

/// Fraction of samples whose ratio lies outside `[1 − ε, 1 + ε]`, i.e. `|r − 1| > ε`.
/// A diagnostic (not differentiated).
pub fn clip_fraction(ratio: &Tensor, clip: f64) -> Result<f32> {
    let ratio = to_f64_vec(ratio)?;
    let clipped = ratio.iter().filter(|&&r| (r - 1.0).abs() > clip).count();
    Ok((clipped as f64 / ratio.len() as f64) as f32)
}

fn to_f64_vec(tensor: &Tensor) -> Result<Vec<f64>> {
    tensor.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::AdvantageStd;
    use crate::golden::{extra, f32s, f64s, golden};
    use crate::ppo::math::normalize_advantages;
    use candle_core::{Device, Var};
    use serde_json::Value;

    /// A tensor of the golden numbers in `dtype`, shaped `shape`.
    fn tensor(values: &[f64], shape: &[usize], dtype: DType) -> Tensor {
        Tensor::from_slice(values, shape, &Device::Cpu)
            .unwrap()
            .to_dtype(dtype)
            .unwrap()
    }

    fn scalar(t: &Tensor) -> f64 {
        t.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap()
    }

    fn assert_close(actual: f64, expected: f64, tol: f64, what: &str) {
        let err = (actual - expected).abs();
        assert!(
            err <= tol * expected.abs().max(1e-3),
            "{what}: got {actual}, expected {expected} (error {err:e})"
        );
    }

    /// In f32 (what training uses) within 1e-5, and in f64 to near machine precision, which
    /// shows the formulas, not just the rounding, agree with the reference.
    const PRECISIONS: [(DType, f64); 2] = [(DType::F32, 1e-5), (DType::F64, 1e-10)];

    /// Diagonal-Gaussian log-prob and entropy match torch's `Normal(...).log_prob/entropy`
    /// summed over action dimensions.
    #[test]
    fn diag_gaussian_matches_golden() {
        let golden = golden();
        let block = &golden["diag_gaussian"];
        let batch = block["batch"].as_u64().unwrap() as usize;
        let act_dim = block["act_dim"].as_u64().unwrap() as usize;
        for (dtype, tol) in PRECISIONS {
            let mean = tensor(&f64s(&block["mean"]), &[batch, act_dim], dtype);
            let log_std = tensor(&f64s(&block["log_std"]), &[act_dim], dtype);
            let actions = tensor(&f64s(&block["actions"]), &[batch, act_dim], dtype);

            let log_probs = to_f64_vec(&log_prob(&mean, &log_std, &actions).unwrap()).unwrap();
            let entropies = to_f64_vec(&entropy(&log_std, batch).unwrap()).unwrap();
            for (i, (got, want)) in log_probs.iter().zip(f64s(&block["log_prob"])).enumerate() {
                assert_close(*got, want, tol, &format!("log_prob[{i}] {dtype:?}"));
            }
            for (i, (got, want)) in entropies.iter().zip(f64s(&block["entropy"])).enumerate() {
                assert_close(*got, want, tol, &format!("entropy[{i}] {dtype:?}"));
            }
        }
    }

    struct LossInputs {
        ratio: Tensor,
        log_ratio: Tensor,
        raw_advantages: Tensor,
        sb3_advantages: Tensor,
        returns: Tensor,
        values: Tensor,
    }

    fn loss_inputs(block: &Value, dtype: DType) -> LossInputs {
        let old = f64s(&block["old_log_prob"]);
        let new = f64s(&block["new_log_prob"]);
        let n = old.len();
        let log_ratio: Vec<f64> = new.iter().zip(&old).map(|(n, o)| n - o).collect();
        let raw = f64s(&block["advantages"]);
        let mut sb3: Vec<f32> = raw.iter().map(|&a| a as f32).collect();
        normalize_advantages(&mut sb3, AdvantageStd::Sample, 1e-8);
        let sb3_advantages = if dtype == DType::F64 {
            tensor(&f64s(&block["adv_normalized_sb3"]), &[n], dtype)
        } else {
            Tensor::from_slice(&sb3, n, &Device::Cpu).unwrap()
        };
        let log_ratio = tensor(&log_ratio, &[n], dtype);
        LossInputs {
            ratio: log_ratio.exp().unwrap(),
            log_ratio,
            raw_advantages: tensor(&raw, &[n], dtype),
            sb3_advantages,
            returns: tensor(&f64s(&block["returns"]), &[n], dtype),
            values: tensor(&f64s(&block["values_pred"]), &[n], dtype),
        }
    }

    /// The policy losses (clipped with SB3-normalized and with raw advantages, CPI) and the
    /// value losses (MSE, Huber δ = 1) match SB3/torch.
    #[test]
    fn ppo_losses_match_golden() {
        let golden = golden();
        let block = &golden["ppo_losses"];
        let clip = block["clip"].as_f64().unwrap();
        for (dtype, tol) in PRECISIONS {
            let x = loss_inputs(block, dtype);
            let expect = |got: Result<Tensor>, key: &str| {
                let want = block[key].as_f64().unwrap();
                assert_close(
                    scalar(&got.unwrap()),
                    want,
                    tol,
                    &format!("{key} {dtype:?}"),
                );
            };
            expect(
                clipped_surrogate_loss(&x.ratio, &x.sb3_advantages, clip),
                "clip_loss_with_sb3_normalization",
            );
            expect(
                clipped_surrogate_loss(&x.ratio, &x.raw_advantages, clip),
                "clip_loss_raw_advantages",
            );
            expect(
                cpi_loss(&x.ratio, &x.raw_advantages),
                "cpi_loss_raw_advantages",
            );
            expect(mse_value_loss(&x.values, &x.returns), "value_loss_mse");
            expect(
                huber_value_loss(&x.values, &x.returns, 1.0),
                "value_loss_huber_delta1",
            );
        }
    }

    /// approx_kl ((r − 1) − log r) and the clip fraction (|r − 1| > ε) match CleanRL's.
    #[test]
    fn diagnostics_match_golden() {
        let golden = golden();
        let block = &golden["ppo_losses"];
        let clip = block["clip"].as_f64().unwrap();
        for (dtype, tol) in PRECISIONS {
            let x = loss_inputs(block, dtype);
            let kl = f64::from(approx_kl(&x.log_ratio).unwrap());
            // The diagnostics are reported as f32.
            assert_close(
                kl,
                block["approx_kl"].as_f64().unwrap(),
                tol.max(1e-6),
                "kl",
            );
            let fraction = f64::from(clip_fraction(&x.ratio, clip).unwrap());
            assert_eq!(fraction, block["clip_fraction"].as_f64().unwrap());
        }
    }

    /// Autograd gradient of `f` at `x0` (a `[n]` f64 tensor) against central differences.
    fn check_gradient(x0: &[f64], f: impl Fn(&Tensor) -> Tensor) -> Vec<f64> {
        let var = Var::from_slice(x0, x0.len(), &Device::Cpu).unwrap();
        let grads = f(var.as_tensor()).backward().unwrap();
        let autograd = to_f64_vec(grads.get(var.as_tensor()).unwrap()).unwrap();
        let h = 1e-6;
        for i in 0..x0.len() {
            let mut plus = x0.to_vec();
            let mut minus = x0.to_vec();
            plus[i] += h;
            minus[i] -= h;
            let at = |x: &[f64]| scalar(&f(&Tensor::from_slice(x, x.len(), &Device::Cpu).unwrap()));
            let numeric = (at(&plus) - at(&minus)) / (2.0 * h);
            assert!(
                (numeric - autograd[i]).abs() < 1e-6 * numeric.abs().max(1.0),
                "component {i}: autograd {} vs finite difference {numeric}",
                autograd[i]
            );
        }
        autograd
    }

    fn f64_tensor(values: &[f64]) -> Tensor {
        Tensor::from_slice(values, values.len(), &Device::Cpu).unwrap()
    }

    /// Minimising the clipped surrogate raises the ratio of a positive-advantage sample and
    /// lowers that of a negative one, and gives no gradient once the ratio is past the clip on
    /// the side the advantage favours; autograd agrees with finite differences.
    #[test]
    fn clipped_surrogate_gradient_signs() {
        let advantages = f64_tensor(&[2.0, -1.5, 2.0, -1.5, 2.0, -1.5]);
        // In range, in range, above 1 + ε with A > 0, below 1 − ε with A < 0,
        // below 1 − ε with A > 0, above 1 + ε with A < 0.
        let ratio = [1.05, 0.95, 1.3, 0.7, 0.7, 1.3];
        let grad = check_gradient(&ratio, |r| {
            clipped_surrogate_loss(r, &advantages, 0.2).unwrap()
        });
        assert!(grad[0] < 0.0, "positive advantage: raise the ratio");
        assert!(grad[1] > 0.0, "negative advantage: lower the ratio");
        assert_eq!(grad[2], 0.0, "already raised past 1 + ε");
        assert_eq!(grad[3], 0.0, "already lowered past 1 − ε");
        assert!(
            grad[4] < 0.0,
            "clipping never hides a move the advantage opposes"
        );
        assert!(
            grad[5] > 0.0,
            "clipping never hides a move the advantage opposes"
        );
    }

    /// The CPI and KL-penalty losses push the ratio along the advantage; the penalty pushes the
    /// new policy's mean back towards the old one.
    #[test]
    fn cpi_and_kl_penalty_gradient_signs() {
        let advantages = f64_tensor(&[1.0, -1.0]);
        let cpi = check_gradient(&[1.5, 0.5], |r| cpi_loss(r, &advantages).unwrap());
        assert!(cpi[0] < 0.0 && cpi[1] > 0.0);

        let mean_old = Tensor::from_slice(&[0.0f64, 0.0], (2, 1), &Device::Cpu).unwrap();
        let log_std = f64_tensor(&[0.0]);
        let ratio = f64_tensor(&[1.0, 1.0]);
        let toward_old = check_gradient(&[0.4, -0.3], |mean_new| {
            let kl = diag_gaussian_kl(
                &mean_old,
                &log_std,
                &mean_new.reshape((2, 1)).unwrap(),
                &log_std,
            )
            .unwrap();
            kl_penalty_loss(&ratio, &advantages, &kl, 3.0).unwrap()
        });
        assert!(toward_old[0] > 0.0 && toward_old[1] < 0.0);
    }

    /// The value losses pull the prediction towards the target (gradient sign of pred − target)
    /// and Huber's gradient is capped at δ/n.
    #[test]
    fn value_loss_gradient_signs() {
        let target = f64_tensor(&[1.0, 1.0, 1.0]);
        let pred = [3.0, 0.5, 1.2];
        let mse = check_gradient(&pred, |p| mse_value_loss(p, &target).unwrap());
        let huber = check_gradient(&pred, |p| huber_value_loss(p, &target, 1.0).unwrap());
        for grad in [&mse, &huber] {
            assert!(grad[0] > 0.0 && grad[1] < 0.0 && grad[2] > 0.0);
        }
        assert!((huber[0] - 1.0 / 3.0).abs() < 1e-12, "linear branch: δ/n");
        assert!(
            (huber[1] + 0.5 / 3.0).abs() < 1e-12,
            "quadratic branch: e/n"
        );
    }

    /// log_prob's and the KL's gradients with respect to the mean and the log-std match finite
    /// differences (they carry the policy gradient through the ratio).
    #[test]
    fn log_prob_and_kl_gradients() {
        let actions = Tensor::from_slice(&[0.3f64, -1.0], (1, 2), &Device::Cpu).unwrap();
        let log_std = f64_tensor(&[-0.2, 0.4]);
        let toward_action = check_gradient(&[0.0, 0.0], |mean| {
            log_prob(&mean.reshape((1, 2)).unwrap(), &log_std, &actions)
                .unwrap()
                .sum_all()
                .unwrap()
        });
        assert!(toward_action[0] > 0.0 && toward_action[1] < 0.0);

        let mean = Tensor::from_slice(&[0.1f64, 0.2], (1, 2), &Device::Cpu).unwrap();
        check_gradient(&[-0.2, 0.4], |log_std| {
            log_prob(&mean, log_std, &actions)
                .unwrap()
                .sum_all()
                .unwrap()
        });
        check_gradient(&[-0.2, 0.4], |log_std| {
            diag_gaussian_kl(&mean, &f64_tensor(&[0.1, 0.1]), &actions, log_std)
                .unwrap()
                .sum_all()
                .unwrap()
        });
        let grad = check_gradient(&[0.5, -0.5], |log_std| {
            entropy(log_std, 4).unwrap().sum_all().unwrap()
        });
        assert_eq!(grad, vec![4.0, 4.0]);
    }

    /// The closed-form KL is zero between equal policies, ½Δ² for a unit-variance mean shift,
    /// and log(σ_new/σ_old) + σ_old²/(2σ_new²) − ½ for a pure change of scale; it sums over
    /// dimensions.
    #[test]
    fn diag_gaussian_kl_reference_values() {
        let kl = |mean_old: &[f64], ls_old: &[f64], mean_new: &[f64], ls_new: &[f64]| {
            let d = mean_old.len();
            let shaped = |v: &[f64]| Tensor::from_slice(v, (1, d), &Device::Cpu).unwrap();
            scalar(
                &diag_gaussian_kl(
                    &shaped(mean_old),
                    &f64_tensor(ls_old),
                    &shaped(mean_new),
                    &f64_tensor(ls_new),
                )
                .unwrap()
                .sum_all()
                .unwrap(),
            )
        };
        assert!(kl(&[0.3, -0.2], &[0.1, -0.4], &[0.3, -0.2], &[0.1, -0.4]).abs() < 1e-15);
        assert!((kl(&[0.0], &[0.0], &[1.5], &[0.0]) - 0.5 * 1.5 * 1.5).abs() < 1e-12);
        let (s_old, s_new) = (0.5f64, 2.0f64);
        let scale_only = (s_new / s_old).ln() + s_old * s_old / (2.0 * s_new * s_new) - 0.5;
        assert!((kl(&[0.0], &[s_old.ln()], &[0.0], &[s_new.ln()]) - scale_only).abs() < 1e-12);
        let both = kl(
            &[0.0, 0.0],
            &[0.0, s_old.ln()],
            &[1.5, 0.0],
            &[0.0, s_new.ln()],
        );
        assert!((both - (0.5 * 1.5 * 1.5 + scale_only)).abs() < 1e-12);
    }

    const CLEANRL: ValueClipStyle = ValueClipStyle::CleanRl;

    /// CleanRL's value clipping: without movement beyond the clip, Mse is ½ of the MSE and Huber
    /// is the Huber loss; once the prediction moves past the clip in the direction that helps,
    /// the clipped (larger) error is used and its gradient vanishes.
    #[test]
    fn cleanrl_clipped_value_loss_behaviour() {
        let target = f64_tensor(&[2.0, -1.0]);
        let old = f64_tensor(&[1.0, 0.0]);
        let within = f64_tensor(&[1.1, -0.1]);
        let mse = scalar(&mse_value_loss(&within, &target).unwrap());
        let clipped_mse = scalar(
            &clipped_value_loss(&within, &old, &target, 0.2, ValueLoss::Mse, 1.0, CLEANRL).unwrap(),
        );
        assert!((clipped_mse - 0.5 * mse).abs() < 1e-12);
        let huber = scalar(&huber_value_loss(&within, &target, 1.0).unwrap());
        let huber_kind = ValueLoss::Huber;
        let clipped_huber = scalar(
            &clipped_value_loss(&within, &old, &target, 0.2, huber_kind, 1.0, CLEANRL).unwrap(),
        );
        assert!((clipped_huber - huber).abs() < 1e-12);

        let grad = check_gradient(&[1.5, -0.5], |pred| {
            clipped_value_loss(pred, &old, &target, 0.2, ValueLoss::Mse, 1.0, CLEANRL).unwrap()
        });
        assert_eq!(grad, vec![0.0, 0.0]);
        let expected = 0.5 * ((1.2f64 - 2.0).powi(2) + (-0.2f64 + 1.0).powi(2)) / 2.0;
        let got = scalar(
            &clipped_value_loss(
                &f64_tensor(&[1.5, -0.5]),
                &old,
                &target,
                0.2,
                ValueLoss::Mse,
                1.0,
                CLEANRL,
            )
            .unwrap(),
        );
        assert!((got - expected).abs() < 1e-12);
    }

    /// SB3's value clipping keeps the loss's weight: without movement beyond the clip it is the
    /// unclipped loss itself (MSE without a ½), and beyond the clip the loss of the clipped
    /// prediction, whose gradient vanishes on either side.
    #[test]
    fn sb3_clipped_value_loss_is_the_loss_of_the_clipped_prediction() {
        let sb3 = ValueClipStyle::Sb3;
        let target = f64_tensor(&[2.0, -1.0]);
        let old = f64_tensor(&[1.0, 0.0]);
        let within = f64_tensor(&[1.1, -0.1]);
        for kind in [ValueLoss::Mse, ValueLoss::Huber] {
            let plain = scalar(&value_loss(&within, &target, kind, 0.5).unwrap());
            let clipped = clipped_value_loss(&within, &old, &target, 0.2, kind, 0.5, sb3).unwrap();
            assert!((scalar(&clipped) - plain).abs() < 1e-12, "{kind:?}");
        }
        let beyond = [1.5, -0.5];
        let grad = check_gradient(&beyond, |pred| {
            clipped_value_loss(pred, &old, &target, 0.2, ValueLoss::Mse, 1.0, sb3).unwrap()
        });
        assert_eq!(grad, vec![0.0, 0.0]);
        let got = clipped_value_loss(
            &f64_tensor(&beyond),
            &old,
            &target,
            0.2,
            ValueLoss::Mse,
            1.0,
            sb3,
        );
        let expected = ((1.2f64 - 2.0).powi(2) + (-0.2f64 + 1.0).powi(2)) / 2.0;
        assert!((scalar(&got.unwrap()) - expected).abs() < 1e-12);
    }

    /// Both styles of value clipping, with MSE and with Huber (δ = 0.7): loss and gradient match
    /// the NumPy reference, with predictions inside and beyond the clip on both sides.
    #[test]
    fn clipped_value_loss_matches_reference() {
        let extra = extra();
        let block = &extra["value_clip"];
        let clip = block["clip"].as_f64().unwrap();
        let delta = block["huber_delta"].as_f64().unwrap();
        let pred = f64s(&block["pred"]);
        let old = f64_tensor(&f64s(&block["old_values"]));
        let returns = f64_tensor(&f64s(&block["returns"]));
        for (style, style_name) in [(ValueClipStyle::Sb3, "sb3"), (CLEANRL, "cleanrl")] {
            for (kind, kind_name) in [(ValueLoss::Mse, "mse"), (ValueLoss::Huber, "huber")] {
                let key = format!("{style_name}_{kind_name}");
                let expected = &block[&key];
                let loss = |p: &Tensor| {
                    clipped_value_loss(p, &old, &returns, clip, kind, delta, style).unwrap()
                };
                assert_close(
                    scalar(&loss(&f64_tensor(&pred))),
                    expected["loss"].as_f64().unwrap(),
                    1e-12,
                    &key,
                );
                let grad = check_gradient(&pred, loss);
                for (i, (got, want)) in grad.iter().zip(f64s(&expected["grad"])).enumerate() {
                    assert!(
                        (got - want).abs() < 1e-12,
                        "{key} grad[{i}]: {got} vs {want}"
                    );
                }
            }
        }
    }

    /// Huber at δ ≠ 1 is `½e²` inside and `δ(|e| − ½δ)` outside.
    #[test]
    fn huber_branches() {
        let pred = f64_tensor(&[0.5, 4.0]);
        let target = f64_tensor(&[0.0, 0.0]);
        let got = scalar(&huber_value_loss(&pred, &target, 2.0).unwrap());
        let expected = (0.5 * 0.25 + 2.0 * (4.0 - 1.0)) / 2.0;
        assert!((got - expected).abs() < 1e-12);
    }

    /// Adaptive β: halve below d_targ/1.5, double above 1.5·d_targ, keep in between.
    #[test]
    fn adapt_kl_beta_rule() {
        let d_targ = 0.01;
        assert_eq!(adapt_kl_beta(1.0, 0.005, d_targ), 0.5);
        assert_eq!(adapt_kl_beta(1.0, 0.016, d_targ), 2.0);
        assert_eq!(adapt_kl_beta(1.0, 0.01, d_targ), 1.0);
        assert_eq!(adapt_kl_beta(1.0, 0.007, d_targ), 1.0);
        assert_eq!(adapt_kl_beta(1.0, 0.0149, d_targ), 1.0);
    }

    /// The closed-form KL matches the NumPy reference's (taken there through full covariance
    /// matrices), and so do the KL-penalty loss at each of the PPO paper's fixed β and the clip
    /// fraction at ε ≠ 0.2.
    #[test]
    fn kl_and_kl_penalty_match_reference() {
        let extra = extra();
        let block = &extra["diag_gaussian_kl"];
        let batch = block["batch"].as_u64().unwrap() as usize;
        let act_dim = block["act_dim"].as_u64().unwrap() as usize;
        let penalty = &extra["kl_penalty"];
        for (dtype, tol) in PRECISIONS {
            let kl = diag_gaussian_kl(
                &tensor(&f64s(&block["mean_old"]), &[batch, act_dim], dtype),
                &tensor(&f64s(&block["log_std_old"]), &[act_dim], dtype),
                &tensor(&f64s(&block["mean_new"]), &[batch, act_dim], dtype),
                &tensor(&f64s(&block["log_std_new"]), &[act_dim], dtype),
            )
            .unwrap();
            for (i, (got, want)) in to_f64_vec(&kl)
                .unwrap()
                .iter()
                .zip(f64s(&block["kl"]))
                .enumerate()
            {
                assert_close(*got, want, tol, &format!("kl[{i}] {dtype:?}"));
            }
            let log_ratio = tensor(&f64s(&penalty["log_ratio"]), &[batch], dtype);
            let ratio = log_ratio.exp().unwrap();
            let advantages = tensor(&f64s(&penalty["advantages"]), &[batch], dtype);
            for (beta, want) in f64s(&penalty["betas"])
                .into_iter()
                .zip(f64s(&penalty["losses"]))
            {
                let got = kl_penalty_loss(&ratio, &advantages, &kl, beta).unwrap();
                assert_close(
                    scalar(&got),
                    want,
                    tol,
                    &format!("kl penalty β = {beta} {dtype:?}"),
                );
            }
            let clip = penalty["clip"].as_f64().unwrap();
            // The diagnostics are reported as f32.
            assert_eq!(
                clip_fraction(&ratio, clip).unwrap(),
                penalty["clip_fraction"].as_f64().unwrap() as f32
            );
        }
    }

    /// The batch mean of the closed-form KL over plain numbers matches the reference's mean.
    #[test]
    fn mean_diag_gaussian_kl_matches_reference() {
        let extra = extra();
        let block = &extra["diag_gaussian_kl"];
        let kl = mean_diag_gaussian_kl(
            &f32s(&block["mean_old"]),
            &f32s(&block["log_std_old"]),
            &f32s(&block["mean_new"]),
            &f32s(&block["log_std_new"]),
        );
        // The inputs are rounded to f32 first.
        assert_close(kl, block["kl_mean"].as_f64().unwrap(), 1e-6, "kl_mean");
        let same = f32s(&block["mean_old"]);
        let log_std = f32s(&block["log_std_old"]);
        assert!(mean_diag_gaussian_kl(&same, &log_std, &same, &log_std).abs() < 1e-12);
    }

    /// The adaptive-β rule matches the reference on every case (both thresholds, on them, each
    /// d_targ of the PPO paper's Table 1) and over a sequence of updates.
    #[test]
    fn adapt_kl_beta_matches_reference() {
        let extra = extra();
        let block = &extra["adaptive_beta"];
        let cases = f64s(&block["beta"])
            .into_iter()
            .zip(f64s(&block["kl"]))
            .zip(f64s(&block["d_targ"]));
        for (((beta, kl), d_targ), want) in cases.zip(f64s(&block["adapted"])) {
            assert_eq!(
                adapt_kl_beta(beta, kl, d_targ),
                want,
                "β {beta}, KL {kl}, d_targ {d_targ}"
            );
        }
        let mut beta = 1.0;
        for (kl, want) in f64s(&block["sequence_kl"])
            .into_iter()
            .zip(f64s(&block["sequence_beta"]))
        {
            beta = adapt_kl_beta(beta, kl, 0.01);
            assert_eq!(beta, want, "after KL {kl}");
        }
    }

    /// Huber at δ ∈ {0.3, 0.5, 2}: the mean loss and its gradient match the reference.
    #[test]
    fn huber_matches_reference() {
        let extra = extra();
        let block = &extra["huber"];
        let pred = f64s(&block["pred"]);
        let target = f64_tensor(&f64s(&block["target"]));
        for (delta, expected) in block["results"].as_object().unwrap() {
            let delta: f64 = delta.parse().unwrap();
            let loss = huber_value_loss(&f64_tensor(&pred), &target, delta).unwrap();
            assert_close(
                scalar(&loss),
                expected["loss"].as_f64().unwrap(),
                1e-12,
                "loss",
            );
            let grad = check_gradient(&pred, |p| huber_value_loss(p, &target, delta).unwrap());
            for (i, (got, want)) in grad.iter().zip(f64s(&expected["grad"])).enumerate() {
                assert!(
                    (got - want).abs() < 1e-12,
                    "δ {delta} grad[{i}]: {got} vs {want}"
                );
            }
        }
    }
}
