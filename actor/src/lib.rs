//! An actor: one process, one rapier3d simulator, the current policy.
//!
//! - [`env`]: the environments (rapier3d re-creations of the study's PyBullet ones).
//! - [`policy`]: the model definition shared with the learner, and the batch-1 runner.
//! - [`normalize`]: observation/reward normalization, applied identically on both sides.
//! - [`rollout`]: collecting T steps straight into a loaned shared-memory batch.
//! - [`transport`]: the iceoryx2 services of a run, as both sides open them.
//! - [`run`]: the actor process: hello, then wait for weights → collect → publish, until stop.
//! - [`logging`]: the tracing set-up both binaries share.
//! - [`rng`]: the seedable, checkpointable random number generator.

pub mod env;
pub mod logging;
pub mod normalize;
pub mod policy;
pub mod rng;
pub mod rollout;
pub mod run;
pub mod transport;
