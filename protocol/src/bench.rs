//! What `learner bench` asks of `actor bench` and what it gets back: the stages that run the
//! actor's own code (bare simulator, actor loop, episode snapshot) are measured in an actor
//! process, as a run uses them, and reported as one JSON object on its stdout.

use crate::EnvId;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The measurement to make, passed as JSON in `actor bench --spec`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorBenchSpec {
    /// Seed of the initial policy and of every random action.
    pub seed: u64,
    /// T: steps of each collected batch.
    pub steps_per_actor: usize,
    /// The actor loop is measured once for each E here: T/E steps in each of E environments.
    pub envs_per_actor: Vec<usize>,
    /// Stepping time per environment, bare simulator.
    pub simulator_budget_s: f64,
    /// Collecting time per environment; at least one batch of T steps.
    pub actor_budget_s: f64,
    /// Episode length at which the snapshot is measured (at most 999: episodes end at 1000).
    pub snapshot_steps: u32,
    /// The policy to act with: a fresh network as a run starts it.
    pub policy: PolicySpec,
}

/// The model settings of the run whose initial policy the actor measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicySpec {
    /// Widths of the hidden layers of both networks.
    pub hidden_sizes: Vec<usize>,
    /// Whether the policy mean goes through a final Tanh.
    pub tanh_mean: bool,
    /// The nonlinearity after each hidden layer.
    #[serde(default)]
    pub activation: crate::Activation,
    /// gSDE's state-dependent noise.
    #[serde(default)]
    pub state_dependent_noise: bool,
    /// gSDE: steps between noise draws per environment; 0, once per batch.
    #[serde(default)]
    pub sde_sample_freq: u32,
    /// Orthogonal initialization with per-layer gains (else PyTorch's default `nn.Linear` one).
    pub ortho_init: bool,
    /// The initial log standard deviation of every action dimension.
    pub init_log_std: f64,
    /// Whether observations are normalized before the networks see them.
    pub normalize_obs: bool,
    /// ε added to the variance when normalizing observations.
    pub norm_eps: f64,
    /// Normalized observations are clipped to ±this.
    pub obs_clip: f64,
}

/// Everything one `actor bench` measured, by environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorBenchReport {
    /// Bare simulator steps per second, uniform random actions.
    pub simulator: BTreeMap<EnvId, f64>,
    /// The actor loop by E: simulator, policy forward with sampling, value, normalization,
    /// written into a rollout payload.
    pub actor_loop: BTreeMap<EnvId, BTreeMap<usize, ActorLoopRate>>,
    /// The episode snapshot: its size, encoding and replay times.
    pub snapshot: BTreeMap<EnvId, SnapshotTiming>,
    /// The policy and value forwards of one observation, the actor's per-step inference.
    pub forward: BTreeMap<EnvId, ForwardTiming>,
}

/// The actor loop's speed (all environments of the actor together) and the share of it that
/// is the simulator, timed inside the loop on the loop's own actions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActorLoopRate {
    /// Env steps per second over all the actor's environments.
    pub steps_per_s: f64,
    /// The environments' `step` and `reset`, per env step. The bare simulator's rate is no
    /// baseline for the loop's overhead: its uniform random actions cost the Ant's contacts
    /// more than a policy's do, enough to hide the policy's few microseconds.
    pub simulator_us_per_step: f64,
}

/// One row through both networks: as the actor runs it, and through candle's tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForwardTiming {
    /// `PolicyRunner::forward`: candle's GEMM called directly, candle's bits (µs per call, best
    /// of several batches of calls).
    pub plain_us: f64,
    /// The same forwards through candle tensors (`ActorCritic::mean` and `value`): the baseline.
    pub candle_us: f64,
}

/// The exact-resume snapshot of one environment's episode in progress: encoded with every
/// batch, replayed once when a resumed run hands it back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SnapshotTiming {
    /// Steps of the episode in progress.
    pub episode_steps: u32,
    /// Length of the encoded snapshot.
    pub bytes: usize,
    /// Best of 50 encodes.
    pub encode_us: f64,
    /// Best of 3 replays in a fresh simulator.
    pub replay_ms: f64,
}
