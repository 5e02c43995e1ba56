//! PPO itself, free of transport and processes:
//!
//! - [`math`]: advantages (GAE, rewards-to-go), normalization, explained variance.
//! - [`loss`]: the surrogate objectives (L^CLIP, L^CPI, L^KLPEN), value and entropy terms.
//! - [`update`]: K epochs × minibatches over one iteration's batch, in the order of the math.
//! - [`optim`]: our Adam (exposed moments) and global gradient-norm clipping.

pub mod loss;
pub mod math;
pub mod optim;
pub mod update;
