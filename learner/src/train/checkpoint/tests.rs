//! Checkpoints written and read back whole: round trips, damage, unusable values, failed
//! writes, other networks, and the files of earlier versions.

use super::format::{decode, CHECKSUM_KEY, OLD_CHECKSUM};
use super::schema::{OBS_COUNT, OBS_MEAN, OBS_VAR, RESUME_STATE, REWARD_VAR};
use super::*;
use candle_core::{DType, Device};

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

/// Where tensor `name`'s data starts in `file`.
fn offset_of(file: &[u8], name: &str) -> usize {
    decode(file).unwrap().tensors[name].data.as_ptr() as usize - file.as_ptr() as usize
}

/// The checksum in the header of `file`: its position and its hex digits.
fn stored_checksum(file: &[u8]) -> (usize, String) {
    let (_, metadata) = safetensors::SafeTensors::read_metadata(file).unwrap();
    let sum = metadata.metadata().as_ref().unwrap()[CHECKSUM_KEY].clone();
    let at = file
        .windows(sum.len())
        .position(|w| w == sum.as_bytes())
        .unwrap();
    (at, sum)
}

/// Overwrites bytes of tensor `name` from byte `at` on, as damage on disk would; with
/// `reseal`, the checksum is recomputed so that only the checks on values can notice.
fn patch(path: &Path, name: &str, at: usize, bytes: &[u8], reseal: bool) {
    let mut file = std::fs::read(path).unwrap();
    let start = offset_of(&file, name) + at;
    file[start..start + bytes.len()].copy_from_slice(bytes);
    if reseal {
        let sum = {
            let tensors = decode(&file).unwrap().tensors;
            super::checksum::checksum(
                tensors
                    .iter()
                    .map(|(n, t)| (n.as_str(), t.dtype, t.shape.as_slice(), t.data)),
            )
        };
        let (at, old) = stored_checksum(&file);
        file[at..at + old.len()].copy_from_slice(sum.as_bytes());
    }
    std::fs::write(path, file).unwrap();
}

/// Rewrites the file as versions before checksums wrote it: candle's writer, no metadata.
fn strip_checksum(path: &Path) {
    let tensors = candle_core::safetensors::load(path, &Device::Cpu).unwrap();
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

/// Invariant: `save` writes a standard safetensors file: a header padded to 8 bytes, the
/// tensors back to back, each aligned to its element size, the checksum in the metadata (a
/// SHA-256 in hex); candle (and so any safetensors reader) reads every tensor, and no tensor
/// besides the parameters and statistics is there.
#[test]
fn save_writes_standard_aligned_safetensors() {
    let layout = small_layout();
    let (_dir, path) = saved(&layout);
    let file = std::fs::read(&path).unwrap();
    let header_len = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
    assert_eq!(header_len % 8, 0);
    let tensors = decode(&file).unwrap().tensors;
    let mut spans: Vec<(usize, usize, usize)> = tensors
        .values()
        .map(|t| {
            let start = t.data.as_ptr() as usize - file.as_ptr() as usize;
            let size = t.dtype.bitsize() / 8;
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
    let (_, sum) = stored_checksum(&file);
    assert_eq!(sum.len(), 64);
    assert!(sum.bytes().all(|b| b.is_ascii_hexdigit()), "{sum}");
    let mut read: Vec<String> = candle_core::safetensors::load(&path, &Device::Cpu)
        .unwrap()
        .into_keys()
        .collect();
    read.sort();
    assert_eq!(read, tensors.keys().cloned().collect::<Vec<_>>());
    let mut expected: Vec<String> = layout.specs().iter().map(|s| s.name.clone()).collect();
    expected.extend(
        [
            "actor.0.snapshot",
            "actor.2.snapshot",
            "counters.policy_version_global_step",
            RESUME_STATE,
            OBS_COUNT,
            OBS_MEAN,
            OBS_VAR,
            REWARD_VAR,
        ]
        .map(String::from),
    );
    expected.sort();
    assert_eq!(read, expected);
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
    ] {
        let (_dir, path) = saved(&layout);
        let file = std::fs::read(&path).unwrap();
        let byte = decode(&file).unwrap().tensors[name].data[at];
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
    // The checksum itself: one of its hex digits changed.
    let (_dir, path) = saved(&layout);
    let mut file = std::fs::read(&path).unwrap();
    let (at, sum) = stored_checksum(&file);
    file[at + 7] = if sum.as_bytes()[7] == b'0' {
        b'1'
    } else {
        b'0'
    };
    std::fs::write(&path, file).unwrap();
    assert!(
        load_error(&path, &layout)
            .to_string()
            .contains("its checksum does not match"),
        "the checksum's own damage"
    );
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

/// Checkpoints of the versions that kept an FNV-1a checksum as a tensor still load, values
/// intact, unverified; the old checksum is not among the tensors read.
#[test]
fn a_checkpoint_with_the_old_checksum_tensor_loads_unverified() {
    let layout = small_layout();
    let (_dir, path) = saved(&layout);
    let mut tensors = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
    let old_sum = Tensor::new(&[1u8, 2, 3, 4, 5, 6, 7, 8], &Device::Cpu).unwrap();
    tensors.insert(OLD_CHECKSUM.to_owned(), old_sum);
    candle_core::safetensors::save(&tensors, &path).unwrap();
    let file = std::fs::read(&path).unwrap();
    let decoded = decode(&file).unwrap();
    assert!(!decoded.tensors.contains_key(OLD_CHECKSUM));
    assert_eq!(decoded.checksum, super::format::Verified::Outdated);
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
             and hidden sizes [64, 64]: resume with the run's own --env, \
             --hidden-sizes and --state-dependent-noise, or start a new run",
            path.display()
        )
    );
    let gsde = pendulum.clone().with_state_dependent_noise(true);
    let message = load_error(&path, &gsde).to_string();
    assert!(
        message.ends_with(
            "builds one for 5 observations, 1 action and hidden sizes [64, 64] with gSDE's \
             log-std matrix: resume with the run's own --env, --hidden-sizes and \
             --state-dependent-noise, or start a new run"
        ),
        "{message}"
    );
    let (_gsde_dir, gsde_path) = saved(&gsde);
    let message = load_error(&gsde_path, &pendulum).to_string();
    assert!(
        message.contains("holds a network for 5 observations, 1 action and hidden sizes [64, 64] with gSDE's log-std matrix; this run's"),
        "{message}"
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
    let mut tensors = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
    let wide = Tensor::zeros((8, 5), DType::F64, &Device::Cpu).unwrap();
    tensors.insert("value.0.weight".into(), wide);
    candle_core::safetensors::save(&tensors, &path).unwrap();
    assert!(
        load_error(&path, &layout)
            .to_string()
            .ends_with("is invalid: value.0.weight has dtype F64, expected F32"),
        "a parameter of another dtype"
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
    assert!(
        error
            .to_string()
            .contains("its length does not match its header, as a truncated file's would"),
        "{error}"
    );
    let missing = dir.path().join("missing.safetensors");
    assert_eq!(
        load_error(&missing, &layout).to_string(),
        format!("checkpoint {}: no such file", missing.display())
    );
}
