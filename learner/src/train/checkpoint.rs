//! Checkpoints: safetensors files holding both networks and the normalizer statistics,
//! written atomically (write to a temporary file, fsync, rename), so a crash mid-write never
//! leaves a corrupt checkpoint under the final name.
//!
//! Each file also holds `checksum.fnv1a64`, a checksum of every other tensor, so that damage
//! after the write (a flipped byte in the optimizer state, which nothing else would notice) is
//! refused at load instead of silently poisoning the resumed run.

use super::evaluator::EvalState;
use super::{BEST_CHECKPOINT_FILE, CHECKPOINT_FILE};
use candle_core::{DType, Device, Tensor};
use model::normalize::RunningMeanStd;
use protocol::ParamLayout;
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use thiserror::Error;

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
         resume with the run's own --env and --hidden-sizes, or start a new run",
        describe(.holds),
        describe(.expected)
    )]
    Mismatch {
        path: PathBuf,
        holds: ParamLayout,
        expected: ParamLayout,
    },
}

/// A network's dimensions as the mismatch errors name them.
pub fn describe(layout: &ParamLayout) -> String {
    let count = |n: usize, what: &str| format!("{n} {what}{}", if n == 1 { "" } else { "s" });
    format!(
        "{}, {} and hidden sizes {:?}",
        count(layout.obs_dim, "observation"),
        count(layout.act_dim, "action"),
        layout.hidden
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

const OBS_MEAN: &str = "obs_norm.mean";
const OBS_VAR: &str = "obs_norm.var";
const OBS_COUNT: &str = "obs_norm.count";
const REWARD_VAR: &str = "reward_norm.var";
const COUNTERS: &str = "counters.policy_version_global_step";
const RESUME_STATE: &str = "learner.resume_state";
const EVAL_STATE: &str = "eval.state";
/// FNV-1a-64 of every other tensor (see [`checksum`]), as 8 little-endian bytes.
const CHECKSUM: &str = "checksum.fnv1a64";

fn actor_snapshot_name(actor_id: usize) -> String {
    format!("actor.{actor_id}.snapshot")
}

fn invalid(path: &Path, detail: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Invalid {
        path: path.to_owned(),
        detail: detail.to_string(),
    }
}

/// The element types a checkpoint stores, named as safetensors names them.
#[derive(Debug, Clone, Copy)]
enum Dtype {
    U8,
    I64,
    F32,
    F64,
}

impl Dtype {
    fn name(self) -> &'static str {
        match self {
            Dtype::U8 => "U8",
            Dtype::I64 => "I64",
            Dtype::F32 => "F32",
            Dtype::F64 => "F64",
        }
    }

    fn size(self) -> usize {
        match self {
            Dtype::U8 => 1,
            Dtype::F32 => 4,
            Dtype::I64 | Dtype::F64 => 8,
        }
    }
}

/// One tensor to write: its raw little-endian bytes, as safetensors stores them.
#[derive(Debug, Clone)]
struct Blob {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl Blob {
    fn bytes(name: &str, bytes: &[u8]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::U8,
            shape: vec![bytes.len()],
            data: bytes.to_vec(),
        }
    }

    fn f64s(name: &str, values: &[f64]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::F64,
            shape: vec![values.len()],
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    fn i64s(name: &str, values: &[i64]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::I64,
            shape: vec![values.len()],
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    fn f32s(name: &str, shape: &[usize], values: &[f32]) -> Self {
        Self {
            name: name.to_owned(),
            dtype: Dtype::F32,
            shape: shape.to_vec(),
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
}

/// FNV-1a, 64 bits: no dependency, and plenty to detect accidental damage (not tampering).
struct Fnv1a64(u64);

impl Fnv1a64 {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &byte in bytes {
            self.0 = (self.0 ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
        }
    }

    /// Lengths precede variable-size fields, so that moving bytes from one field (or tensor) to
    /// the next changes the checksum.
    fn write_len(&mut self, len: usize) {
        self.write(&(len as u64).to_le_bytes());
    }
}

/// The checksum of tensors given as (name, dtype, shape, data), in ascending name order: the
/// FNV-1a-64 of, per tensor, the name, the dtype's name, the shape and the data, each preceded
/// by its length (the shape by its rank, then each dimension) as a little-endian u64.
fn checksum<'a>(
    tensors: impl IntoIterator<Item = (&'a str, &'a str, &'a [usize], &'a [u8])>,
) -> u64 {
    let mut hash = Fnv1a64::new();
    for (name, dtype, shape, data) in tensors {
        hash.write_len(name.len());
        hash.write(name.as_bytes());
        hash.write_len(dtype.len());
        hash.write(dtype.as_bytes());
        hash.write_len(shape.len());
        for &dim in shape {
            hash.write_len(dim);
        }
        hash.write_len(data.len());
        hash.write(data);
    }
    hash.0
}

/// The safetensors file of `blobs` and their checksum tensor.
fn encode(mut blobs: Vec<Blob>) -> Result<Vec<u8>, String> {
    blobs.sort_by(|a, b| a.name.cmp(&b.name));
    let sum = checksum(blobs.iter().map(|b| {
        (
            b.name.as_str(),
            b.dtype.name(),
            b.shape.as_slice(),
            b.data.as_slice(),
        )
    }));
    blobs.push(Blob::bytes(CHECKSUM, &sum.to_le_bytes()));
    // Widest elements first, as the safetensors crate orders them: with the header padded to
    // 8 bytes, every tensor's data is then aligned to its element size, so that readers that
    // map the file can use it in place.
    blobs.sort_by(|a, b| {
        b.dtype
            .size()
            .cmp(&a.dtype.size())
            .then(a.name.cmp(&b.name))
    });
    let mut header = serde_json::Map::new();
    let mut offset = 0;
    for blob in &blobs {
        let end = offset + blob.data.len();
        header.insert(
            blob.name.clone(),
            serde_json::json!({
                "dtype": blob.dtype.name(),
                "shape": blob.shape,
                "data_offsets": [offset, end],
            }),
        );
        offset = end;
    }
    let mut header = serde_json::to_vec(&header).map_err(|e| format!("header: {e}"))?;
    header.resize(header.len().next_multiple_of(8), b' ');
    let mut file = Vec::with_capacity(8 + header.len() + offset);
    file.extend((header.len() as u64).to_le_bytes());
    file.extend(header);
    for blob in &blobs {
        file.extend(&blob.data);
    }
    Ok(file)
}

/// A tensor as the file stores it.
struct Stored<'a> {
    dtype: String,
    shape: Vec<usize>,
    data: &'a [u8],
}

/// Every tensor of a safetensors file, by name, read from its header.
fn stored_tensors(file: &[u8]) -> Result<BTreeMap<String, Stored<'_>>, String> {
    #[derive(Deserialize)]
    struct Info {
        dtype: String,
        shape: Vec<usize>,
        data_offsets: [usize; 2],
    }
    let too_short = || "the file is shorter than its header says".to_owned();
    let len: [u8; 8] = file
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(too_short)?;
    let header_end = usize::try_from(u64::from_le_bytes(len))
        .ok()
        .and_then(|n| n.checked_add(8))
        .ok_or_else(too_short)?;
    let header = file.get(8..header_end).ok_or_else(too_short)?;
    let body = &file[header_end..];
    let mut entries: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| format!("header: {e}"))?;
    entries.remove("__metadata__");
    entries
        .into_iter()
        .map(|(name, value)| {
            let info: Info =
                serde_json::from_value(value).map_err(|e| format!("header of {name}: {e}"))?;
            let [start, end] = info.data_offsets;
            let data = body
                .get(start..end)
                .ok_or_else(|| format!("{name} lies outside the file"))?;
            let stored = Stored {
                dtype: info.dtype,
                shape: info.shape,
                data,
            };
            Ok((name, stored))
        })
        .collect()
}

/// Refuses `file` (the checkpoint at `path`) when its checksum does not match its content.
fn verify_checksum(path: &Path, file: &[u8]) -> Result<(), String> {
    let mut tensors = stored_tensors(file)?;
    // Files written before checksums existed have none: they load unverified.
    let Some(stored) = tensors.remove(CHECKSUM) else {
        return Ok(());
    };
    let expected: [u8; 8] = match stored.data.try_into() {
        Ok(bytes) if stored.dtype == "U8" => bytes,
        _ => {
            return Err(format!(
                "{CHECKSUM} has dtype {} and shape {:?}, expected U8 and [8]",
                stored.dtype, stored.shape
            ))
        }
    };
    let actual = checksum(
        tensors
            .iter()
            .map(|(name, t)| (name.as_str(), t.dtype.as_str(), t.shape.as_slice(), t.data)),
    );
    if actual == u64::from_le_bytes(expected) {
        return Ok(());
    }
    let file_name = path.file_name().and_then(|n| n.to_str());
    let other = if file_name == Some(BEST_CHECKPOINT_FILE) {
        CHECKPOINT_FILE
    } else {
        BEST_CHECKPOINT_FILE
    };
    Err(format!(
        "its checksum does not match its content (the file is corrupt); restore it from a \
         backup, or use the {other} beside it if there is one"
    ))
}

/// Names the first value of tensor `name` that a checkpoint cannot hold: a non-finite one, or
/// a negative one where `non_negative` (variances, counts).
fn check_values<T: Copy + Into<f64>>(
    name: &str,
    values: &[T],
    non_negative: bool,
) -> Result<(), String> {
    for (index, &value) in values.iter().enumerate() {
        let value: f64 = value.into();
        if !value.is_finite() {
            return Err(format!(
                "{name} holds a non-finite value ({value}) at index {index}"
            ));
        }
        if non_negative && value < 0.0 {
            return Err(format!(
                "{name} holds a negative value ({value}) at index {index}"
            ));
        }
    }
    Ok(())
}

/// Refuses normalizer statistics that would turn every normalized observation or reward into
/// garbage (the actors would then be blamed for the non-finite values).
fn check_stats(obs: &RunningMeanStd, reward_var: f64) -> Result<(), String> {
    check_values(OBS_MEAN, &obs.mean, false)?;
    check_values(OBS_VAR, &obs.var, true)?;
    check_values(OBS_COUNT, &[obs.count], true)?;
    check_values(REWARD_VAR, &[reward_var], true)
}

/// The tensors of the parameters (in layout order) and `stats`, checked as [`load`] checks
/// them.
fn blobs(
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
        return Err(format!(
            "{OBS_MEAN} has {} values and {OBS_VAR} {}, expected {} (the observation dimension)",
            stats.obs.mean.len(),
            stats.obs.var.len(),
            layout.obs_dim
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

/// Writes `bytes` to `path` and waits until they are on disk.
fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = std::fs::File::create(path)?;
    file.write_all(bytes)?;
    file.sync_all()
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
    let file = blobs(layout, params, stats)
        .and_then(encode)
        .map_err(|detail| CheckpointError::Refused {
            path: path.to_owned(),
            detail,
            kept,
        })?;
    let write_error = |source, kept| CheckpointError::Write {
        path: path.to_owned(),
        source,
        kept,
    };
    let tmp = path.with_extension("safetensors.tmp");
    if let Err(e) = write_synced(&tmp, &file).and_then(|()| std::fs::rename(&tmp, path)) {
        // The partial file is of no use, and may be what filled the disk. If it cannot be
        // removed either, the write's error is still the one to report.
        let _ = std::fs::remove_file(&tmp);
        return Err(write_error(e, kept));
    }
    // Persist the rename itself. A bare file name's parent is "", which is the working directory.
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| {
            write_error(
                e,
                "the new checkpoint is in place, but may not survive a power loss",
            )
        })
}

/// The layout of the networks the checkpoint's tensors describe, inferred from the policy's
/// weights; `None` unless every tensor of that layout is there with its shape.
fn stored_layout(tensors: &HashMap<String, Tensor>) -> Option<ParamLayout> {
    let mut layers = Vec::new();
    while let Some(weight) = tensors.get(&format!("policy.{}.weight", layers.len())) {
        match *weight.dims() {
            [fan_out, fan_in] => layers.push((fan_out, fan_in)),
            _ => return None,
        }
    }
    let (&(act_dim, _), hidden) = layers.split_last()?;
    let hidden: Vec<usize> = hidden.iter().map(|&(fan_out, _)| fan_out).collect();
    let layout = ParamLayout::new(layers[0].1, act_dim, &hidden);
    fits(&layout, tensors).then_some(layout)
}

/// Whether `tensors` hold every parameter of `layout`, with its shape.
fn fits(layout: &ParamLayout, tensors: &HashMap<String, Tensor>) -> bool {
    layout.specs().iter().all(|spec| {
        tensors
            .get(&spec.name)
            .is_some_and(|t| t.dims() == spec.shape.as_slice())
    })
}

/// Load a checkpoint written by [`save`] for `layout`: the parameter tensors (layout order) and
/// the statistics.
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
    let tensors =
        candle_core::safetensors::load_buffer(&file, &Device::Cpu).map_err(|e| invalid(path, e))?;
    verify_checksum(path, &file).map_err(|detail| invalid(path, detail))?;
    if !fits(layout, &tensors) {
        if let Some(holds) = stored_layout(&tensors) {
            return Err(CheckpointError::Mismatch {
                path: path.to_owned(),
                holds,
                expected: layout.clone(),
            });
        }
    }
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
        let t = t.to_dtype(DType::F32).map_err(|e| invalid(path, e))?;
        let values: Vec<f32> = t
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .map_err(|e| invalid(path, e))?;
        check_values(&spec.name, &values, false).map_err(|detail| invalid(path, detail))?;
        params.push(t);
    }
    let f64s = |name: &str| -> Result<Vec<f64>, CheckpointError> {
        get(name)?
            .to_dtype(DType::F64)
            .and_then(|t| t.to_vec1::<f64>())
            .map_err(|e| invalid(path, e))
    };
    let scalar = |name: &str| -> Result<f64, CheckpointError> {
        match f64s(name)?[..] {
            [value] => Ok(value),
            ref values => Err(invalid(
                path,
                format!("{name} holds {} values, expected 1", values.len()),
            )),
        }
    };
    let mean = f64s(OBS_MEAN)?;
    let var = f64s(OBS_VAR)?;
    if mean.len() != layout.obs_dim || var.len() != layout.obs_dim {
        return Err(invalid(
            path,
            format!(
                "{OBS_MEAN} has {} values and {OBS_VAR} {}, expected {} (the observation \
                 dimension)",
                mean.len(),
                var.len(),
                layout.obs_dim
            ),
        ));
    }
    let obs = RunningMeanStd {
        mean,
        var,
        count: scalar(OBS_COUNT)?,
    };
    let reward_var = scalar(REWARD_VAR)?;
    check_stats(&obs, reward_var).map_err(|detail| invalid(path, detail))?;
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
        obs,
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

    fn small_layout() -> ParamLayout {
        ParamLayout::new(5, 1, &[8])
    }

    fn params_of(layout: &ParamLayout) -> Vec<Tensor> {
        layout
            .specs()
            .iter()
            .enumerate()
            .map(|(i, spec)| {
                let n: usize = spec.shape.iter().product();
                let values: Vec<f32> = (0..n).map(|k| (i * 100 + k) as f32 * 0.01).collect();
                Tensor::from_vec(values, spec.shape.as_slice(), &Device::Cpu).unwrap()
            })
            .collect()
    }

    fn stats_of(layout: &ParamLayout) -> CheckpointStats {
        CheckpointStats {
            obs: RunningMeanStd {
                mean: vec![0.5; layout.obs_dim],
                var: vec![2.0; layout.obs_dim],
                count: 77.0,
            },
            reward_var: 3.5,
            policy_version: 9,
            global_step: 18432,
            resume_state: vec![1, 2, 3, 4, 5, 6],
            actor_snapshots: vec![Some(vec![4, 5]), None, Some(vec![6; 40])],
            eval: None,
        }
    }

    /// A checkpoint of `layout` saved in a new directory (kept alive by the returned guard).
    fn saved(layout: &ParamLayout) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(CHECKPOINT_FILE);
        save(&path, layout, &params_of(layout), &stats_of(layout)).unwrap();
        (dir, path)
    }

    /// Overwrites bytes of tensor `name` from byte `at` on, as damage on disk would; with
    /// `reseal`, the checksum is recomputed so that only the checks on values can notice.
    fn patch(path: &Path, name: &str, at: usize, bytes: &[u8], reseal: bool) {
        let mut file = std::fs::read(path).unwrap();
        let offset_of = |file: &[u8], name: &str| {
            let tensors = stored_tensors(file).unwrap();
            tensors[name].data.as_ptr() as usize - file.as_ptr() as usize
        };
        let start = offset_of(&file, name) + at;
        file[start..start + bytes.len()].copy_from_slice(bytes);
        if reseal {
            let sum = {
                let tensors = stored_tensors(&file).unwrap();
                checksum(
                    tensors
                        .iter()
                        .filter(|(n, _)| n.as_str() != CHECKSUM)
                        .map(|(n, t)| (n.as_str(), t.dtype.as_str(), t.shape.as_slice(), t.data)),
                )
            };
            let at = offset_of(&file, CHECKSUM);
            file[at..at + 8].copy_from_slice(&sum.to_le_bytes());
        }
        std::fs::write(path, file).unwrap();
    }

    /// Rewrites the file as versions before checksums wrote it: candle's writer, no checksum.
    fn strip_checksum(path: &Path) {
        let mut tensors = candle_core::safetensors::load(path, &Device::Cpu).unwrap();
        assert!(tensors.remove(CHECKSUM).is_some());
        candle_core::safetensors::save(&tensors, path).unwrap();
    }

    fn load_error(path: &Path, layout: &ParamLayout) -> CheckpointError {
        load(path, layout).expect_err("the checkpoint loaded")
    }

    /// Loading `path` fails as `Invalid` with exactly `detail`.
    fn assert_invalid(path: &Path, layout: &ParamLayout, detail: &str) {
        let error = load_error(path, layout);
        assert!(
            matches!(error, CheckpointError::Invalid { .. }),
            "{error:?}"
        );
        assert_eq!(
            error.to_string(),
            format!("checkpoint {} is invalid: {detail}", path.display())
        );
    }

    /// Invariant: what `save` writes, `load` reads back exactly, actor snapshots included
    /// (with the gaps where an actor had none), and the evaluation state where there is one.
    #[test]
    fn round_trip_with_actor_snapshots() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("checkpoint.safetensors");
        let layout = small_layout();
        let params = params_of(&layout);
        let stats = stats_of(&layout);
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

    /// Invariant: the hash is FNV-1a-64 (reference values of its specification).
    #[test]
    fn fnv1a64_matches_its_reference_values() {
        let hash = |bytes: &[u8]| {
            let mut h = Fnv1a64::new();
            h.write(bytes);
            h.0
        };
        assert_eq!(hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(hash(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(hash(b"foobar"), 0x8594_4171_f739_67e8);
    }

    /// Invariant: the checksum changes with any tensor's name, dtype, shape or bytes, and when
    /// bytes move from one tensor to the next.
    #[test]
    fn checksum_covers_names_dtypes_shapes_and_bytes() {
        type Tensors<'a> = [(&'a str, &'a str, &'a [usize], &'a [u8]); 2];
        let sum = |tensors: Tensors| checksum(tensors);
        let base: Tensors = [("a", "U8", &[2], b"ab"), ("b", "U8", &[1], b"c")];
        let variants: [Tensors; 5] = [
            [("A", "U8", &[2], b"ab"), base[1]],
            [("a", "I8", &[2], b"ab"), base[1]],
            [("a", "U8", &[2, 1], b"ab"), base[1]],
            [("a", "U8", &[2], b"ac"), base[1]],
            [("a", "U8", &[1], b"a"), ("b", "U8", &[2], b"bc")],
        ];
        let mut sums: Vec<u64> = variants.into_iter().map(sum).collect();
        sums.push(sum(base));
        sums.sort();
        sums.dedup();
        assert_eq!(sums.len(), 6, "two variants collide");
    }

    /// Invariant: `save` writes a standard safetensors file: a header padded to 8 bytes, the
    /// tensors back to back, each aligned to its element size, the checksum among them; candle
    /// (and so any safetensors reader) reads every tensor.
    #[test]
    fn save_writes_standard_aligned_safetensors() {
        let layout = small_layout();
        let (_dir, path) = saved(&layout);
        let file = std::fs::read(&path).unwrap();
        let header_len = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
        assert_eq!(header_len % 8, 0);
        let tensors = stored_tensors(&file).unwrap();
        let mut spans: Vec<(usize, usize, usize)> = tensors
            .values()
            .map(|t| {
                let start = t.data.as_ptr() as usize - file.as_ptr() as usize;
                let size = match t.dtype.as_str() {
                    "U8" => 1,
                    "F32" => 4,
                    "I64" | "F64" => 8,
                    other => panic!("unexpected dtype {other}"),
                };
                (start, start + t.data.len(), size)
            })
            .collect();
        spans.sort();
        let mut at = 8 + header_len;
        for (start, end, size) in spans {
            assert_eq!(start, at, "a gap or an overlap");
            assert_eq!(start % size, 0, "misaligned");
            at = end;
        }
        assert_eq!(at, file.len());
        assert_eq!(tensors[CHECKSUM].dtype, "U8");
        assert_eq!(tensors[CHECKSUM].shape, [8]);
        let mut read: Vec<String> = candle_core::safetensors::load(&path, &Device::Cpu)
            .unwrap()
            .into_keys()
            .collect();
        read.sort();
        assert_eq!(read, tensors.keys().cloned().collect::<Vec<_>>());
    }

    /// A byte changed anywhere (the optimizer state, a weight, an actor snapshot, the checksum
    /// itself) is refused as corruption, and the message points at the other checkpoint.
    #[test]
    fn damaged_bytes_fail_the_checksum() {
        let layout = small_layout();
        for (name, at) in [
            (RESUME_STATE, 3),
            ("policy.0.weight", 4),
            ("actor.2.snapshot", 39),
            (CHECKSUM, 7),
        ] {
            let (_dir, path) = saved(&layout);
            let file = std::fs::read(&path).unwrap();
            let byte = stored_tensors(&file).unwrap()[name].data[at];
            patch(&path, name, at, &[byte ^ 0x01], false);
            assert_invalid(
                &path,
                &layout,
                "its checksum does not match its content (the file is corrupt); restore it \
                 from a backup, or use the checkpoint-best.safetensors beside it if there is one",
            );
            patch(&path, name, at, &[byte], false);
            assert!(load(&path, &layout).is_ok(), "{name}: restoring the byte");
        }
        let dir = tempfile::tempdir().unwrap();
        let best = dir.path().join(BEST_CHECKPOINT_FILE);
        save(&best, &layout, &params_of(&layout), &stats_of(&layout)).unwrap();
        patch(&best, RESUME_STATE, 0, &[0xff], false);
        let message = load_error(&best, &layout).to_string();
        assert!(
            message.ends_with("use the checkpoint.safetensors beside it if there is one"),
            "{message}"
        );
    }

    /// Checkpoints written before checksums existed still load, values intact.
    #[test]
    fn a_checkpoint_without_checksum_still_loads() {
        let layout = small_layout();
        let (_dir, path) = saved(&layout);
        strip_checksum(&path);
        let (params, stats) = load(&path, &layout).unwrap();
        assert_eq!(stats, stats_of(&layout));
        for (a, b) in params_of(&layout).iter().zip(&params) {
            let a: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
            let b: Vec<f32> = b.flatten_all().unwrap().to_vec1().unwrap();
            assert_eq!(a, b);
        }
    }

    /// A NaN or infinity in a parameter or a normalizer statistic (or a negative variance or
    /// count) is refused at load, naming the tensor and the index, whether the checksum
    /// matches (a value written so) or the file has none (an older version's).
    #[test]
    fn unusable_values_are_refused_naming_tensor_and_index() {
        let layout = small_layout();
        let cases: [(&str, usize, Vec<u8>, &str); 7] = [
            (
                "policy.0.weight",
                3,
                f32::NAN.to_le_bytes().to_vec(),
                "a non-finite value (NaN)",
            ),
            (
                "policy.log_std",
                0,
                f32::INFINITY.to_le_bytes().to_vec(),
                "a non-finite value (inf)",
            ),
            (
                "value.1.bias",
                0,
                f32::NEG_INFINITY.to_le_bytes().to_vec(),
                "a non-finite value (-inf)",
            ),
            (
                OBS_MEAN,
                4,
                f64::INFINITY.to_le_bytes().to_vec(),
                "a non-finite value (inf)",
            ),
            (
                OBS_VAR,
                2,
                f64::NAN.to_le_bytes().to_vec(),
                "a non-finite value (NaN)",
            ),
            (
                OBS_COUNT,
                0,
                (-1.0f64).to_le_bytes().to_vec(),
                "a negative value (-1)",
            ),
            (
                REWARD_VAR,
                0,
                f64::NAN.to_le_bytes().to_vec(),
                "a non-finite value (NaN)",
            ),
        ];
        for (name, index, value, what) in cases {
            for old_format in [false, true] {
                let (_dir, path) = saved(&layout);
                if old_format {
                    strip_checksum(&path);
                }
                patch(&path, name, index * value.len(), &value, !old_format);
                assert_invalid(
                    &path,
                    &layout,
                    &format!("{name} holds {what} at index {index}"),
                );
            }
        }
    }

    /// `save` refuses what `load` would refuse, naming it, and leaves the file as it was (or
    /// absent): a diverged run never replaces a good checkpoint with an unusable one.
    #[test]
    fn save_refuses_unusable_values_and_keeps_the_previous_file() {
        let layout = small_layout();
        let (dir, path) = saved(&layout);
        let before = std::fs::read(&path).unwrap();
        let mut params = params_of(&layout);
        let mut weights: Vec<f32> = params[0].flatten_all().unwrap().to_vec1().unwrap();
        weights[3] = f32::NAN;
        params[0] = Tensor::from_vec(weights, params[0].dims(), &Device::Cpu).unwrap();
        let error = save(&path, &layout, &params, &stats_of(&layout)).unwrap_err();
        assert!(
            matches!(error, CheckpointError::Refused { .. }),
            "{error:?}"
        );
        assert_eq!(
            error.to_string(),
            format!(
                "refusing to write checkpoint {}: policy.0.weight holds a non-finite value \
                 (NaN) at index 3; the previous checkpoint is intact",
                path.display()
            )
        );
        let mut stats = stats_of(&layout);
        stats.obs.var[1] = f64::INFINITY;
        let error = save(&path, &layout, &params_of(&layout), &stats).unwrap_err();
        assert!(
            error
                .to_string()
                .contains("obs_norm.var holds a non-finite value (inf) at index 1"),
            "{error}"
        );
        assert_eq!(std::fs::read(&path).unwrap(), before);
        let fresh = dir.path().join("fresh.safetensors");
        let error = save(&fresh, &layout, &params, &stats_of(&layout)).unwrap_err();
        assert!(
            error.to_string().ends_with("; no checkpoint was written"),
            "{error}"
        );
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        assert_eq!(names, [CHECKPOINT_FILE]);
    }

    /// A write that fails (here: a full disk, /dev/full) is reported as a write failure with
    /// the OS's error, not as an invalid checkpoint; the previous file is intact and the
    /// temporary file is gone.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_failed_write_names_the_os_error_and_leaves_no_temporary_file() {
        let layout = small_layout();
        let (_dir, path) = saved(&layout);
        let before = std::fs::read(&path).unwrap();
        let tmp = path.with_extension("safetensors.tmp");
        std::os::unix::fs::symlink("/dev/full", &tmp).unwrap();
        let error = save(&path, &layout, &params_of(&layout), &stats_of(&layout)).unwrap_err();
        assert!(
            matches!(&error, CheckpointError::Write { source, .. } if source.raw_os_error() == Some(28)),
            "{error:?}"
        );
        assert_eq!(
            error.to_string(),
            format!(
                "cannot write checkpoint {}: No space left on device (os error 28); the \
                 previous checkpoint is intact",
                path.display()
            )
        );
        assert_eq!(std::fs::read(&path).unwrap(), before);
        assert!(
            tmp.symlink_metadata().is_err(),
            "the temporary file is left"
        );
        assert!(Path::new("/dev/full").exists());
    }

    /// A sound checkpoint of another network (another env, other hidden sizes) is reported as
    /// a mismatch between what it holds and what the configuration builds, not as corruption.
    #[test]
    fn another_network_is_a_mismatch_not_corruption() {
        let pendulum = ParamLayout::new(5, 1, &[64, 64]);
        let (_dir, path) = saved(&pendulum);
        let error = load_error(&path, &ParamLayout::new(28, 8, &[64, 64]));
        assert!(
            matches!(error, CheckpointError::Mismatch { .. }),
            "{error:?}"
        );
        assert_eq!(
            error.to_string(),
            format!(
                "checkpoint {} holds a network for 5 observations, 1 action and hidden sizes \
                 [64, 64]; this run's configuration builds one for 28 observations, 8 actions \
                 and hidden sizes [64, 64]: resume with the run's own --env and \
                 --hidden-sizes, or start a new run",
                path.display()
            )
        );
        let message = load_error(&path, &ParamLayout::new(5, 1, &[32, 32])).to_string();
        assert!(
            message.contains(
                "holds a network for 5 observations, 1 action and hidden sizes [64, 64]; this \
                 run's configuration builds one for 5 observations, 1 action and hidden sizes \
                 [32, 32]"
            ),
            "{message}"
        );
    }

    /// Tensors that describe no network consistently are invalid, whatever layout is asked.
    #[test]
    fn inconsistent_tensors_are_invalid() {
        let layout = small_layout();
        let (_dir, path) = saved(&layout);
        let mut tensors = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
        tensors.remove(CHECKSUM);
        let odd = Tensor::zeros((8, 3), DType::F32, &Device::Cpu).unwrap();
        tensors.insert("value.0.weight".into(), odd);
        candle_core::safetensors::save(&tensors, &path).unwrap();
        let error = load_error(&path, &layout);
        assert!(
            matches!(error, CheckpointError::Invalid { .. }),
            "{error:?}"
        );
        assert!(
            error
                .to_string()
                .ends_with("is invalid: value.0.weight has shape [8, 3], expected [8, 5]"),
            "{error}"
        );
        let other = ParamLayout::new(28, 8, &[8]);
        let error = load_error(&path, &other);
        assert!(
            matches!(error, CheckpointError::Invalid { .. }),
            "{error:?}"
        );
    }

    /// A missing file is named as such, a truncated one as invalid.
    #[test]
    fn missing_and_truncated_files_are_named() {
        let layout = small_layout();
        let (dir, path) = saved(&layout);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let error = load_error(&path, &layout);
        assert!(
            matches!(error, CheckpointError::Invalid { .. }),
            "{error:?}"
        );
        let missing = dir.path().join("missing.safetensors");
        assert_eq!(
            load_error(&missing, &layout).to_string(),
            format!("checkpoint {}: no such file", missing.display())
        );
    }
}
