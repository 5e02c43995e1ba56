//! The run directory's lifecycle: where a run lives (`run.run_dir`, or `runs/<run id>`), what a
//! fresh start does with an earlier run's files (refuse, or set them aside under
//! `--auto-resume`), and what a resume checks and records (the directory writable, changed
//! settings written back to config.toml).

use super::{tensorboard, BEST_CHECKPOINT_FILE, CHECKPOINT_FILE, METRICS_FILE};
use crate::config::ValidConfig;
use crate::error::LearnerError;
use protocol::services::MAX_RUN_ID_LEN;
use protocol::EnvId;
use std::path::{Path, PathBuf};

/// The run directory a config names: `run.run_dir`, else `runs/<run_id>` when the run id is
/// fixed; `None` when both are left to the defaults (a new, unique run id).
pub fn configured_run_dir(config: &ValidConfig) -> Option<PathBuf> {
    let run = config.run();
    run.run_dir
        .clone()
        .or_else(|| run.run_id.as_ref().map(|id| PathBuf::from("runs").join(id)))
}

/// The default run id: environment, UTC time and pid, so concurrent runs never collide.
pub fn default_run_id(env: EnvId) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    run_id_of(env, secs, std::process::id())
}

/// `<env>-<secs>-<pid>`, the environment's name cut short where the whole would pass
/// [`MAX_RUN_ID_LEN`] (`inverted-double-pendulum` with a 10-digit time and a 7-digit pid): the
/// time and pid keep it unique.
fn run_id_of(env: EnvId, secs: u64, pid: u32) -> String {
    let suffix = format!("-{secs}-{pid}");
    let room = MAX_RUN_ID_LEN.saturating_sub(suffix.len());
    let name = env.name();
    let name = name[..name.len().min(room)].trim_end_matches('-');
    format!("{name}{suffix}")
}

/// What a fresh start does with the files of an earlier run that left no checkpoint to resume
/// from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EarlierRunFiles {
    /// Refuse to start, naming them: someone chose this directory and would lose or mix them.
    Refuse,
    /// Rename them to `NAME.stale-<unix seconds>` and start: under `--auto-resume` a learner
    /// that died before its first checkpoint must come back, not fail on every restart.
    SetAside,
}

/// Creates the run directory of a fresh start and writes its config.toml, after dealing with
/// what an earlier run left there as `earlier` says. A checkpoint always refuses the start, as
/// that run is to be resumed.
pub(super) fn prepare_run_dir(
    run_dir: &Path,
    config: &ValidConfig,
    earlier: EarlierRunFiles,
) -> Result<(), LearnerError> {
    let err = |source| LearnerError::RunDir {
        path: run_dir.to_owned(),
        source,
    };
    if run_dir.join(CHECKPOINT_FILE).exists() {
        return Err(LearnerError::RunExists {
            path: run_dir.to_owned(),
        });
    }
    std::fs::create_dir_all(run_dir).map_err(err)?;
    let toml = config.to_toml_string()?;
    let found = earlier_run_files(run_dir, &toml).map_err(err)?;
    if !found.is_empty() {
        match earlier {
            EarlierRunFiles::Refuse => {
                return Err(LearnerError::RunFilesExist {
                    path: run_dir.to_owned(),
                    found,
                })
            }
            EarlierRunFiles::SetAside => {
                let moved = set_aside(run_dir, &found, unix_seconds()).map_err(err)?;
                tracing::warn!(
                    run_dir = %run_dir.display(),
                    kept_as = moved.join(", "),
                    "--auto-resume: the run directory holds an earlier run's files but no checkpoint (the learner stopped before its first one); starting the run afresh, the earlier files kept under new names"
                );
            }
        }
    }
    std::fs::write(run_dir.join(crate::config::CONFIG_FILE_NAME), toml).map_err(err)?;
    Ok(())
}

/// The files in `run_dir` that a fresh run would overwrite or append to, or that would mix
/// with its own (TensorBoard reads every event file of the folder), by their names in
/// `run_dir`. Those that hold nothing to lose do not count: an empty metrics.jsonl, and a
/// config.toml that is `config_toml` already (a restart of the same command).
fn earlier_run_files(run_dir: &Path, config_toml: &str) -> std::io::Result<Vec<String>> {
    let mut found = Vec::new();
    match std::fs::symlink_metadata(run_dir.join(METRICS_FILE)) {
        Ok(meta) if meta.is_file() && meta.len() == 0 => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
        Ok(_) => found.push(METRICS_FILE.to_owned()),
    }
    // checkpoint::save writes `NAME.tmp` first: one left by a crash may be a whole checkpoint.
    for name in [CHECKPOINT_FILE, BEST_CHECKPOINT_FILE] {
        let tmp = format!("{name}.tmp");
        for name in [name, tmp.as_str()] {
            if run_dir.join(name).symlink_metadata().is_ok() {
                found.push(name.to_owned());
            }
        }
    }
    let events = run_dir.join(tensorboard::DIR);
    if events.is_dir() {
        for entry in std::fs::read_dir(&events)? {
            if entry?
                .file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
            {
                found.push(tensorboard::DIR.to_owned());
                break;
            }
        }
    }
    // A config.toml alone is what a start that failed before its first iteration left (a bad
    // key file, a run id in use): it records no training, and the corrected command replaces it.
    if !found.is_empty() {
        let config = run_dir.join(crate::config::CONFIG_FILE_NAME);
        match std::fs::read(&config) {
            Ok(bytes) if bytes == config_toml.as_bytes() => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            _ => found.insert(0, crate::config::CONFIG_FILE_NAME.to_owned()),
        }
    }
    Ok(found)
}

/// Renames each of `names` in `run_dir` to `NAME.stale-<now>`, or `NAME.stale-<now>-K` with
/// the first K for which none of the new names exists yet, so that nothing is overwritten and
/// the files of one earlier run keep one suffix. Returns the new names.
fn set_aside(run_dir: &Path, names: &[String], now: u64) -> std::io::Result<Vec<String>> {
    let renamed = |suffix: &str| -> Vec<String> {
        names
            .iter()
            .map(|name| format!("{name}.stale-{suffix}"))
            .collect()
    };
    let mut new_names = renamed(&now.to_string());
    let mut k = 2;
    // One learner per run directory: nothing else creates these names meanwhile.
    while new_names
        .iter()
        .any(|name| run_dir.join(name).symlink_metadata().is_ok())
    {
        new_names = renamed(&format!("{now}-{k}"));
        k += 1;
    }
    for (name, new_name) in names.iter().zip(&new_names) {
        std::fs::rename(run_dir.join(name), run_dir.join(new_name))?;
    }
    Ok(new_names)
}

fn unix_seconds() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// Refuses a resume's run directory at once when it cannot be written: the checkpoint goes
/// through a temporary file beside the old one, which would fail only after an iteration had
/// trained.
pub(super) fn check_writable(run_dir: &Path) -> Result<(), LearnerError> {
    let probe = run_dir.join(format!(".write-check-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .and_then(|()| std::fs::remove_file(&probe))
        .map_err(|source| LearnerError::RunDir {
            path: run_dir.to_owned(),
            source,
        })
}

/// A resume given flags that change settings (`--total-steps` to extend a run, or another
/// `--seed`): the run's config.toml is rewritten to what this session runs with, as its
/// checkpoints record it, and each change is logged with its earlier value; so the directory
/// always says how its latest part was trained. The run directory's own path, given as
/// `--resume` however the user spells it, is not a change.
pub(super) fn record_resumed_config(
    run_dir: &Path,
    config: &ValidConfig,
) -> Result<(), LearnerError> {
    let path = run_dir.join(crate::config::CONFIG_FILE_NAME);
    let err = |source| LearnerError::RunDir {
        path: run_dir.to_owned(),
        source,
    };
    let earlier = std::fs::read_to_string(&path).map_err(err)?;
    let now = config.to_toml_string()?;
    let changes = changed_settings(&earlier, &now);
    if changes.is_empty() {
        return Ok(());
    }
    tracing::warn!(
        changed = changes.join("; "),
        "resuming with settings other than the run's config.toml: it is rewritten to this session's"
    );
    let tmp = path.with_extension("toml.tmp");
    std::fs::write(&tmp, now)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .map_err(err)
}

/// The settings that differ between two config.toml texts, as `table.key: old → new` (`—` for
/// one that is absent), in key order; `run.run_dir` is left out.
fn changed_settings(earlier: &str, now: &str) -> Vec<String> {
    fn flatten(text: &str) -> std::collections::BTreeMap<String, String> {
        let mut settings = std::collections::BTreeMap::new();
        let Ok(table) = text.parse::<toml::Table>() else {
            return settings;
        };
        for (name, value) in table {
            match value {
                toml::Value::Table(inner) => {
                    for (key, value) in inner {
                        settings.insert(format!("{name}.{key}"), value.to_string());
                    }
                }
                value => {
                    settings.insert(name, value.to_string());
                }
            }
        }
        settings.remove("run.run_dir");
        settings
    }
    let (earlier, now) = (flatten(earlier), flatten(now));
    let mut keys: Vec<&String> = earlier.keys().chain(now.keys()).collect();
    keys.sort_unstable();
    keys.dedup();
    keys.into_iter()
        .filter(|key| earlier.get(*key) != now.get(*key))
        .map(|key| {
            let shown = |v: Option<&String>| v.map_or("—".to_owned(), Clone::clone);
            format!(
                "{key}: {} → {}",
                shown(earlier.get(key)),
                shown(now.get(key))
            )
        })
        .collect()
}

#[cfg(test)]
mod resumed_config_tests {
    use super::*;

    /// Only real changes are reported, each with both values; the run directory's spelling
    /// and comments are not changes.
    #[test]
    fn changed_settings_name_each_change() {
        let earlier = "# header\n[run]\nseed = 1\ntotal_steps = 2000000\nrun_dir = \"runs/a\"\n\n[ppo]\nepochs = 10\n";
        let same = "# other header\n[run]\nseed = 1\ntotal_steps = 2000000\nrun_dir = \"./runs/a\"\n\n[ppo]\nepochs = 10\n";
        assert!(changed_settings(earlier, same).is_empty());
        let extended = "[run]\nseed = 7\ntotal_steps = 4000000\nrun_dir = \"runs/a\"\n\n[ppo]\nepochs = 10\ntarget_kl = 0.02\n";
        assert_eq!(
            changed_settings(earlier, extended),
            [
                "ppo.target_kl: — → 0.02",
                "run.seed: 1 → 7",
                "run.total_steps: 2000000 → 4000000"
            ]
        );
    }

    /// A resume with a changed setting rewrites config.toml to the session's config; one
    /// without leaves the file byte for byte.
    #[test]
    fn a_resume_records_what_it_runs_with() {
        let dir = tempfile::tempdir().unwrap();
        let config = crate::config::Config::resolve(None, None, &Default::default())
            .unwrap()
            .with_run_location("a".into(), dir.path().to_owned())
            .unwrap();
        let path = dir.path().join(crate::config::CONFIG_FILE_NAME);
        let written = config.to_toml_string().unwrap();
        std::fs::write(&path, &written).unwrap();
        record_resumed_config(dir.path(), &config).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), written);

        let mut overrides = crate::config::Overrides::default();
        overrides.run.total_steps = Some(4_000_000);
        let extended = crate::config::Config::resolve(None, None, &overrides)
            .unwrap()
            .with_run_location("a".into(), dir.path().to_owned())
            .unwrap();
        record_resumed_config(dir.path(), &extended).unwrap();
        let now = std::fs::read_to_string(&path).unwrap();
        assert_eq!(now, extended.to_toml_string().unwrap());
        assert!(now.contains("total_steps = 4000000"), "{now}");
    }
}

#[cfg(test)]
mod prepare_run_dir_tests {
    use super::*;
    use crate::config::CONFIG_FILE_NAME;

    fn config(seed: u64) -> ValidConfig {
        let mut overrides = crate::config::Overrides::default();
        overrides.run.run_id = Some("run-1".into());
        overrides.run.seed = Some(seed);
        crate::config::Config::resolve(None, None, &overrides).unwrap()
    }

    /// What an earlier run with seed 1 left before its first checkpoint.
    fn earlier_run(dir: &Path) {
        std::fs::create_dir_all(dir).unwrap();
        let toml = config(1).to_toml_string().unwrap();
        std::fs::write(dir.join(CONFIG_FILE_NAME), toml).unwrap();
        std::fs::write(dir.join(METRICS_FILE), "{\"iteration\":0}\n").unwrap();
    }

    fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap()
            .map(|entry| {
                let entry = entry.unwrap();
                let name = entry.file_name().to_string_lossy().into_owned();
                (name, std::fs::read(entry.path()).unwrap_or_default())
            })
            .collect();
        files.sort();
        files
    }

    /// A fresh start into an earlier run's directory without a checkpoint is refused, naming
    /// the files and the way out, and leaves every file as it was.
    #[test]
    fn a_fresh_start_refuses_an_earlier_runs_files() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("run");
        earlier_run(&run_dir);
        let before = contents(&run_dir);
        let error = prepare_run_dir(&run_dir, &config(5), EarlierRunFiles::Refuse).unwrap_err();
        assert!(
            matches!(&error, LearnerError::RunFilesExist { found, .. } if found == &[CONFIG_FILE_NAME, METRICS_FILE]),
            "{error:?}"
        );
        let text = error.to_string();
        assert!(
            text.contains("already holds files of an earlier run (config.toml, metrics.jsonl)"),
            "{text}"
        );
        assert!(text.contains(&run_dir.display().to_string()), "{text}");
        assert!(text.contains("another --run-dir"), "{text}");
        assert_eq!(contents(&run_dir), before);
    }

    /// Each of the files a run writes refuses a fresh start on its own.
    #[test]
    fn each_run_file_refuses_a_fresh_start() {
        let events = format!("{}/events.out.tfevents.1700000000.host", tensorboard::DIR);
        let cases: [(&str, &str); 6] = [
            (METRICS_FILE, "{\"iteration\":0"),
            (BEST_CHECKPOINT_FILE, "weights"),
            ("checkpoint.safetensors.tmp", "weights"),
            ("checkpoint-best.safetensors.tmp", "weights"),
            (&events, "event"),
            (CHECKPOINT_FILE, "weights"),
        ];
        for (name, text) in cases {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join(name);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, text).unwrap();
            let error =
                prepare_run_dir(dir.path(), &config(5), EarlierRunFiles::Refuse).unwrap_err();
            let shown = name.split('/').next().unwrap();
            match &error {
                LearnerError::RunFilesExist { found, .. } => assert_eq!(found, &[shown], "{name}"),
                LearnerError::RunExists { .. } => assert_eq!(name, CHECKPOINT_FILE),
                other => panic!("{name}: {other:?}"),
            }
            assert_eq!(std::fs::read_to_string(&path).unwrap(), text, "{name}");
        }
    }

    /// A checkpoint refuses a fresh start even where earlier files would be set aside: that
    /// run is to be resumed, as the message says.
    #[test]
    fn a_checkpoint_is_never_set_aside() {
        let dir = tempfile::tempdir().unwrap();
        earlier_run(dir.path());
        std::fs::write(dir.path().join(CHECKPOINT_FILE), "weights").unwrap();
        let before = contents(dir.path());
        let error = prepare_run_dir(dir.path(), &config(5), EarlierRunFiles::SetAside).unwrap_err();
        assert!(matches!(error, LearnerError::RunExists { .. }), "{error:?}");
        assert!(error.to_string().contains("--resume"), "{error}");
        assert_eq!(contents(dir.path()), before);
    }

    /// Files that are not the run's own do not stand in the way, nor do run files with nothing
    /// to lose (an empty metrics.jsonl, a config.toml alone, an empty tensorboard folder); a
    /// missing directory is created.
    #[test]
    fn other_files_and_empty_ones_do_not_refuse_a_start() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("run");
        prepare_run_dir(&run_dir, &config(5), EarlierRunFiles::Refuse).unwrap();
        let toml = config(5).to_toml_string().unwrap();
        assert_eq!(
            std::fs::read_to_string(run_dir.join(CONFIG_FILE_NAME)).unwrap(),
            toml
        );

        std::fs::write(run_dir.join("notes.txt"), "my notes").unwrap();
        std::fs::write(run_dir.join("ppo.key"), "secret").unwrap();
        std::fs::write(run_dir.join(format!("{METRICS_FILE}.stale-1")), "{}\n").unwrap();
        std::fs::write(run_dir.join(METRICS_FILE), "").unwrap();
        std::fs::create_dir(run_dir.join(tensorboard::DIR)).unwrap();
        let before = contents(&run_dir);
        prepare_run_dir(&run_dir, &config(5), EarlierRunFiles::Refuse).unwrap();
        assert_eq!(contents(&run_dir), before);

        // The config.toml of a start that never trained (a bad key file, say) is replaced by
        // the corrected command's; beside metrics of the earlier run it refuses, as above.
        std::fs::write(run_dir.join(CONFIG_FILE_NAME), "[run]\nseed = 1\n").unwrap();
        prepare_run_dir(&run_dir, &config(5), EarlierRunFiles::Refuse).unwrap();
        assert_eq!(
            std::fs::read_to_string(run_dir.join(CONFIG_FILE_NAME)).unwrap(),
            toml
        );
    }

    /// Under `--auto-resume` an earlier run's files are renamed with one suffix, never over
    /// files set aside before, and the run starts with its own config.
    #[test]
    fn auto_resume_sets_earlier_files_aside() {
        let dir = tempfile::tempdir().unwrap();
        earlier_run(dir.path());
        let events = dir
            .path()
            .join(tensorboard::DIR)
            .join("events.out.tfevents.1.host");
        std::fs::create_dir(events.parent().unwrap()).unwrap();
        std::fs::write(&events, "event").unwrap();
        let found = earlier_run_files(dir.path(), &config(5).to_toml_string().unwrap()).unwrap();
        assert_eq!(found, [CONFIG_FILE_NAME, METRICS_FILE, tensorboard::DIR]);
        std::fs::write(dir.path().join("metrics.jsonl.stale-100"), "kept").unwrap();
        let moved = set_aside(dir.path(), &found, 100).unwrap();
        assert_eq!(
            moved,
            [
                "config.toml.stale-100-2",
                "metrics.jsonl.stale-100-2",
                "tensorboard.stale-100-2"
            ]
        );
        let read = |name: &str| std::fs::read_to_string(dir.path().join(name)).unwrap();
        assert_eq!(read("metrics.jsonl.stale-100"), "kept");
        assert_eq!(read("metrics.jsonl.stale-100-2"), "{\"iteration\":0}\n");
        assert_eq!(
            read("config.toml.stale-100-2"),
            config(1).to_toml_string().unwrap()
        );
        assert_eq!(
            read("tensorboard.stale-100-2/events.out.tfevents.1.host"),
            "event"
        );

        earlier_run(dir.path());
        prepare_run_dir(dir.path(), &config(5), EarlierRunFiles::SetAside).unwrap();
        assert_eq!(read(CONFIG_FILE_NAME), config(5).to_toml_string().unwrap());
        assert!(!dir.path().join(METRICS_FILE).exists());
        let stale: Vec<String> = contents(dir.path())
            .into_iter()
            .map(|(name, _)| name)
            .filter(|name| name.starts_with("metrics.jsonl.stale-"))
            .collect();
        assert_eq!(stale.len(), 3, "{stale:?}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::services::RunNames;

    /// Every environment's default run id is a valid one, also at the longest time and pid
    /// (Linux's pid limit is 2^22); only the name is cut, and only where it must be.
    #[test]
    fn default_run_ids_are_valid_for_every_environment() {
        for env in EnvId::ALL {
            let id = run_id_of(env, 9_999_999_999, 4_194_304);
            assert!(RunNames::new(&id).is_ok(), "{id}");
            assert!(id.ends_with("-9999999999-4194304"), "{id}");
            let name = id.trim_end_matches("-9999999999-4194304");
            assert!(env.name().starts_with(name) && !name.is_empty(), "{id}");
            let short = run_id_of(env, 1, 2);
            assert_eq!(short, format!("{}-1-2", env.name()));
        }
        assert_eq!(
            run_id_of(EnvId::InvertedDoublePendulum, 1_798_155_935, 7284),
            "inverted-double-pendu-1798155935-7284"
        );
    }
}
