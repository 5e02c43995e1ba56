//! The fused update against the candle reference ([`Learner::update`]) on small synthetic
//! batches: one minibatch step (its losses, and its gradient, which Adam's first moment holds
//! after one step from zero), and whole updates (parameters, moments, every statistic) for each
//! objective (the adaptive and the fixed KL penalty among them), value loss, value clipping,
//! log-std mode, tanh on the mean, advantage scope, the target-KL stop and a skipped non-finite
//! step.

use super::flat_adam::FlatAdam;
use super::mlp::tanh;
use crate::config::{
    AdvantageNormScope, AdvantageStd, LogStdMode, Objective, ValueClipStyle, ValueLoss,
};
use crate::ppo::loss;
use crate::ppo::math::normalize_advantages;
use crate::ppo::optim::{Adam, AdamConfig};
use crate::ppo::trpo::TrpoSettings;
use crate::ppo::update::{Learner, UpdateSettings, UpdateStats};
use crate::train::batch::TrainingBatch;
use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor, Var};
use model::init::initial_params;
use model::policy::ActorCritic;
use protocol::{Activation, ParamLayout};
use rng::Rng;

pub(super) fn learner(layout: &ParamLayout, seed: u64) -> Learner {
    let flat = initial_params(layout, seed.is_multiple_of(2), -0.35, &mut Rng::new(seed));
    let vars: Vec<Var> = model::policy::split_flat(layout, &flat, &Device::Cpu)
        .unwrap()
        .iter()
        .map(|t| Var::from_tensor(t).unwrap())
        .collect();
    let adam = Adam::new(
        vars.clone(),
        AdamConfig {
            eps: 1e-5,
            ..AdamConfig::default()
        },
    )
    .unwrap();
    Learner {
        layout: layout.clone(),
        vars,
        adam,
        kl_beta: 1.0,
    }
}

/// A batch whose old log-probs and values are the model's own plus noise, so ratios and value
/// changes spread across the clip bounds from the first step.
pub(super) fn batch(learner: &Learner, tanh_mean: bool, rows: usize, seed: u64) -> TrainingBatch {
    let mut rng = Rng::new(seed);
    let (obs_dim, act_dim) = (learner.layout.obs_dim, learner.layout.act_dim);
    let obs: Vec<f32> = (0..rows * obs_dim).map(|_| rng.normal() as f32).collect();
    let actions: Vec<f32> = (0..rows * act_dim)
        .map(|_| 0.8 * rng.normal() as f32)
        .collect();
    let model: ActorCritic = learner.model(tanh_mean).unwrap();
    let obs_t = Tensor::from_slice(&obs, (rows, obs_dim), &Device::Cpu).unwrap();
    let actions_t = Tensor::from_slice(&actions, (rows, act_dim), &Device::Cpu).unwrap();
    let (mean, log_std) = model.distribution(&obs_t).unwrap();
    let log_probs = loss::log_prob(&mean, &log_std, &actions_t)
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let values = model.value(&obs_t).unwrap().to_vec1::<f32>().unwrap();
    TrainingBatch {
        obs,
        old_log_probs: log_probs
            .iter()
            .map(|lp| lp + 0.3 * rng.normal() as f32)
            .collect(),
        old_values: values
            .iter()
            .map(|v| v + 0.3 * rng.normal() as f32)
            .collect(),
        advantages: (0..rows).map(|_| 1.5 * rng.normal() as f32).collect(),
        returns: (0..rows).map(|_| rng.normal() as f32).collect(),
        actions,
        rows,
    }
}

pub(super) fn base_settings() -> UpdateSettings {
    UpdateSettings {
        epochs: 3,
        minibatch_size: 64,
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
        ent_coef: 0.01,
        max_grad_norm: Some(0.5),
        advantage_norm: Some(AdvantageNormScope::Minibatch),
        advantage_std: AdvantageStd::Sample,
        advantage_norm_eps: 1e-8,
        target_kl: None,
        log_std_mode: LogStdMode::Learned,
        tanh_mean: true,
    }
}

/// Every setting the fused path branches on, each at least once.
fn cases() -> Vec<(&'static str, UpdateSettings)> {
    let base = base_settings();
    vec![
        ("clip huber minibatch-norm learned tanh", base.clone()),
        (
            "cpi mse batch-norm fixed no-tanh",
            UpdateSettings {
                objective: Objective::Cpi,
                value_loss: ValueLoss::Mse,
                advantage_norm: Some(AdvantageNormScope::Batch),
                advantage_std: AdvantageStd::Population,
                advantage_norm_eps: 1e-10,
                log_std_mode: LogStdMode::Fixed,
                tanh_mean: false,
                ..base.clone()
            },
        ),
        (
            "kl-penalty huber cleanrl-value-clip minibatch-population-std",
            UpdateSettings {
                objective: Objective::KlPenalty,
                kl_target: 0.01,
                advantage_std: AdvantageStd::Population,
                value_clip: Some(0.2),
                value_clip_style: ValueClipStyle::CleanRl,
                ..base.clone()
            },
        ),
        (
            "clip mse sb3-value-clip no-norm no-grad-clip",
            UpdateSettings {
                value_loss: ValueLoss::Mse,
                value_clip: Some(0.1),
                advantage_norm: None,
                max_grad_norm: None,
                tanh_mean: false,
                ..base.clone()
            },
        ),
        (
            "fixed-kl-penalty mse cleanrl-value-clip batch-norm sample-std",
            UpdateSettings {
                objective: Objective::KlPenaltyFixed,
                kl_beta_init: 3.0,
                value_loss: ValueLoss::Mse,
                value_clip: Some(0.15),
                value_clip_style: ValueClipStyle::CleanRl,
                advantage_norm: Some(AdvantageNormScope::Batch),
                advantage_norm_eps: 1e-10,
                ..base.clone()
            },
        ),
        (
            "kl-penalty fixed huber-delta sb3-value-clip",
            UpdateSettings {
                objective: Objective::KlPenalty,
                kl_target: 1e-4,
                value_loss: ValueLoss::Huber,
                huber_delta: 0.3,
                value_clip: Some(0.2),
                log_std_mode: LogStdMode::Fixed,
                ent_coef: 0.0,
                ..base.clone()
            },
        ),
    ]
}

/// The cases a layout runs: with gSDE only the clip and CPI objectives (the others are refused
/// by the config).
fn cases_for(layout: &ParamLayout) -> Vec<(&'static str, UpdateSettings)> {
    cases()
        .into_iter()
        .filter(|(_, settings)| {
            !layout.state_dependent_noise
                || matches!(settings.objective, Objective::Clip | Objective::Cpi)
        })
        .collect()
}

/// `a` and `b` agree within `rel` of their magnitude, with a floor of `rel · scale` for
/// elements near zero.
fn assert_close(a: &[f32], b: &[f32], rel: f64, scale: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: length");
    for (i, (&x, &y)) in a.iter().zip(b).enumerate() {
        let (x, y) = (f64::from(x), f64::from(y));
        let err = (x - y).abs();
        assert!(
            err <= rel * (y.abs() + scale),
            "{what}[{i}]: fused {x} vs candle {y} (error {err:e})"
        );
    }
}

fn max_abs(v: &[f32]) -> f64 {
    v.iter().fold(0.0f64, |m, &x| m.max(f64::from(x).abs()))
}

fn assert_stats_close(fused: &UpdateStats, candle: &UpdateStats, rel: f64, what: &str) {
    assert_eq!(fused.epochs_run, candle.epochs_run, "{what}: epochs_run");
    assert_eq!(
        fused.minibatch_steps, candle.minibatch_steps,
        "{what}: minibatch_steps"
    );
    assert_eq!(
        fused.skipped_steps, candle.skipped_steps,
        "{what}: skipped_steps"
    );
    assert_eq!(fused.kl_beta, candle.kl_beta, "{what}: kl_beta");
    let pairs = [
        ("policy_loss", fused.policy_loss, candle.policy_loss),
        ("value_loss", fused.value_loss, candle.value_loss),
        ("entropy", fused.entropy, candle.entropy),
        ("approx_kl", fused.approx_kl, candle.approx_kl),
        ("clipfrac", fused.clipfrac, candle.clipfrac),
        ("grad_norm", fused.grad_norm, candle.grad_norm),
    ];
    for (name, x, y) in pairs {
        assert!(
            (x - y).abs() <= rel * y.abs().max(1e-3),
            "{what}: {name} fused {x} vs candle {y}"
        );
    }
    assert_eq!(
        fused.explained_variance.to_bits(),
        candle.explained_variance.to_bits(),
        "{what}: explained_variance"
    );
}

/// Runs both paths from the same learner, batch and RNG; returns each one's stats, parameters
/// and optimizer state.
fn run_both(
    layout: &ParamLayout,
    settings: &UpdateSettings,
    rows: usize,
    lr: f64,
    batch_edit: impl Fn(&mut TrainingBatch),
) -> [(UpdateStats, Vec<f32>, FlatAdam, f64); 2] {
    let mut b = batch(&learner(layout, 11), settings.tanh_mean, rows, 12);
    batch_edit(&mut b);
    let mut reference = learner(layout, 11);
    let mut fused = learner(layout, 11);
    let candle_stats = reference
        .update(&b, settings, lr, &mut Rng::new(13))
        .unwrap();
    let fused_stats = fused
        .update_fused(&b, settings, lr, &mut Rng::new(13))
        .unwrap();
    [(fused_stats, fused), (candle_stats, reference)].map(|(stats, l)| {
        (
            stats,
            l.flat_params().unwrap(),
            l.flat_adam().unwrap(),
            l.kl_beta,
        )
    })
}

/// One minibatch step (K = 1, one minibatch, no clipping of the norm so Adam's first moment is
/// (1 − β1)·g): the losses, the norm and every gradient element agree to f32 rounding.
#[test]
fn one_step_losses_and_gradients_agree() {
    for layout in [
        ParamLayout::new(5, 2, &[16, 16]),
        ParamLayout::new(7, 3, &[12]),
        ParamLayout::new(5, 2, &[16, 16]).with_activation(Activation::Relu),
        ParamLayout::new(5, 2, &[16, 16])
            .with_activation(Activation::Relu)
            .with_state_dependent_noise(true),
        ParamLayout::new(7, 3, &[12]).with_state_dependent_noise(true),
    ] {
        for (name, settings) in cases_for(&layout) {
            let settings = UpdateSettings {
                epochs: 1,
                max_grad_norm: None,
                ..settings
            };
            let [(fs, fp, fa, _), (cs, cp, ca, _)] = run_both(&layout, &settings, 64, 3e-3, |_| {});
            assert_eq!(cs.minibatch_steps, 1);
            assert_stats_close(&fs, &cs, 2e-5, name);
            let scale = max_abs(&ca.first_moments) * 0.1;
            assert_close(&fa.first_moments, &ca.first_moments, 2e-5, scale, name);
            assert_close(&fp, &cp, 1e-5, 1e-3, name);
            assert_eq!(fa.step, ca.step);
        }
    }
}

/// Whole updates (3 epochs × 4 minibatches) end at the same parameters, moments and statistics
/// within 1e-4, with Tanh or ReLU between layers.
#[test]
fn full_updates_agree() {
    let tanh = ParamLayout::new(5, 2, &[16, 16]);
    let relu = tanh.clone().with_activation(Activation::Relu);
    let gsde = relu.clone().with_state_dependent_noise(true);
    for (layout, (name, settings)) in cases()
        .into_iter()
        .map(|case| (&tanh, case))
        .chain(cases().into_iter().take(2).map(|case| (&relu, case)))
        .chain(cases_for(&gsde).into_iter().map(|case| (&gsde, case)))
    {
        let [(fs, fp, fa, fb), (cs, cp, ca, cb)] = run_both(layout, &settings, 256, 3e-3, |_| {});
        assert_eq!(cs.minibatch_steps, 12, "{name}");
        assert!(
            cs.clipfrac > 0.0,
            "{name}: the batch reaches the clip bounds"
        );
        assert_stats_close(&fs, &cs, 1e-4, name);
        assert_close(&fp, &cp, 1e-4, 1e-2, name);
        assert_close(
            &fa.first_moments,
            &ca.first_moments,
            1e-4,
            max_abs(&ca.first_moments) * 1e-2,
            name,
        );
        assert_close(
            &fa.second_moments,
            &ca.second_moments,
            1e-4,
            max_abs(&ca.second_moments) * 1e-2,
            name,
        );
        assert_eq!(fa.step, ca.step, "{name}");
        assert_eq!(fb, cb, "{name}: kl_beta");
    }
}

/// A target KL the first epoch exceeds stops both paths after that epoch.
#[test]
fn target_kl_stops_both_after_the_same_epoch() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let settings = UpdateSettings {
        target_kl: Some(1e-4),
        ..base_settings()
    };
    let [(fs, fp, _, _), (cs, cp, _, _)] = run_both(&layout, &settings, 256, 1e-2, |_| {});
    assert_eq!(cs.epochs_run, 1);
    assert_stats_close(&fs, &cs, 1e-4, "target_kl");
    assert_close(&fp, &cp, 1e-4, 1e-2, "target_kl");
}

/// The log-probabilities of `b`'s actions under `learner`'s policy: old log-probs that make
/// θ_old exactly the learner's θ, so the first step's ratios are all 1.
pub(super) fn own_log_probs(learner: &Learner, tanh_mean: bool, b: &TrainingBatch) -> Vec<f32> {
    let (obs_dim, act_dim) = (learner.layout.obs_dim, learner.layout.act_dim);
    let model = learner.model(tanh_mean).unwrap();
    let obs = Tensor::from_slice(&b.obs, (b.rows, obs_dim), &Device::Cpu).unwrap();
    let actions = Tensor::from_slice(&b.actions, (b.rows, act_dim), &Device::Cpu).unwrap();
    let mean = model.mean(&obs).unwrap();
    loss::log_prob(&mean, &model.log_std, &actions)
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
}

/// The clip fraction of every objective counts |r − 1| > `clip`, the setting, in both paths.
#[test]
fn clip_fraction_follows_the_clip_setting() {
    use crate::config::{Config, Preset};
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let objectives = [Objective::Clip, Objective::Cpi, Objective::KlPenalty];
    for objective in objectives {
        for clip in [0.05, 0.4] {
            let mut config = Config::preset(Preset::Study);
            config.ppo.objective = objective;
            config.ppo.clip = clip;
            config.ppo.samples_per_iteration = Some(128);
            config.ppo.minibatch_size = Some(128);
            config.ppo.epochs = 1;
            let settings = UpdateSettings::from_config(&config.validate().unwrap());
            // One step, so the fraction is that of the ratios at θ_old.
            let l = learner(&layout, 11);
            let b = batch(&l, settings.tanh_mean, 128, 12);
            let log_ratio: Vec<f32> = own_log_probs(&l, settings.tanh_mean, &b)
                .iter()
                .zip(&b.old_log_probs)
                .map(|(new, old)| new - old)
                .collect();
            let ratio = Tensor::from_vec(log_ratio, 128, &Device::Cpu)
                .unwrap()
                .exp()
                .unwrap();
            let expected = f64::from(loss::clip_fraction(&ratio, clip).unwrap());
            let [(fs, ..), (cs, ..)] = run_both(&layout, &settings, 128, 1e-3, |_| {});
            let what = format!("{objective:?} clip {clip}");
            assert_eq!(cs.clipfrac, expected, "{what}: candle");
            assert_eq!(fs.clipfrac, expected, "{what}: fused");
        }
    }
}

/// `target_kl` reads as CleanRL's: after each epoch, the approx_kl of its last minibatch (taken
/// before that minibatch's step) against the target. Only the first epoch's last minibatch
/// starts far from θ_old here, so the epoch's average stays under the target and its last
/// minibatch does not.
#[test]
fn target_kl_reads_the_last_minibatch_like_cleanrl() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let settings = UpdateSettings {
        target_kl: Some(0.4),
        ..base_settings()
    };
    let mut order: Vec<usize> = (0..256).collect();
    Rng::new(13).shuffle(&mut order);
    let reference = learner(&layout, 11);
    let [(fs, ..), (cs, ..)] = run_both(&layout, &settings, 256, 1e-7, |b| {
        b.old_log_probs = own_log_probs(&reference, settings.tanh_mean, b);
        // log r = 1 on the last minibatch of the first epoch: approx_kl e − 2 ≈ 0.72 there.
        for &i in &order[192..] {
            b.old_log_probs[i] -= 1.0;
        }
    });
    assert!(cs.approx_kl < 0.4, "the epoch's average {}", cs.approx_kl);
    assert_eq!((cs.epochs_run, fs.epochs_run), (1, 1));
}

/// The mean over `b` of the exact KL(π_θ ‖ π_after) between `learner`'s policy and the one of
/// the flat parameters `after`, by the reference's closed form.
pub(super) fn batch_kl(
    learner: &Learner,
    after: &[f32],
    tanh_mean: bool,
    b: &TrainingBatch,
) -> f64 {
    let layout = &learner.layout;
    let before = learner.model(tanh_mean).unwrap();
    let after = ActorCritic::from_flat(layout, after, tanh_mean, &Device::Cpu).unwrap();
    let obs = Tensor::from_slice(&b.obs, (b.rows, layout.obs_dim), &Device::Cpu).unwrap();
    let kl = loss::diag_gaussian_kl(
        &before.mean(&obs).unwrap(),
        &before.log_std,
        &after.mean(&obs).unwrap(),
        &after.log_std,
    )
    .unwrap();
    f64::from(kl.mean_all().unwrap().to_scalar::<f32>().unwrap())
}

/// β adapts from the exact KL(π_old ‖ π_new) of the policy the update ended with, over the
/// whole batch (the PPO paper §4), in both paths: with d_targ at half that KL, β doubles,
/// although the approx_kl seen before each step stays under 1.5·d_targ.
#[test]
fn kl_beta_adapts_to_the_final_policys_kl() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let reference = learner(&layout, 11);
    let on_policy = |b: &mut TrainingBatch| {
        b.old_log_probs = own_log_probs(&reference, true, b);
    };
    let settings = |d_targ| UpdateSettings {
        epochs: 1,
        objective: Objective::KlPenalty,
        kl_target: d_targ,
        ..base_settings()
    };
    // β changes only after the update, so d_targ does not change the parameters.
    let [(_, fp, ..), _] = run_both(&layout, &settings(1.0), 256, 3e-3, on_policy);
    let mut b = batch(&reference, true, 256, 12);
    on_policy(&mut b);
    let d_targ = batch_kl(&reference, &fp, true, &b) / 2.0;
    let [(fs, _, _, fb), (cs, _, _, cb)] =
        run_both(&layout, &settings(d_targ), 256, 3e-3, on_policy);
    assert!(cs.approx_kl < 1.5 * d_targ && fs.approx_kl < 1.5 * d_targ);
    assert_eq!((cb, fb), (2.0, 2.0));
}

/// When target_kl ends the epochs early, β still adapts, in both paths.
#[test]
fn kl_beta_adapts_after_an_early_stop() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let settings = UpdateSettings {
        objective: Objective::KlPenalty,
        kl_target: 1e-6,
        target_kl: Some(1e-6),
        ..base_settings()
    };
    let [(fs, _, _, fb), (cs, _, _, cb)] = run_both(&layout, &settings, 256, 3e-3, |_| {});
    assert_eq!((cs.epochs_run, fs.epochs_run), (1, 1));
    assert_eq!((cb, fb), (2.0, 2.0));
}

/// The advantage std is its own setting: normalizing the whole batch by its sample std, in
/// either path, is the same update as no normalization of advantages that were normalized that
/// way beforehand; and per minibatch, the population std gives another update than the sample
/// std.
#[test]
fn advantage_std_is_its_own_setting() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let with = |advantage_norm, advantage_std| UpdateSettings {
        advantage_norm,
        advantage_std,
        ..base_settings()
    };
    let batch_sample = with(Some(AdvantageNormScope::Batch), AdvantageStd::Sample);
    let [(_, fused, ..), (_, candle, ..)] = run_both(&layout, &batch_sample, 256, 3e-3, |_| {});
    let [(_, fused_pre, ..), (_, candle_pre, ..)] =
        run_both(&layout, &with(None, AdvantageStd::Sample), 256, 3e-3, |b| {
            normalize_advantages(&mut b.advantages, AdvantageStd::Sample, 1e-8)
        });
    assert_eq!(fused, fused_pre);
    assert_eq!(candle, candle_pre);

    let minibatch = |std| with(Some(AdvantageNormScope::Minibatch), std);
    let [(_, fused_sample, ..), (_, candle_sample, ..)] =
        run_both(&layout, &minibatch(AdvantageStd::Sample), 256, 3e-3, |_| {});
    let [(_, fused_population, ..), (_, candle_population, ..)] = run_both(
        &layout,
        &minibatch(AdvantageStd::Population),
        256,
        3e-3,
        |_| {},
    );
    assert_ne!(fused_sample, fused_population);
    assert_ne!(candle_sample, candle_population);
}

/// The fixed-β penalty uses its own β throughout, in both paths: it is what they report, the
/// β carried between updates stays as it was, and the penalty moves the parameters differently
/// from L^CPI alone.
#[test]
fn fixed_kl_penalty_keeps_its_beta() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let fixed = UpdateSettings {
        objective: Objective::KlPenaltyFixed,
        kl_beta_init: 3.0,
        ..base_settings()
    };
    let [(fs, fp, _, fb), (cs, cp, _, cb)] = run_both(&layout, &fixed, 256, 3e-3, |_| {});
    assert_eq!((cs.kl_beta, fs.kl_beta), (3.0, 3.0));
    assert_eq!((cb, fb), (1.0, 1.0));
    let cpi = UpdateSettings {
        objective: Objective::Cpi,
        ..base_settings()
    };
    let [(_, fused_cpi, ..), (_, candle_cpi, ..)] = run_both(&layout, &cpi, 256, 3e-3, |_| {});
    assert_ne!(fp, fused_cpi);
    assert_ne!(cp, candle_cpi);
}

/// A sample with an infinite advantage makes its minibatch's gradient non-finite: both paths
/// skip that step and count it, and otherwise agree.
#[test]
fn non_finite_step_is_skipped_by_both() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let settings = UpdateSettings {
        advantage_norm: None,
        ..base_settings()
    };
    let [(fs, fp, fa, _), (cs, cp, ca, _)] = run_both(&layout, &settings, 256, 3e-3, |b| {
        b.advantages[17] = f32::INFINITY
    });
    assert_eq!(cs.skipped_steps, 3, "one per epoch");
    assert_eq!(cs.minibatch_steps, 9);
    assert_stats_close(&fs, &cs, 1e-4, "non-finite");
    assert_close(&fp, &cp, 1e-4, 1e-2, "non-finite");
    assert_eq!(fa.step, ca.step);
}

/// Copying the state into flat buffers and back changes nothing: an update of no epochs leaves
/// parameters and optimizer state bit for bit.
#[test]
fn flat_round_trip_is_lossless() {
    let layout = ParamLayout::new(5, 2, &[16, 16]);
    let mut l = learner(&layout, 3);
    let b = batch(&l, true, 128, 4);
    l.update(&b, &base_settings(), 1e-3, &mut Rng::new(5))
        .unwrap();
    let before = (l.flat_params().unwrap(), l.adam.state().unwrap());
    let settings = UpdateSettings {
        epochs: 0,
        ..base_settings()
    };
    l.update_fused(&b, &settings, 1e-3, &mut Rng::new(5))
        .unwrap();
    assert_eq!((l.flat_params().unwrap(), l.adam.state().unwrap()), before);
}

/// Given the same gradient, the flat Adam step is the reference's bit for bit (the same f32
/// operations in the same order), including a parameter left out of the step.
#[test]
fn flat_adam_matches_reference_bitwise() {
    let config = AdamConfig {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-5,
    };
    let initial = [vec![0.5f32, -0.25, 1.0], vec![2.0f32]];
    let vars: Vec<Var> = initial
        .iter()
        .map(|p| Var::from_slice(p, p.len(), &Device::Cpu).unwrap())
        .collect();
    let mut reference = Adam::new(vars.clone(), config).unwrap();
    let mut flat = FlatAdam {
        config,
        first_moments: vec![0.0; 4],
        second_moments: vec![0.0; 4],
        step: 0,
    };
    let mut params: Vec<f32> = initial.concat();
    for step in 0..5 {
        let s = step as f32;
        let g = [0.3 * s - 1.0, (s * 0.7).sin(), 2.0 - s, (s * 1.3).cos()];
        let mut store = GradStore::default();
        // The second parameter is trained only on even steps.
        let trained = if step % 2 == 0 { 0..4 } else { 0..3 };
        store.insert(
            vars[0].as_tensor(),
            Tensor::from_slice(&g[..3], 3, &Device::Cpu).unwrap(),
        );
        if step % 2 == 0 {
            store.insert(
                vars[1].as_tensor(),
                Tensor::from_slice(&g[3..], 1, &Device::Cpu).unwrap(),
            );
        }
        reference.step(&store, 1e-2).unwrap();
        flat.step(&mut params, &g, &[trained], 1e-2);
    }
    let reference_params: Vec<f32> = vars
        .iter()
        .flat_map(|v| v.as_tensor().to_vec1::<f32>().unwrap())
        .collect();
    assert_eq!(params, reference_params);
    let state = reference.state().unwrap();
    let widen = |m: &[f32]| m.iter().map(|&x| f64::from(x)).collect::<Vec<_>>();
    assert_eq!(
        widen(&flat.first_moments),
        state.first_moments.concat(),
        "m"
    );
    assert_eq!(
        widen(&flat.second_moments),
        state.second_moments.concat(),
        "v"
    );
}

/// Flat clipping equals the reference's over the same gradients: the norm over the trained
/// ranges only (here all but a 3-element middle part, like a fixed log-std), and each trained
/// gradient scaled by the same factor.
#[test]
fn flat_clip_matches_reference() {
    let parts: [Vec<f32>; 3] = [
        (0..37).map(|i| (i as f32 * 0.61).sin()).collect(),
        vec![5.0, -4.0, 3.0],
        (0..20).map(|i| (i as f32 * 0.3).cos() * 0.2).collect(),
    ];
    let vars: Vec<Var> = parts
        .iter()
        .map(|p| Var::from_slice(p, p.len(), &Device::Cpu).unwrap())
        .collect();
    for max_norm in [0.5, 1e3] {
        let mut store = GradStore::default();
        for (var, part) in vars.iter().zip(&parts) {
            store.insert(
                var.as_tensor(),
                Tensor::from_slice(part, part.len(), &Device::Cpu).unwrap(),
            );
        }
        let trained_vars = [vars[0].clone(), vars[2].clone()];
        let reference_norm =
            crate::ppo::optim::clip_grad_norm(&mut store, &trained_vars, max_norm).unwrap();
        let mut flat = parts.concat();
        let norm = super::flat_adam::clip_grad_norm(&mut flat, &[0..37, 40..60], max_norm);
        assert!((norm - reference_norm).abs() <= 1e-12 * reference_norm);
        let reference: Vec<f32> = [0, 2]
            .iter()
            .flat_map(|&i| {
                store
                    .get(vars[i].as_tensor())
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            })
            .collect();
        assert_eq!([&flat[..37], &flat[40..]].concat(), reference);
        assert_eq!(
            &flat[37..40],
            &parts[1][..],
            "the untrained part is left alone"
        );
    }
}

/// The rational tanh stays within 5e-7 of libm's on [−10, 10] and is odd and saturating.
#[test]
fn fast_tanh_is_accurate() {
    let mut worst = 0.0f32;
    for i in -200_000..=200_000 {
        let x = i as f32 * 5e-5;
        worst = worst.max((tanh(x) - x.tanh()).abs());
        assert_eq!(tanh(-x), -tanh(x));
    }
    assert!(worst < 5e-7, "max error {worst:e}");
    assert_eq!(tanh(50.0), 1.0);
    assert_eq!(tanh(-1e30), -1.0);
    assert!(tanh(f32::NAN).is_nan());
}

/// Not a check: prints the median wall time of one update per iteration at the study preset
/// (N·T = 2048, K = 10, M = 64, hidden 64-64) on the pendulum's and Ant's dimensions, candle
/// reference against fused, and the fused TRPO update (its policy step and the same value
/// epochs), in one process and thread. Run with
/// `RAYON_NUM_THREADS=1 cargo test --release -p learner --lib bench_update -- --ignored --nocapture`.
#[test]
#[ignore]
fn bench_update_study_preset() {
    let settings = UpdateSettings {
        epochs: 10,
        minibatch_size: 64,
        advantage_norm: Some(AdvantageNormScope::Batch),
        advantage_std: AdvantageStd::Population,
        advantage_norm_eps: 1e-10,
        ent_coef: 0.0,
        ..base_settings()
    };
    let repeats = 7;
    for (env, obs_dim, act_dim) in [("pendulum", 5, 1), ("ant", 28, 8)] {
        let layout = ParamLayout::new(obs_dim, act_dim, &[64, 64]);
        let b = batch(&learner(&layout, 1), settings.tanh_mean, 2048, 2);
        let trpo = UpdateSettings {
            objective: Objective::Trpo,
            ..settings.clone()
        };
        let median = |fused: bool, settings: &UpdateSettings| {
            let mut l = learner(&layout, 1);
            let mut rng = Rng::new(3);
            let mut times: Vec<f64> = (0..=repeats)
                .map(|_| {
                    let start = std::time::Instant::now();
                    if fused {
                        l.update_fused(&b, settings, 3e-4, &mut rng).unwrap();
                    } else {
                        l.update(&b, settings, 3e-4, &mut rng).unwrap();
                    }
                    start.elapsed().as_secs_f64()
                })
                .skip(1)
                .collect();
            times.sort_by(f64::total_cmp);
            times[times.len() / 2]
        };
        let candle = median(false, &settings);
        let fused = median(true, &settings);
        let fused_trpo = median(true, &trpo);
        eprintln!(
            "{env} (obs {obs_dim}, act {act_dim}): candle {:.1} ms, fused {:.1} ms per update, {:.1}x; fused TRPO {:.1} ms",
            candle * 1e3,
            fused * 1e3,
            candle / fused,
            fused_trpo * 1e3
        );
    }
}

/// The value network's half on a second thread changes no bit: two updates in a row, for every
/// setting the fused path branches on, a last minibatch shorter than M, a target-KL stop and a
/// skipped non-finite step, end at the same parameters, moments, β and statistics as on one.
#[test]
fn two_threads_update_bit_for_bit_as_one() {
    let mut variants = cases();
    variants.push((
        "target-kl stop",
        UpdateSettings {
            target_kl: Some(1e-4),
            ..base_settings()
        },
    ));
    let non_finite = "non-finite advantage";
    variants.push((
        non_finite,
        UpdateSettings {
            advantage_norm: None,
            ..base_settings()
        },
    ));
    for layout in [
        ParamLayout::new(5, 1, &[16, 16]),
        ParamLayout::new(28, 8, &[12]),
    ] {
        for (name, settings) in &variants {
            let mut b = batch(&learner(&layout, 21), settings.tanh_mean, 250, 22);
            if *name == non_finite {
                b.advantages[17] = f32::INFINITY;
            }
            let [one, two] = [1, 2].map(|threads| {
                let mut l = learner(&layout, 21);
                let mut rng = Rng::new(23);
                let stats: Vec<UpdateStats> = (0..2)
                    .map(|_| {
                        l.update_fused_on(&b, settings, 3e-3, &mut rng, threads)
                            .unwrap()
                    })
                    .collect();
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
                let adam = l.flat_adam().unwrap();
                (
                    stats,
                    bits(&l.flat_params().unwrap()),
                    bits(&adam.first_moments),
                    bits(&adam.second_moments),
                    adam.step,
                    l.kl_beta.to_bits(),
                    rng.next_u64(),
                )
            });
            assert!(one.0[1].minibatch_steps > 0, "{name}: it trained");
            if *name == non_finite {
                assert!(one.0[0].skipped_steps > 0, "{name}: a step was skipped");
            }
            assert_eq!(one, two, "{name}, {layout:?}");
        }
    }
}
