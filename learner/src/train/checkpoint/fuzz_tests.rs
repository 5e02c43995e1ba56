//! Seeded property tests of [`load`] on damaged and hostile files: truncated, bits flipped,
//! bytes inserted, deleted or overwritten, a header length that lies, header edits, and well
//! formed safetensors files whose tensors have the wrong names, dtypes, shapes or values. A
//! load is an error or a checkpoint that `save` writes and `load` reads back the same, never a
//! panic, and it allocates in proportion to the file whatever lengths the file declares.

use super::format::{decode, encode, Blob};
use super::schema::{self, COUNTERS, EVAL_STATE, OBS_COUNT, OBS_MEAN, OBS_VAR, REWARD_VAR};
use super::*;
use crate::train::evaluation::EvalSummary;
use crate::train::evaluator::{EvalRecord, EvalState};
use candle_core::Device;
use rng::fuzz::{hex, rounds, splice, LargestAllocation, Mutator};
use safetensors::Dtype;

fn layout() -> ParamLayout {
    ParamLayout::new(3, 1, &[4])
}

fn params(layout: &ParamLayout) -> Vec<Tensor> {
    layout
        .specs()
        .iter()
        .enumerate()
        .map(|(i, spec)| {
            let n: usize = spec.shape.iter().product();
            let values: Vec<f32> = (0..n).map(|k| (i * 10 + k) as f32 * 0.125 - 1.0).collect();
            Tensor::from_vec(values, spec.shape.as_slice(), &Device::Cpu).unwrap()
        })
        .collect()
}

fn stats(layout: &ParamLayout) -> CheckpointStats {
    CheckpointStats {
        obs: RunningMeanStd {
            mean: vec![-0.5; layout.obs_dim],
            var: vec![2.0; layout.obs_dim],
            count: 40.0,
        },
        reward_var: 1.5,
        policy_version: 3,
        global_step: 3000,
        resume_state: (0..24).collect(),
        actor_snapshots: vec![None, Some(vec![9; 12])],
        eval: Some(EvalState {
            next_due: 4000,
            best: Some(EvalRecord {
                iteration: 2,
                global_step: 2000,
                policy_version: 2,
                summary: EvalSummary {
                    mean: -120.25,
                    std: 8.0,
                },
            }),
        }),
    }
}

/// A load's result in comparable form: each parameter's shape and bits, the statistics, and
/// the evaluation state as bytes (its summary may be NaN, never equal to itself).
#[derive(Debug, PartialEq)]
struct Loaded {
    params: Vec<(Vec<usize>, Vec<u32>)>,
    stats: CheckpointStats,
    eval: Option<Vec<u8>>,
}

impl Loaded {
    fn of(params: &[Tensor], stats: &CheckpointStats) -> Self {
        let bits = |t: &Tensor| {
            let values: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            (
                t.dims().to_vec(),
                values.iter().map(|v| v.to_bits()).collect(),
            )
        };
        let eval = stats
            .eval
            .as_ref()
            .map(|eval| bincode::serde::encode_to_vec(eval, bincode::config::standard()).unwrap());
        Self {
            params: params.iter().map(bits).collect(),
            stats: CheckpointStats {
                eval: None,
                ..stats.clone()
            },
            eval,
        }
    }
}

/// Loads files written into one temporary directory, each checked as the module docs say.
struct Files {
    dir: tempfile::TempDir,
    layout: ParamLayout,
}

impl Files {
    fn new() -> Self {
        Self {
            dir: tempfile::tempdir().unwrap(),
            layout: layout(),
        }
    }

    /// A checkpoint file of [`params`] and [`stats`], as `save` writes it.
    fn valid(&self) -> Vec<u8> {
        let path = self.dir.path().join("valid.safetensors");
        save(
            &path,
            &self.layout,
            &params(&self.layout),
            &stats(&self.layout),
        )
        .unwrap();
        std::fs::read(path).unwrap()
    }

    /// `bytes` loaded as a checkpoint file; what loads is saved and loaded again, and must come
    /// back the same (`save` writes whatever `load` accepts). `what` and the bytes in hex name
    /// the input in a failure.
    fn load(&self, bytes: &[u8], what: &str) -> Result<Loaded, CheckpointError> {
        let path = self.dir.path().join("damaged.safetensors");
        write_new(&path, bytes);
        let (loaded, largest) = LargestAllocation::during(|| load(&path, &self.layout));
        // The file itself, a parsed copy of its header and the tensors' values.
        let bound = 4 * bytes.len() + (64 << 10);
        assert!(
            largest <= bound,
            "{what}: {largest} bytes allocated (at most {bound}) for {}",
            hex(bytes)
        );
        let (params, stats) = loaded?;
        // As `save` writes it, without its fsyncs (which would take most of the test's time).
        let again = self.dir.path().join("again.safetensors");
        let reloaded = schema::to_blobs(&self.layout, &params, &stats)
            .and_then(|blobs| encode(&blobs))
            .map_err(|detail| invalid(&again, detail))
            .and_then(|file| {
                write_new(&again, &file);
                load(&again, &self.layout)
            })
            .map(|(params, stats)| Loaded::of(&params, &stats));
        let loaded = Loaded::of(&params, &stats);
        match reloaded {
            Ok(reloaded) => assert_eq!(reloaded, loaded, "{what}: {}", hex(bytes)),
            Err(e) => panic!(
                "{what}: loads, but does not save and load again ({e}): {}",
                hex(bytes)
            ),
        }
        Ok(loaded)
    }
}

/// Writes `bytes` to a new file at `path`: rewriting a file in place makes ext4 flush it to disk
/// on close (its `auto_da_alloc`), a millisecond each time.
fn write_new(path: &Path, bytes: &[u8]) {
    let _ = std::fs::remove_file(path);
    std::fs::write(path, bytes).unwrap();
}

/// The header's length, as the first 8 bytes of a safetensors file give it.
fn header_len(file: &[u8]) -> usize {
    u64::from_le_bytes(file[..8].try_into().unwrap()) as usize
}

/// `file` with its JSON header replaced by `header`, the length prefix telling the truth.
fn with_header(file: &[u8], header: &[u8]) -> Vec<u8> {
    let body = &file[8 + header_len(file)..];
    [&(header.len() as u64).to_le_bytes()[..], header, body].concat()
}

/// Punctuation and values of a safetensors header.
const HEADER_TOKENS: &[&str] = &[
    "\"",
    ",",
    ":",
    "[",
    "]",
    "{",
    "}",
    " ",
    "\\u0000",
    "F32",
    "F64",
    "U8",
    "I64",
    "BF16",
    "F4",
    "BOOL",
    "\"dtype\"",
    "\"shape\"",
    "\"data_offsets\"",
    "\"__metadata__\"",
    "0",
    "-1",
    "1e3",
    "null",
    "18446744073709551615",
    "4294967296",
    "policy.0.weight",
    "obs_norm.var",
];

/// Invariant: no damage to a checkpoint with its checksum loads as anything but the checkpoint
/// that was written (an edit the checksum does not cover, such as JSON whitespace, may load, as
/// the same checkpoint): every truncation, 3000 random edits, 1500 edits of the JSON header
/// with its length kept true, and the length prefix set to 0, to edge values and to random ones.
#[test]
fn a_damaged_checkpoint_is_refused_or_the_one_written() {
    let files = Files::new();
    let valid = files.valid();
    let original = files.load(&valid, "the valid file").unwrap();
    let mut m = Mutator::new(0xF4A3_0201);
    let mut inputs: Vec<(String, Vec<u8>)> = (0..valid.len())
        .map(|len| (format!("truncated to {len}"), valid[..len].to_vec()))
        .collect();
    inputs.extend((0..3000).map(|i| (format!("edit {i}"), m.mutate_with(&valid, HEADER_TOKENS))));
    let header = &valid[8..8 + header_len(&valid)];
    for i in 0..rounds(1500) {
        let edited = m.mutate_with(header, HEADER_TOKENS);
        inputs.push((format!("header edit {i}"), with_header(&valid, &edited)));
    }
    let true_len = header_len(&valid) as u64;
    for i in 0..rounds(200) {
        let lie = match i {
            0 => true_len - 1,
            1 => true_len + 1,
            2 => valid.len() as u64,
            _ => m.integer(),
        };
        inputs.push((
            format!("header length {lie}"),
            splice(&valid, 0, 8, &lie.to_le_bytes()),
        ));
    }
    for (what, bytes) in &inputs {
        if let Ok(loaded) = files.load(bytes, what) {
            assert_eq!(
                loaded,
                original,
                "{what}: loads as another checkpoint: {}",
                hex(bytes)
            );
        }
    }
}

/// The tensors of a file `decode` reads, as blobs to write again.
fn blobs_of(file: &[u8]) -> Option<Vec<Blob>> {
    let tensors = decode(file).ok()?.tensors;
    let blobs = tensors.into_iter().map(|(name, t)| Blob {
        name,
        dtype: t.dtype,
        shape: t.shape,
        data: t.data.to_vec(),
    });
    Some(blobs.collect())
}

/// Invariant: damage a checksum cannot catch (a file without one, as versions before checksums
/// wrote, or damage with the checksum recomputed) is refused or loads as a checkpoint that saves
/// and loads again the same: 4000 edits of a file without checksum, 4000 resealed.
#[test]
fn unverifiable_damage_is_refused_or_loads_consistently() {
    let files = Files::new();
    let valid = files.valid();
    let unsealed = {
        let blobs = blobs_of(&valid).unwrap();
        let views = blobs.iter().map(|b| {
            let view = safetensors::tensor::TensorView::new(b.dtype, b.shape.clone(), &b.data);
            (b.name.as_str(), view.unwrap())
        });
        safetensors::serialize(views.collect::<Vec<_>>(), None).unwrap()
    };
    let mut m = Mutator::new(0xF4A3_0202);
    for i in 0..rounds(4000) {
        let bad = m.mutate_with(&unsealed, HEADER_TOKENS);
        let _ = files.load(&bad, &format!("unsealed edit {i}"));
    }
    // Edits that keep every length, in the tensors' bytes: what a checksum recomputed over
    // damaged data lets through to the checks on values.
    let body = 8 + header_len(&valid);
    for i in 0..rounds(4000) {
        let mut bad = valid.clone();
        for _ in 0..1 + m.below(4) {
            let width = [1, 4, 8][m.below(3)];
            let at = body + m.below(valid.len() - body - width);
            bad[at..at + width].copy_from_slice(&m.integer().to_le_bytes()[..width]);
        }
        let file = encode(&blobs_of(&bad).unwrap()).unwrap();
        let _ = files.load(&file, &format!("resealed edit {i}"));
    }
}

/// Regression (found by `a_damaged_checkpoint_is_refused_or_the_one_written`, a header edit):
/// the checksum's key damaged in the header made the file load unverified, as one written
/// before checksums existed, and a tensor renamed by the same damage (the resume state) was then
/// missing without a word.
#[test]
fn a_damaged_checksum_key_is_corruption() {
    let files = Files::new();
    let mut damaged = files.valid();
    for (from, to) in [
        ("checksum.sha256", "checksum.sha25X"),
        ("learner.resume_state", "learner.resume_stat3"),
    ] {
        let at = damaged
            .windows(from.len())
            .position(|w| w == from.as_bytes())
            .unwrap();
        damaged[at..at + to.len()].copy_from_slice(to.as_bytes());
    }
    let error = files.load(&damaged, "damaged key").unwrap_err();
    assert!(
        error
            .to_string()
            .contains("its metadata holds no checksum.sha256 (the file is corrupt)"),
        "{error}"
    );
}

/// Dtypes of each element width, so that a changed dtype keeps the file well formed.
fn same_width(dtype: Dtype) -> &'static [Dtype] {
    match dtype.bitsize() {
        8 => &[Dtype::U8, Dtype::I8, Dtype::BOOL, Dtype::F8_E4M3],
        32 => &[Dtype::F32, Dtype::I32, Dtype::U32],
        _ => &[Dtype::F64, Dtype::I64, Dtype::U64, Dtype::C64],
    }
}

/// Invariant: a well formed, correctly checksummed file is refused when a tensor the checkpoint
/// needs is missing or has another dtype or shape, or a value that `save` refuses; any other
/// change (an unknown tensor, an optional one dropped) loads consistently. 3000 files of one
/// change each.
#[test]
fn wrong_tensors_in_a_well_formed_file_are_refused() {
    let files = Files::new();
    let valid = files.valid();
    let blobs = blobs_of(&valid).unwrap();
    let layout = layout();
    let required: Vec<String> = layout
        .specs()
        .into_iter()
        .map(|s| s.name)
        .chain([OBS_MEAN, OBS_VAR, OBS_COUNT, REWARD_VAR, COUNTERS].map(String::from))
        .collect();
    let mut m = Mutator::new(0xF4A3_0203);
    for i in 0..rounds(3000) {
        let mut changed = blobs.clone();
        let at = m.below(changed.len());
        let blob = &mut changed[at];
        let name = blob.name.clone();
        let n = blob.shape.iter().product::<usize>();
        // Whether the change must be refused (`Some(true)`), must load (`Some(false)`), or
        // may do either (`None`: the evaluation state's bytes, which may still decode).
        let refused = match m.below(5) {
            0 => {
                let others = same_width(blob.dtype);
                blob.dtype = others[m.below(others.len())];
                Some(blob.dtype != blobs[at].dtype)
            }
            1 => {
                let shapes = [vec![n, 1], vec![1, n], vec![n], vec![], vec![n, 1, 1]];
                blob.shape = shapes[m.below(shapes.len())].clone();
                if blob.shape.is_empty() && n != 1 {
                    blob.shape = vec![n, 1];
                }
                Some(blob.shape != blobs[at].shape)
            }
            2 => {
                changed.remove(at);
                Some(required.contains(&name))
            }
            3 => {
                // Another value in one element: refused where it is not one a checkpoint
                // holds (a non-finite float; a negative variance, count or counter). Bytes
                // tensors are opaque, except the evaluation state's encoding.
                let width = blob.dtype.bitsize() / 8;
                let k = m.below(blob.data.len() / width);
                let word = m.integer().to_le_bytes();
                blob.data[k * width..(k + 1) * width].copy_from_slice(&word[..width]);
                let value = match blob.dtype {
                    Dtype::F32 => f32::from_le_bytes(word[..4].try_into().unwrap()) as f64,
                    Dtype::F64 => f64::from_le_bytes(word),
                    Dtype::I64 => i64::from_le_bytes(word) as f64,
                    _ => 0.0,
                };
                let non_negative =
                    [OBS_VAR, OBS_COUNT, REWARD_VAR, COUNTERS].contains(&name.as_str());
                (name != EVAL_STATE).then_some(!value.is_finite() || (non_negative && value < 0.0))
            }
            _ => {
                changed.push(Blob::bytes(&format!("unknown.{i}"), &m.random(16)));
                Some(false)
            }
        };
        let file = encode(&changed).unwrap();
        let what = format!("change {i} of {name}");
        let loaded = files.load(&file, &what);
        match refused {
            Some(true) => assert!(loaded.is_err(), "{what}: loaded {}", hex(&file)),
            Some(false) => assert!(
                loaded.is_ok(),
                "{what}: refused ({:?}): {}",
                loaded.err(),
                hex(&file)
            ),
            None => {}
        }
    }
}
