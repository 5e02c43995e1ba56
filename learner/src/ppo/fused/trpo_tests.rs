//! The fused TRPO step against references computed another way: its gradient against candle's
//! autograd of L^CPI, its Fisher-vector product against a dense KL Hessian from second
//! differences of an f64 forward written here, and a whole update against the surrogate and KL
//! recomputed by candle.

use super::mlp::Mlp;
use super::tests::{base_settings, batch, batch_kl, learner, own_log_probs};
use super::trpo::PolicyProblem;
use crate::config::{AdvantageNormScope, AdvantageStd, LogStdMode, Objective};
use crate::ppo::loss;
use crate::ppo::math::normalize_advantages;
use crate::ppo::update::{Learner, UpdateSettings};
use crate::train::batch::TrainingBatch;
use candle_core::{Device, Tensor};
use model::policy::ActorCritic;
use protocol::{Activation, ParamLayout};
use rng::Rng;

fn settings(log_std_mode: LogStdMode, tanh_mean: bool) -> UpdateSettings {
    UpdateSettings {
        objective: Objective::Trpo,
        advantage_norm: Some(AdvantageNormScope::Batch),
        advantage_std: AdvantageStd::Sample,
        advantage_norm_eps: 1e-8,
        ent_coef: 0.0,
        log_std_mode,
        tanh_mean,
        ..base_settings()
    }
}

/// The batch's advantages normalized over the whole batch, as the policy step sees them.
fn normalized(b: &TrainingBatch) -> Vec<f32> {
    let mut advantages = b.advantages.clone();
    normalize_advantages(&mut advantages, AdvantageStd::Sample, 1e-8);
    advantages
}

/// mean(r·Â) of the policy of the flat parameters `flat` on `b`, by candle.
fn candle_surrogate(
    layout: &ParamLayout,
    flat: &[f32],
    tanh_mean: bool,
    b: &TrainingBatch,
    advantages: &[f32],
) -> f64 {
    let model = ActorCritic::from_flat(layout, flat, tanh_mean, &Device::Cpu).unwrap();
    let obs = Tensor::from_slice(&b.obs, (b.rows, layout.obs_dim), &Device::Cpu).unwrap();
    let actions = Tensor::from_slice(&b.actions, (b.rows, layout.act_dim), &Device::Cpu).unwrap();
    let log_probs = loss::log_prob(&model.mean(&obs).unwrap(), &model.log_std, &actions)
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let sum: f64 = log_probs
        .iter()
        .zip(&b.old_log_probs)
        .zip(advantages)
        .map(|((&new, &old), &a)| f64::from(new - old).exp() * f64::from(a))
        .sum();
    sum / b.rows as f64
}

/// g = ∇L(θ_old) over the policy's parameters (net, then log-std) equals candle's autograd of
/// mean(r·Â) + c2·S, and L(θ_old) its value, with the entropy bonus on and off the log-std.
#[test]
fn policy_gradient_matches_candle_autograd() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let tanh_mean = true;
    let ent_coef = 0.01;
    let l = learner(&layout, 11);
    let b = batch(&l, tanh_mean, 128, 12);
    let advantages = normalized(&b);
    let flat = l.flat_params().unwrap();
    let policy_len = layout.policy_len();

    let model = l.model(tanh_mean).unwrap();
    let obs = Tensor::from_slice(&b.obs, (b.rows, 5), &Device::Cpu).unwrap();
    let actions = Tensor::from_slice(&b.actions, (b.rows, 2), &Device::Cpu).unwrap();
    let old = Tensor::from_slice(&b.old_log_probs, b.rows, &Device::Cpu).unwrap();
    let adv = Tensor::from_slice(&advantages, b.rows, &Device::Cpu).unwrap();
    let ratio = loss::log_prob(&model.mean(&obs).unwrap(), &model.log_std, &actions)
        .unwrap()
        .sub(&old)
        .unwrap()
        .exp()
        .unwrap();
    let objective = ratio
        .mul(&adv)
        .unwrap()
        .mean_all()
        .unwrap()
        .add(
            &loss::entropy(&model.log_std, b.rows)
                .unwrap()
                .mean_all()
                .unwrap()
                .affine(ent_coef, 0.0)
                .unwrap(),
        )
        .unwrap();
    let grads = objective.backward().unwrap();
    let policy_vars = 2 * (layout.hidden.len() + 1) + 1;
    let reference: Vec<f32> = l.vars[..policy_vars]
        .iter()
        .flat_map(|v| {
            grads
                .get(v.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect();

    let policy = Mlp::policy(&layout, tanh_mean);
    let mut problem = PolicyProblem::new(
        &policy,
        &b,
        advantages.clone(),
        &flat[..policy_len],
        true,
        ent_coef,
    );
    let (surrogate, g) = problem.surrogate_and_gradient();
    let scale = reference
        .iter()
        .fold(0.0f64, |m, &x| m.max(f64::from(x).abs()));
    assert!(scale > 1e-3, "a gradient to compare: {scale}");
    for (i, (&x, &y)) in g.iter().zip(&reference).enumerate() {
        let y = f64::from(y);
        assert!(
            (x - y).abs() <= 1e-4 * scale,
            "g[{i}]: fused {x} vs candle {y}"
        );
    }
    let log_std_sum: f64 = flat[policy_len - 2..policy_len]
        .iter()
        .map(|&x| f64::from(x))
        .sum();
    let expected =
        candle_surrogate(&layout, &flat, tanh_mean, &b, &advantages) + ent_coef * log_std_sum;
    assert!(
        (surrogate - expected).abs() < 1e-5,
        "{surrogate} vs {expected}"
    );

    let mut fixed = PolicyProblem::new(&policy, &b, advantages, &flat[..policy_len], false, 0.0);
    let (_, g_fixed) = fixed.surrogate_and_gradient();
    assert_eq!(&g_fixed[policy_len - 2..], [0.0, 0.0]);
}

/// The policy's means in f64, from the flat parameters `params` in the layout's order (each
/// layer's `[out, in]` weight, then its bias; the layout's activation after the hidden layers
/// and, if `tanh_mean`, a Tanh after the output).
fn means_f64(
    layout: &ParamLayout,
    tanh_mean: bool,
    params: &[f64],
    obs: &[f32],
    rows: usize,
) -> Vec<f64> {
    let mut sizes = vec![layout.obs_dim];
    sizes.extend(&layout.hidden);
    sizes.push(layout.act_dim);
    let mut out = Vec::with_capacity(rows * layout.act_dim);
    for row in obs.chunks(layout.obs_dim).take(rows) {
        let mut x: Vec<f64> = row.iter().map(|&v| f64::from(v)).collect();
        let mut offset = 0;
        for (layer, pair) in sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let weight = &params[offset..offset + fan_in * fan_out];
            let bias = &params[offset + fan_in * fan_out..offset + fan_in * fan_out + fan_out];
            offset += fan_in * fan_out + fan_out;
            let last = layer + 2 == sizes.len();
            x = (0..fan_out)
                .map(|o| {
                    let z = bias[o]
                        + (0..fan_in)
                            .map(|i| weight[o * fan_in + i] * x[i])
                            .sum::<f64>();
                    match (last, layout.activation) {
                        (false, Activation::Tanh) => z.tanh(),
                        (false, Activation::Relu) => z.max(0.0),
                        (true, _) if tanh_mean => z.tanh(),
                        (true, _) => z,
                    }
                })
                .collect();
        }
        out.extend(x);
    }
    out
}

/// Mean over the rows of KL(π_old ‖ π_new) of the policy vectors `old` and `new` (net, then
/// log-std), in f64.
fn mean_kl_f64(
    layout: &ParamLayout,
    tanh_mean: bool,
    old: &[f64],
    new: &[f64],
    obs: &[f32],
    rows: usize,
) -> f64 {
    let act = layout.act_dim;
    let net = old.len() - act;
    let (mu_old, mu_new) = (
        means_f64(layout, tanh_mean, old, obs, rows),
        means_f64(layout, tanh_mean, new, obs, rows),
    );
    let mut sum = 0.0;
    for k in 0..rows {
        for j in 0..act {
            let (lo, ln) = (old[net + j], new[net + j]);
            let gap = mu_old[k * act + j] - mu_new[k * act + j];
            sum += ln - lo + ((2.0 * lo).exp() + gap * gap) / (2.0 * (2.0 * ln).exp()) - 0.5;
        }
    }
    sum / rows as f64
}

/// The Hessian of the mean KL at θ_old, by central second differences of [`mean_kl_f64`].
fn kl_hessian(
    layout: &ParamLayout,
    tanh_mean: bool,
    theta: &[f64],
    obs: &[f32],
    rows: usize,
) -> Vec<Vec<f64>> {
    let n = theta.len();
    let h = 1e-4;
    let kl = |di: (usize, f64), dj: (usize, f64)| {
        let mut p = theta.to_vec();
        p[di.0] += di.1;
        p[dj.0] += dj.1;
        mean_kl_f64(layout, tanh_mean, theta, &p, obs, rows)
    };
    let second = |i, j| {
        (kl((i, h), (j, h)) - kl((i, h), (j, -h)) - kl((i, -h), (j, h)) + kl((i, -h), (j, -h)))
            / (4.0 * h * h)
    };
    (0..n)
        .map(|i| (0..n).map(|j| second(i, j)).collect())
        .collect()
}

/// F·v (the closed form through the JVP and the backward pass) equals the dense KL Hessian's
/// product H·v for random v, on a tiny net with and without Tanh on the mean, Tanh or ReLU
/// between layers; the log-std block
/// of H is 2·I and its cross terms with the net 0, as the closed form says; the damping adds
/// damping·v; a log-std basis vector maps to exactly (2 + damping) times itself.
#[test]
fn fisher_product_equals_the_kl_hessian() {
    let tanh_layout = ParamLayout::new(3, 2, &[4, 3]);
    let relu_layout = tanh_layout.clone().with_activation(Activation::Relu);
    let (rows, net) = (24, tanh_layout.policy_len() - 2);
    for (layout, tanh_mean) in [
        (&tanh_layout, true),
        (&tanh_layout, false),
        (&relu_layout, false),
    ] {
        let l = learner(layout, 5);
        let mut flat = l.flat_params().unwrap();
        flat[net] = -0.3;
        flat[net + 1] = 0.2;
        let b = batch(&l, tanh_mean, rows, 6);
        let theta: Vec<f64> = flat[..net + 2].iter().map(|&x| f64::from(x)).collect();
        let hessian = kl_hessian(layout, tanh_mean, &theta, &b.obs, rows);
        for j in 0..2 {
            for (i, row) in hessian.iter().enumerate() {
                let expected = if i == net + j { 2.0 } else { 0.0 };
                let h = row[net + j];
                assert!((h - expected).abs() < 1e-5, "H[{i}][log-std {j}] = {h}");
            }
        }

        let policy = Mlp::policy(layout, tanh_mean);
        let mut problem = PolicyProblem::new(
            &policy,
            &b,
            b.advantages.clone(),
            &flat[..net + 2],
            true,
            0.0,
        );
        let mut rng = Rng::new(7);
        for _ in 0..4 {
            let v: Vec<f64> = (0..net + 2).map(|_| rng.normal()).collect();
            let hv: Vec<f64> = hessian
                .iter()
                .map(|row| row.iter().zip(&v).map(|(h, x)| h * x).sum())
                .collect();
            let mut fv = vec![0.0; v.len()];
            problem.fisher_product(&v, &mut fv, 0.0);
            let scale = hv.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for (i, (f, h)) in fv.iter().zip(&hv).enumerate() {
                assert!(
                    (f - h).abs() < 1e-4 * scale,
                    "{:?} tanh {tanh_mean}: (F·v)[{i}] = {f}, (H·v)[{i}] = {h}",
                    layout.activation
                );
            }
            let mut damped = vec![0.0; v.len()];
            problem.fisher_product(&v, &mut damped, 0.1);
            for ((d, f), x) in damped.iter().zip(&fv).zip(&v) {
                assert!((d - f - 0.1 * x).abs() < 1e-12);
            }
        }
        let mut basis = vec![0.0; net + 2];
        basis[net + 1] = 1.0;
        let mut out = vec![1.0; net + 2];
        problem.fisher_product(&basis, &mut out, 0.1);
        let mut expected = vec![0.0; net + 2];
        expected[net + 1] = 2.1;
        assert_eq!(out, expected);
    }
}

/// One TRPO update on an on-policy batch increases the surrogate (recomputed by candle) by the
/// reported improvement, at a mean KL (recomputed by candle) in (0, 1.5·δ], which it reports as
/// approx_kl. Only the value network has Adam steps: K·(rows/M) of them, with the policy's
/// moments left at zero, so a checkpoint stores and restores them as for PPO. A fixed log-std
/// stays where it was.
#[test]
fn one_update_increases_the_surrogate_within_the_trust_region() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let policy_len = layout.policy_len();
    for (log_std_mode, tanh_mean) in [(LogStdMode::Learned, true), (LogStdMode::Fixed, false)] {
        let what = format!("log-std {log_std_mode:?}, tanh {tanh_mean}");
        let s = settings(log_std_mode, tanh_mean);
        let before: Learner = learner(&layout, 21);
        let mut b = batch(&before, tanh_mean, 256, 22);
        b.old_log_probs = own_log_probs(&before, tanh_mean, &b);
        let advantages = normalized(&b);
        let start = before.flat_params().unwrap();
        let mut l = learner(&layout, 21);
        let stats = l.update_fused(&b, &s, 3e-3, &mut Rng::new(23)).unwrap();
        let end = l.flat_params().unwrap();
        let trpo = stats.trpo.expect("TRPO stats");

        assert!(!trpo.rejected, "{what}: {trpo:?}");
        let gain = candle_surrogate(&layout, &end, tanh_mean, &b, &advantages)
            - candle_surrogate(&layout, &start, tanh_mean, &b, &advantages);
        assert!(gain > 0.0, "{what}: the surrogate fell by {gain}");
        assert!(
            (gain - trpo.surrogate_improvement).abs() < 1e-3 * gain,
            "{what}: improvement {gain} vs reported {}",
            trpo.surrogate_improvement
        );
        let kl = batch_kl(&before, &end, tanh_mean, &b);
        assert!(kl > 0.0 && kl <= 1.5 * 0.01, "{what}: KL {kl}");
        assert!((stats.approx_kl - kl).abs() < 1e-4, "{what}: {stats:?}");
        assert!(
            (stats.policy_loss + candle_surrogate(&layout, &end, tanh_mean, &b, &advantages)).abs()
                < 1e-5,
            "{what}: policy_loss {}",
            stats.policy_loss
        );

        let adam = l.flat_adam().unwrap();
        assert_eq!(adam.step, 3 * 256 / 64, "{what}");
        assert_eq!(stats.minibatch_steps, 12, "{what}");
        assert!(adam.first_moments[..policy_len].iter().all(|&m| m == 0.0));
        assert!(adam.second_moments[..policy_len].iter().all(|&m| m == 0.0));
        assert!(adam.first_moments[policy_len..].iter().any(|&m| m != 0.0));
        assert_ne!(start[policy_len..], end[policy_len..], "{what}: value");
        if log_std_mode == LogStdMode::Fixed {
            assert_eq!(
                start[policy_len - 2..policy_len],
                end[policy_len - 2..policy_len]
            );
        }
    }
}

/// Advantages that are all zero give no direction: no trial step improves the surrogate, the
/// policy keeps θ_old bit for bit, the rejection is reported with every trial as a backtrack,
/// and the value network is still fitted.
#[test]
fn no_acceptable_step_keeps_theta_old() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let policy_len = layout.policy_len();
    let mut l = learner(&layout, 31);
    let mut b = batch(&l, true, 128, 32);
    b.advantages.fill(0.0);
    let start = l.flat_params().unwrap();
    let stats = l
        .update_fused(
            &b,
            &settings(LogStdMode::Learned, true),
            3e-3,
            &mut Rng::new(33),
        )
        .unwrap();
    let end = l.flat_params().unwrap();
    let trpo = stats.trpo.unwrap();
    assert!(trpo.rejected);
    assert_eq!(trpo.backtracks, 10);
    assert_eq!(trpo.surrogate_improvement, 0.0);
    assert_eq!(stats.approx_kl, 0.0);
    assert_eq!(start[..policy_len], end[..policy_len]);
    assert_ne!(start[policy_len..], end[policy_len..]);
}
