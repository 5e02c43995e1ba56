//! The names of the metrics of `metrics.jsonl` (and of the TensorBoard scalars), namespaced as
//! CleanRL's: `charts/` what the run achieved, `eval/` the deterministic policy's evaluation,
//! `losses/` the update's terms and diagnostics, `system/` the processes and their timings.
//! Every reader and writer of the file spells a name through these.

/// This iteration's clip range ε (annealed or not).
pub const CLIP_RANGE: &str = "charts/clip_range";
/// Episodes that ended in the iteration.
pub const EPISODES: &str = "charts/episodes";
/// Mean length of those episodes; null when none ended.
pub const EPISODIC_LENGTH: &str = "charts/episodic_length";
/// Mean raw return of those episodes; null when none ended.
pub const EPISODIC_RETURN: &str = "charts/episodic_return";
/// This iteration's learning rate (annealed or not).
pub const LEARNING_RATE: &str = "charts/learning_rate";
/// Env steps per second over the iteration.
pub const SPS: &str = "charts/sps";
/// Mean return of the deterministic policy's evaluation; only in evaluated iterations.
pub const EVAL_RETURN: &str = "eval/episodic_return";
/// The standard deviation of those returns; only in evaluated iterations.
pub const EVAL_RETURN_STD: &str = "eval/episodic_return_std";
/// Each evaluated episode's return, in episode order (an array); only in evaluated iterations.
pub const EVAL_RETURNS: &str = "eval/episodic_returns";
/// Env steps over all actors so far, this iteration's included.
pub const GLOBAL_STEP: &str = "global_step";
/// The iteration's number, from 0.
pub const ITERATION: &str = "iteration";
/// The update's mean approximate KL(π_old ‖ π) ("k3").
pub const APPROX_KL: &str = "losses/approx_kl";
/// Fraction of ratios outside [1 − clip, 1 + clip].
pub const CLIPFRAC: &str = "losses/clipfrac";
/// The policy's entropy.
pub const ENTROPY: &str = "losses/entropy";
/// Epochs the update ran (fewer than K after a target-KL stop).
pub const EPOCHS_RUN: &str = "losses/epochs_run";
/// How much of the returns' variance the value function explains.
pub const EXPLAINED_VARIANCE: &str = "losses/explained_variance";
/// Mean gradient norm before clipping.
pub const GRAD_NORM: &str = "losses/grad_norm";
/// The KL penalty's β of the update (reported for every objective).
pub const KL_BETA: &str = "losses/kl_beta";
/// The mean policy loss.
pub const POLICY_LOSS: &str = "losses/policy_loss";
/// Minibatch steps skipped for a non-finite gradient.
pub const SKIPPED_STEPS: &str = "losses/skipped_steps";
/// TRPO's surrogate gain of the accepted step; only in TRPO runs.
pub const SURROGATE_IMPROVEMENT: &str = "losses/surrogate_improvement";
/// Trial steps TRPO's line search refused; only in TRPO runs.
pub const TRPO_BACKTRACKS: &str = "losses/trpo_backtracks";
/// 1 when TRPO's line search accepted no step (θ_old kept), else 0; only in TRPO runs.
pub const TRPO_REJECTED: &str = "losses/trpo_rejected";
/// The mean value loss.
pub const VALUE_LOSS: &str = "losses/value_loss";
/// The version of the policy the iteration trained (θ_old's).
pub const POLICY_VERSION: &str = "policy_version";
/// The process behind each trained batch, in actor order.
pub const ACTOR_PIDS: &str = "system/actor_pids";
/// Actor restarts so far.
pub const ACTOR_RESTARTS: &str = "system/actor_restarts";
/// Batches trained on so far.
pub const BATCHES_CONSUMED: &str = "system/batches_consumed";
/// Batches discarded so far (a non-finite value, a wrong dimension, version or length).
pub const BATCHES_DISCARDED: &str = "system/batches_discarded";
/// Seconds the learner waited for the iteration's batches.
pub const COLLECT_S: &str = "system/collect_s";
/// Simulator states that went non-finite so far (each ended its episode).
pub const NON_FINITE_STEPS: &str = "system/non_finite_steps";
/// Versions by which the trained batch's policy was behind the learner's (0 or 1).
pub const POLICY_LAG: &str = "system/policy_lag";
/// Batches received from remote actors so far; only in runs that listen for them.
pub const REMOTE_BATCHES: &str = "system/remote_batches";
/// Network messages discarded so far; only in runs that listen for remote actors.
pub const REMOTE_DISCARDED: &str = "system/remote_discarded";
/// Seconds the update took.
pub const UPDATE_S: &str = "system/update_s";
/// Seconds since the run started, start-up included, at the iteration's end.
pub const WALL_S: &str = "system/wall_s";

/// Every name a line can hold, in the order of the line (sorted).
pub const ALL: [&str; 36] = [
    CLIP_RANGE,
    EPISODES,
    EPISODIC_LENGTH,
    EPISODIC_RETURN,
    LEARNING_RATE,
    SPS,
    EVAL_RETURN,
    EVAL_RETURN_STD,
    EVAL_RETURNS,
    GLOBAL_STEP,
    ITERATION,
    APPROX_KL,
    CLIPFRAC,
    ENTROPY,
    EPOCHS_RUN,
    EXPLAINED_VARIANCE,
    GRAD_NORM,
    KL_BETA,
    POLICY_LOSS,
    SKIPPED_STEPS,
    SURROGATE_IMPROVEMENT,
    TRPO_BACKTRACKS,
    TRPO_REJECTED,
    VALUE_LOSS,
    POLICY_VERSION,
    ACTOR_PIDS,
    ACTOR_RESTARTS,
    BATCHES_CONSUMED,
    BATCHES_DISCARDED,
    COLLECT_S,
    NON_FINITE_STEPS,
    POLICY_LAG,
    REMOTE_BATCHES,
    REMOTE_DISCARDED,
    UPDATE_S,
    WALL_S,
];
