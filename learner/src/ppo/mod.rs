//! PPO itself, free of transport and processes:
//!
//! - [`math`]: advantages (GAE, rewards-to-go), normalization, explained variance.
//! - [`loss`]: the surrogate objectives (L^CLIP, L^CPI, L^KLPEN), value and entropy terms.
//! - [`update`]: K epochs × minibatches over one iteration's batch, in the order of the math.
//! - [`optim`]: our Adam (exposed moments) and global gradient-norm clipping.
//! - [`trpo`]: TRPO's policy step apart from the networks: conjugate gradient, step size, line
//!   search.
//! - [`fused`]: the same update with a hand-written forward and backward over flat buffers, the
//!   fast path; [`update`] stays the candle reference.

pub mod fused;
pub mod loss;
pub mod math;
pub mod optim;
pub mod trpo;
pub mod update;
