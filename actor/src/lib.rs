//! An actor: one process, one rapier3d simulator, the current policy.
//!
//! - [`bench`](mod@bench): `actor bench`, the actor-side stages of `learner bench`.
//! - [`rollout`]: collecting T steps straight into a loaned shared-memory batch, and the
//!   episode snapshot that lets another process continue it.
//! - [`run`]: the actor process: hello, then wait for weights → collect → publish, until stop.
//!
//! May depend on: `protocol` (the contract and its transport), `model` (the policy and the
//! normalizers), `envs`, `rng`. Never on `learner`.

pub mod bench;
pub mod rollout;
pub mod run;
