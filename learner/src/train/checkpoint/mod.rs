//! Checkpoints: safetensors files holding both networks, the normalizer statistics and what a
//! resumed run needs, written atomically, each carrying a checksum of its tensors so that damage
//! after the write is refused at load.
//!
//! - `schema`: the tensors' names, dtypes and shapes, and how parameters and
//!   [`CheckpointStats`] become them and are read back.
//! - `format`: the safetensors file (through the `safetensors` crate), the checksum in its
//!   metadata.
//! - `checksum`: SHA-256 over every tensor's name, dtype, shape and bytes.
//! - `values`: the values a checkpoint may hold (finite, variances and counts not negative).
//! - `atomic`: write to a temporary file, fsync, rename, fsync the directory.

mod atomic;
mod checksum;
mod format;
#[cfg(test)]
mod fuzz_tests;
mod schema;
#[cfg(test)]
mod tests;
mod values;

use super::evaluator::EvalState;
use super::{BEST_CHECKPOINT_FILE, CHECKPOINT_FILE};
use candle_core::Tensor;
use format::Verified;
use model::normalize::RunningMeanStd;
use protocol::ParamLayout;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a checkpoint could not be written or read.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// The file could not be read.
    #[error("checkpoint {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file could not be written (the OS's error); `kept` says what `path` holds now.
    #[error("cannot write checkpoint {path}: {source}; {kept}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
        kept: &'static str,
    },
    /// `save` was given what `load` would refuse (a non-finite value, as when the training
    /// diverged; parameters not of the layout), so the previous file is kept rather than
    /// replaced by an unusable one.
    #[error("refusing to write checkpoint {path}: {detail}; {kept}")]
    Refused {
        path: PathBuf,
        detail: String,
        kept: &'static str,
    },
    /// The file is corrupt, truncated, or holds values no run can continue from.
    #[error("checkpoint {path} is invalid: {detail}")]
    Invalid { path: PathBuf, detail: String },
    /// A sound checkpoint of another network than the one this run's configuration builds.
    #[error(
        "checkpoint {path} holds a network for {}; this run's configuration builds one for {}: \
         resume with the run's own --env, --hidden-sizes and --state-dependent-noise, or start a new run",
        describe(.holds),
        describe(.expected)
    )]
    Mismatch {
        path: PathBuf,
        // Boxed: two layouts inline would make every error of the learner this large.
        holds: Box<ParamLayout>,
        expected: Box<ParamLayout>,
    },
}

/// A network's dimensions as the mismatch errors name them.
pub fn describe(layout: &ParamLayout) -> String {
    let count = |n: usize, what: &str| format!("{n} {what}{}", if n == 1 { "" } else { "s" });
    format!(
        "{}, {} and hidden sizes {:?}{}",
        count(layout.obs_dim, "observation"),
        count(layout.act_dim, "action"),
        layout.hidden,
        if layout.state_dependent_noise {
            " with gSDE's log-std matrix"
        } else {
            ""
        }
    )
}

/// What a checkpoint holds beyond the parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointStats {
    pub obs: RunningMeanStd,
    pub reward_var: f64,
    pub policy_version: u64,
    pub global_step: u64,
    /// Everything else a resumed run needs (optimizer moments, normalizers, RNG, counters),
    /// bincode-encoded by the learner; stored as a `u8` tensor.
    pub resume_state: Vec<u8>,
    /// Each actor's episode snapshot (indexed by actor id) matching the last trained batch, so
    /// a resumed run's actors continue their episodes; `None` where there is none.
    pub actor_snapshots: Vec<Option<Vec<u8>>>,
    /// The evaluations' schedule and best, in runs that evaluate (`None` in the others, whose
    /// files stay as they were before evaluations existed).
    pub eval: Option<EvalState>,
}

/// A checkpoint in memory: the parameters (copies, in layout order) and the statistics, to be
/// written now or once the evaluation it waits for is done.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub params: Vec<Tensor>,
    pub stats: CheckpointStats,
}

impl Checkpoint {
    /// Write it to `path` atomically, as [`save`].
    pub fn save(&self, path: &Path, layout: &ParamLayout) -> Result<(), CheckpointError> {
        save(path, layout, &self.params, &self.stats)
    }
}

fn invalid(path: &Path, detail: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Invalid {
        path: path.to_owned(),
        detail: detail.to_string(),
    }
}

/// Write `path` atomically with the parameters (in layout order, named as the layout names
/// them) and `stats`. Whatever goes wrong before the rename, `path` keeps what it held.
pub fn save(
    path: &Path,
    layout: &ParamLayout,
    params: &[Tensor],
    stats: &CheckpointStats,
) -> Result<(), CheckpointError> {
    let kept = if path.exists() {
        "the previous checkpoint is intact"
    } else {
        "no checkpoint was written"
    };
    let file = schema::to_blobs(layout, params, stats)
        .and_then(|blobs| format::encode(&blobs))
        .map_err(|detail| CheckpointError::Refused {
            path: path.to_owned(),
            detail,
            kept,
        })?;
    atomic::replace(path, &file).map_err(|failure| {
        let (source, kept) = match failure {
            atomic::Failure::Unchanged(source) => (source, kept),
            atomic::Failure::NotDurable(source) => (
                source,
                "the new checkpoint is in place, but may not survive a power loss",
            ),
        };
        CheckpointError::Write {
            path: path.to_owned(),
            source,
            kept,
        }
    })
}

/// Load a checkpoint written by [`save`] for `layout`: the parameter tensors (layout order) and
/// the statistics. The file is read once and parsed once.
pub fn load(
    path: &Path,
    layout: &ParamLayout,
) -> Result<(Vec<Tensor>, CheckpointStats), CheckpointError> {
    let file = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_owned(),
        source: match source.kind() {
            std::io::ErrorKind::NotFound => {
                std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")
            }
            _ => source,
        },
    })?;
    let decoded = format::decode(&file).map_err(|detail| invalid(path, detail))?;
    match decoded.checksum {
        Verified::Match | Verified::Absent => {}
        Verified::Mismatch => {
            let why = "its checksum does not match its content";
            return Err(invalid(path, corrupt(path, why)));
        }
        Verified::Missing => {
            let why = format!("its metadata holds no {}", format::CHECKSUM_KEY);
            return Err(invalid(path, corrupt(path, &why)));
        }
        Verified::Outdated => tracing::warn!(
            path = %path.display(),
            "checkpoint written by an earlier version, whose checksum ({}) this one no longer \
             verifies: loading it unverified (the next checkpoint of the run carries a {})",
            format::OLD_CHECKSUM,
            format::CHECKSUM_KEY
        ),
    }
    if !schema::fits(layout, &decoded.tensors) {
        if let Some(holds) = schema::stored_layout(&decoded.tensors) {
            return Err(CheckpointError::Mismatch {
                path: path.to_owned(),
                holds: Box::new(holds),
                expected: Box::new(layout.clone()),
            });
        }
    }
    schema::from_tensors(path, layout, &decoded.tensors)
}

/// What a file whose checksum fails (`why`) says, pointing at the other checkpoint of the run.
fn corrupt(path: &Path, why: &str) -> String {
    let file_name = path.file_name().and_then(|n| n.to_str());
    let other = if file_name == Some(BEST_CHECKPOINT_FILE) {
        CHECKPOINT_FILE
    } else {
        BEST_CHECKPOINT_FILE
    };
    format!(
        "{why} (the file is corrupt); restore it from a backup, or use the {other} beside it if \
         there is one"
    )
}
