//! The model both sides of a run compute identically, so the actor acts with exactly the policy
//! the learner trains and normalizes exactly as the learner does:
//!
//! - [`policy`]: the policy and value networks on the parameter layout of
//!   [`protocol::ParamLayout`], their batched forward pass (the learner's) and the batch-1
//!   runner that samples actions (the actor's).
//! - [`init`]: initial parameters (PyTorch's default or orthogonal).
//! - [`normalize`]: observation and reward normalization (`VecNormalize`-style), in one f32
//!   function both sides call.
//!
//! May depend on: `protocol` (the layout), `rng`, candle. Never on `actor`, `learner` or `envs`.

pub mod init;
pub mod normalize;
pub mod policy;
