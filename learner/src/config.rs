//! The configuration of a training run: what it is made of, where each value comes from, and
//! what is derived from it.
//!
//! A run's settings come in layers: a [`Preset`] (the study's Table 3.1, SB3's or CleanRL's
//! defaults), then an optional TOML file, then command-line flags, each layer an [`Overrides`]
//! in which only the given values replace the ones below ([`Config::resolve`]). The result is a
//! [`Config`] of one struct per concern ([`RunConfig`], [`PpoConfig`], [`SystemConfig`]).
//! [`Config::validate`] rejects nonsense with a message naming the field and its allowed range,
//! and computes the derived values once ([`Derived`]), giving a [`ValidConfig`], which writes
//! itself back as a complete TOML file ([`ValidConfig::to_toml_string`]).
//!
//! Other implementations give these hyperparameters other names, and sometimes give a name
//! another meaning (SB3's `batch_size` is the *minibatch* size). Their names are accepted as
//! aliases, and [`names`] lists the mapping, printed by `learner names` ([`print_names`]).
//!
//! Three quantities can be given in either of two ways: T as `steps_per_actor` or as
//! `samples_per_iteration` (N·T), M as `minibatch_size` or as `num_minibatches`, and the initial
//! action spread as `init_action_variance` or as `init_log_std`. A layer that gives either
//! member of such a pair replaces the whole pair of the layers below it, so `--n-steps 512`
//! over the study's `samples_per_iteration = 2048` means T = 512, not a conflict.
//!
//! Limits that can be switched off (`value_clip`, `max_grad_norm`, `target_kl`) take a number
//! or `"off"`, in TOML and on the command line.

use std::fmt;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use clap::ValueEnum;
use protocol::{EnvId, MAX_HIDDEN_LAYERS};
use serde::{Deserialize, Serialize};

/// Name of the file in a run directory that holds the run's resolved config.
pub const CONFIG_FILE_NAME: &str = "config.toml";

/// Largest integer a TOML file can hold; a config that could not be written back is rejected.
const TOML_INT_MAX: u64 = i64::MAX as u64;

/// A complete set of PPO hyperparameters to start from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ValueEnum)]
pub enum Preset {
    /// The replication study: its Table 3.1 plus the choices it describes.
    #[default]
    #[serde(rename = "study")]
    #[value(name = "study")]
    Study,
    /// Stable-Baselines3's PPO defaults.
    #[serde(rename = "sb3")]
    #[value(name = "sb3")]
    Sb3,
    /// CleanRL's ppo_continuous_action.py defaults.
    #[serde(rename = "cleanrl")]
    #[value(name = "cleanrl")]
    CleanRl,
}

/// How the advantage Â_t is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum AdvantageKind {
    /// GAE(λ) (the PPO paper): exponentially weighted TD residuals, bootstrapped from V at the end.
    Gae,
    /// The study's: discounted return of the episode, walked backwards over rewards, minus V(s_t).
    RewardsToGo,
}

/// The surrogate objective the policy maximizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// L^CLIP (the study's eq. 2.11): the probability ratio clipped to [1 - clip, 1 + clip].
    Clip,
    /// L^CPI (eq. 2.10): the unclipped ratio, the PPO paper's "no clipping" baseline.
    Cpi,
    /// L^KLPEN (eq. 2.12): the ratio minus β·KL, β adapted towards kl_target every iteration.
    KlPenalty,
}

/// The loss of the value function against its return targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ValueLoss {
    /// Huber (smooth L1) with huber_delta: 0.5·e² inside ±δ, linear outside (the study).
    Huber,
    /// Squared error e² (SB3, CleanRL; the loss module documents where it carries CleanRL's ½).
    Mse,
}

/// Over which samples advantages are normalized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum AdvantageNormScope {
    /// Each minibatch with its own mean and std (SB3, CleanRL).
    Minibatch,
    /// The whole N·T batch once per iteration.
    Batch,
}

/// Whether the policy's state-independent log-std is trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LogStdMode {
    /// Trained with the policy (SB3, CleanRL).
    Learned,
    /// Kept at its initial value.
    Fixed,
}

/// Format of the log lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line, for machines.
    Json,
}

/// When to draw a progress bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Progress {
    /// Only when stderr is a terminal.
    Auto,
    /// Always, even into a file.
    Always,
    /// Never.
    Never,
}

/// What a run trains on, for how long, and where it is kept (the `[run]` table).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunConfig {
    /// The environment every actor simulates.
    pub env: EnvId,
    /// Seed of the run; every random choice in it derives from this, so a run can be repeated.
    pub seed: u64,
    /// Budget of environment steps over all actors; training stops at the first iteration that reaches it.
    pub total_steps: u64,
    /// Name of the run, also the prefix of its shared-memory services; none lets the caller generate one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run_id: Option<String>,
    /// Directory for the run's config, logs and checkpoints; none lets the caller derive it from the run id.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run_dir: Option<PathBuf>,
}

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

/// The PPO hyperparameters (the `[ppo]` table); the PPO paper's symbols in the doc lines.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PpoConfig {
    /// T: environment steps each actor runs per iteration. Given either this or `samples_per_iteration`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps_per_actor: Option<usize>,
    /// N·T: samples one iteration trains on, the study's "N = 2048"; T is this divided by the actors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples_per_iteration: Option<usize>,
    /// K: passes over an iteration's samples.
    pub epochs: usize,
    /// M: samples per gradient step. Given either this or `num_minibatches`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub minibatch_size: Option<usize>,
    /// Gradient steps per epoch, CleanRL's way of giving M (= N·T / this).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub num_minibatches: Option<usize>,
    /// Adam step size, the same for the policy and the value network.
    pub learning_rate: f64,
    /// Decay the learning rate linearly to 0 over the run (the paper's α on Atari).
    pub anneal_lr: bool,
    /// γ: discount of future rewards.
    pub gamma: f64,
    /// λ: GAE's trade-off between bias (0, one-step TD) and variance (1, Monte Carlo).
    pub gae_lambda: f64,
    /// How Â_t is estimated.
    pub advantage: AdvantageKind,
    /// Which surrogate the policy maximizes.
    pub objective: Objective,
    /// ε: the probability ratio is clipped to [1 - ε, 1 + ε] in L^CLIP.
    pub clip: f64,
    /// d_targ: the KL that L^KLPEN's β is adapted towards.
    pub kl_target: f64,
    /// β₀: L^KLPEN's initial penalty coefficient.
    pub kl_beta_init: f64,
    /// Loss of V against the return targets.
    pub value_loss: ValueLoss,
    /// δ: where the Huber loss turns from quadratic to linear.
    pub huber_delta: f64,
    /// Keep V within ± this of the rollout's values in the loss (SB3's `clip_range_vf`); "off" to not clip.
    #[serde(serialize_with = "number_or_off::serialize")]
    pub value_clip: Option<f64>,
    /// c1: weight of the value loss in the combined loss.
    pub vf_coef: f64,
    /// c2: weight of the entropy bonus, which keeps exploration up.
    pub ent_coef: f64,
    /// Scale the gradient down to this global norm when it is larger; "off" to never scale.
    #[serde(serialize_with = "number_or_off::serialize")]
    pub max_grad_norm: Option<f64>,
    /// Adam's ε, which bounds the step where the second moment is tiny.
    pub adam_eps: f64,
    /// Adam's β1: decay rate of the gradient's running mean.
    pub adam_beta1: f64,
    /// Adam's β2: decay rate of the gradient's running square.
    pub adam_beta2: f64,
    /// Shift and scale advantages to zero mean and unit variance before the loss.
    pub normalize_advantage: bool,
    /// Over which samples the advantage mean and std are taken.
    pub advantage_norm_scope: AdvantageNormScope,
    /// Added to the advantage std before dividing (the study's "numeric stability").
    pub advantage_norm_eps: f64,
    /// Widths of the hidden layers of the policy and of the value MLP, each followed by a Tanh.
    pub hidden_sizes: Vec<usize>,
    /// Put a Tanh on the policy's mean, keeping it inside the action range (the study).
    pub tanh_mean: bool,
    /// Whether the log-std is trained.
    pub log_std_mode: LogStdMode,
    /// The study's σ: the initial action *variance*, so std = √σ. Given either this or `init_log_std`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub init_action_variance: Option<f64>,
    /// Initial log of the action std (SB3's `log_std_init`). Given either this or `init_action_variance`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub init_log_std: Option<f64>,
    /// Orthogonal weights, zero biases: gain √2 on hidden layers, 0.01 on the policy head, 1 on the value head.
    pub ortho_init: bool,
    /// Normalize observations by the learner's running mean and variance (SB3's VecNormalize).
    pub normalize_obs: bool,
    /// Divide rewards by the running std of the discounted return (VecNormalize, with γ).
    pub normalize_reward: bool,
    /// Normalized observations are clipped to ± this.
    pub obs_clip: f64,
    /// Normalized rewards are clipped to ± this.
    pub reward_clip: f64,
    /// Added to the running variances before their square root.
    pub norm_eps: f64,
    /// Skip an iteration's remaining epochs once approx_kl exceeds this (as CleanRL); "off" runs all K.
    #[serde(serialize_with = "number_or_off::serialize")]
    pub target_kl: Option<f64>,
}

impl PpoConfig {
    /// The hyperparameters `preset` stands for.
    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Study => Self::study(),
            Preset::Sb3 => Self::sb3(),
            Preset::CleanRl => Self::cleanrl(),
        }
    }

    /// Table 3.1 of the study and its stated choices; the rest as SB3, the study's baseline.
    fn study() -> Self {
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
            kl_target: 0.01,
            kl_beta_init: 1.0,
            value_loss: ValueLoss::Huber,
            huber_delta: 1.0,
            value_clip: None,
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: Some(0.5),
            adam_eps: 1e-8,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            normalize_advantage: true,
            advantage_norm_scope: AdvantageNormScope::Minibatch,
            advantage_norm_eps: 1e-10,
            hidden_sizes: vec![64, 64],
            tanh_mean: true,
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
            epochs: 10,
            minibatch_size: Some(64),
            num_minibatches: None,
            learning_rate: 3e-4,
            anneal_lr: false,
            gamma: 0.99,
            gae_lambda: 0.95,
            advantage: AdvantageKind::Gae,
            objective: Objective::Clip,
            clip: 0.2,
            kl_target: 0.01,
            kl_beta_init: 1.0,
            value_loss: ValueLoss::Mse,
            huber_delta: 1.0,
            value_clip: None,
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: Some(0.5),
            adam_eps: 1e-8,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            normalize_advantage: true,
            advantage_norm_scope: AdvantageNormScope::Minibatch,
            advantage_norm_eps: 1e-8,
            hidden_sizes: vec![64, 64],
            tanh_mean: false,
            log_std_mode: LogStdMode::Learned,
            init_action_variance: None,
            init_log_std: Some(0.0),
            ortho_init: true,
            normalize_obs: false,
            normalize_reward: false,
            obs_clip: 10.0,
            reward_clip: 10.0,
            norm_eps: 1e-8,
            target_kl: None,
        }
    }

    /// CleanRL's ppo_continuous_action.py, including its normalize-and-clip environment wrappers.
    fn cleanrl() -> Self {
        Self {
            steps_per_actor: Some(2048),
            samples_per_iteration: None,
            epochs: 10,
            minibatch_size: None,
            num_minibatches: Some(32),
            learning_rate: 3e-4,
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            advantage: AdvantageKind::Gae,
            objective: Objective::Clip,
            clip: 0.2,
            kl_target: 0.01,
            kl_beta_init: 1.0,
            value_loss: ValueLoss::Mse,
            huber_delta: 1.0,
            // NOTE: CleanRL's clip_vloss clips the value with the policy's clip_coef.
            value_clip: Some(0.2),
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: Some(0.5),
            adam_eps: 1e-5,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            normalize_advantage: true,
            advantage_norm_scope: AdvantageNormScope::Minibatch,
            advantage_norm_eps: 1e-8,
            hidden_sizes: vec![64, 64],
            tanh_mean: false,
            log_std_mode: LogStdMode::Learned,
            init_action_variance: None,
            init_log_std: Some(0.0),
            ortho_init: true,
            normalize_obs: true,
            normalize_reward: true,
            obs_clip: 10.0,
            reward_clip: 10.0,
            norm_eps: 1e-8,
            target_kl: None,
        }
    }
}

/// How the learner runs its actors and reports (the `[system]` table).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SystemConfig {
    /// N: actor processes, each with its own simulator.
    pub actors: usize,
    /// The actors are started by someone else (another machine, a debugger) instead of spawned.
    pub external: bool,
    /// Write a checkpoint every this many iterations; 0 writes one only at the end.
    pub checkpoint_every: u64,
    /// Format of the log lines.
    pub log_format: LogFormat,
    /// When to draw a progress bar.
    pub progress: Progress,
    /// Seconds to wait for an actor's batch before counting the actor as hung.
    pub batch_timeout_s: f64,
    /// Restarts of crashed or hung actors before the run gives up.
    pub max_actor_restarts: u32,
    /// Threads of the learner's tensor work; 0 = automatic (`RAYON_NUM_THREADS` if set, else one:
    /// these networks are too small for a pool).
    pub learner_threads: usize,
}

impl Default for SystemConfig {
    fn default() -> Self {
        Self {
            actors: 2,
            external: false,
            checkpoint_every: 10,
            log_format: LogFormat::Text,
            progress: Progress::Auto,
            batch_timeout_s: 60.0,
            max_actor_restarts: 5,
            learner_threads: 0,
        }
    }
}

/// A whole configuration as given, before validation; `Default` is the study preset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Config {
    /// The `[run]` table.
    pub run: RunConfig,
    /// The `[ppo]` table.
    pub ppo: PpoConfig,
    /// The `[system]` table.
    pub system: SystemConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self::preset(Preset::default())
    }
}

/// Values of one layer above the preset (a TOML file or the command line); `None` keeps the value below.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Overrides {
    /// Overrides of the `[run]` table.
    pub run: RunOverrides,
    /// Overrides of the `[ppo]` table.
    pub ppo: PpoOverrides,
    /// Overrides of the `[system]` table.
    pub system: SystemOverrides,
}

/// One optional value per [`RunConfig`] field, with the same name and meaning.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
#[allow(missing_docs)]
pub struct RunOverrides {
    #[serde(alias = "env_id")]
    pub env: Option<EnvId>,
    pub seed: Option<u64>,
    #[serde(alias = "total_timesteps")]
    pub total_steps: Option<u64>,
    pub run_id: Option<String>,
    pub run_dir: Option<PathBuf>,
}

/// One optional value per [`PpoConfig`] field, with the same name and meaning; a limit that can be
/// switched off is `Some(None)` when switched off.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
#[allow(missing_docs)]
pub struct PpoOverrides {
    #[serde(alias = "n_steps", alias = "num_steps")]
    pub steps_per_actor: Option<usize>,
    pub samples_per_iteration: Option<usize>,
    #[serde(alias = "n_epochs", alias = "update_epochs")]
    pub epochs: Option<usize>,
    #[serde(alias = "batch_size")]
    pub minibatch_size: Option<usize>,
    pub num_minibatches: Option<usize>,
    #[serde(alias = "lr")]
    pub learning_rate: Option<f64>,
    pub anneal_lr: Option<bool>,
    pub gamma: Option<f64>,
    pub gae_lambda: Option<f64>,
    pub advantage: Option<AdvantageKind>,
    pub objective: Option<Objective>,
    #[serde(alias = "clip_range", alias = "clip_coef")]
    pub clip: Option<f64>,
    pub kl_target: Option<f64>,
    pub kl_beta_init: Option<f64>,
    pub value_loss: Option<ValueLoss>,
    pub huber_delta: Option<f64>,
    #[serde(
        alias = "clip_range_vf",
        deserialize_with = "number_or_off::deserialize"
    )]
    pub value_clip: Option<Option<f64>>,
    pub vf_coef: Option<f64>,
    pub ent_coef: Option<f64>,
    #[serde(deserialize_with = "number_or_off::deserialize")]
    pub max_grad_norm: Option<Option<f64>>,
    pub adam_eps: Option<f64>,
    pub adam_beta1: Option<f64>,
    pub adam_beta2: Option<f64>,
    #[serde(alias = "norm_adv")]
    pub normalize_advantage: Option<bool>,
    pub advantage_norm_scope: Option<AdvantageNormScope>,
    pub advantage_norm_eps: Option<f64>,
    pub hidden_sizes: Option<Vec<usize>>,
    pub tanh_mean: Option<bool>,
    pub log_std_mode: Option<LogStdMode>,
    pub init_action_variance: Option<f64>,
    #[serde(alias = "log_std_init")]
    pub init_log_std: Option<f64>,
    pub ortho_init: Option<bool>,
    pub normalize_obs: Option<bool>,
    pub normalize_reward: Option<bool>,
    #[serde(alias = "clip_obs")]
    pub obs_clip: Option<f64>,
    #[serde(alias = "clip_reward")]
    pub reward_clip: Option<f64>,
    pub norm_eps: Option<f64>,
    #[serde(deserialize_with = "number_or_off::deserialize")]
    pub target_kl: Option<Option<f64>>,
}

/// One optional value per [`SystemConfig`] field, with the same name and meaning.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
#[allow(missing_docs)]
pub struct SystemOverrides {
    #[serde(alias = "n_envs", alias = "num_envs")]
    pub actors: Option<usize>,
    pub external: Option<bool>,
    pub checkpoint_every: Option<u64>,
    pub log_format: Option<LogFormat>,
    pub progress: Option<Progress>,
    pub batch_timeout_s: Option<f64>,
    pub max_actor_restarts: Option<u32>,
    pub learner_threads: Option<usize>,
}

/// A config file: the layer's values, and optionally the preset they are layered on.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ConfigFile {
    preset: Option<Preset>,
    run: RunOverrides,
    ppo: PpoOverrides,
    system: SystemOverrides,
}

impl ConfigFile {
    fn read(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse(&text, path)
    }

    /// Parses `text`; `path` only names the file in errors.
    fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|error| ConfigError::Parse {
            path: path.to_path_buf(),
            error,
        })
    }

    fn into_parts(self) -> (Option<Preset>, Overrides) {
        (
            self.preset,
            Overrides {
                run: self.run,
                ppo: self.ppo,
                system: self.system,
            },
        )
    }
}

/// Why a configuration was refused. Messages name the field as `table.key`, the way the TOML file
/// spells it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file could not be read.
    #[error("cannot read config file {}: {error}", path.display())]
    Read { path: PathBuf, error: io::Error },
    /// The config file is not TOML, or has a key or value this config does not know; the toml
    /// crate's message gives line and column.
    #[error("{}: {error}", path.display())]
    Parse {
        path: PathBuf,
        error: toml::de::Error,
    },
    /// A value outside what makes sense for its field.
    #[error("{field} = {value} is out of range: must be {allowed}")]
    OutOfRange {
        field: &'static str,
        value: String,
        allowed: String,
    },
    /// Both members of an either-or pair were given in the same layer.
    #[error("{first} and {second} are both given: give only one of them")]
    Conflict {
        first: &'static str,
        second: &'static str,
    },
    /// Neither member of an either-or pair was given.
    #[error("neither {first} nor {second} is given: give one of them")]
    Missing {
        first: &'static str,
        second: &'static str,
    },
    /// Two fields that describe the same quantity give different values.
    #[error("{field} = {value} disagrees with {other}")]
    Disagree {
        field: &'static str,
        value: String,
        other: String,
    },
    /// The config could not be written as TOML.
    #[error("cannot write the config as TOML: {0}")]
    Serialize(#[from] toml::ser::Error),
    /// `--auto-resume` cannot find the run it would continue.
    #[error("--auto-resume needs a fixed run directory: give --run-dir or --run-id")]
    AutoResumeWithoutRunDir,
}

/// Values computed from a [`Config`] once, at validation, so every part of the run uses the same.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    /// T: environment steps each actor runs per iteration.
    pub steps_per_actor: usize,
    /// N·T: samples one iteration trains on.
    pub batch_size: usize,
    /// M: samples per gradient step; it divides N·T, so every minibatch is full.
    pub minibatch_size: usize,
    /// N·T / M: gradient steps per epoch.
    pub num_minibatches: usize,
    /// The policy's initial log-std, from `init_action_variance` or `init_log_std`.
    pub init_log_std: f64,
    /// Iterations until `total_steps` is reached: ⌈total_steps / N·T⌉.
    pub iterations: u64,
}

/// A [`Config`] that passed [`Config::validate`], with its [`Derived`] values. Only validation
/// makes one, so holding one means the values are consistent.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidConfig {
    config: Config,
    derived: Derived,
}

impl ValidConfig {
    /// The configuration as given.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The `[run]` table.
    pub fn run(&self) -> &RunConfig {
        &self.config.run
    }

    /// The `[ppo]` table.
    pub fn ppo(&self) -> &PpoConfig {
        &self.config.ppo
    }

    /// The `[system]` table.
    pub fn system(&self) -> &SystemConfig {
        &self.config.system
    }

    /// The values computed at validation.
    pub fn derived(&self) -> &Derived {
        &self.derived
    }

    /// Gives the config back for changes, which then need validating again.
    pub fn into_config(self) -> Config {
        self.config
    }

    /// The same config with the run's name and directory chosen, as the caller does when none was given.
    pub fn with_run_location(
        self,
        run_id: String,
        run_dir: PathBuf,
    ) -> Result<ValidConfig, ConfigError> {
        let mut config = self.config;
        config.run.run_id = Some(run_id);
        config.run.run_dir = Some(run_dir);
        config.validate()
    }

    /// The config as a complete TOML file that `--config` reads back into the same config; the
    /// derived values are written as comments for the reader.
    pub fn to_toml_string(&self) -> Result<String, ConfigError> {
        let d = &self.derived;
        let header = format!(
            "# Resolved config of a learner run; `learner --config FILE` reads it back.\n\
             # Derived at validation: T = {} steps per actor, N·T = {} samples per iteration,\n\
             # M = {} per minibatch, {} minibatches per epoch, initial log-std {}, {} iterations.\n\n",
            d.steps_per_actor, d.batch_size, d.minibatch_size, d.num_minibatches, d.init_log_std, d.iterations,
        );
        Ok(header + &toml::to_string(&self.config)?)
    }
}

impl Config {
    /// The config `preset` stands for, with the default run and system settings.
    pub fn preset(preset: Preset) -> Self {
        Self {
            run: RunConfig::default(),
            ppo: PpoConfig::preset(preset),
            system: SystemConfig::default(),
        }
    }

    /// Layers the preset, the file and the command line, in that order, and validates the result.
    ///
    /// `preset` is the command line's; without one the file's `preset` key is used, and without
    /// that [`Preset::Study`].
    pub fn resolve(
        preset: Option<Preset>,
        file: Option<&Path>,
        overrides: &Overrides,
    ) -> Result<ValidConfig, ConfigError> {
        let (file_preset, file_overrides) = match file {
            Some(path) => ConfigFile::read(path)?.into_parts(),
            None => (None, Overrides::default()),
        };
        let mut config = Config::preset(preset.or(file_preset).unwrap_or_default());
        config.apply(&file_overrides);
        config.apply(overrides);
        config.validate()
    }

    /// Replaces the values `overrides` gives; for an either-or pair, a layer giving either member
    /// replaces both.
    pub fn apply(&mut self, overrides: &Overrides) {
        self.run.apply(&overrides.run);
        self.ppo.apply(&overrides.ppo);
        self.system.apply(&overrides.system);
    }

    /// Checks every field and computes the derived values.
    pub fn validate(self) -> Result<ValidConfig, ConfigError> {
        self.run.check()?;
        self.ppo.check()?;
        self.system.check()?;
        let derived = self.derive()?;
        Ok(ValidConfig {
            config: self,
            derived,
        })
    }

    fn derive(&self) -> Result<Derived, ConfigError> {
        let actors = self.system.actors;
        let steps_per_actor = self.ppo.resolve_steps_per_actor(actors)?;
        let batch_size =
            steps_per_actor
                .checked_mul(actors)
                .ok_or_else(|| ConfigError::OutOfRange {
                    field: "ppo.steps_per_actor",
                    value: steps_per_actor.to_string(),
                    allowed: format!(
                        "small enough that N·T fits in memory with system.actors = {actors}"
                    ),
                })?;
        let (minibatch_size, num_minibatches) = self.ppo.resolve_minibatches(batch_size)?;
        Ok(Derived {
            steps_per_actor,
            batch_size,
            minibatch_size,
            num_minibatches,
            init_log_std: self.ppo.resolve_init_log_std()?,
            iterations: self.run.total_steps.div_ceil(batch_size as u64),
        })
    }
}

/// Sets `target` to the given value, if any.
fn set<T: Clone>(target: &mut T, given: &Option<T>) {
    if let Some(value) = given {
        *target = value.clone();
    }
}

/// Replaces both members of an either-or pair when a layer gives either of them.
fn set_pair<A: Clone, B: Clone>(
    targets: (&mut Option<A>, &mut Option<B>),
    given: (&Option<A>, &Option<B>),
) {
    if given.0.is_some() || given.1.is_some() {
        *targets.0 = given.0.clone();
        *targets.1 = given.1.clone();
    }
}

impl RunConfig {
    fn apply(&mut self, o: &RunOverrides) {
        set(&mut self.env, &o.env);
        set(&mut self.seed, &o.seed);
        set(&mut self.total_steps, &o.total_steps);
        set(&mut self.run_id, &o.run_id.clone().map(Some));
        set(&mut self.run_dir, &o.run_dir.clone().map(Some));
    }

    fn check(&self) -> Result<(), ConfigError> {
        require(
            self.seed <= TOML_INT_MAX,
            "run.seed",
            self.seed,
            format!("<= {TOML_INT_MAX}, the largest TOML integer"),
        )?;
        require(
            (1..=TOML_INT_MAX).contains(&self.total_steps),
            "run.total_steps",
            self.total_steps,
            format!(">= 1 and <= {TOML_INT_MAX}"),
        )?;
        if let Some(run_id) = &self.run_id {
            let usable = !run_id.is_empty()
                && run_id != "."
                && run_id != ".."
                && !run_id.contains(['/', '\\']);
            require(
                usable,
                "run.run_id",
                format!("{run_id:?}"),
                "a non-empty name without '/' or '\\', other than '.' and '..'",
            )?;
        }
        Ok(())
    }
}

impl PpoConfig {
    fn apply(&mut self, o: &PpoOverrides) {
        set_pair(
            (&mut self.steps_per_actor, &mut self.samples_per_iteration),
            (&o.steps_per_actor, &o.samples_per_iteration),
        );
        set(&mut self.epochs, &o.epochs);
        set_pair(
            (&mut self.minibatch_size, &mut self.num_minibatches),
            (&o.minibatch_size, &o.num_minibatches),
        );
        set(&mut self.learning_rate, &o.learning_rate);
        set(&mut self.anneal_lr, &o.anneal_lr);
        set(&mut self.gamma, &o.gamma);
        set(&mut self.gae_lambda, &o.gae_lambda);
        set(&mut self.advantage, &o.advantage);
        set(&mut self.objective, &o.objective);
        set(&mut self.clip, &o.clip);
        set(&mut self.kl_target, &o.kl_target);
        set(&mut self.kl_beta_init, &o.kl_beta_init);
        set(&mut self.value_loss, &o.value_loss);
        set(&mut self.huber_delta, &o.huber_delta);
        set(&mut self.value_clip, &o.value_clip);
        set(&mut self.vf_coef, &o.vf_coef);
        set(&mut self.ent_coef, &o.ent_coef);
        set(&mut self.max_grad_norm, &o.max_grad_norm);
        set(&mut self.adam_eps, &o.adam_eps);
        set(&mut self.adam_beta1, &o.adam_beta1);
        set(&mut self.adam_beta2, &o.adam_beta2);
        set(&mut self.normalize_advantage, &o.normalize_advantage);
        set(&mut self.advantage_norm_scope, &o.advantage_norm_scope);
        set(&mut self.advantage_norm_eps, &o.advantage_norm_eps);
        set(&mut self.hidden_sizes, &o.hidden_sizes);
        set(&mut self.tanh_mean, &o.tanh_mean);
        set(&mut self.log_std_mode, &o.log_std_mode);
        set_pair(
            (&mut self.init_action_variance, &mut self.init_log_std),
            (&o.init_action_variance, &o.init_log_std),
        );
        set(&mut self.ortho_init, &o.ortho_init);
        set(&mut self.normalize_obs, &o.normalize_obs);
        set(&mut self.normalize_reward, &o.normalize_reward);
        set(&mut self.obs_clip, &o.obs_clip);
        set(&mut self.reward_clip, &o.reward_clip);
        set(&mut self.norm_eps, &o.norm_eps);
        set(&mut self.target_kl, &o.target_kl);
    }

    /// Checks each field on its own; what depends on several fields is checked by the `resolve_*` functions.
    fn check(&self) -> Result<(), ConfigError> {
        if let Some(t) = self.steps_per_actor {
            // NOTE: T travels to the actors as a u32 in the weights header.
            require(
                (1..=u32::MAX as usize).contains(&t),
                "ppo.steps_per_actor",
                t,
                format!(">= 1 and <= {}", u32::MAX),
            )?;
        }
        if let Some(samples) = self.samples_per_iteration {
            require(samples >= 1, "ppo.samples_per_iteration", samples, ">= 1")?;
        }
        require(self.epochs >= 1, "ppo.epochs", self.epochs, ">= 1")?;
        if let Some(m) = self.minibatch_size {
            require(m >= 1, "ppo.minibatch_size", m, ">= 1")?;
        }
        if let Some(count) = self.num_minibatches {
            require(count >= 1, "ppo.num_minibatches", count, ">= 1")?;
        }
        positive("ppo.learning_rate", self.learning_rate)?;
        require(
            self.gamma > 0.0 && self.gamma <= 1.0,
            "ppo.gamma",
            self.gamma,
            "in (0, 1]",
        )?;
        require(
            (0.0..=1.0).contains(&self.gae_lambda),
            "ppo.gae_lambda",
            self.gae_lambda,
            "in [0, 1]",
        )?;
        require(
            self.clip > 0.0 && self.clip < 1.0,
            "ppo.clip",
            self.clip,
            "in (0, 1), so that the ratio's lower bound 1 - clip stays positive",
        )?;
        positive("ppo.kl_target", self.kl_target)?;
        // NOTE: β only ever doubles or halves, so starting at 0 would switch the penalty off for good.
        positive("ppo.kl_beta_init", self.kl_beta_init)?;
        positive("ppo.huber_delta", self.huber_delta)?;
        if let Some(value_clip) = self.value_clip {
            positive("ppo.value_clip", value_clip)?;
        }
        non_negative("ppo.vf_coef", self.vf_coef)?;
        non_negative("ppo.ent_coef", self.ent_coef)?;
        if let Some(max_grad_norm) = self.max_grad_norm {
            positive("ppo.max_grad_norm", max_grad_norm)?;
        }
        positive("ppo.adam_eps", self.adam_eps)?;
        require(
            (0.0..1.0).contains(&self.adam_beta1),
            "ppo.adam_beta1",
            self.adam_beta1,
            "in [0, 1)",
        )?;
        require(
            (0.0..1.0).contains(&self.adam_beta2),
            "ppo.adam_beta2",
            self.adam_beta2,
            "in [0, 1)",
        )?;
        positive("ppo.advantage_norm_eps", self.advantage_norm_eps)?;
        let sizes = &self.hidden_sizes;
        require(
            (1..=MAX_HIDDEN_LAYERS).contains(&sizes.len())
                && sizes
                    .iter()
                    .all(|&width| (1..=u32::MAX as usize).contains(&width)),
            "ppo.hidden_sizes",
            format!("{sizes:?}"),
            format!("1 to {MAX_HIDDEN_LAYERS} layer widths, each >= 1"),
        )?;
        if let Some(variance) = self.init_action_variance {
            positive("ppo.init_action_variance", variance)?;
        }
        if let Some(log_std) = self.init_log_std {
            require(log_std.is_finite(), "ppo.init_log_std", log_std, "finite")?;
        }
        positive("ppo.obs_clip", self.obs_clip)?;
        positive("ppo.reward_clip", self.reward_clip)?;
        positive("ppo.norm_eps", self.norm_eps)?;
        if let Some(target_kl) = self.target_kl {
            positive("ppo.target_kl", target_kl)?;
        }
        Ok(())
    }

    /// T, from `steps_per_actor` or from `samples_per_iteration` shared among `actors`.
    fn resolve_steps_per_actor(&self, actors: usize) -> Result<usize, ConfigError> {
        match (self.steps_per_actor, self.samples_per_iteration) {
            (Some(t), None) => Ok(t),
            (None, Some(samples)) => {
                require(
                    samples.is_multiple_of(actors),
                    "ppo.samples_per_iteration",
                    samples,
                    format!(
                        "a multiple of system.actors = {actors}, so every actor runs the same T"
                    ),
                )?;
                let t = samples / actors;
                require(
                    t <= u32::MAX as usize,
                    "ppo.samples_per_iteration",
                    samples,
                    format!("<= {} × system.actors", u32::MAX),
                )?;
                Ok(t)
            }
            (Some(t), Some(samples)) if t.checked_mul(actors) == Some(samples) => Ok(t),
            (Some(t), Some(samples)) => Err(ConfigError::Disagree {
                field: "ppo.samples_per_iteration",
                value: samples.to_string(),
                other: format!("ppo.steps_per_actor × system.actors = {t} × {actors}"),
            }),
            (None, None) => Err(ConfigError::Missing {
                first: "ppo.steps_per_actor",
                second: "ppo.samples_per_iteration",
            }),
        }
    }

    /// (M, N·T / M), from `minibatch_size` or from `num_minibatches`; either must divide N·T.
    fn resolve_minibatches(&self, batch_size: usize) -> Result<(usize, usize), ConfigError> {
        let divides_batch = |field, value: usize| {
            require(
                value <= batch_size && batch_size.is_multiple_of(value),
                field,
                value,
                format!("a divisor of the batch size N·T = {batch_size}, so that every minibatch is full"),
            )
        };
        match (self.minibatch_size, self.num_minibatches) {
            (Some(m), None) => {
                divides_batch("ppo.minibatch_size", m)?;
                Ok((m, batch_size / m))
            }
            (None, Some(count)) => {
                divides_batch("ppo.num_minibatches", count)?;
                Ok((batch_size / count, count))
            }
            (Some(_), Some(_)) => Err(ConfigError::Conflict {
                first: "ppo.minibatch_size",
                second: "ppo.num_minibatches",
            }),
            (None, None) => Err(ConfigError::Missing {
                first: "ppo.minibatch_size",
                second: "ppo.num_minibatches",
            }),
        }
    }

    /// The initial log-std; from a variance σ, log √σ = ln(σ) / 2.
    fn resolve_init_log_std(&self) -> Result<f64, ConfigError> {
        match (self.init_action_variance, self.init_log_std) {
            (Some(variance), None) => Ok(0.5 * variance.ln()),
            (None, Some(log_std)) => Ok(log_std),
            (Some(_), Some(_)) => Err(ConfigError::Conflict {
                first: "ppo.init_action_variance",
                second: "ppo.init_log_std",
            }),
            (None, None) => Err(ConfigError::Missing {
                first: "ppo.init_action_variance",
                second: "ppo.init_log_std",
            }),
        }
    }
}

impl SystemConfig {
    fn apply(&mut self, o: &SystemOverrides) {
        set(&mut self.actors, &o.actors);
        set(&mut self.external, &o.external);
        set(&mut self.checkpoint_every, &o.checkpoint_every);
        set(&mut self.log_format, &o.log_format);
        set(&mut self.progress, &o.progress);
        set(&mut self.batch_timeout_s, &o.batch_timeout_s);
        set(&mut self.max_actor_restarts, &o.max_actor_restarts);
        set(&mut self.learner_threads, &o.learner_threads);
    }

    fn check(&self) -> Result<(), ConfigError> {
        require(
            (1..=protocol::MAX_ACTORS).contains(&self.actors),
            "system.actors",
            self.actors,
            format!("between 1 and {}", protocol::MAX_ACTORS),
        )?;
        require(
            self.checkpoint_every <= TOML_INT_MAX,
            "system.checkpoint_every",
            self.checkpoint_every,
            format!("<= {TOML_INT_MAX}"),
        )?;
        positive("system.batch_timeout_s", self.batch_timeout_s)
    }
}

/// Fails with [`ConfigError::OutOfRange`] naming `field` unless `ok`.
fn require(
    ok: bool,
    field: &'static str,
    value: impl fmt::Display,
    allowed: impl Into<String>,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            field,
            value: value.to_string(),
            allowed: allowed.into(),
        })
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), ConfigError> {
    require(
        value.is_finite() && value > 0.0,
        field,
        value,
        "> 0 and finite",
    )
}

fn non_negative(field: &'static str, value: f64) -> Result<(), ConfigError> {
    require(
        value.is_finite() && value >= 0.0,
        field,
        value,
        ">= 0 and finite",
    )
}

/// Parses a command-line value of a limit that can be switched off: a number, or `off` for `None`.
pub fn parse_number_or_off(text: &str) -> Result<Option<f64>, String> {
    if text == number_or_off::OFF {
        return Ok(None);
    }
    text.parse().map(Some).map_err(|_| {
        format!(
            "expected a number or \"{}\", got {text:?}",
            number_or_off::OFF
        )
    })
}

/// A limit that can be switched off is a number or `"off"` in TOML, which has no null.
mod number_or_off {
    use serde::de::{self, Deserializer, Unexpected, Visitor};
    use serde::Serializer;
    use std::fmt;

    pub const OFF: &str = "off";

    pub fn serialize<S: Serializer>(value: &Option<f64>, serializer: S) -> Result<S::Ok, S::Error> {
        match value {
            Some(number) => serializer.serialize_f64(*number),
            None => serializer.serialize_str(OFF),
        }
    }

    /// A present key gives `Some`: `Some(None)` for "off"; a missing key stays `None` by `serde(default)`.
    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Option<Option<f64>>, D::Error> {
        deserializer.deserialize_any(NumberOrOff).map(Some)
    }

    struct NumberOrOff;

    impl Visitor<'_> for NumberOrOff {
        type Value = Option<f64>;

        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            write!(f, "a number or \"{OFF}\"")
        }

        fn visit_f64<E: de::Error>(self, value: f64) -> Result<Self::Value, E> {
            Ok(Some(value))
        }

        fn visit_i64<E: de::Error>(self, value: i64) -> Result<Self::Value, E> {
            Ok(Some(value as f64))
        }

        fn visit_u64<E: de::Error>(self, value: u64) -> Result<Self::Value, E> {
            Ok(Some(value as f64))
        }

        fn visit_str<E: de::Error>(self, value: &str) -> Result<Self::Value, E> {
            if value == OFF {
                Ok(None)
            } else {
                Err(E::invalid_value(Unexpected::Str(value), &self))
            }
        }
    }
}

/// How one config field is called here, in the PPO paper, in SB3 and in CleanRL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NameRow {
    /// `table.key` in this project's TOML; the flag is the key in kebab-case.
    pub field: &'static str,
    /// The PPO paper's (or the study's) symbol; "—" where it has none.
    pub paper: &'static str,
    /// Stable-Baselines3's name; "—" where it has none.
    pub sb3: &'static str,
    /// CleanRL's (ppo_continuous_action.py) name; "—" where it has none.
    pub cleanrl: &'static str,
    /// Other names accepted for the field, in TOML as written and as flags in kebab-case.
    pub aliases: &'static [&'static str],
    /// What the field means here.
    pub meaning: &'static str,
}

const fn row(
    field: &'static str,
    paper: &'static str,
    sb3: &'static str,
    cleanrl: &'static str,
    aliases: &'static [&'static str],
    meaning: &'static str,
) -> NameRow {
    NameRow {
        field,
        paper,
        sb3,
        cleanrl,
        aliases,
        meaning,
    }
}

#[rustfmt::skip]
const NAMES: &[NameRow] = &[
    row("run.env", "—", "env", "env_id", &["env_id"], "environment to train on: pendulum-swingup or ant"),
    row("run.seed", "—", "seed", "seed", &[], "seed every random choice of the run derives from"),
    row("run.total_steps", "—", "total_timesteps", "total_timesteps", &["total_timesteps"], "budget of env steps over all actors"),
    row("run.run_id", "—", "—", "run_name", &[], "name of the run and prefix of its services; generated when not given"),
    row("run.run_dir", "—", "—", "—", &[], "directory of the run's config, logs and checkpoints"),
    row("ppo.steps_per_actor", "T", "n_steps", "num_steps", &["n_steps", "num_steps"], "env steps per actor per iteration (or give samples_per_iteration)"),
    row("ppo.samples_per_iteration", "N·T (the study's N)", "n_steps × n_envs", "batch_size", &[], "samples per iteration over all actors; T = this / actors"),
    row("ppo.epochs", "K", "n_epochs", "update_epochs", &["n_epochs", "update_epochs"], "passes over each iteration's samples"),
    row("ppo.minibatch_size", "M", "batch_size (!)", "minibatch_size", &["batch_size"], "samples per gradient step (or give num_minibatches)"),
    row("ppo.num_minibatches", "—", "—", "num_minibatches", &[], "gradient steps per epoch; M = N·T / this"),
    row("ppo.learning_rate", "Adam stepsize", "learning_rate", "learning_rate", &["lr"], "Adam step size of both networks"),
    row("ppo.anneal_lr", "α (Atari)", "— (schedule)", "anneal_lr", &[], "decay the learning rate linearly to 0 over the run"),
    row("ppo.gamma", "γ", "gamma", "gamma", &[], "discount"),
    row("ppo.gae_lambda", "λ", "gae_lambda", "gae_lambda", &[], "GAE's bias/variance trade-off"),
    row("ppo.advantage", "Â_t", "— (GAE)", "— (GAE)", &[], "advantage estimator: gae or rewards-to-go (the study's)"),
    row("ppo.objective", "L^CLIP, L^CPI, L^KLPEN", "— (clip)", "— (clip)", &[], "surrogate objective: clip, cpi or kl-penalty"),
    row("ppo.clip", "ε", "clip_range", "clip_coef", &["clip_range", "clip_coef"], "clip range of the probability ratio"),
    row("ppo.kl_target", "d_targ", "—", "—", &[], "KL the penalty's β adapts towards (kl-penalty only)"),
    row("ppo.kl_beta_init", "β", "—", "—", &[], "initial KL penalty coefficient (kl-penalty only)"),
    row("ppo.value_loss", "L^VF", "— (MSE)", "— (0.5·MSE)", &[], "value loss: huber (the study's) or mse"),
    row("ppo.huber_delta", "—", "—", "—", &[], "where the Huber loss turns linear"),
    row("ppo.value_clip", "—", "clip_range_vf", "clip_vloss (with clip_coef)", &["clip_range_vf"], "clip V's change from the rollout's values; off to not clip"),
    row("ppo.vf_coef", "c1", "vf_coef", "vf_coef", &[], "weight of the value loss"),
    row("ppo.ent_coef", "c2", "ent_coef", "ent_coef", &[], "weight of the entropy bonus"),
    row("ppo.max_grad_norm", "—", "max_grad_norm", "max_grad_norm", &[], "clip the global gradient norm; off to not clip"),
    row("ppo.adam_eps", "—", "— (torch 1e-8)", "— (1e-5)", &[], "Adam's epsilon"),
    row("ppo.adam_beta1", "—", "— (torch 0.9)", "— (torch 0.9)", &[], "Adam's first-moment decay"),
    row("ppo.adam_beta2", "—", "— (torch 0.999)", "— (torch 0.999)", &[], "Adam's second-moment decay"),
    row("ppo.normalize_advantage", "—", "normalize_advantage", "norm_adv", &["norm_adv"], "normalize advantages to zero mean, unit variance"),
    row("ppo.advantage_norm_scope", "—", "— (minibatch)", "— (minibatch)", &[], "normalize advantages per minibatch or per batch"),
    row("ppo.advantage_norm_eps", "numeric stability (the study)", "— (1e-8)", "— (1e-8)", &[], "added to the advantage std before dividing"),
    row("ppo.hidden_sizes", "64, 64", "net_arch", "— (64, 64)", &[], "hidden layer widths of the policy and value MLPs"),
    row("ppo.tanh_mean", "—", "—", "—", &[], "Tanh on the policy mean output (the study's)"),
    row("ppo.log_std_mode", "—", "— (learned)", "— (learned)", &[], "learned or fixed log-std"),
    row("ppo.init_action_variance", "σ (the study)", "—", "—", &[], "initial action variance, std = sqrt(σ) (or give init_log_std)"),
    row("ppo.init_log_std", "—", "log_std_init", "— (0)", &["log_std_init"], "initial log of the action std (or give init_action_variance)"),
    row("ppo.ortho_init", "—", "ortho_init", "— (layer_init)", &[], "orthogonal init: gain √2 hidden, 0.01 policy head, 1 value head"),
    row("ppo.normalize_obs", "—", "VecNormalize norm_obs", "NormalizeObservation", &[], "normalize observations by the learner's running statistics"),
    row("ppo.normalize_reward", "—", "VecNormalize norm_reward", "NormalizeReward", &[], "scale rewards by the running std of the discounted return"),
    row("ppo.obs_clip", "—", "clip_obs", "— (10)", &["clip_obs"], "clip normalized observations to ± this"),
    row("ppo.reward_clip", "—", "clip_reward", "— (10)", &["clip_reward"], "clip normalized rewards to ± this"),
    row("ppo.norm_eps", "—", "epsilon (VecNormalize)", "epsilon", &[], "added to running variances before the square root"),
    row("ppo.target_kl", "—", "target_kl (at 1.5×)", "target_kl", &[], "stop the epochs early once approx_kl exceeds this; off to not stop"),
    row("system.actors", "N", "n_envs", "num_envs", &["n_envs", "num_envs"], "actor processes, each with its own simulator"),
    row("system.external", "—", "—", "—", &[], "actors are started elsewhere instead of spawned"),
    row("system.checkpoint_every", "—", "—", "—", &[], "iterations between checkpoints; 0 = only at the end"),
    row("system.log_format", "—", "—", "—", &[], "log lines as text or json"),
    row("system.progress", "—", "—", "—", &[], "progress bar: auto, always or never"),
    row("system.batch_timeout_s", "—", "—", "—", &[], "seconds without a batch before an actor counts as hung"),
    row("system.max_actor_restarts", "—", "—", "—", &[], "restarts of failed actors before the run gives up"),
    row("system.learner_threads", "—", "—", "—", &[], "threads of the learner's tensor work; 0 = automatic (RAYON_NUM_THREADS if set, else 1: the networks are too small for a pool)"),
];

/// Every config field with its names in the PPO paper, SB3 and CleanRL, in the order of the TOML file.
pub fn names() -> &'static [NameRow] {
    NAMES
}

/// Prints [`names`] as an aligned table, for `learner names`.
pub fn print_names(out: &mut impl Write) -> io::Result<()> {
    let header = ["field", "PPO paper", "SB3", "CleanRL", "aliases", "meaning"].map(String::from);
    let rows: Vec<[String; 6]> = NAMES
        .iter()
        .map(|r| {
            [
                r.field,
                r.paper,
                r.sb3,
                r.cleanrl,
                &r.aliases.join(", "),
                r.meaning,
            ]
            .map(String::from)
        })
        .collect();
    let mut widths = [0; 6];
    for cells in std::iter::once(&header).chain(&rows) {
        for (width, cell) in widths.iter_mut().zip(cells) {
            *width = (*width).max(cell.chars().count());
        }
    }
    writeln!(
        out,
        "Names of the config fields here and in the PPO paper, Stable-Baselines3 and CleanRL."
    )?;
    writeln!(out, "Aliases are accepted in TOML as written and as flags in kebab-case; \"—\" means no such name.\n")?;
    for cells in std::iter::once(&header).chain(&rows) {
        let line: Vec<String> = cells
            .iter()
            .zip(widths)
            .map(|(cell, width)| format!("{cell:<width$}"))
            .collect();
        writeln!(out, "{}", line.join("  ").trim_end())?;
    }
    Ok(())
}

/// Helpers the tests of this module and of the CLI share.
#[cfg(test)]
pub(crate) mod test_support {
    use super::*;

    /// A preset's config as TOML tables, with run_id and run_dir set so that every key of it appears.
    pub fn preset_table(preset: Preset) -> toml::Table {
        let mut config = Config::preset(preset);
        config.run.run_id = Some("base".into());
        config.run.run_dir = Some("runs/base".into());
        toml::from_str(&toml::to_string(&config).unwrap()).unwrap()
    }

    /// `(table, key, value)` of every field in a config table.
    pub fn entries(table: &toml::Table) -> Vec<(String, String, toml::Value)> {
        let mut entries = Vec::new();
        for (section, fields) in table {
            for (key, value) in fields.as_table().unwrap() {
                entries.push((section.clone(), key.clone(), value.clone()));
            }
        }
        entries
    }

    /// Another valid spelling for each enum value, so a changed table still deserializes.
    const OTHER_VARIANT: &[(&str, &str)] = &[
        ("pendulum-swingup", "ant"),
        ("gae", "rewards-to-go"),
        ("clip", "kl-penalty"),
        ("huber", "mse"),
        ("mse", "huber"),
        ("minibatch", "batch"),
        ("learned", "fixed"),
        ("text", "json"),
        ("auto", "never"),
    ];

    /// A copy of `value` that differs from it and still has a type its field accepts.
    fn changed(key: &str, value: &toml::Value) -> toml::Value {
        use toml::Value;
        match value {
            Value::Integer(i) => Value::Integer(i + 1),
            Value::Float(x) => Value::Float(x + 0.25),
            Value::Boolean(b) => Value::Boolean(!b),
            Value::Array(items) => {
                Value::Array(items.iter().map(|item| changed(key, item)).collect())
            }
            Value::String(s) if s == "off" => Value::Float(0.25),
            Value::String(s) if key == "run_id" || key == "run_dir" => {
                Value::String(format!("{s}-changed"))
            }
            Value::String(s) => match OTHER_VARIANT.iter().find(|(from, _)| from == s) {
                Some((_, to)) => Value::String(to.to_string()),
                None => panic!("{key} = {s:?}: add another spelling of this enum to OTHER_VARIANT"),
            },
            other => panic!("{key} = {other}: a value of this type is not expected in a config"),
        }
    }

    /// The preset's table with every value changed.
    pub fn changed_table(preset: Preset) -> toml::Table {
        let mut table = preset_table(preset);
        for (_, fields) in table.iter_mut() {
            for (key, value) in fields.as_table_mut().unwrap().iter_mut() {
                *value = changed(key, value);
            }
        }
        table
    }

    /// The config's fields as a TOML table, the shape [`preset_table`] gives.
    pub fn config_table(config: &Config) -> toml::Table {
        toml::from_str(&toml::to_string(config).unwrap()).unwrap()
    }

    /// A preset whose pairs (T, M, initial spread) are given by other members than `preset`'s.
    pub fn other_preset(preset: Preset) -> Preset {
        match preset {
            Preset::Study => Preset::Sb3,
            Preset::Sb3 => Preset::CleanRl,
            Preset::CleanRl => Preset::Study,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::*;
    use super::*;
    use std::collections::BTreeSet;

    fn parse_overrides(text: &str) -> Overrides {
        ConfigFile::parse(text, Path::new("test.toml"))
            .unwrap()
            .into_parts()
            .1
    }

    /// Resolves a file's text over the study preset.
    fn resolve_text(text: &str) -> Result<ValidConfig, ConfigError> {
        let (preset, overrides) = ConfigFile::parse(text, Path::new("test.toml"))?.into_parts();
        let mut config = Config::preset(preset.unwrap_or_default());
        config.apply(&overrides);
        config.validate()
    }

    fn assert_rejected(text: &str, field: &str) {
        match resolve_text(text) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(error) => assert!(
                error.to_string().contains(field),
                "{field} not named in: {error}"
            ),
        }
    }

    fn write_file(dir: &tempfile::TempDir, text: &str) -> PathBuf {
        let path = dir.path().join(CONFIG_FILE_NAME);
        std::fs::write(&path, text).unwrap();
        path
    }

    /// The study preset is Table 3.1 of PPO.md plus the study's stated choices.
    #[test]
    fn study_preset_is_table_3_1() {
        let valid = Config::resolve(Some(Preset::Study), None, &Overrides::default()).unwrap();
        let ppo = valid.ppo();
        assert_eq!(ppo.clip, 0.2);
        assert_eq!(ppo.gamma, 0.99);
        assert_eq!(ppo.init_action_variance, Some(0.5));
        assert_eq!(ppo.samples_per_iteration, Some(2048));
        assert_eq!(ppo.epochs, 10);
        assert_eq!(ppo.advantage_norm_eps, 1e-10);
        assert_eq!(ppo.learning_rate, 2e-4);
        assert_eq!(ppo.hidden_sizes, [64, 64]);
        assert!(ppo.tanh_mean);
        assert_eq!(ppo.value_loss, ValueLoss::Huber);
        assert_eq!(ppo.huber_delta, 1.0);
        assert_eq!((ppo.advantage, ppo.gae_lambda), (AdvantageKind::Gae, 0.95));
        assert_eq!(ppo.objective, Objective::Clip);
        assert_eq!(ppo.minibatch_size, Some(64));
        assert_eq!(ppo.max_grad_norm, Some(0.5));
        assert!(ppo.normalize_obs && ppo.normalize_reward && ppo.normalize_advantage);
        assert_eq!((ppo.obs_clip, ppo.reward_clip), (10.0, 10.0));
        assert_eq!(ppo.adam_eps, 1e-8);
        assert_eq!((ppo.kl_target, ppo.kl_beta_init), (0.01, 1.0));
        let d = valid.derived();
        assert_eq!(
            (
                d.steps_per_actor,
                d.batch_size,
                d.minibatch_size,
                d.num_minibatches
            ),
            (1024, 2048, 64, 32)
        );
        assert!((d.init_log_std - 0.5f64.sqrt().ln()).abs() < 1e-15);
    }

    /// The sb3 preset is SB3's PPO defaults as PPO.md lists them.
    #[test]
    fn sb3_preset_is_sb3_defaults() {
        let valid = Config::resolve(Some(Preset::Sb3), None, &Overrides::default()).unwrap();
        let ppo = valid.ppo();
        assert_eq!(ppo.learning_rate, 3e-4);
        assert!(!ppo.anneal_lr);
        assert_eq!(ppo.steps_per_actor, Some(2048));
        assert_eq!(ppo.minibatch_size, Some(64));
        assert_eq!(ppo.epochs, 10);
        assert_eq!(ppo.gae_lambda, 0.95);
        assert_eq!(ppo.max_grad_norm, Some(0.5));
        assert_eq!(ppo.init_log_std, Some(0.0));
        assert_eq!(ppo.value_loss, ValueLoss::Mse);
        assert_eq!(ppo.value_clip, None);
        assert!(!ppo.tanh_mean);
        assert_eq!((ppo.vf_coef, ppo.ent_coef), (0.5, 0.0));
        assert_eq!(ppo.adam_eps, 1e-8);
        assert!(ppo.ortho_init);
        let d = valid.derived();
        assert_eq!(
            (
                d.steps_per_actor,
                d.batch_size,
                d.minibatch_size,
                d.init_log_std
            ),
            (2048, 4096, 64, 0.0)
        );
    }

    /// The cleanrl preset is ppo_continuous_action.py's defaults as PPO.md lists them.
    #[test]
    fn cleanrl_preset_is_ppo_continuous_action() {
        let valid = Config::resolve(Some(Preset::CleanRl), None, &Overrides::default()).unwrap();
        let ppo = valid.ppo();
        assert_eq!(ppo.learning_rate, 3e-4);
        assert!(ppo.anneal_lr);
        assert_eq!(ppo.num_minibatches, Some(32));
        assert_eq!(ppo.value_clip, Some(ppo.clip));
        assert_eq!(ppo.adam_eps, 1e-5);
        assert!(ppo.ortho_init);
        assert_eq!(ppo.steps_per_actor, Some(2048));
        assert_eq!(ppo.epochs, 10);
        assert!(!ppo.tanh_mean);
        assert_eq!(ppo.init_log_std, Some(0.0));
        assert_eq!(ppo.value_loss, ValueLoss::Mse);
        assert_eq!(ppo.vf_coef, 0.5);
        assert_eq!(ppo.max_grad_norm, Some(0.5));
        assert!(ppo.normalize_obs && ppo.normalize_reward);
        let d = valid.derived();
        assert_eq!(
            (d.batch_size, d.num_minibatches, d.minibatch_size),
            (4096, 32, 128)
        );
    }

    /// Without a preset anywhere the study's is used, and `Config::default` is the same.
    #[test]
    fn default_preset_is_study() {
        let valid = Config::resolve(None, None, &Overrides::default()).unwrap();
        assert_eq!(valid.config(), &Config::preset(Preset::Study));
        assert_eq!(Config::default(), Config::preset(Preset::Study));
        assert_eq!(valid.run(), &RunConfig::default());
        assert_eq!(valid.system().actors, 2);
    }

    /// SB3's and CleanRL's names, and `lr`, set this project's fields in a TOML file.
    #[test]
    fn toml_aliases_set_the_same_fields() {
        let valid = resolve_text(
            "[run]\nenv_id = \"ant\"\ntotal_timesteps = 5000\n\
             [ppo]\nn_steps = 256\nbatch_size = 128\nclip_range = 0.1\nn_epochs = 4\nlr = 1e-3\nlog_std_init = -0.5\n\
             [system]\nnum_envs = 4\n",
        )
        .unwrap();
        let ppo = valid.ppo();
        assert_eq!(valid.run().env, EnvId::Ant);
        assert_eq!(valid.run().total_steps, 5000);
        assert_eq!(
            (ppo.steps_per_actor, ppo.samples_per_iteration),
            (Some(256), None)
        );
        assert_eq!(ppo.minibatch_size, Some(128));
        assert_eq!((ppo.clip, ppo.epochs, ppo.learning_rate), (0.1, 4, 1e-3));
        assert_eq!(valid.derived().init_log_std, -0.5);
        assert_eq!(valid.system().actors, 4);
        assert_eq!(valid.derived().batch_size, 1024);
    }

    /// Every alias the names table lists is accepted in TOML and means its field.
    #[test]
    fn every_listed_alias_works_in_toml() {
        let tables: Vec<_> = [Preset::Study, Preset::Sb3, Preset::CleanRl]
            .map(changed_table)
            .into();
        for row in NAMES.iter().filter(|row| !row.aliases.is_empty()) {
            let (section, key) = row.field.split_once('.').unwrap();
            let value = tables
                .iter()
                .find_map(|table| table[section].get(key))
                .unwrap();
            let by_name = parse_overrides(&format!("[{section}]\n{key} = {value}"));
            assert_ne!(by_name, Overrides::default());
            for alias in row.aliases {
                assert_eq!(
                    parse_overrides(&format!("[{section}]\n{alias} = {value}")),
                    by_name,
                    "alias {alias}"
                );
            }
        }
    }

    /// CleanRL's num_minibatches gives M = N·T / num_minibatches.
    #[test]
    fn num_minibatches_derives_the_minibatch_size() {
        let valid = resolve_text("[ppo]\nnum_minibatches = 8\n").unwrap();
        assert_eq!(valid.ppo().minibatch_size, None);
        assert_eq!(
            (
                valid.derived().num_minibatches,
                valid.derived().minibatch_size
            ),
            (8, 256)
        );
    }

    /// T is samples_per_iteration shared among the actors: 2048 / 2 = 1024, 2048 / 4 = 512.
    #[test]
    fn steps_per_actor_derives_from_samples_and_actors() {
        assert_eq!(
            resolve_text("[ppo]\nsamples_per_iteration = 2048\n")
                .unwrap()
                .derived()
                .steps_per_actor,
            1024
        );
        let four = resolve_text("[system]\nactors = 4\n").unwrap();
        assert_eq!(
            (four.derived().steps_per_actor, four.derived().batch_size),
            (512, 2048)
        );
    }

    /// T and N·T both given and consistent is accepted.
    #[test]
    fn consistent_steps_and_samples_are_accepted() {
        let valid =
            resolve_text("[ppo]\nsteps_per_actor = 1024\nsamples_per_iteration = 2048\n").unwrap();
        assert_eq!(valid.derived().steps_per_actor, 1024);
    }

    /// The file overrides the preset, and the command line overrides the file.
    #[test]
    fn command_line_overrides_file_overrides_preset() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(&dir, "[ppo]\nlearning_rate = 1e-3\ngamma = 0.9\n");
        let mut cli = Overrides::default();
        cli.ppo.learning_rate = Some(5e-4);
        let valid = Config::resolve(Some(Preset::Sb3), Some(&path), &cli).unwrap();
        assert_eq!(valid.ppo().learning_rate, 5e-4);
        assert_eq!(valid.ppo().gamma, 0.9);
        assert_eq!(
            valid.ppo().value_loss,
            ValueLoss::Mse,
            "the rest is the preset's"
        );
    }

    /// The file's `preset` key picks the base, and the command line's preset wins over it.
    #[test]
    fn file_preset_is_used_unless_the_command_line_names_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(&dir, "preset = \"cleanrl\"\n");
        let from_file = Config::resolve(None, Some(&path), &Overrides::default()).unwrap();
        assert_eq!(from_file.ppo(), &PpoConfig::preset(Preset::CleanRl));
        let from_cli =
            Config::resolve(Some(Preset::Sb3), Some(&path), &Overrides::default()).unwrap();
        assert_eq!(from_cli.ppo(), &PpoConfig::preset(Preset::Sb3));
    }

    /// A layer giving one member of an either-or pair replaces the pair given below it.
    #[test]
    fn a_layer_replaces_a_whole_pair() {
        let valid = resolve_text(
            "[ppo]\nsteps_per_actor = 512\nnum_minibatches = 4\ninit_log_std = -1.0\n",
        )
        .unwrap();
        let ppo = valid.ppo();
        assert_eq!(
            (ppo.steps_per_actor, ppo.samples_per_iteration),
            (Some(512), None)
        );
        assert_eq!((ppo.minibatch_size, ppo.num_minibatches), (None, Some(4)));
        assert_eq!(
            (ppo.init_action_variance, ppo.init_log_std),
            (None, Some(-1.0))
        );
        assert_eq!(
            (valid.derived().batch_size, valid.derived().minibatch_size),
            (1024, 256)
        );
    }

    /// "off" switches a limit off and a number switches it on, in TOML.
    #[test]
    fn off_switches_a_limit_off() {
        let valid =
            resolve_text("[ppo]\nmax_grad_norm = \"off\"\nvalue_clip = 0.3\ntarget_kl = 0.02\n")
                .unwrap();
        assert_eq!(
            (
                valid.ppo().max_grad_norm,
                valid.ppo().value_clip,
                valid.ppo().target_kl
            ),
            (None, Some(0.3), Some(0.02))
        );
        let error = resolve_text("[ppo]\nmax_grad_norm = \"none\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("a number or \"off\"") && error.contains("line 2"),
            "{error}"
        );
    }

    /// A negative learning rate gets exactly the message the field and range are named in.
    #[test]
    fn negative_learning_rate_message() {
        let error = resolve_text("[ppo]\nlearning_rate = -0.1\n").unwrap_err();
        assert_eq!(
            error.to_string(),
            "ppo.learning_rate = -0.1 is out of range: must be > 0 and finite"
        );
    }

    macro_rules! rejects {
        ($($(#[$doc:meta])* $name:ident: $text:expr => $field:expr;)*) => {
            $( $(#[$doc])* #[test] fn $name() { assert_rejected($text, $field); } )*
        };
    }

    rejects! {
        /// A learning rate that is not a finite number is rejected.
        rejects_infinite_learning_rate: "[ppo]\nlearning_rate = inf" => "ppo.learning_rate";
        /// Zero actors are rejected.
        rejects_zero_actors: "[system]\nactors = 0" => "system.actors";
        /// T = 0 is rejected.
        rejects_zero_steps_per_actor: "[ppo]\nsteps_per_actor = 0" => "ppo.steps_per_actor";
        /// A T that does not fit the weights header's u32 is rejected.
        rejects_huge_steps_per_actor: "[ppo]\nsteps_per_actor = 5000000000" => "ppo.steps_per_actor";
        /// Zero samples per iteration are rejected.
        rejects_zero_samples: "[ppo]\nsamples_per_iteration = 0" => "ppo.samples_per_iteration";
        /// Samples per iteration that the actors cannot share equally are rejected.
        rejects_samples_not_shared_equally: "[ppo]\nsamples_per_iteration = 2049" => "system.actors";
        /// T and N·T that disagree are rejected, naming both.
        rejects_disagreeing_steps_and_samples: "[ppo]\nsteps_per_actor = 512\nsamples_per_iteration = 2048" => "ppo.steps_per_actor × system.actors = 512 × 2";
        /// K = 0 is rejected.
        rejects_zero_epochs: "[ppo]\nepochs = 0" => "ppo.epochs";
        /// M = 0 is rejected.
        rejects_zero_minibatch: "[ppo]\nminibatch_size = 0" => "ppo.minibatch_size";
        /// M > N·T is rejected.
        rejects_minibatch_larger_than_batch: "[ppo]\nminibatch_size = 4096" => "ppo.minibatch_size = 4096";
        /// An M that leaves a partial minibatch is rejected.
        rejects_minibatch_not_dividing_batch: "[ppo]\nminibatch_size = 100" => "N·T = 2048";
        /// Zero minibatches are rejected.
        rejects_zero_num_minibatches: "[ppo]\nnum_minibatches = 0" => "ppo.num_minibatches";
        /// More minibatches than samples are rejected.
        rejects_more_minibatches_than_samples: "[ppo]\nnum_minibatches = 4096" => "ppo.num_minibatches";
        /// minibatch_size and num_minibatches given together are rejected.
        rejects_minibatch_size_with_num_minibatches: "[ppo]\nminibatch_size = 64\nnum_minibatches = 32" => "ppo.num_minibatches";
        /// γ = 0 is rejected.
        rejects_zero_gamma: "[ppo]\ngamma = 0.0" => "ppo.gamma";
        /// γ > 1 is rejected.
        rejects_gamma_above_one: "[ppo]\ngamma = 1.01" => "in (0, 1]";
        /// λ < 0 is rejected.
        rejects_negative_lambda: "[ppo]\ngae_lambda = -0.1" => "ppo.gae_lambda";
        /// λ > 1 is rejected.
        rejects_lambda_above_one: "[ppo]\ngae_lambda = 1.5" => "ppo.gae_lambda";
        /// ε ≤ 0 is rejected.
        rejects_non_positive_clip: "[ppo]\nclip = 0.0" => "ppo.clip";
        /// ε ≥ 1 is rejected.
        rejects_clip_of_one: "[ppo]\nclip = 1.0" => "ppo.clip";
        /// d_targ ≤ 0 is rejected.
        rejects_non_positive_kl_target: "[ppo]\nkl_target = 0.0" => "ppo.kl_target";
        /// β₀ ≤ 0 is rejected.
        rejects_non_positive_kl_beta: "[ppo]\nkl_beta_init = 0.0" => "ppo.kl_beta_init";
        /// δ ≤ 0 is rejected.
        rejects_non_positive_huber_delta: "[ppo]\nhuber_delta = -1.0" => "ppo.huber_delta";
        /// A value clip ≤ 0 is rejected ("off" is the way to switch it off).
        rejects_non_positive_value_clip: "[ppo]\nvalue_clip = 0.0" => "ppo.value_clip";
        /// A negative c1 is rejected.
        rejects_negative_vf_coef: "[ppo]\nvf_coef = -0.5" => "ppo.vf_coef";
        /// A negative c2 is rejected.
        rejects_negative_ent_coef: "[ppo]\nent_coef = -0.01" => "ppo.ent_coef";
        /// A gradient norm limit ≤ 0 is rejected.
        rejects_non_positive_max_grad_norm: "[ppo]\nmax_grad_norm = 0.0" => "ppo.max_grad_norm";
        /// Adam's ε ≤ 0 is rejected.
        rejects_non_positive_adam_eps: "[ppo]\nadam_eps = 0.0" => "ppo.adam_eps";
        /// Adam's β1 ≥ 1 is rejected.
        rejects_adam_beta1_of_one: "[ppo]\nadam_beta1 = 1.0" => "ppo.adam_beta1";
        /// Adam's β2 < 0 is rejected.
        rejects_negative_adam_beta2: "[ppo]\nadam_beta2 = -0.1" => "ppo.adam_beta2";
        /// An advantage normalization ε ≤ 0 is rejected.
        rejects_non_positive_advantage_eps: "[ppo]\nadvantage_norm_eps = 0.0" => "ppo.advantage_norm_eps";
        /// No hidden layers are rejected.
        rejects_empty_hidden_sizes: "[ppo]\nhidden_sizes = []" => "ppo.hidden_sizes";
        /// A hidden layer of width 0 is rejected.
        rejects_zero_hidden_size: "[ppo]\nhidden_sizes = [64, 0]" => "ppo.hidden_sizes = [64, 0]";
        /// More hidden layers than the weights header describes are rejected.
        rejects_too_many_hidden_layers: "[ppo]\nhidden_sizes = [8, 8, 8, 8, 8]" => "ppo.hidden_sizes";
        /// init_action_variance and init_log_std given together are rejected.
        rejects_variance_with_log_std: "[ppo]\ninit_action_variance = 0.5\ninit_log_std = 0.0" => "ppo.init_action_variance and ppo.init_log_std";
        /// A variance ≤ 0 is rejected.
        rejects_non_positive_variance: "[ppo]\ninit_action_variance = 0.0" => "ppo.init_action_variance";
        /// A non-finite initial log-std is rejected.
        rejects_non_finite_log_std: "[ppo]\ninit_log_std = nan" => "ppo.init_log_std";
        /// An observation clip ≤ 0 is rejected.
        rejects_non_positive_obs_clip: "[ppo]\nobs_clip = 0.0" => "ppo.obs_clip";
        /// A reward clip ≤ 0 is rejected.
        rejects_non_positive_reward_clip: "[ppo]\nreward_clip = -10.0" => "ppo.reward_clip";
        /// A normalizer ε ≤ 0 is rejected.
        rejects_non_positive_norm_eps: "[ppo]\nnorm_eps = 0.0" => "ppo.norm_eps";
        /// A target KL ≤ 0 is rejected ("off" is the way to switch it off).
        rejects_non_positive_target_kl: "[ppo]\ntarget_kl = 0.0" => "ppo.target_kl";
        /// A budget of 0 steps is rejected.
        rejects_zero_total_steps: "[run]\ntotal_steps = 0" => "run.total_steps";
        /// A run id that is not a plain name is rejected.
        rejects_run_id_with_a_slash: "[run]\nrun_id = \"a/b\"" => "run.run_id";
        /// A batch timeout ≤ 0 is rejected.
        rejects_non_positive_batch_timeout: "[system]\nbatch_timeout_s = 0.0" => "system.batch_timeout_s";
    }

    /// A seed TOML cannot store is rejected, so the run's config.toml can always be written.
    #[test]
    fn rejects_seed_beyond_toml_integers() {
        let mut config = Config::default();
        config.run.seed = u64::MAX;
        assert!(config
            .validate()
            .unwrap_err()
            .to_string()
            .contains("run.seed"));
    }

    /// A config built in code without either member of a pair is rejected, naming both.
    #[test]
    fn rejects_a_pair_with_no_member() {
        let mut config = Config::default();
        config.ppo.samples_per_iteration = None;
        let error = config.validate().unwrap_err().to_string();
        assert!(
            error.contains("ppo.steps_per_actor") && error.contains("ppo.samples_per_iteration"),
            "{error}"
        );
    }

    /// An unknown key is rejected with its name, its line and the file's path.
    #[test]
    fn unknown_key_is_named_with_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(&dir, "[ppo]\ngamma = 0.9\nlearning_rat = 1e-3\n");
        let error = Config::resolve(None, Some(&path), &Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("learning_rat") && error.contains("line 3"),
            "{error}"
        );
        assert!(error.contains(&path.display().to_string()), "{error}");
        assert_rejected("[pppo]\ngamma = 0.9\n", "pppo");
    }

    /// Malformed TOML is rejected with the parser's line and column and the file's path.
    #[test]
    fn malformed_toml_is_named_with_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(&dir, "[ppo]\ngamma = 0.9\nclip = \n");
        let error = Config::resolve(None, Some(&path), &Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(error.contains("line 3, column"), "{error}");
        assert!(error.starts_with(&path.display().to_string()), "{error}");
    }

    /// An unknown enum value is rejected with the allowed spellings.
    #[test]
    fn unknown_enum_value_lists_the_allowed_ones() {
        let error = resolve_text("[ppo]\nobjective = \"kl_penalty\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("kl-penalty") && error.contains("cpi"),
            "{error}"
        );
        let error = resolve_text("[run]\nenv = \"foo\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("pendulum-swingup") && error.contains("ant"),
            "{error}"
        );
    }

    /// A missing config file is reported with its path.
    #[test]
    fn missing_file_is_named() {
        let error = Config::resolve(
            None,
            Some(Path::new("no/such/config.toml")),
            &Overrides::default(),
        )
        .unwrap_err();
        assert!(error.to_string().contains("no/such/config.toml"), "{error}");
    }

    /// Every preset's ValidConfig, written as TOML and read back with --config, is the same config.
    #[test]
    fn toml_round_trip_gives_the_same_config() {
        let dir = tempfile::tempdir().unwrap();
        for preset in [Preset::Study, Preset::Sb3, Preset::CleanRl] {
            let mut overrides = Overrides::default();
            overrides.run.run_id = Some("run-1".into());
            overrides.run.run_dir = Some(dir.path().join("run-1"));
            overrides.ppo.target_kl = Some(Some(0.015));
            overrides.ppo.max_grad_norm = Some(None);
            let valid = Config::resolve(Some(preset), None, &overrides).unwrap();
            let path = write_file(&dir, &valid.to_toml_string().unwrap());
            let read_back = Config::resolve(None, Some(&path), &Overrides::default()).unwrap();
            assert_eq!(read_back, valid, "{preset:?}");
        }
    }

    /// Every field of a file is applied: a file changing every value of one preset, read over
    /// another, gives exactly the changed values.
    #[test]
    fn every_field_of_a_file_is_applied() {
        for preset in [Preset::Study, Preset::Sb3, Preset::CleanRl] {
            let changed = changed_table(preset);
            let mut config = Config::preset(other_preset(preset));
            config.apply(&parse_overrides(&toml::to_string(&changed).unwrap()));
            assert_eq!(config_table(&config), changed, "{preset:?}");
        }
    }

    /// The names table has a row for every config field and none for a field that does not exist;
    /// the fields come from the serialized presets, so a new field without a row fails here.
    #[test]
    fn names_cover_every_field() {
        let fields: BTreeSet<String> = [Preset::Study, Preset::Sb3, Preset::CleanRl]
            .iter()
            .flat_map(|&preset| entries(&preset_table(preset)))
            .map(|(section, key, _)| format!("{section}.{key}"))
            .collect();
        let rows: BTreeSet<String> = names().iter().map(|row| row.field.to_string()).collect();
        assert_eq!(rows.len(), names().len(), "a field has two rows");
        assert_eq!(rows, fields);
    }

    /// `print_names` prints one line per field with its names and meaning.
    #[test]
    fn print_names_prints_every_row() {
        let mut out = Vec::new();
        print_names(&mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        for row in names() {
            let line = text
                .lines()
                .find(|line| line.starts_with(&format!("{} ", row.field)))
                .unwrap();
            assert!(
                line.contains(row.sb3) && line.contains(row.cleanrl) && line.ends_with(row.meaning),
                "{line}"
            );
        }
        assert!(text
            .lines()
            .any(|line| line.starts_with("ppo.minibatch_size") && line.contains("batch_size (!)")));
    }
}
