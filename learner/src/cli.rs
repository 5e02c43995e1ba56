//! The `learner` command line.
//!
//! `learner [TRAIN FLAGS]` trains; the subcommands `names`, `bench` and `eval` do the rest. The
//! train flags are the config's fields in kebab-case (`ppo.minibatch_size` is `--minibatch-size`),
//! with SB3's and CleanRL's names as aliases (`--batch-size`, `--n-steps`, `--clip-range`). Every
//! one is optional: only the flags given override the preset and the config file
//! ([`TrainArgs::overrides`], layered by [`Config::resolve`]). Enum values are spelled as in
//! TOML (`--objective kl-penalty`); limits take a number or `off`; switches take an optional
//! `true`/`false` (`--anneal-lr` alone means true).

use std::path::PathBuf;

use clap::builder::{PossibleValuesParser, TypedValueParser};
use clap::{Args, Parser, Subcommand};
use protocol::EnvId;

use crate::config::{
    parse_number_or_off, AdvantageKind, AdvantageNormScope, Config, ConfigError, LogFormat,
    LogStdMode, Objective, Overrides, PpoOverrides, Preset, Progress, RunOverrides,
    SystemOverrides, ValidConfig, ValueLoss, CONFIG_FILE_NAME,
};

/// A limit's value on the command line; `None` is `off`. Named so that clap does not read
/// `Option<Option<f64>>` as a flag whose value may be left out.
type NumberOrOff = Option<f64>;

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
    Bench(BenchArgs),
    /// Run a trained policy without exploration noise and report its returns.
    Eval(EvalArgs),
}

/// Arguments of `learner bench`.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct BenchArgs {
    /// Print the results as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Run each measurement briefly, for a smoke test.
    #[arg(long)]
    pub quick: bool,
}

/// Arguments of `learner eval`.
#[derive(Debug, Clone, PartialEq, Args)]
pub struct EvalArgs {
    /// The run directory whose latest checkpoint is evaluated.
    pub run_dir: PathBuf,
    /// Episodes to run.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub episodes: u32,
    /// Seed of the episodes' initial states.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write a film strip of the first episode to this PNG file.
    #[arg(long, value_name = "FILE.png")]
    pub render: Option<PathBuf>,
    /// Frames of the film strip, evenly spaced over the episode.
    #[arg(long, default_value_t = 8, requires = "render",
          value_parser = clap::value_parser!(u32).range(2..=crate::tools::render::MAX_FRAMES as i64))]
    pub frames: u32,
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
    #[arg(long, value_name = "RUN_DIR", conflicts_with = "config")]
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
    pub run: RunFlags,
    /// The `[ppo]` settings.
    #[command(flatten, next_help_heading = "PPO")]
    pub ppo: PpoFlags,
    /// The `[system]` settings.
    #[command(flatten, next_help_heading = "System")]
    pub system: SystemFlags,
}

/// Flags of the `[run]` table.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct RunFlags {
    /// Environment to train on.
    #[arg(long, visible_alias = "env-id", value_parser = env_parser())]
    pub env: Option<EnvId>,
    /// Seed every random choice of the run derives from.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Budget of environment steps over all actors.
    #[arg(long, visible_alias = "total-timesteps")]
    pub total_steps: Option<u64>,
    /// Name of the run and prefix of its services [default: generated].
    #[arg(long)]
    pub run_id: Option<String>,
    /// Directory of the run's config, logs and checkpoints [default: derived from the run id].
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
}

/// Flags of the `[ppo]` table.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct PpoFlags {
    /// T: env steps per actor per iteration (instead of --samples-per-iteration).
    #[arg(long, visible_aliases = ["n-steps", "num-steps"])]
    pub steps_per_actor: Option<usize>,
    /// N·T: samples per iteration over all actors, the study's N; T = this / actors.
    #[arg(long)]
    pub samples_per_iteration: Option<usize>,
    /// K: passes over each iteration's samples.
    #[arg(long, visible_aliases = ["n-epochs", "update-epochs"])]
    pub epochs: Option<usize>,
    /// M: samples per gradient step (SB3's --batch-size; instead of --num-minibatches).
    #[arg(long, visible_alias = "batch-size")]
    pub minibatch_size: Option<usize>,
    /// Gradient steps per epoch (CleanRL); M = N·T / this.
    #[arg(long)]
    pub num_minibatches: Option<usize>,
    /// Adam step size of both networks.
    #[arg(long, visible_alias = "lr")]
    pub learning_rate: Option<f64>,
    /// Decay the learning rate linearly to 0 over the run.
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub anneal_lr: Option<bool>,
    /// γ: discount.
    #[arg(long)]
    pub gamma: Option<f64>,
    /// λ: GAE's bias/variance trade-off.
    #[arg(long)]
    pub gae_lambda: Option<f64>,
    /// Advantage estimator.
    #[arg(long, value_enum)]
    pub advantage: Option<AdvantageKind>,
    /// Surrogate objective.
    #[arg(long, value_enum)]
    pub objective: Option<Objective>,
    /// ε: clip range of the probability ratio.
    #[arg(long, visible_aliases = ["clip-range", "clip-coef"])]
    pub clip: Option<f64>,
    /// d_targ: the KL the penalty's β adapts towards (kl-penalty).
    #[arg(long)]
    pub kl_target: Option<f64>,
    /// β₀: initial KL penalty coefficient (kl-penalty).
    #[arg(long)]
    pub kl_beta_init: Option<f64>,
    /// Value loss.
    #[arg(long, value_enum)]
    pub value_loss: Option<ValueLoss>,
    /// δ: where the Huber loss turns linear.
    #[arg(long)]
    pub huber_delta: Option<f64>,
    /// Clip V's change from the rollout's values to ± this, or off.
    #[arg(long, visible_alias = "clip-range-vf", value_parser = parse_number_or_off, value_name = "NUMBER|off")]
    pub value_clip: Option<NumberOrOff>,
    /// c1: weight of the value loss.
    #[arg(long)]
    pub vf_coef: Option<f64>,
    /// c2: weight of the entropy bonus.
    #[arg(long)]
    pub ent_coef: Option<f64>,
    /// Clip the global gradient norm to this, or off.
    #[arg(long, value_parser = parse_number_or_off, value_name = "NUMBER|off")]
    pub max_grad_norm: Option<NumberOrOff>,
    /// Adam's epsilon.
    #[arg(long)]
    pub adam_eps: Option<f64>,
    /// Adam's first-moment decay β1.
    #[arg(long)]
    pub adam_beta1: Option<f64>,
    /// Adam's second-moment decay β2.
    #[arg(long)]
    pub adam_beta2: Option<f64>,
    /// Normalize advantages to zero mean and unit variance.
    #[arg(long, visible_alias = "norm-adv", num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub normalize_advantage: Option<bool>,
    /// Normalize advantages per minibatch or per batch.
    #[arg(long, value_enum)]
    pub advantage_norm_scope: Option<AdvantageNormScope>,
    /// Added to the advantage std before dividing (the study's numeric stability).
    #[arg(long)]
    pub advantage_norm_eps: Option<f64>,
    /// Hidden layer widths of the policy and value MLPs, comma-separated.
    #[arg(long, value_delimiter = ',', value_name = "WIDTHS")]
    pub hidden_sizes: Option<Vec<usize>>,
    /// Tanh on the policy mean output.
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub tanh_mean: Option<bool>,
    /// Learned or fixed log-std.
    #[arg(long, value_enum)]
    pub log_std_mode: Option<LogStdMode>,
    /// The study's σ: initial action variance, std = sqrt(σ) (instead of --init-log-std).
    #[arg(long)]
    pub init_action_variance: Option<f64>,
    /// Initial log of the action std (instead of --init-action-variance).
    #[arg(long, visible_alias = "log-std-init")]
    pub init_log_std: Option<f64>,
    /// Orthogonal init: gain √2 hidden, 0.01 policy head, 1 value head.
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub ortho_init: Option<bool>,
    /// Normalize observations by the learner's running statistics.
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub normalize_obs: Option<bool>,
    /// Scale rewards by the running std of the discounted return.
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub normalize_reward: Option<bool>,
    /// Clip normalized observations to ± this.
    #[arg(long, visible_alias = "clip-obs")]
    pub obs_clip: Option<f64>,
    /// Clip normalized rewards to ± this.
    #[arg(long, visible_alias = "clip-reward")]
    pub reward_clip: Option<f64>,
    /// Added to running variances before the square root.
    #[arg(long)]
    pub norm_eps: Option<f64>,
    /// Stop an iteration's epochs once approx_kl exceeds this, or off.
    #[arg(long, value_parser = parse_number_or_off, value_name = "NUMBER|off")]
    pub target_kl: Option<NumberOrOff>,
}

/// Flags of the `[system]` table.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct SystemFlags {
    /// N: actor processes, each with its own simulator.
    #[arg(long, visible_aliases = ["n-envs", "num-envs"])]
    pub actors: Option<usize>,
    /// Wait for actors started elsewhere instead of spawning them.
    #[arg(long, num_args = 0..=1, default_missing_value = "true", value_name = "BOOL")]
    pub external: Option<bool>,
    /// Iterations between checkpoints; 0 writes one only at the end.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Format of the log lines.
    #[arg(long, value_enum)]
    pub log_format: Option<LogFormat>,
    /// When to draw a progress bar.
    #[arg(long, value_enum)]
    pub progress: Option<Progress>,
    /// Seconds without a batch before an actor counts as hung.
    #[arg(long)]
    pub batch_timeout_s: Option<f64>,
    /// Restarts of failed actors before the run gives up.
    #[arg(long)]
    pub max_actor_restarts: Option<u32>,
    /// Threads of the learner's tensor work; 0 = automatic (RAYON_NUM_THREADS if set, else 1).
    #[arg(long)]
    pub learner_threads: Option<usize>,
}

/// Accepts exactly the environment names, so clap lists them when given another.
fn env_parser() -> impl TypedValueParser<Value = EnvId> {
    PossibleValuesParser::new(EnvId::ALL.map(EnvId::name))
        .map(|name| EnvId::from_name(&name).expect("the parser admits only EnvId names"))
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
            run: self.run.overrides(),
            ppo: self.ppo.overrides(),
            system: self.system.overrides(),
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

impl RunFlags {
    fn overrides(&self) -> RunOverrides {
        RunOverrides {
            env: self.env,
            seed: self.seed,
            total_steps: self.total_steps,
            run_id: self.run_id.clone(),
            run_dir: self.run_dir.clone(),
        }
    }
}

impl PpoFlags {
    fn overrides(&self) -> PpoOverrides {
        PpoOverrides {
            steps_per_actor: self.steps_per_actor,
            samples_per_iteration: self.samples_per_iteration,
            epochs: self.epochs,
            minibatch_size: self.minibatch_size,
            num_minibatches: self.num_minibatches,
            learning_rate: self.learning_rate,
            anneal_lr: self.anneal_lr,
            gamma: self.gamma,
            gae_lambda: self.gae_lambda,
            advantage: self.advantage,
            objective: self.objective,
            clip: self.clip,
            kl_target: self.kl_target,
            kl_beta_init: self.kl_beta_init,
            value_loss: self.value_loss,
            huber_delta: self.huber_delta,
            value_clip: self.value_clip,
            vf_coef: self.vf_coef,
            ent_coef: self.ent_coef,
            max_grad_norm: self.max_grad_norm,
            adam_eps: self.adam_eps,
            adam_beta1: self.adam_beta1,
            adam_beta2: self.adam_beta2,
            normalize_advantage: self.normalize_advantage,
            advantage_norm_scope: self.advantage_norm_scope,
            advantage_norm_eps: self.advantage_norm_eps,
            hidden_sizes: self.hidden_sizes.clone(),
            tanh_mean: self.tanh_mean,
            log_std_mode: self.log_std_mode,
            init_action_variance: self.init_action_variance,
            init_log_std: self.init_log_std,
            ortho_init: self.ortho_init,
            normalize_obs: self.normalize_obs,
            normalize_reward: self.normalize_reward,
            obs_clip: self.obs_clip,
            reward_clip: self.reward_clip,
            norm_eps: self.norm_eps,
            target_kl: self.target_kl,
        }
    }
}

impl SystemFlags {
    fn overrides(&self) -> SystemOverrides {
        SystemOverrides {
            actors: self.actors,
            external: self.external,
            checkpoint_every: self.checkpoint_every,
            log_format: self.log_format,
            progress: self.progress,
            batch_timeout_s: self.batch_timeout_s,
            max_actor_restarts: self.max_actor_restarts,
            learner_threads: self.learner_threads,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::names;
    use crate::config::test_support::*;
    use clap::error::ErrorKind;
    use clap::CommandFactory;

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

    /// The subcommands and their arguments parse.
    #[test]
    fn subcommands_parse() {
        assert_eq!(parse(&["names"]).command, Some(Command::Names));
        assert_eq!(
            parse(&["bench", "--json", "--quick"]).command,
            Some(Command::Bench(BenchArgs {
                json: true,
                quick: true
            }))
        );
        assert_eq!(
            parse(&["bench"]).command,
            Some(Command::Bench(BenchArgs {
                json: false,
                quick: false
            }))
        );
        let eval = parse(&["eval", "runs/a", "--episodes", "5"]).command;
        assert_eq!(
            eval,
            Some(Command::Eval(EvalArgs {
                run_dir: "runs/a".into(),
                episodes: 5,
                seed: 0,
                render: None,
                frames: 8
            }))
        );
        assert_eq!(
            parse(&["eval", "runs/a"]).command,
            Some(Command::Eval(EvalArgs {
                run_dir: "runs/a".into(),
                episodes: 10,
                seed: 0,
                render: None,
                frames: 8
            }))
        );
        assert_eq!(
            parse(&["eval", "runs/a", "--seed", "3", "--render", "a.png", "--frames", "4"]).command,
            Some(Command::Eval(EvalArgs {
                run_dir: "runs/a".into(),
                episodes: 10,
                seed: 3,
                render: Some("a.png".into()),
                frames: 4
            }))
        );
        assert_eq!(
            parse_error(&["eval", "runs/a", "--frames", "4"]).kind(),
            ErrorKind::MissingRequiredArgument
        );
        assert_eq!(
            parse_error(&["eval", "runs/a", "--episodes", "0"]).kind(),
            ErrorKind::ValueValidation
        );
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
        for preset in [Preset::Study, Preset::Sb3, Preset::CleanRl] {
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
        let tables: Vec<_> = [Preset::Study, Preset::Sb3, Preset::CleanRl]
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
