//! `learner bench`: the throughput of every stage of the system, each beside its baseline, in
//! one run, so a slow stage is visible at once.
//!
//! Stages, in the order they run (all single-threaded unless noted):
//! 1. `simulator`, `actor_loop`, `snapshot`: measured by `actor bench` in an actor process, as
//!    a run uses them: the bare simulator with uniform random actions (beside PyBullet's and
//!    MuJoCo's figures for this machine, quoted from `shared/specs/ENVS.md`), the actor loop
//!    (simulator, policy forward with sampling, value, normalization) with a fresh study-preset
//!    network, its simulator share timed inside it, and the exact-resume snapshot (encode per
//!    batch, replay at a resume).
//! 2. `transport`: one rollout batch over iceoryx2 (loan, write, send, receive, read), beside a
//!    plain copy of the same bytes.
//! 3. `learner`: one PPO update at the study preset on a synthetic batch, with one thread and
//!    with the default thread count.
//! 4. `train`: a short real training run with spawned actor processes, beside SB3's figure.
//!
//! [`BenchReport`] is the JSON report (`--json`) and, through `Display`, the table.

mod report;
mod stages;

pub use report::{
    ActorLoop, BenchReport, QuotedRate, SimulatorRate, TrainThroughput, TransportTiming,
    UpdateTiming,
};
pub use stages::{run, BenchError};

/// Arguments of `learner bench`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct BenchArgs {
    /// Print the results as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Run each measurement briefly, for a smoke test.
    #[arg(long)]
    pub quick: bool,
}
