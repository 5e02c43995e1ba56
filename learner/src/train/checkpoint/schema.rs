//! What a checkpoint's tensors are: their names, dtypes and shapes, and how the parameters and
//! [`CheckpointStats`] become them and are read back, checked as they go.

use super::format::{Blob, Stored};
use super::values::{check_stats, check_values};
use super::{invalid, CheckpointError, CheckpointStats};
use candle_core::{DType, Device, Tensor};
use model::normalize::RunningMeanStd;
use protocol::ParamLayout;
use safetensors::Dtype;
use std::collections::BTreeMap;
use std::path::Path;

// The parameters are named as the layout names them (`policy.0.weight`, …), as f32.
pub(super) const OBS_MEAN: &str = "obs_norm.mean";
pub(super) const OBS_VAR: &str = "obs_norm.var";
pub(super) const OBS_COUNT: &str = "obs_norm.count";
pub(super) const REWARD_VAR: &str = "reward_norm.var";
/// The policy version and the global step, as two i64.
pub(super) const COUNTERS: &str = "counters.policy_version_global_step";
pub(super) const RESUME_STATE: &str = "learner.resume_state";
pub(super) const EVAL_STATE: &str = "eval.state";

pub(super) fn actor_snapshot_name(actor_id: usize) -> String {
    format!("actor.{actor_id}.snapshot")
}

/// The tensors of the parameters (in layout order) and `stats`, checked as [`from_tensors`]
/// checks them.
pub(super) fn to_blobs(
    layout: &ParamLayout,
    params: &[Tensor],
    stats: &CheckpointStats,
) -> Result<Vec<Blob>, String> {
    let specs = layout.specs();
    if params.len() != specs.len() {
        return Err(format!(
            "{} parameter tensors for a layout of {}",
            params.len(),
            specs.len()
        ));
    }
    let mut blobs = Vec::new();
    for (spec, param) in specs.iter().zip(params) {
        if param.dims() != spec.shape.as_slice() {
            return Err(format!(
                "{} has shape {:?}, expected {:?}",
                spec.name,
                param.dims(),
                spec.shape
            ));
        }
        let values: Vec<f32> = param
            .to_dtype(DType::F32)
            .and_then(|t| t.flatten_all())
            .and_then(|t| t.to_vec1())
            .map_err(|e| format!("{}: {e}", spec.name))?;
        check_values(&spec.name, &values, false)?;
        blobs.push(Blob::f32s(&spec.name, &spec.shape, &values));
    }
    if stats.obs.mean.len() != layout.obs_dim || stats.obs.var.len() != layout.obs_dim {
        return Err(obs_dim_mismatch(
            stats.obs.mean.len(),
            stats.obs.var.len(),
            layout,
        ));
    }
    check_stats(&stats.obs, stats.reward_var)?;
    blobs.push(Blob::f64s(OBS_MEAN, &stats.obs.mean));
    blobs.push(Blob::f64s(OBS_VAR, &stats.obs.var));
    blobs.push(Blob::f64s(OBS_COUNT, &[stats.obs.count]));
    blobs.push(Blob::f64s(REWARD_VAR, &[stats.reward_var]));
    blobs.push(Blob::bytes(RESUME_STATE, &stats.resume_state));
    for (id, snapshot) in stats.actor_snapshots.iter().enumerate() {
        if let Some(bytes) = snapshot {
            blobs.push(Blob::bytes(&actor_snapshot_name(id), bytes));
        }
    }
    if let Some(eval) = &stats.eval {
        let bytes = bincode::serde::encode_to_vec(eval, bincode::config::standard())
            .map_err(|e| format!("evaluation state: {e}"))?;
        blobs.push(Blob::bytes(EVAL_STATE, &bytes));
    }
    let counters = [stats.policy_version, stats.global_step]
        .map(|c| i64::try_from(c).map_err(|_| format!("counter {c} exceeds the i64 range")));
    let [version, step] = counters;
    blobs.push(Blob::i64s(COUNTERS, &[version?, step?]));
    Ok(blobs)
}

fn obs_dim_mismatch(mean: usize, var: usize, layout: &ParamLayout) -> String {
    format!(
        "{OBS_MEAN} has {mean} values and {OBS_VAR} {var}, expected {} (the observation \
         dimension)",
        layout.obs_dim
    )
}

/// The layout of the networks the checkpoint's tensors describe, inferred from the policy's
/// weights and its log-std's shape (a matrix with gSDE); `None` unless every tensor of that
/// layout is there with its shape. The activation is not in the tensors: it is the default's.
pub(super) fn stored_layout(tensors: &BTreeMap<String, Stored<'_>>) -> Option<ParamLayout> {
    let mut layers = Vec::new();
    while let Some(weight) = tensors.get(&format!("policy.{}.weight", layers.len())) {
        match weight.shape[..] {
            [fan_out, fan_in] => layers.push((fan_out, fan_in)),
            _ => return None,
        }
    }
    let (&(act_dim, _), hidden) = layers.split_last()?;
    let hidden: Vec<usize> = hidden.iter().map(|&(fan_out, _)| fan_out).collect();
    let layout = ParamLayout::new(layers[0].1, act_dim, &hidden);
    [false, true]
        .into_iter()
        .map(|gsde| layout.clone().with_state_dependent_noise(gsde))
        .find(|layout| fits(layout, tensors))
}

/// Whether `tensors` hold every parameter of `layout`, with its shape.
pub(super) fn fits(layout: &ParamLayout, tensors: &BTreeMap<String, Stored<'_>>) -> bool {
    layout.specs().iter().all(|spec| {
        tensors
            .get(&spec.name)
            .is_some_and(|t| t.shape == spec.shape)
    })
}

/// The tensors of one checkpoint file (at `path`, for the errors), read as [`to_blobs`] wrote
/// them.
struct Reader<'f, 'a> {
    path: &'f Path,
    tensors: &'f BTreeMap<String, Stored<'a>>,
}

impl<'a> Reader<'_, 'a> {
    fn invalid(&self, detail: impl std::fmt::Display) -> CheckpointError {
        invalid(self.path, detail)
    }

    fn get(&self, name: &str) -> Result<&Stored<'a>, CheckpointError> {
        self.tensors
            .get(name)
            .ok_or_else(|| self.invalid(format!("missing tensor {name}")))
    }

    /// The data of tensor `name` if it has `dtype` and one dimension (any length).
    fn vector(
        &self,
        stored: &Stored<'a>,
        name: &str,
        dtype: Dtype,
    ) -> Result<&'a [u8], CheckpointError> {
        if stored.dtype != dtype || stored.shape.len() != 1 {
            return Err(self.invalid(format!(
                "{name} has dtype {} and shape {:?}, expected {dtype} and one dimension",
                stored.dtype, stored.shape
            )));
        }
        Ok(stored.data)
    }

    fn bytes(&self, name: &str) -> Result<Option<Vec<u8>>, CheckpointError> {
        match self.tensors.get(name) {
            Some(stored) => Ok(Some(self.vector(stored, name, Dtype::U8)?.to_vec())),
            None => Ok(None),
        }
    }

    fn f64s(&self, name: &str) -> Result<Vec<f64>, CheckpointError> {
        let data = self.vector(self.get(name)?, name, Dtype::F64)?;
        Ok(data
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect())
    }

    fn scalar(&self, name: &str) -> Result<f64, CheckpointError> {
        match self.f64s(name)?[..] {
            [value] => Ok(value),
            ref values => {
                Err(self.invalid(format!("{name} holds {} values, expected 1", values.len())))
            }
        }
    }

    fn i64s(&self, name: &str) -> Result<Vec<i64>, CheckpointError> {
        let data = self.vector(self.get(name)?, name, Dtype::I64)?;
        Ok(data
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect())
    }

    /// The parameter of `spec`'s name and shape, as f32, every value finite.
    fn param(&self, name: &str, shape: &[usize]) -> Result<Tensor, CheckpointError> {
        let stored = self.get(name)?;
        if stored.shape != shape {
            return Err(self.invalid(format!(
                "{name} has shape {:?}, expected {shape:?}",
                stored.shape
            )));
        }
        if stored.dtype != Dtype::F32 {
            return Err(self.invalid(format!("{name} has dtype {}, expected F32", stored.dtype)));
        }
        let values: Vec<f32> = stored
            .data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        check_values(name, &values, false).map_err(|detail| self.invalid(detail))?;
        Tensor::from_vec(values, shape, &Device::Cpu).map_err(|e| self.invalid(e))
    }
}

/// The parameters (layout order) and the statistics that `tensors`, the tensors of the file at
/// `path`, hold for `layout`, each checked as [`to_blobs`] checks it.
pub(super) fn from_tensors(
    path: &Path,
    layout: &ParamLayout,
    tensors: &BTreeMap<String, Stored<'_>>,
) -> Result<(Vec<Tensor>, CheckpointStats), CheckpointError> {
    let read = Reader { path, tensors };
    let params = layout
        .specs()
        .iter()
        .map(|spec| read.param(&spec.name, &spec.shape))
        .collect::<Result<Vec<_>, _>>()?;
    let mean = read.f64s(OBS_MEAN)?;
    let var = read.f64s(OBS_VAR)?;
    if mean.len() != layout.obs_dim || var.len() != layout.obs_dim {
        return Err(read.invalid(obs_dim_mismatch(mean.len(), var.len(), layout)));
    }
    let obs = RunningMeanStd {
        mean,
        var,
        count: read.scalar(OBS_COUNT)?,
    };
    let reward_var = read.scalar(REWARD_VAR)?;
    check_stats(&obs, reward_var).map_err(|detail| read.invalid(detail))?;
    let counters = read.i64s(COUNTERS)?;
    let &[version, step] = counters.as_slice() else {
        return Err(read.invalid("counters must be two non-negative integers"));
    };
    let (Ok(policy_version), Ok(global_step)) = (u64::try_from(version), u64::try_from(step))
    else {
        return Err(read.invalid("counters must be two non-negative integers"));
    };
    // Absent in checkpoints written before resuming existed: they still evaluate, but cannot resume.
    let resume_state = read.bytes(RESUME_STATE)?.unwrap_or_default();
    let mut actor_snapshots = Vec::new();
    for id in 0..protocol::MAX_ACTORS {
        if let Some(bytes) = read.bytes(&actor_snapshot_name(id))? {
            actor_snapshots.resize(id + 1, None);
            actor_snapshots[id] = Some(bytes);
        }
    }
    let eval = match read.bytes(EVAL_STATE)? {
        Some(bytes) => {
            let (eval, _) = bincode::serde::decode_from_slice(&bytes, bincode::config::standard())
                .map_err(|e| read.invalid(format!("evaluation state: {e}")))?;
            Some(eval)
        }
        None => None,
    };
    let stats = CheckpointStats {
        obs,
        reward_var,
        policy_version,
        global_step,
        resume_state,
        actor_snapshots,
        eval,
    };
    Ok((params, stats))
}
