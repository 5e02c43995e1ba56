//! The `learner` command line.
//!
//! `learner [TRAIN FLAGS]` trains; `learner names` prints the names map, and the tools'
//! subcommands (`bench`, `eval`, `plot`, `study`, `trajectory`) hand their arguments, untouched,
//! to the `learner-tools` binary beside this one, which parses and runs them.
//!
//! The train flags are the config's fields in kebab-case (`ppo.minibatch_size` is
//! `--minibatch-size`), with SB3's and CleanRL's names as aliases (`--batch-size`, `--n-steps`,
//! `--clip-range`). Every one is optional: only the flags given override the preset and the config file
//! ([`TrainArgs::overrides`], layered by [`Config::resolve`]). Enum values are spelled as in
//! TOML (`--objective kl-penalty`); limits take a number or `off`; switches take an optional
//! `true`/`false` (`--anneal-lr` alone means true).
//!
//! The train flags of the settings are the config's override structs themselves ([`RunOverrides`],
//! [`PpoOverrides`], [`SystemOverrides`], made by the config's settings table), so a flag and its
//! TOML key cannot drift apart; this module adds the flags that are not settings (`--config`,
//! `--resume`, ...) and the subcommands.

use std::ffi::OsString;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::config::{
    Config, ConfigError, LogFormat, Overrides, PpoOverrides, Preset, RunOverrides, SystemOverrides,
    ValidConfig, CONFIG_FILE_NAME,
};

/// The `learner` binary's arguments.
#[derive(Debug, Parser)]
#[command(
    name = "learner",
    version,
    about = "Trains a PPO policy with actor processes over shared memory.",
    long_about = "Trains a PPO policy with actor processes over shared memory.\n\n\
                  Settings are layered: --preset, then --config FILE, then the flags below. \
                  `learner names` shows how each setting is called in the PPO paper, SB3 and CleanRL.",
    args_conflicts_with_subcommands = true,
    allow_negative_numbers = true
)]
pub struct Cli {
    /// What to do instead of training.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// How to train, when no subcommand is given.
    #[command(flatten)]
    pub train: TrainArgs,
}

/// The subcommands; without one, `learner` trains.
#[derive(Debug, Clone, PartialEq, Subcommand)]
pub enum Command {
    /// Print each setting's name here, in the PPO paper, in SB3 and in CleanRL, and its meaning.
    Names,
    /// Measure environment and update throughput.
    #[command(disable_help_flag = true)]
    Bench(ToolArgs),
    /// Run a trained policy without exploration noise and report its returns.
    #[command(disable_help_flag = true)]
    Eval(ToolArgs),
    /// Draw learning curves of run directories: the mean over seeds with a min–max band.
    #[command(disable_help_flag = true)]
    Plot(ToolArgs),
    /// Train a grid of settings × environments × seeds (resumably) and write its results chapter.
    #[command(disable_help_flag = true)]
    Study(ToolArgs),
    /// Run an environment open-loop from a forced state; one JSON line per step.
    #[command(disable_help_flag = true)]
    Trajectory(ToolArgs),
}

impl Command {
    /// The tool's name and its arguments as given, for a subcommand that `learner-tools` runs;
    /// `None` for the ones this binary runs itself.
    pub fn tool(&self) -> Option<(&'static str, &[OsString])> {
        match self {
            Self::Names => None,
            Self::Bench(a) => Some(("bench", &a.args)),
            Self::Eval(a) => Some(("eval", &a.args)),
            Self::Plot(a) => Some(("plot", &a.args)),
            Self::Study(a) => Some(("study", &a.args)),
            Self::Trajectory(a) => Some(("trajectory", &a.args)),
        }
    }
}

/// A tool's arguments, untouched: `learner-tools` parses them (and answers their `--help`), so
/// the training binary links none of the tools' code.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct ToolArgs {
    /// The tool's arguments; `learner TOOL --help` lists them.
    #[arg(
        trailing_var_arg = true,
        allow_hyphen_values = true,
        value_name = "ARGS"
    )]
    pub args: Vec<OsString>,
}

/// The train flags.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct TrainArgs {
    /// TOML file layered over the preset; a run directory's config.toml gives that run's config.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Hyperparameters to start from [default: study, or the config file's `preset`].
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Continue the run in RUN_DIR from its latest checkpoint, with its config.toml as the config file.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["config", "run_dir", "preset"])]
    pub resume: Option<PathBuf>,
    /// Continue the run in the run directory (--run-dir, or runs/RUN_ID) if it holds a
    /// checkpoint, else start it: for service units that restart a crashed learner.
    #[arg(long, conflicts_with = "resume")]
    pub auto_resume: bool,
    /// Train at most N iterations in this session, then checkpoint and exit 0; continue later
    /// with `--resume RUN_DIR` (for time-limited job slots).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub stop_after_iterations: Option<u64>,
    /// Log JSON lines (the same as --log-format json).
    #[arg(long, conflicts_with = "log_format")]
    pub log_json: bool,
    /// The `[run]` settings.
    #[command(flatten, next_help_heading = "Run")]
    pub run: RunOverrides,
    /// The `[ppo]` settings.
    #[command(flatten, next_help_heading = "PPO")]
    pub ppo: PpoOverrides,
    /// The `[system]` settings.
    #[command(flatten, next_help_heading = "System")]
    pub system: SystemOverrides,
}

impl TrainArgs {
    /// The config file to layer: `--config`, or the config.toml of the run being resumed.
    pub fn config_file(&self) -> Option<PathBuf> {
        self.config.clone().or_else(|| {
            self.resume
                .as_ref()
                .map(|run_dir| run_dir.join(CONFIG_FILE_NAME))
        })
    }

    /// The values the flags give, for [`Config::resolve`].
    pub fn overrides(&self) -> Overrides {
        let mut overrides = Overrides {
            run: self.run.clone(),
            ppo: self.ppo.clone(),
            system: self.system.clone(),
        };
        if self.log_json {
            overrides.system.log_format = Some(LogFormat::Json);
        }
        overrides
    }

    /// The preset, the config file and these flags, layered and validated.
    pub fn resolve(&self) -> Result<ValidConfig, ConfigError> {
        Config::resolve(
            self.preset,
            self.config_file().as_deref(),
            &self.overrides(),
        )
    }

    /// The config and the run directory to resume: `--resume`, or with `--auto-resume` the run
    /// directory the config names when it holds a checkpoint (the config then layers on that
    /// run's config.toml, as `--resume` does).
    pub fn resolve_run(&self) -> Result<(ValidConfig, Option<PathBuf>), ConfigError> {
        let config = self.resolve()?;
        if !self.auto_resume {
            return Ok((config, self.resume.clone()));
        }
        let run_dir = crate::train::configured_run_dir(&config)
            .ok_or(ConfigError::AutoResumeWithoutRunDir)?;
        if !run_dir.join(crate::train::CHECKPOINT_FILE).exists() {
            return Ok((config, None));
        }
        let resumed = Self {
            resume: Some(run_dir.clone()),
            auto_resume: false,
            ..self.clone()
        };
        Ok((resumed.resolve()?, Some(run_dir)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::test_support::*;
    use crate::config::{names, AdvantageKind, Objective, ValueLoss};
    use clap::error::ErrorKind;
    use clap::CommandFactory;
    use protocol::EnvId;

    fn parse(args: &[&str]) -> Cli {
        Cli::try_parse_from(std::iter::once("learner").chain(args.iter().copied())).unwrap()
    }

    fn train_overrides(args: &[String]) -> Overrides {
        let cli =
            Cli::try_parse_from(std::iter::once("learner".to_string()).chain(args.iter().cloned()))
                .unwrap_or_else(|error| panic!("{args:?}: {error}"));
        assert_eq!(cli.command, None);
        cli.train.overrides()
    }

    fn parse_error(args: &[&str]) -> clap::Error {
        Cli::try_parse_from(std::iter::once("learner").chain(args.iter().copied())).unwrap_err()
    }

    /// A TOML value as the command line spells it.
    fn flag_value(value: &toml::Value) -> String {
        match value {
            toml::Value::String(s) => s.clone(),
            toml::Value::Array(items) => items.iter().map(flag_value).collect::<Vec<_>>().join(","),
            other => other.to_string(),
        }
    }

    /// clap's own consistency checks pass (unique ids, aliases and conflicts that exist).
    #[test]
    fn command_is_consistent() {
        Cli::command().debug_assert();
    }

    /// Train flags work without a subcommand.
    #[test]
    fn bare_flags_train() {
        let cli = parse(&["--actors", "2", "--env", "ant"]);
        assert_eq!(cli.command, None);
        assert_eq!(cli.train.system.actors, Some(2));
        assert_eq!(cli.train.run.env, Some(EnvId::Ant));
        assert_eq!(parse(&[]).train, TrainArgs::default());
    }

    /// Each tool's arguments are kept as given, flags and `--help` included, for
    /// `learner-tools`; `names` is this binary's own.
    #[test]
    fn tool_subcommands_keep_their_arguments() {
        assert_eq!(parse(&["names"]).command, Some(Command::Names));
        assert_eq!(parse(&["names"]).command.unwrap().tool(), None);
        let cases: [(&[&str], &str); 5] = [
            (&["bench", "--json", "--quick"], "bench"),
            (&["eval", "runs/a", "--episodes", "5", "--help"], "eval"),
            (&["plot", "runs/a", "-o", "c.svg", "--x", "wall"], "plot"),
            (&["study", "studies/a.toml", "--aggregate-only"], "study"),
            (
                &["trajectory", "--env", "ant", "--state", "-0.1,0"],
                "trajectory",
            ),
        ];
        for (args, name) in cases {
            let command = parse(args).command.unwrap();
            let (tool, given) = command.tool().unwrap();
            let expected: Vec<OsString> = args[1..].iter().map(OsString::from).collect();
            assert_eq!((tool, given), (name, expected.as_slice()), "{args:?}");
        }
        let bare = parse(&["plot"]).command.unwrap();
        assert_eq!(bare.tool(), Some(("plot", &[][..])));
    }

    /// Train flags and a subcommand cannot be mixed.
    #[test]
    fn train_flags_conflict_with_subcommands() {
        let error = parse_error(&["--actors", "2", "names"]);
        assert!(
            matches!(
                error.kind(),
                ErrorKind::ArgumentConflict | ErrorKind::UnknownArgument
            ),
            "{error}"
        );
    }

    /// SB3's and CleanRL's spellings set this project's fields on the command line.
    #[test]
    fn cli_aliases_set_the_same_fields() {
        let cli = parse(&[
            "--n-steps",
            "256",
            "--batch-size",
            "128",
            "--clip-range",
            "0.1",
            "--lr",
            "1e-3",
            "--num-envs",
            "4",
        ]);
        let o = cli.train.overrides();
        assert_eq!(
            (o.ppo.steps_per_actor, o.ppo.minibatch_size, o.ppo.clip),
            (Some(256), Some(128), Some(0.1))
        );
        assert_eq!(
            (o.ppo.learning_rate, o.system.actors),
            (Some(1e-3), Some(4))
        );
        let o = parse(&["--num-minibatches", "8", "--log-std-init", "-0.5"])
            .train
            .overrides();
        assert_eq!(
            (o.ppo.num_minibatches, o.ppo.init_log_std),
            (Some(8), Some(-0.5))
        );
    }

    /// Every config field is a flag named in kebab-case: flags changing every value of one preset,
    /// applied over another, give exactly the changed values.
    #[test]
    fn every_field_is_a_flag() {
        for preset in [Preset::Study, Preset::Sb3, Preset::CleanRl, Preset::Zoo] {
            let changed = changed_table(preset);
            let args: Vec<String> = entries(&changed)
                .into_iter()
                .flat_map(|(_, key, value)| {
                    [format!("--{}", key.replace('_', "-")), flag_value(&value)]
                })
                .collect();
            let mut config = Config::preset(other_preset(preset));
            config.apply(&train_overrides(&args));
            assert_eq!(config_table(&config), changed, "{preset:?}");
        }
    }

    /// Every alias the names table lists is also a flag, and sets its field.
    #[test]
    fn every_listed_alias_is_a_flag() {
        let tables: Vec<_> = [Preset::Study, Preset::Sb3, Preset::CleanRl, Preset::Zoo]
            .map(changed_table)
            .into();
        for row in names().iter().filter(|row| !row.aliases.is_empty()) {
            let (section, key) = row.field.split_once('.').unwrap();
            let value = flag_value(
                tables
                    .iter()
                    .find_map(|table| table[section].get(key))
                    .unwrap(),
            );
            let by_name = train_overrides(&[format!("--{}", key.replace('_', "-")), value.clone()]);
            for alias in row.aliases {
                let by_alias =
                    train_overrides(&[format!("--{}", alias.replace('_', "-")), value.clone()]);
                assert_eq!(by_alias, by_name, "alias {alias}");
            }
        }
    }

    /// An unknown environment is refused with the allowed names listed.
    #[test]
    fn unknown_env_lists_the_allowed_ones() {
        let error = parse_error(&["--env", "foo"]);
        assert_eq!(error.kind(), ErrorKind::InvalidValue);
        let message = error.to_string();
        assert!(
            message.contains("pendulum-swingup") && message.contains("ant"),
            "{message}"
        );
    }

    /// Enum values use the TOML spellings, and others are refused with the allowed ones listed.
    #[test]
    fn enum_values_are_spelled_as_in_toml() {
        let o = parse(&[
            "--objective",
            "kl-penalty",
            "--advantage",
            "rewards-to-go",
            "--preset",
            "cleanrl",
        ]);
        assert_eq!(o.train.preset, Some(Preset::CleanRl));
        assert_eq!(o.train.ppo.objective, Some(Objective::KlPenalty));
        assert_eq!(o.train.ppo.advantage, Some(AdvantageKind::RewardsToGo));
        let message = parse_error(&["--objective", "kl_penalty"]).to_string();
        assert!(
            message.contains("clip") && message.contains("cpi") && message.contains("kl-penalty"),
            "{message}"
        );
    }

    /// `off` switches a limit off, a number sets it, anything else is refused.
    #[test]
    fn limits_take_a_number_or_off() {
        let o = parse(&["--max-grad-norm", "off", "--target-kl", "0.02"])
            .train
            .overrides();
        assert_eq!(
            (o.ppo.max_grad_norm, o.ppo.target_kl, o.ppo.value_clip),
            (Some(None), Some(Some(0.02)), None)
        );
        assert!(parse_error(&["--value-clip", "none"])
            .to_string()
            .contains("\"off\""));
    }

    /// A switch alone means true, and takes an explicit true or false.
    #[test]
    fn switches_take_an_optional_value() {
        let o = parse(&["--anneal-lr", "--external", "--normalize-obs", "false"])
            .train
            .overrides();
        assert_eq!(
            (o.ppo.anneal_lr, o.system.external, o.ppo.normalize_obs),
            (Some(true), Some(true), Some(false))
        );
    }

    /// --eval-every takes a step count from 1; 0, a negative or a fractional count is refused
    /// with a message saying what it takes.
    #[test]
    fn eval_every_takes_a_positive_step_count() {
        let system = parse(&["--eval-every", "20480", "--eval-episodes", "5"])
            .train
            .system;
        assert_eq!(
            (system.eval_every, system.eval_episodes),
            (Some(20480), Some(5))
        );
        for bad in ["0", "-5", "1e5"] {
            let message = parse_error(&["--eval-every", bad]).to_string();
            assert!(
                message.contains("--eval-every")
                    && message.contains("a whole number of env steps from 1"),
                "{message}"
            );
        }
    }

    /// --log-json means --log-format json, and the two cannot be mixed.
    #[test]
    fn log_json_selects_json_lines() {
        assert_eq!(
            parse(&["--log-json"]).train.overrides().system.log_format,
            Some(LogFormat::Json)
        );
        assert_eq!(
            parse_error(&["--log-json", "--log-format", "text"]).kind(),
            ErrorKind::ArgumentConflict
        );
    }

    /// Hidden sizes are a comma-separated list.
    #[test]
    fn hidden_sizes_are_a_comma_list() {
        assert_eq!(
            parse(&["--hidden-sizes", "128,64,32"])
                .train
                .ppo
                .hidden_sizes,
            Some(vec![128, 64, 32])
        );
    }

    /// --resume layers the run's config.toml and cannot be combined with --config.
    #[test]
    fn resume_uses_the_run_config() {
        let resume = parse(&["--resume", "runs/a"]).train;
        assert_eq!(
            resume.config_file(),
            Some(PathBuf::from("runs/a").join(CONFIG_FILE_NAME))
        );
        assert_eq!(
            parse_error(&["--resume", "runs/a", "--config", "b.toml"]).kind(),
            ErrorKind::ArgumentConflict
        );
    }

    /// The flags override the config file, which overrides the preset.
    #[test]
    fn flags_override_file_overrides_preset() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "preset = \"sb3\"\n[ppo]\nlearning_rate = 1e-3\ngamma = 0.9\n",
        )
        .unwrap();
        let args = parse(&[
            "--config",
            path.to_str().unwrap(),
            "--lr",
            "5e-4",
            "--actors",
            "4",
        ])
        .train;
        let valid = args.resolve().unwrap();
        assert_eq!((valid.ppo().learning_rate, valid.ppo().gamma), (5e-4, 0.9));
        assert_eq!(
            valid.ppo().value_loss,
            ValueLoss::Mse,
            "the file's preset is the base"
        );
        assert_eq!(valid.derived().batch_size, 4 * 2048);
    }

    /// T derives from --samples-per-iteration and --actors: 2048 / 2 = 1024.
    #[test]
    fn steps_per_actor_derives_from_flags() {
        let valid = parse(&["--samples-per-iteration", "2048", "--actors", "2"])
            .train
            .resolve()
            .unwrap();
        assert_eq!(valid.derived().steps_per_actor, 1024);
    }

    /// A flag value out of range is refused by validation with the field named.
    #[test]
    fn out_of_range_flag_names_the_field() {
        let error = parse(&["--lr", "-0.1"]).train.resolve().unwrap_err();
        assert_eq!(
            error.to_string(),
            "ppo.learning_rate = -0.1 is out of range: must be > 0 and finite"
        );
    }
}
