//! The learner's one error type: every way a run, the fleet or a tool can fail, each variant
//! with the message a user sees.

use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LearnerError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Transport(#[from] protocol::transport::TransportError),
    #[error(transparent)]
    Protocol(#[from] protocol::ProtocolError),
    #[error(transparent)]
    Remote(#[from] remote::RemoteError),
    #[error(transparent)]
    Checkpoint(#[from] crate::train::checkpoint::CheckpointError),
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
    /// The run directory cannot be created or written.
    #[error("run directory {path}: {source}")]
    RunDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// An actor could not be started.
    #[error("cannot start actor {actor_id} ({binary}): {source}")]
    Spawn {
        actor_id: u32,
        binary: PathBuf,
        source: std::io::Error,
    },
    /// An actor died and the restart budget is spent (or restarts are impossible).
    #[error("actor {actor_id} died ({status}) and cannot be replaced: {why}")]
    ActorDied {
        actor_id: u32,
        status: String,
        why: String,
    },
    /// A fresh run would overwrite the checkpoint of an earlier one.
    #[error("run directory {} already holds a checkpoint: continue that run with `--resume {}` (or `--auto-resume`), or give another --run-dir", path.display(), path.display())]
    RunExists { path: PathBuf },
    /// A fresh run would overwrite or append to the files of an earlier one that left no
    /// checkpoint to resume from.
    #[error("run directory {} already holds files of an earlier run ({}) but no checkpoint to resume it from: a fresh start would overwrite or mix with them; move them away, or give another --run-dir", path.display(), found.join(", "))]
    RunFilesExist { path: PathBuf, found: Vec<String> },
    /// An evaluation during training could not run (its thread did not start or panicked).
    #[error("evaluation: {0}")]
    Evaluation(String),
    /// Actors did not connect or deliver in time.
    #[error("timed out after {seconds:.0} s waiting for {what}")]
    Timeout { what: String, seconds: f64 },
    /// The update left a parameter non-finite: nothing after it can train or act.
    #[error("the update of iteration {iteration} diverged: {parameter} is non-finite (learning rate {learning_rate:e}); the run stopped, and no checkpoint holds the diverged networks (a resume continues from the last one): lower --learning-rate or set --max-grad-norm")]
    Diverged {
        iteration: u64,
        parameter: String,
        learning_rate: f64,
    },
}
