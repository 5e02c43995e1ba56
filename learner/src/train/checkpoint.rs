//! Checkpoints: safetensors files holding both networks and the normalizer statistics,
//! written atomically (write to a temporary file, fsync, rename), so a crash mid-write never
//! leaves a corrupt checkpoint under the final name.

use super::evaluator::EvalState;
use candle_core::{DType, Device, Tensor};
use model::normalize::RunningMeanStd;
use protocol::ParamLayout;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum CheckpointError {
    /// The file could not be written or read.
    #[error("checkpoint {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file is not a valid checkpoint of this layout.
    #[error("checkpoint {path} is invalid: {detail}")]
    Invalid { path: PathBuf, detail: String },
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

const OBS_MEAN: &str = "obs_norm.mean";
const OBS_VAR: &str = "obs_norm.var";
const OBS_COUNT: &str = "obs_norm.count";
const REWARD_VAR: &str = "reward_norm.var";
const COUNTERS: &str = "counters.policy_version_global_step";
const RESUME_STATE: &str = "learner.resume_state";
const EVAL_STATE: &str = "eval.state";

fn actor_snapshot_name(actor_id: usize) -> String {
    format!("actor.{actor_id}.snapshot")
}

fn invalid(path: &Path, detail: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Invalid {
        path: path.to_owned(),
        detail: detail.to_string(),
    }
}

/// Write `path` atomically with the parameters (in layout order, named as the layout names
/// them) and `stats`.
pub fn save(
    path: &Path,
    layout: &ParamLayout,
    params: &[Tensor],
    stats: &CheckpointStats,
) -> Result<(), CheckpointError> {
    let io = |source| CheckpointError::Io {
        path: path.to_owned(),
        source,
    };
    let mut tensors: HashMap<String, Tensor> = HashMap::new();
    for (spec, param) in layout.specs().iter().zip(params) {
        tensors.insert(spec.name.clone(), param.clone());
    }
    let cpu = Device::Cpu;
    let f64s = |v: &[f64]| Tensor::from_slice(v, v.len(), &cpu);
    let put =
        |tensors: &mut HashMap<String, Tensor>, name: &str, t: candle_core::Result<Tensor>| {
            t.map(|t| tensors.insert(name.to_owned(), t))
                .map_err(|e| invalid(path, e))
        };
    put(&mut tensors, OBS_MEAN, f64s(&stats.obs.mean))?;
    put(&mut tensors, OBS_VAR, f64s(&stats.obs.var))?;
    put(&mut tensors, OBS_COUNT, f64s(&[stats.obs.count]))?;
    put(&mut tensors, REWARD_VAR, f64s(&[stats.reward_var]))?;
    let state = &stats.resume_state;
    put(
        &mut tensors,
        RESUME_STATE,
        Tensor::from_slice(state, state.len(), &cpu),
    )?;
    for (id, snapshot) in stats.actor_snapshots.iter().enumerate() {
        if let Some(bytes) = snapshot {
            put(
                &mut tensors,
                &actor_snapshot_name(id),
                Tensor::from_slice(bytes, bytes.len(), &cpu),
            )?;
        }
    }
    if let Some(eval) = &stats.eval {
        let bytes = bincode::serde::encode_to_vec(eval, bincode::config::standard())
            .map_err(|e| invalid(path, e))?;
        put(
            &mut tensors,
            EVAL_STATE,
            Tensor::from_slice(&bytes, bytes.len(), &cpu),
        )?;
    }
    let counters = [stats.policy_version as i64, stats.global_step as i64];
    put(
        &mut tensors,
        COUNTERS,
        Tensor::from_slice(&counters, 2, &cpu),
    )?;
    let tmp = path.with_extension("safetensors.tmp");
    candle_core::safetensors::save(&tensors, &tmp).map_err(|e| invalid(path, e))?;
    std::fs::File::open(&tmp)
        .and_then(|f| f.sync_all())
        .map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)?;
    if let Some(dir) = path.parent() {
        // Persist the rename itself.
        std::fs::File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(io)?;
    }
    Ok(())
}

/// Load a checkpoint written by [`save`] for `layout`: the parameter tensors (layout order) and
/// the statistics.
pub fn load(
    path: &Path,
    layout: &ParamLayout,
) -> Result<(Vec<Tensor>, CheckpointStats), CheckpointError> {
    if !path.exists() {
        return Err(CheckpointError::Io {
            path: path.to_owned(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let tensors =
        candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| invalid(path, e))?;
    let get = |name: &str| {
        tensors
            .get(name)
            .ok_or_else(|| invalid(path, format!("missing tensor {name}")))
    };
    let mut params = Vec::new();
    for spec in layout.specs() {
        let t = get(&spec.name)?;
        if t.dims() != spec.shape.as_slice() {
            return Err(invalid(
                path,
                format!(
                    "{} has shape {:?}, expected {:?}",
                    spec.name,
                    t.dims(),
                    spec.shape
                ),
            ));
        }
        params.push(t.to_dtype(DType::F32).map_err(|e| invalid(path, e))?);
    }
    let f64s = |name: &str| -> Result<Vec<f64>, CheckpointError> {
        get(name)?
            .to_dtype(DType::F64)
            .and_then(|t| t.to_vec1::<f64>())
            .map_err(|e| invalid(path, e))
    };
    let mean = f64s(OBS_MEAN)?;
    let var = f64s(OBS_VAR)?;
    if mean.len() != layout.obs_dim || var.len() != layout.obs_dim {
        return Err(invalid(
            path,
            "observation statistics do not match the observation dimension",
        ));
    }
    let count = f64s(OBS_COUNT)?[0];
    let reward_var = f64s(REWARD_VAR)?[0];
    let counters = get(COUNTERS)?
        .to_vec1::<i64>()
        .map_err(|e| invalid(path, e))?;
    if counters.len() != 2 || counters.iter().any(|c| *c < 0) {
        return Err(invalid(path, "counters must be two non-negative integers"));
    }
    // Absent in checkpoints written before resuming existed: they still evaluate, but cannot resume.
    let resume_state = match tensors.get(RESUME_STATE) {
        Some(t) => t.to_vec1::<u8>().map_err(|e| invalid(path, e))?,
        None => Vec::new(),
    };
    let mut actor_snapshots = Vec::new();
    for id in 0..protocol::MAX_ACTORS {
        if let Some(t) = tensors.get(&actor_snapshot_name(id)) {
            actor_snapshots.resize(id + 1, None);
            actor_snapshots[id] = Some(t.to_vec1::<u8>().map_err(|e| invalid(path, e))?);
        }
    }
    let eval = match tensors.get(EVAL_STATE) {
        Some(t) => {
            let bytes = t.to_vec1::<u8>().map_err(|e| invalid(path, e))?;
            let (eval, _) = bincode::serde::decode_from_slice(&bytes, bincode::config::standard())
                .map_err(|e| invalid(path, format!("evaluation state: {e}")))?;
            Some(eval)
        }
        None => None,
    };
    let stats = CheckpointStats {
        obs: RunningMeanStd { mean, var, count },
        reward_var,
        policy_version: counters[0] as u64,
        global_step: counters[1] as u64,
        resume_state,
        actor_snapshots,
        eval,
    };
    Ok((params, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: what `save` writes, `load` reads back exactly, actor snapshots included
    /// (with the gaps where an actor had none), and the evaluation state where there is one.
    #[test]
    fn round_trip_with_actor_snapshots() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("checkpoint.safetensors");
        let layout = ParamLayout::new(5, 1, &[8]);
        let params: Vec<Tensor> = layout
            .specs()
            .iter()
            .enumerate()
            .map(|(i, spec)| {
                let n: usize = spec.shape.iter().product();
                let values: Vec<f32> = (0..n).map(|k| (i * 100 + k) as f32 * 0.01).collect();
                Tensor::from_vec(values, spec.shape.as_slice(), &Device::Cpu).unwrap()
            })
            .collect();
        let stats = CheckpointStats {
            obs: RunningMeanStd {
                mean: vec![0.5; 5],
                var: vec![2.0; 5],
                count: 77.0,
            },
            reward_var: 3.5,
            policy_version: 9,
            global_step: 18432,
            resume_state: vec![1, 2, 3],
            actor_snapshots: vec![Some(vec![4, 5]), None, Some(vec![6; 40])],
            eval: None,
        };
        save(&path, &layout, &params, &stats).unwrap();
        let (loaded_params, loaded) = load(&path, &layout).unwrap();
        assert_eq!(loaded, stats);
        for (param, tensor) in params.iter().zip(&loaded_params) {
            let a: Vec<f32> = param.flatten_all().unwrap().to_vec1().unwrap();
            let b: Vec<f32> = tensor.flatten_all().unwrap().to_vec1().unwrap();
            assert_eq!(a, b);
        }
        let names = |path: &Path| {
            let mut names: Vec<String> = candle_core::safetensors::load(path, &Device::Cpu)
                .unwrap()
                .into_keys()
                .collect();
            names.sort();
            names
        };
        assert!(!names(&path).iter().any(|n| n.starts_with("eval")));
        let evaluating = CheckpointStats {
            eval: Some(EvalState {
                next_due: 20_000,
                best: Some(crate::train::evaluator::EvalRecord {
                    iteration: 4,
                    global_step: 10_240,
                    policy_version: 5,
                    summary: crate::train::evaluation::EvalSummary {
                        mean: 812.5,
                        std: 3.25,
                    },
                }),
            }),
            ..stats
        };
        save(&path, &layout, &params, &evaluating).unwrap();
        assert_eq!(load(&path, &layout).unwrap().1, evaluating);
    }
}
