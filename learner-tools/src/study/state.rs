//! Where each run of a grid stands, read from its directory: finished (skipped), interrupted
//! (resumed from its checkpoint) or not started (trained from scratch). A run with no
//! checkpoint whose raw data is committed beside the chapter is finished too (`study::standing`
//! decides that, as it knows where the chapter is).

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::series::{Series, SeriesError};
use learner::config::{Config, ConfigError, Overrides, ValidConfig, CONFIG_FILE_NAME};
use learner::train::checkpoint::{self, CheckpointError};
use learner::train::CHECKPOINT_FILE;

/// Why a run directory cannot be continued.
#[derive(Debug, Error)]
pub enum StateError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Series(#[from] SeriesError),
    /// The run was trained with another config than the grid now gives it.
    #[error("{} was trained with another config than the grid gives it ({differences}): move the run directory away to retrain it, or restore the setting", path.display())]
    ConfigChanged { path: PathBuf, differences: String },
    /// The checkpoint has spent the budget but the metrics do not reach it.
    #[error("{}: the checkpoint is at step {checkpoint} but metrics.jsonl ends at step {metrics}: the metrics are incomplete; move the run directory away to retrain it", path.display())]
    MetricsBehind {
        path: PathBuf,
        checkpoint: u64,
        metrics: u64,
    },
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    /// No checkpoint: trained from scratch (what a run without one wrote is discarded).
    Fresh,
    /// A checkpoint short of the budget: resumed from it.
    Interrupted { step: u64 },
    /// The checkpoint and the metrics reach the budget.
    Finished { step: u64 },
    /// No checkpoint, but the raw data committed beside the chapter reaches the budget with the
    /// config the grid gives the run: skipped, the chapter reads the raw data.
    Committed { step: u64 },
}

/// Where the run in `dir` stands, for `expected`, the config the grid gives it.
///
/// The checkpoint decides, since a resume starts from it and the evaluation reads it; the
/// metrics must reach it too, as the chapter is computed from them. The budget is reached at
/// the first iteration whose step count is at least `run.total_steps`.
pub fn classify(dir: &Path, expected: &ValidConfig) -> Result<RunState, StateError> {
    let checkpoint_path = dir.join(CHECKPOINT_FILE);
    if !checkpoint_path.exists() {
        return Ok(RunState::Fresh);
    }
    let stored = Config::resolve(
        None,
        Some(&dir.join(CONFIG_FILE_NAME)),
        &Overrides::default(),
    )?;
    let differences = differences(&stored, expected)?;
    if !differences.is_empty() {
        return Err(StateError::ConfigChanged {
            path: dir.join(CONFIG_FILE_NAME),
            differences: differences.join(", "),
        });
    }
    let layout = stored.param_layout();
    let (_, stats) = checkpoint::load(&checkpoint_path, &layout)?;
    let step = stats.global_step;
    let total = expected.run().total_steps;
    if step < total {
        return Ok(RunState::Interrupted { step });
    }
    let metrics = Series::read(dir)?.steps();
    if metrics < step {
        return Err(StateError::MetricsBehind {
            path: dir.to_path_buf(),
            checkpoint: step,
            metrics,
        });
    }
    Ok(RunState::Finished { step })
}

/// The fields in which two configs differ, as `table.key (run value, grid value)`; the run's
/// names do not count (each session of a study run names its own).
fn differences(stored: &ValidConfig, expected: &ValidConfig) -> Result<Vec<String>, ConfigError> {
    let show = |v: Option<&toml::Value>| v.map_or("unset".to_string(), toml::Value::to_string);
    Ok(field_differences(stored.config(), expected.config())?
        .into_iter()
        .map(|(field, a, b)| {
            format!(
                "{field}: {} in the run, {} in the grid",
                show(a.as_ref()),
                show(b.as_ref())
            )
        })
        .collect())
}

/// A field two configs disagree on: `table.key`, and its value in each (none where unset).
pub(crate) type FieldDifference = (String, Option<toml::Value>, Option<toml::Value>);

/// Every `table.key` whose value differs between `a` and `b`, sorted, with both values; the
/// run's names (id and directory) do not count.
pub(crate) fn field_differences(
    a: &Config,
    b: &Config,
) -> Result<Vec<FieldDifference>, ConfigError> {
    let table = |config: &Config| -> Result<toml::Table, ConfigError> {
        let mut config = config.clone();
        config.run.run_id = None;
        config.run.run_dir = None;
        Ok(toml::Table::try_from(&config)?)
    };
    let (a, b) = (table(a)?, table(b)?);
    let section = |t: &toml::Table, name: &str| {
        t.get(name)
            .and_then(toml::Value::as_table)
            .cloned()
            .unwrap_or_default()
    };
    let mut found = Vec::new();
    let names: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for name in names {
        let (ours, theirs) = (section(&a, name), section(&b, name));
        let keys: std::collections::BTreeSet<&String> = ours.keys().chain(theirs.keys()).collect();
        for key in keys {
            if ours.get(key) != theirs.get(key) {
                found.push((
                    format!("{name}.{key}"),
                    ours.get(key).cloned(),
                    theirs.get(key).cloned(),
                ));
            }
        }
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::tests::{fabricate_run, pendulum_config};

    /// No directory, or one with metrics but no checkpoint, is fresh; a checkpoint short of
    /// the budget is interrupted; one at the budget with the metrics there is finished.
    #[test]
    fn runs_are_classified_by_checkpoint_and_metrics() {
        let root = tempfile::tempdir().unwrap();
        let config = pendulum_config(8192, 1);
        let missing = root.path().join("missing");
        assert_eq!(classify(&missing, &config).unwrap(), RunState::Fresh);
        let no_checkpoint = fabricate_run(&root.path().join("a"), &config, None, 4);
        assert_eq!(classify(&no_checkpoint, &config).unwrap(), RunState::Fresh);
        let halfway = fabricate_run(&root.path().join("b"), &config, Some(4096), 3);
        assert_eq!(
            classify(&halfway, &config).unwrap(),
            RunState::Interrupted { step: 4096 }
        );
        let done = fabricate_run(&root.path().join("c"), &config, Some(8192), 4);
        assert_eq!(
            classify(&done, &config).unwrap(),
            RunState::Finished { step: 8192 }
        );
    }

    /// A finished checkpoint whose metrics stop short is refused, not skipped or retrained.
    #[test]
    fn metrics_behind_the_checkpoint_are_refused() {
        let root = tempfile::tempdir().unwrap();
        let config = pendulum_config(8192, 1);
        let dir = fabricate_run(&root.path().join("a"), &config, Some(8192), 2);
        let error = classify(&dir, &config).unwrap_err();
        assert!(
            matches!(
                error,
                StateError::MetricsBehind {
                    checkpoint: 8192,
                    metrics: 4096,
                    ..
                }
            ),
            "{error}"
        );
    }

    /// A run trained with another config is refused with the differing fields named; its
    /// names (run id, directory) do not count.
    #[test]
    fn a_changed_setting_is_refused() {
        let root = tempfile::tempdir().unwrap();
        let config = pendulum_config(8192, 1);
        let dir = fabricate_run(&root.path().join("a"), &config, Some(4096), 2);
        let mut renamed = config.clone().into_config();
        renamed.run.run_id = Some("other".into());
        renamed.run.run_dir = Some("elsewhere".into());
        assert_eq!(
            classify(&dir, &renamed.validate().unwrap()).unwrap(),
            RunState::Interrupted { step: 4096 }
        );
        let mut changed = config.into_config();
        changed.ppo.clip = 0.3;
        let error = classify(&dir, &changed.validate().unwrap()).unwrap_err();
        let message = error.to_string();
        assert!(
            matches!(error, StateError::ConfigChanged { .. }),
            "{message}"
        );
        assert!(
            message.contains("ppo.clip: 0.2 in the run, 0.3 in the grid"),
            "{message}"
        );
    }
}
