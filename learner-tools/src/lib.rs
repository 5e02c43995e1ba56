//! The learner's tools beside the training path: nothing here runs while a run trains, so the
//! training binary links none of it (no plotting, no rendering). The `learner` binary hands
//! `learner TOOL ARGS…` to this crate's binary, `learner-tools TOOL ARGS…` ([`cli`]).
//!
//! - [`bench`](mod@bench): `learner bench`, the throughput of every stage beside its baseline.
//! - [`eval`]: `learner eval`, a checkpoint's deterministic policy in-process.
//! - [`plot`]: `learner plot`, learning curves of run directories (mean and min–max over seeds).
//! - [`render`]: the film strip of an evaluated episode, as a PNG.
//! - [`study`]: `learner study`, a grid of runs trained one after another and its results
//!   chapter; it spawns training runs, but as child processes of its own.
//! - [`trajectory`]: `learner trajectory`, an env open-loop from a forced state, for
//!   cross-engine checks (`tools/pybullet-check/`).
//! - [`cli`]: the tools' command line; each tool owns its arguments.
//!
//! May depend on: the `learner` library (config, checkpoints, evaluation, training for the
//! bench and the study's runs), `protocol`, `model`, `envs`, `rng`, `remote`.

pub mod bench;
pub mod cli;
pub mod eval;
pub mod plot;
pub mod render;
pub mod study;
pub mod trajectory;
