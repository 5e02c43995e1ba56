//! The values of the settings that choose one of several ways ([`Preset`] and the enums of the
//! settings table), spelled in TOML and on the command line in kebab-case.

use clap::ValueEnum;
use serde::{Deserialize, Serialize};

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
    /// rl-baselines3-zoo's PPO for the run's environment (`hyperparams/ppo.yml`): its tuned
    /// PyBullet walkers' entry (gSDE, ReLU 256-256) for the Ant and the planar walkers, its
    /// untuned entry for the swing-up.
    #[serde(rename = "zoo")]
    #[value(name = "zoo")]
    Zoo,
}

/// How the advantage Â_t is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum AdvantageKind {
    /// GAE(λ) (the PPO paper): exponentially weighted TD residuals, bootstrapped from V at the end.
    Gae,
    /// The study's: discounted return of the episode, walked backwards over rewards, minus
    /// V(s_t); bootstrapped like GAE where a time limit or the batch cuts the episode.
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
    /// L^KLPEN (eq. 2.12): the ratio minus β·KL, β adapted towards kl_target after every update
    /// from the exact KL between θ_old and the updated policy over the batch (the PPO paper §4).
    KlPenalty,
    /// L^KLPEN with β fixed at kl_beta_init (the PPO paper's Table 1 tries 0.3, 1, 3 and 10).
    KlPenaltyFixed,
    /// TRPO (the study's Algorithm 1): a natural-gradient step on L^CPI within mean KL max_kl,
    /// found by conjugate gradient and a backtracking line search; the value network is fitted
    /// as with the others. Runs on the fused update only.
    Trpo,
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

/// How `value_clip` bounds the value loss; both clip V's move from the rollout's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
pub enum ValueClipStyle {
    /// SB3's `clip_range_vf`: the value loss of the clipped prediction, as without clipping.
    #[serde(rename = "sb3")]
    #[value(name = "sb3")]
    Sb3,
    /// CleanRL's `clip_vloss`: the larger of the clipped and unclipped losses, with the MSE
    /// halved (CleanRL's ½; it halves the value loss's weight against the unclipped MSE).
    #[serde(rename = "cleanrl")]
    #[value(name = "cleanrl")]
    CleanRl,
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

/// Which standard deviation advantage normalization divides by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum AdvantageStd {
    /// Sample std, divisor n − 1 (`torch.std`: what SB3 and CleanRL divide by, per minibatch).
    Sample,
    /// Population std, divisor n.
    Population,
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

/// Which implementation runs the PPO update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateBackend {
    /// Hand-written forward and backward over flat buffers (`ppo::fused`): the fast one, equal
    /// to the reference up to float rounding.
    Fused,
    /// candle autograd (`ppo::update`): the reference.
    Candle,
}
