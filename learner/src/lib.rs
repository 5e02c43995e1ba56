//! The learner: spawns and supervises the actors, gathers their rollouts over iceoryx2, runs
//! PPO with candle and broadcasts the new weights (Algorithm 2 of the PPO paper).
//!
//! - [`train`]: the training loop and all wiring, its state (= a checkpoint), batches, metrics;
//!   shutdown is injected.
//! - [`fleet`]: the actors: admission, supervision, the weights broadcast, collection.
//! - [`ppo`]: the math (GAE, rewards-to-go, losses), the update (K epochs × minibatches, in the
//!   order of the math), our Adam and gradient clipping, matched against reference numbers.
//! - [`config`], [`cli`]: the resolved configuration (presets, aliases, validation) and flags.
//! - [`host`]: the host's cores and the binaries installed beside this one.
//! - [`error`]: [`LearnerError`], every way a run fails.
//!
//! The tools that never run while a run trains (`bench`, `eval`, `plot`, `study`,
//! `trajectory`) are the `learner-tools` crate, which depends on this library; the `learner`
//! binary hands those subcommands to its binary, so training links no plotting or rendering.
//!
//! May depend on: `protocol`, `model`, `envs` (evaluation during training), `rng`, `remote`.
//! Never on `actor`: the actor process is spawned as a binary and spoken to only through
//! `protocol`.

pub mod cli;
pub mod config;
pub mod error;
pub mod fleet;
#[cfg(test)]
mod golden;
pub mod host;
pub mod ppo;
pub mod train;

pub use error::LearnerError;

// The property tests measure what the decoders allocate.
#[cfg(test)]
#[global_allocator]
static ALLOCATIONS: rng::fuzz::LargestAllocation = rng::fuzz::LargestAllocation;
