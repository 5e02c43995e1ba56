//! The learner: spawns and supervises the actors, gathers their rollouts over iceoryx2, runs
//! PPO with candle and broadcasts the new weights (Algorithm 2 of the PPO paper).
//!
//! - [`config`], [`cli`]: the resolved configuration (presets, aliases, validation) and flags.
//! - [`run`]: the training loop and all wiring; shutdown is injected.
//! - [`batch`]: N rollouts → one training batch (normalization, rewards, advantages).
//! - [`update`]: the PPO update, K epochs × minibatches, in the order of the math.
//! - [`ppo`]: the math (GAE, rewards-to-go, losses) matched against reference numbers.
//! - [`optim`]: our Adam (exposed moments) and global gradient-norm clipping.
//! - [`init`]: initial parameters (torch default or orthogonal).
//! - [`ports`]: the learner's iceoryx2 ports.
//! - [`supervisor`]: actor processes (spawn, reap, kill) under tokio.
//! - [`metrics`], [`checkpoint`]: `metrics.jsonl` and safetensors checkpoints.
//! - [`eval`], [`render`]: running a checkpoint's deterministic policy, and a PNG film strip.
//! - [`bench`]: the throughput benchmark, each figure beside its baseline.

pub mod batch;
pub mod bench;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod deflate;
pub mod eval;
#[cfg(test)]
mod golden;
pub mod init;
pub mod metrics;
pub mod optim;
pub mod ports;
pub mod ppo;
pub mod render;
pub mod run;
pub mod supervisor;
pub mod update;
