//! A chapter's raw data, committed beside it: per run `<env>/<setting>/seed-<seed>.csv` (the
//! series, [`Series::csv`]) and `seed-<seed>.run.json` (where it trained, from what config and
//! in which sessions). The chapter is computed from these files alone, whether the run
//! directories are there or not, so `learner study --aggregate-only` on a clean checkout writes
//! every committed chapter again byte for byte.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::provenance::Session;
use super::series::Series;
use super::state::field_differences;
use super::{Assets, RunSpec, StudyError};
use learner::config::{Config, Preset, ValidConfig};

/// What a run's sidecar records beside its series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The run directory it was trained in, as the study named it.
    pub run_dir: String,
    /// [`config_fingerprint`] of the config it trained with.
    pub config: String,
    /// Its training sessions, oldest first.
    pub sessions: Vec<Session>,
}

/// One run's raw data, read back.
#[derive(Debug, Clone, PartialEq)]
pub struct RawRun {
    pub series: Series,
    pub record: RunRecord,
}

/// The files of one run's raw data: the CSV and its sidecar.
fn paths(assets: &Assets, run: &RunSpec) -> (PathBuf, PathBuf) {
    let csv = assets.raw(run.env, &run.setting_name, run.seed);
    let record = csv.with_extension("run.json");
    (csv, record)
}

/// A stable name of what `config` trains: FNV-1a (64 bits) of the fields in which it differs
/// from the `study` preset (as sorted `table.key = value` lines), without the run's names (id
/// and directory), which differ between sessions and between grids that share runs. A field
/// added later with its default leaves every fingerprint as it was; any value that changes,
/// in the grid or in the preset, gives another, so raw data of a setting since changed is
/// refused rather than reported under the new setting.
pub fn config_fingerprint(config: &ValidConfig) -> String {
    // A config that validated serializes; should it not, no difference is listed, which still
    // fingerprints consistently.
    let lines: Vec<String> = field_differences(config.config(), &Config::preset(Preset::Study))
        .unwrap_or_default()
        .into_iter()
        .map(|(field, value, _)| {
            let value = value.map_or("unset".to_string(), |v| v.to_string());
            format!("{field} = {value}")
        })
        .collect();
    let hash = lines
        .join("\n")
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325_u64, |hash, byte| {
            (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3)
        });
    format!("fnv1a64:{hash:016x}")
}

impl RawRun {
    /// The raw data of the finished run `run`, read from its directory.
    pub fn from_run_dir(run: &RunSpec) -> Result<Self, StudyError> {
        Ok(Self {
            series: Series::read(&run.dir)?,
            record: RunRecord {
                run_dir: run.dir.display().to_string(),
                config: config_fingerprint(&run.config),
                sessions: Session::read_all(&run.dir),
            },
        })
    }

    /// Writes both files; returns their paths.
    pub fn write(
        &self,
        assets: &Assets,
        run: &RunSpec,
    ) -> Result<[(PathBuf, Vec<u8>); 2], StudyError> {
        let (csv, record) = paths(assets, run);
        let mut json = serde_json::to_string_pretty(&self.record).map_err(|e| StudyError::Io {
            path: record.clone(),
            source: std::io::Error::other(e),
        })?;
        json.push('\n');
        Ok([
            (csv, self.series.csv().into_bytes()),
            (record, json.into_bytes()),
        ])
    }

    /// The committed raw data of `run`, if both its files are there; refused when it was
    /// trained with another config than the grid now gives the run.
    pub fn read(assets: &Assets, run: &RunSpec) -> Result<Option<Self>, StudyError> {
        let (csv, record_path) = paths(assets, run);
        let Some(text) = read_if_there(&csv)? else {
            return Ok(None);
        };
        let Some(record) = read_if_there(&record_path)? else {
            return Ok(None);
        };
        let record: RunRecord = serde_json::from_str(&record).map_err(|e| StudyError::RawData {
            path: record_path.clone(),
            why: e.to_string(),
        })?;
        let expected = config_fingerprint(&run.config);
        if record.config != expected {
            return Err(StudyError::RawData {
                path: record_path,
                why: format!(
                    "trained with another config ({}) than the grid gives {} ({expected}): move the raw files away, or restore the setting",
                    record.config,
                    run.name()
                ),
            });
        }
        let series = Series::from_csv(&text, &csv)?;
        Ok(Some(Self { series, record }))
    }
}

fn read_if_there(path: &Path) -> Result<Option<String>, StudyError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(StudyError::Io {
            path: path.to_path_buf(),
            source,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(change: impl FnOnce(&mut Config)) -> String {
        let mut config = Config::preset(Preset::Study);
        change(&mut config);
        config_fingerprint(&config.validate().unwrap())
    }

    /// The fingerprint names the values, not the run: another id or directory keeps it,
    /// another value of any field changes it, and two changes give neither one's.
    #[test]
    fn the_fingerprint_follows_the_values_that_differ_from_the_preset() {
        let preset = with(|_| {});
        assert_eq!(with(|c| c.run.run_id = Some("x".into())), preset);
        assert_eq!(with(|c| c.run.run_dir = Some("/r/x".into())), preset);
        let clip = with(|c| c.ppo.clip = 0.1);
        let seed = with(|c| c.run.seed = 7);
        let both = with(|c| {
            c.ppo.clip = 0.1;
            c.run.seed = 7;
        });
        for other in [&clip, &seed, &both] {
            assert_ne!(other, &preset);
        }
        assert_ne!(clip, seed);
        assert_ne!(both, clip);
        assert_eq!(
            with(|c| c.ppo.clip = 0.1),
            clip,
            "the same config, the same name"
        );
        assert!(
            preset.starts_with("fnv1a64:") && preset.len() == 24,
            "{preset}"
        );
    }
}
