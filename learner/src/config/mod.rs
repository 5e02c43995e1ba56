//! The configuration of a training run: what it is made of, where each value comes from, and
//! what is derived from it.
//!
//! A run's settings come in layers: a [`Preset`] (the study's Table 3.1, SB3's or CleanRL's
//! defaults), then an optional TOML file, then command-line flags, each layer an [`Overrides`]
//! in which only the given values replace the ones below ([`Config::resolve`]). The result is a
//! [`Config`] of one struct per concern ([`RunConfig`], [`PpoConfig`], [`SystemConfig`]).
//! [`Config::validate`] rejects nonsense with a message naming the field and its allowed range,
//! and computes the derived values once ([`Derived`]), giving a [`ValidConfig`], which writes
//! itself back as a complete TOML file ([`ValidConfig::to_toml_string`]).
//!
//! Other implementations give these hyperparameters other names, and sometimes give a name
//! another meaning (SB3's `batch_size` is the *minibatch* size). Their names are accepted as
//! aliases, and [`names`] lists the mapping, printed by `learner names` ([`print_names`]).
//!
//! Three quantities can be given in either of two ways: T as `steps_per_actor` or as
//! `samples_per_iteration` (N·T), M as `minibatch_size` or as `num_minibatches`, and the initial
//! action spread as `init_action_variance` or as `init_log_std`. A layer that gives either
//! member of such a pair replaces the whole pair of the layers below it, so `--n-steps 512`
//! over the study's `samples_per_iteration = 2048` means T = 512, not a conflict.
//!
//! Limits that can be switched off (`value_clip`, `max_grad_norm`, `target_kl`) take a number
//! or `"off"`, in TOML and on the command line.
//!
//! Each setting is written once, in the table of `settings.rs`: its field, doc line, TOML key,
//! flag, aliases, range check and names all come from its entry (`macros.rs` says how).
//!
//! - `settings`: the table; `macros`: what an entry turns into.
//! - `choices`: the values of the settings that pick one of several ways, and [`Preset`].
//! - `presets`: the values each preset stands for, and the run and system defaults.
//! - `rules`: the range checks of single settings; `validate`: the checks across settings and
//!   the derived values.
//! - `number_or_off`: limits that can be switched off; `names`: `learner names`.

use std::io;
use std::path::{Path, PathBuf};

use protocol::ParamLayout;
use serde::{Deserialize, Serialize};

mod choices;
#[cfg(test)]
mod fuzz_tests;
mod macros;
mod names;
mod number_or_off;
mod presets;
mod rules;
mod settings;
#[cfg(test)]
mod snapshots;
#[cfg(test)]
pub(crate) mod test_support;
#[cfg(test)]
mod tests;
mod validate;

pub use choices::{
    AdvantageKind, AdvantageNormScope, AdvantageStd, LogFormat, LogStdMode, Objective, Preset,
    Progress, UpdateBackend, ValueClipStyle, ValueLoss,
};
pub use names::{names, print_names, NameRow};
pub use number_or_off::parse_number_or_off;
pub use settings::{
    PpoConfig, PpoOverrides, RunConfig, RunOverrides, SystemConfig, SystemOverrides,
};

/// Name of the file in a run directory that holds the run's resolved config.
pub const CONFIG_FILE_NAME: &str = "config.toml";

/// Largest integer a TOML file can hold; a config that could not be written back is rejected.
const TOML_INT_MAX: u64 = i64::MAX as u64;

/// A whole configuration as given, before validation; `Default` is the study preset.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Config {
    /// The `[run]` table.
    pub run: RunConfig,
    /// The `[ppo]` table.
    pub ppo: PpoConfig,
    /// The `[system]` table.
    pub system: SystemConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self::preset(Preset::default())
    }
}

/// Values of one layer above the preset (a TOML file or the command line); `None` keeps the value below.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Overrides {
    /// Overrides of the `[run]` table.
    pub run: RunOverrides,
    /// Overrides of the `[ppo]` table.
    pub ppo: PpoOverrides,
    /// Overrides of the `[system]` table.
    pub system: SystemOverrides,
}

/// A config file: the layer's values, and optionally the preset they are layered on.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ConfigFile {
    preset: Option<Preset>,
    run: RunOverrides,
    ppo: PpoOverrides,
    system: SystemOverrides,
}

impl ConfigFile {
    fn read(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::parse(&text, path)
    }

    /// Parses `text`; `path` only names the file in errors.
    fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|error| ConfigError::Parse {
            path: path.to_path_buf(),
            error,
        })
    }

    fn into_parts(self) -> (Option<Preset>, Overrides) {
        (
            self.preset,
            Overrides {
                run: self.run,
                ppo: self.ppo,
                system: self.system,
            },
        )
    }
}

/// Why a configuration was refused. Messages name the field as `table.key`, the way the TOML file
/// spells it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file could not be read.
    #[error("cannot read config file {}: {error}", path.display())]
    Read { path: PathBuf, error: io::Error },
    /// The config file is not TOML, or has a key or value this config does not know; the toml
    /// crate's message gives line and column.
    #[error("{}: {error}", path.display())]
    Parse {
        path: PathBuf,
        error: toml::de::Error,
    },
    /// A value outside what makes sense for its field.
    #[error("{field} = {value} is out of range: must be {allowed}")]
    OutOfRange {
        field: &'static str,
        value: String,
        allowed: String,
    },
    /// Both members of an either-or pair were given in the same layer.
    #[error("{first} and {second} are both given: give only one of them")]
    Conflict {
        first: &'static str,
        second: &'static str,
    },
    /// Neither member of an either-or pair was given.
    #[error("neither {first} nor {second} is given: give one of them")]
    Missing {
        first: &'static str,
        second: &'static str,
    },
    /// Two fields that describe the same quantity give different values.
    #[error("{field} = {value} disagrees with {other}")]
    Disagree {
        field: &'static str,
        value: String,
        other: String,
    },
    /// The config could not be written as TOML.
    #[error("cannot write the config as TOML: {0}")]
    Serialize(#[from] toml::ser::Error),
    /// `--auto-resume` cannot find the run it would continue.
    #[error("--auto-resume needs a fixed run directory: give --run-dir or --run-id")]
    AutoResumeWithoutRunDir,
}

impl PpoConfig {
    /// The networks these settings describe on `env`.
    pub fn param_layout(&self, env: protocol::EnvId) -> ParamLayout {
        ParamLayout::new(env.obs_dim(), env.act_dim(), &self.hidden_sizes)
            .with_activation(self.activation)
            .with_state_dependent_noise(self.state_dependent_noise)
    }
}

/// Values computed from a [`Config`] once, at validation, so every part of the run uses the same.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    /// T: environment steps each actor runs per iteration.
    pub steps_per_actor: usize,
    /// N·T: samples one iteration trains on.
    pub batch_size: usize,
    /// M: samples per gradient step; it divides N·T, so every minibatch is full.
    pub minibatch_size: usize,
    /// N·T / M: gradient steps per epoch.
    pub num_minibatches: usize,
    /// The policy's initial log-std, from `init_action_variance` or `init_log_std`.
    pub init_log_std: f64,
    /// Iterations until `total_steps` is reached: ⌈total_steps / N·T⌉.
    pub iterations: u64,
}

/// A [`Config`] that passed [`Config::validate`], with its [`Derived`] values. Only validation
/// makes one, so holding one means the values are consistent.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidConfig {
    config: Config,
    derived: Derived,
}

impl ValidConfig {
    /// The configuration as given.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The `[run]` table.
    pub fn run(&self) -> &RunConfig {
        &self.config.run
    }

    /// The `[ppo]` table.
    pub fn ppo(&self) -> &PpoConfig {
        &self.config.ppo
    }

    /// The networks this run trains on its environment.
    pub fn param_layout(&self) -> ParamLayout {
        self.config.ppo.param_layout(self.config.run.env)
    }

    /// The `[system]` table.
    pub fn system(&self) -> &SystemConfig {
        &self.config.system
    }

    /// The values computed at validation.
    pub fn derived(&self) -> &Derived {
        &self.derived
    }

    /// Gives the config back for changes, which then need validating again.
    pub fn into_config(self) -> Config {
        self.config
    }

    /// The same config with the run's name and directory chosen, as the caller does when none was given.
    pub fn with_run_location(
        self,
        run_id: String,
        run_dir: PathBuf,
    ) -> Result<ValidConfig, ConfigError> {
        let mut config = self.config;
        config.run.run_id = Some(run_id);
        config.run.run_dir = Some(run_dir);
        config.validate()
    }

    /// The config as a complete TOML file that `--config` reads back into the same config; the
    /// derived values are written as comments for the reader.
    pub fn to_toml_string(&self) -> Result<String, ConfigError> {
        let d = &self.derived;
        let header = format!(
            "# Resolved config of a learner run; `learner --config FILE` reads it back.\n\
             # Derived at validation: T = {} steps per actor, N·T = {} samples per iteration,\n\
             # M = {} per minibatch, {} minibatches per epoch, initial log-std {}, {} iterations.\n\n",
            d.steps_per_actor, d.batch_size, d.minibatch_size, d.num_minibatches, d.init_log_std, d.iterations,
        );
        Ok(header + &toml::to_string(&self.config)?)
    }
}

impl Config {
    /// The config `preset` stands for on the default environment, with the default run and
    /// system settings.
    pub fn preset(preset: Preset) -> Self {
        Self::preset_on(preset, RunConfig::default().env)
    }

    /// The config `preset` stands for on `env`.
    pub fn preset_on(preset: Preset, env: protocol::EnvId) -> Self {
        Self {
            run: RunConfig {
                env,
                ..RunConfig::default()
            },
            ppo: PpoConfig::preset(preset, env),
            system: SystemConfig::preset(preset, env),
        }
    }

    /// Layers the preset, the file and the command line, in that order, and validates the result.
    ///
    /// `preset` is the command line's; without one the file's `preset` key is used, and without
    /// that [`Preset::Study`].
    pub fn resolve(
        preset: Option<Preset>,
        file: Option<&Path>,
        overrides: &Overrides,
    ) -> Result<ValidConfig, ConfigError> {
        let (file_preset, file_overrides) = match file {
            Some(path) => ConfigFile::read(path)?.into_parts(),
            None => (None, Overrides::default()),
        };
        // The zoo's preset depends on the environment, which the command line or the file names.
        let env = overrides
            .run
            .env
            .or(file_overrides.run.env)
            .unwrap_or(RunConfig::default().env);
        let mut config = Config::preset_on(preset.or(file_preset).unwrap_or_default(), env);
        config.apply(&file_overrides);
        config.apply(overrides);
        config.validate()
    }

    /// Replaces the values `overrides` gives; for an either-or pair, a layer giving either member
    /// replaces both.
    pub fn apply(&mut self, overrides: &Overrides) {
        self.run.apply(&overrides.run);
        self.ppo.apply(&overrides.ppo);
        self.system.apply(&overrides.system);
    }

    /// Checks every field and computes the derived values.
    pub fn validate(self) -> Result<ValidConfig, ConfigError> {
        self.run.check()?;
        self.ppo.check()?;
        self.system.check()?;
        let derived = self.derive()?;
        Ok(ValidConfig {
            config: self,
            derived,
        })
    }
}
