//! The contract between the `actor` and `learner` processes.
//!
//! Everything that crosses a process boundary is defined here, so both sides agree by
//! construction:
//!
//! - [`rollout`]: the zero-copy rollout batch an actor publishes (a `#[repr(C)]` header and a
//!   flat `[f32]` payload whose sections [`RolloutLayout`] locates), and its validation.
//! - [`weights`]: the policy broadcast (header, flattened parameters, normalizer statistics).
//! - [`params`]: the parameter layout of the policy and value networks.
//! - [`control`]: bincode-encoded control messages (an actor's hello, goodbye and episode snapshot).
//! - [`services`]: iceoryx2 service names and the per-run file prefix, all derived from a run id.
//! - [`bench`](mod@bench): what `learner bench` asks of `actor bench`, and the report it gets back.
//! - [`snapshot`]: the episode snapshot an actor sends with every batch, for exact resume.
//! - [`ports`]: the iceoryx2 services of a run *and their settings* (overflow, history, buffer
//!   sizes, publishers), and the ports each side opens on them, as named constants.
//! - [`transport`]: what the ports run on: a run's iceoryx2 configuration, its nodes and their
//!   liveness, and its shared-memory files.
//! - [`args`]: the actor's command line, which the actor parses and the learner renders.
//! - [`logging`]: the tracing set-up every process of a run uses.
//! - [`env_id`]: the environments and their dimensions.
//! - [`error`]: [`ProtocolError`], the typed reason a message is rejected.
//!
//! Bump [`PROTOCOL_VERSION`] whenever a layout or meaning here changes.
//!
//! May depend on: iceoryx2, serde/bincode, tracing, clap (the actor's flags). Never on another
//! crate of the workspace: both sides depend on this one (its tests draw from `rng`).

#![deny(missing_docs)]

pub mod args;
pub mod bench;
pub mod control;
pub mod env_id;
pub mod error;
#[cfg(test)]
mod fuzz_tests;
pub mod logging;
pub mod params;
pub mod ports;
pub mod rollout;
pub mod services;
pub mod snapshot;
pub mod transport;
pub mod weights;

// The property tests measure what the decoders allocate.
#[cfg(test)]
#[global_allocator]
static ALLOCATIONS: rng::fuzz::LargestAllocation = rng::fuzz::LargestAllocation;

pub use args::{ActorArgs, ActorBenchArgs};
pub use control::{ActorHello, ActorMessage, GoodbyeReason, RestoreMessage};
pub use env_id::EnvId;
pub use error::ProtocolError;
pub use params::{Activation, NetKind, ParamLayout, ParamSpec};
pub use rollout::{RolloutHeader, RolloutLayout, RolloutView, RolloutViewMut, MAX_STEPS_PER_ACTOR};
pub use services::{EventKind, RunNames};
pub use snapshot::{EpisodeSnapshot, SnapshotError};
pub use weights::{Command, WeightsHeader, WeightsLayout, MAX_ACTORS, MAX_HIDDEN_LAYERS};

/// Version of every layout in this crate; a peer with another version is refused.
pub const PROTOCOL_VERSION: u32 = 9;

/// The longest timeout any process accepts, in seconds (about 31 years): longer ones do not fit
/// a `Duration` (its conversion panics).
pub const MAX_TIMEOUT_S: f64 = 1e9;
