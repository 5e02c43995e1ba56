//! The values a run starts from: the run and system defaults, and the PPO hyperparameters of each
//! [`Preset`]: the study's written out in full, SB3's and CleanRL's as where they differ from it,
//! rl-baselines3-zoo's per environment as where it differs from SB3's.

use protocol::{Activation, EnvId};

use crate::ppo::trpo::TrpoSettings;

use super::{
    AdvantageKind, AdvantageNormScope, AdvantageStd, LogFormat, LogStdMode, Objective, PpoConfig,
    Preset, Progress, RunConfig, SystemConfig, UpdateBackend, ValueClipStyle, ValueLoss,
};

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            env: EnvId::PendulumSwingup,
            seed: 1,
            total_steps: 2_000_000,
            run_id: None,
            run_dir: None,
        }
    }
}

impl Default for SystemConfig {
    fn default() -> Self {
        Self {
            actors: 2,
            envs_per_actor: 1,
            policy_lag: 0,
            external: false,
            remote_actors: 0,
            listen: None,
            key_file: None,
            checkpoint_every: 10,
            eval_every: None,
            eval_episodes: 10,
            log_format: LogFormat::Text,
            progress: Progress::Auto,
            batch_timeout_s: 60.0,
            max_actor_restarts: 5,
            // Five restarts an hour: a host that fails now and then does not end a week-long
            // run; a crash loop does, after 1 + 2 + 4 + 8 + 16 s of backoff.
            actor_restart_window_s: 3600.0,
            actor_restart_backoff_s: 1.0,
            learner_threads: 0,
            tensorboard: false,
            update_backend: UpdateBackend::Fused,
        }
    }
}

impl SystemConfig {
    /// The system settings `preset` asks for on `env`: the defaults, except the zoo's number of
    /// environments, N·E = 16 for the walkers and 8 for the pendulums and Reacher with the default 2 actors.
    pub fn preset(preset: Preset, env: EnvId) -> Self {
        let defaults = Self::default();
        match preset {
            Preset::Zoo => Self {
                envs_per_actor: zoo_envs(env) / defaults.actors,
                ..defaults
            },
            Preset::Study | Preset::Sb3 | Preset::CleanRl => defaults,
        }
    }
}

/// The zoo's `n_envs` for `env`.
fn zoo_envs(env: EnvId) -> usize {
    match env {
        EnvId::PendulumSwingup
        | EnvId::InvertedPendulum
        | EnvId::InvertedDoublePendulum
        | EnvId::Reacher => 8,
        EnvId::Ant | EnvId::Hopper | EnvId::Walker2d | EnvId::HalfCheetah => 16,
    }
}

impl PpoConfig {
    /// The hyperparameters `preset` stands for on `env` (only the zoo's depend on it).
    pub fn preset(preset: Preset, env: EnvId) -> Self {
        match preset {
            Preset::Study => Self::study(),
            Preset::Sb3 => Self::sb3(),
            Preset::CleanRl => Self::cleanrl(),
            Preset::Zoo => Self::zoo(env),
        }
    }

    /// Table 3.1 of the study and its stated choices; the rest as SB3, the study's baseline. The
    /// other presets are written as their differences from this one.
    fn study() -> Self {
        // NOTE: TRPO's settings are the study's Algorithm 1 in every preset; sb3-contrib's TRPO
        // differs (15 CG steps, shrink 0.8, KL ≤ δ without the 1.5 slack).
        let TrpoSettings {
            max_kl,
            cg_iterations,
            cg_damping,
            line_search_steps,
            line_search_shrink,
            line_search_accept_ratio,
        } = TrpoSettings::default();
        Self {
            steps_per_actor: None,
            // NOTE: the study's "N = 2048" cannot be 2048 actors on one Ryzen; it is N·T here.
            samples_per_iteration: Some(2048),
            epochs: 10,
            minibatch_size: Some(64),
            num_minibatches: None,
            learning_rate: 2e-4,
            anneal_lr: false,
            gamma: 0.99,
            gae_lambda: 0.95,
            advantage: AdvantageKind::Gae,
            objective: Objective::Clip,
            clip: 0.2,
            anneal_clip: false,
            kl_target: 0.01,
            kl_beta_init: 1.0,
            max_kl,
            cg_iterations,
            cg_damping,
            line_search_steps,
            line_search_shrink,
            line_search_accept_ratio,
            value_loss: ValueLoss::Huber,
            huber_delta: 1.0,
            value_clip: None,
            value_clip_style: ValueClipStyle::Sb3,
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: Some(0.5),
            adam_eps: 1e-8,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            normalize_advantage: true,
            advantage_norm_scope: AdvantageNormScope::Minibatch,
            // NOTE: the sample std (n − 1) as SB3 and CleanRL (`advantages.std()`, torch's sample
            // std): what this preset divided by before the estimator became a setting of its own.
            advantage_std: AdvantageStd::Sample,
            advantage_norm_eps: 1e-10,
            hidden_sizes: vec![64, 64],
            activation: Activation::Tanh,
            tanh_mean: true,
            state_dependent_noise: false,
            sde_sample_freq: 0,
            log_std_mode: LogStdMode::Learned,
            init_action_variance: Some(0.5),
            init_log_std: None,
            ortho_init: false,
            normalize_obs: true,
            normalize_reward: true,
            obs_clip: 10.0,
            reward_clip: 10.0,
            norm_eps: 1e-8,
            target_kl: None,
        }
    }

    /// SB3's `PPO` and `MlpPolicy` defaults, without a VecNormalize wrapper (SB3 adds none itself).
    fn sb3() -> Self {
        Self {
            steps_per_actor: Some(2048),
            samples_per_iteration: None,
            learning_rate: 3e-4,
            value_loss: ValueLoss::Mse,
            // NOTE: not torch's default 1e-8: SB3's `ActorCriticPolicy` (MlpPolicy) passes
            // `eps = 1e-5` to Adam when no optimizer arguments are given (2.3.2, policies.py).
            adam_eps: 1e-5,
            advantage_norm_eps: 1e-8,
            tanh_mean: false,
            init_action_variance: None,
            init_log_std: Some(0.0),
            ortho_init: true,
            normalize_obs: false,
            normalize_reward: false,
            ..Self::study()
        }
    }

    /// rl-baselines3-zoo's `hyperparams/ppo.yml` for `env` over SB3's defaults, with its
    /// `normalize: true` (VecNormalize's observation and reward scaling, clipped at 10).
    fn zoo(env: EnvId) -> Self {
        let normalized = Self {
            normalize_obs: true,
            normalize_reward: true,
            ..Self::sb3()
        };
        // n_steps is per environment: N·T = n_envs · n_steps.
        match env {
            // Untuned there (`InvertedPendulumSwingupBulletEnv-v0` and
            // `InvertedDoublePendulumBulletEnv-v0` share this entry). The zoo has none for
            // `InvertedPendulumBulletEnv-v0`; it gets its two siblings' one.
            EnvId::PendulumSwingup | EnvId::InvertedPendulum | EnvId::InvertedDoublePendulum => {
                Self {
                    samples_per_iteration: Some(zoo_envs(env) * 2048),
                    steps_per_actor: None,
                    minibatch_size: Some(64),
                    gae_lambda: 0.95,
                    epochs: 10,
                    ent_coef: 0.0,
                    learning_rate: 2.5e-4,
                    clip: 0.2,
                    ..normalized
                }
            }
            // The PyBullet walkers' tuned entry, lin_0.4 for Hopper and Walker2D; Reacher's is
            // the same but for its batch, schedule and initial log-std.
            EnvId::Ant | EnvId::Hopper | EnvId::Walker2d | EnvId::HalfCheetah | EnvId::Reacher => {
                Self {
                    samples_per_iteration: Some(zoo_envs(env) * 512),
                    steps_per_actor: None,
                    minibatch_size: Some(if env == EnvId::Reacher { 64 } else { 128 }),
                    gamma: 0.99,
                    gae_lambda: 0.9,
                    epochs: 20,
                    ent_coef: 0.0,
                    vf_coef: 0.5,
                    max_grad_norm: Some(0.5),
                    learning_rate: 3e-5,
                    clip: 0.4,
                    anneal_clip: matches!(env, EnvId::Hopper | EnvId::Walker2d | EnvId::Reacher),
                    state_dependent_noise: true,
                    sde_sample_freq: 4,
                    init_log_std: Some(match env {
                        EnvId::Ant => -1.0,
                        EnvId::Reacher => -2.7,
                        _ => -2.0,
                    }),
                    ortho_init: false,
                    activation: Activation::Relu,
                    hidden_sizes: vec![256, 256],
                    ..normalized
                }
            }
        }
    }

    /// CleanRL's ppo_continuous_action.py, including its normalize-and-clip environment wrappers.
    fn cleanrl() -> Self {
        Self {
            steps_per_actor: Some(2048),
            samples_per_iteration: None,
            minibatch_size: None,
            num_minibatches: Some(32),
            learning_rate: 3e-4,
            anneal_lr: true,
            value_loss: ValueLoss::Mse,
            // NOTE: CleanRL's clip_vloss clips the value with the policy's clip_coef.
            value_clip: Some(0.2),
            value_clip_style: ValueClipStyle::CleanRl,
            adam_eps: 1e-5,
            advantage_norm_eps: 1e-8,
            tanh_mean: false,
            init_action_variance: None,
            init_log_std: Some(0.0),
            ortho_init: true,
            ..Self::study()
        }
    }
}
