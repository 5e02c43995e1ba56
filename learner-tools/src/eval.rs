//! `learner eval`: runs a run's latest checkpoint, or the best evaluation's, with the
//! deterministic policy in one env in this process, no actors, and reports each episode's return
//! and length; the episodes are those of the evaluations during training
//! ([`learner::train::evaluation`]). With `--render` it films the first episode
//! ([`crate::render`]).

use crate::render::{self, Snapshot};
use learner::config::{Config, ConfigError, Overrides, CONFIG_FILE_NAME};
use learner::train::checkpoint::{self, CheckpointError};
pub use learner::train::evaluation::EpisodeOutcome;
use learner::train::evaluation::{mean, DeterministicPolicy, EvalSummary};
use protocol::EnvId;
use std::fmt;
use std::path::PathBuf;
use thiserror::Error;

/// Which of a run's checkpoints `learner eval` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CheckpointChoice {
    /// The latest, `checkpoint.safetensors`.
    Latest,
    /// The version of the best evaluation during training, `checkpoint-best.safetensors`.
    Best,
}

impl CheckpointChoice {
    /// The checkpoint's file name in a run directory.
    pub fn file_name(self) -> &'static str {
        match self {
            Self::Latest => learner::train::CHECKPOINT_FILE,
            Self::Best => learner::train::BEST_CHECKPOINT_FILE,
        }
    }
}

/// Arguments of `learner eval`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct EvalArgs {
    /// The run directory whose checkpoint is evaluated.
    pub run_dir: PathBuf,
    /// Which checkpoint: the latest, or the best evaluation's (runs with eval_every).
    #[arg(long, value_enum, default_value_t = CheckpointChoice::Latest)]
    pub checkpoint: CheckpointChoice,
    /// Episodes to run.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub episodes: u32,
    /// Seed of the episodes' initial states; the seed a run's log gives at the start repeats
    /// its evaluations during training.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write a film strip of the first episode to this PNG file.
    #[arg(long, value_name = "FILE.png")]
    pub render: Option<PathBuf>,
    /// Frames of the film strip, evenly spaced over the episode.
    #[arg(long, default_value_t = 8, requires = "render",
          value_parser = clap::value_parser!(u32).range(2..=crate::render::MAX_FRAMES as i64))]
    pub frames: u32,
}

/// Why a run could not be evaluated; each message names the file at fault.
#[derive(Debug, Error)]
pub enum EvalError {
    /// The run directory does not exist.
    #[error("run directory {0} does not exist")]
    NoRunDir(PathBuf),
    /// The run directory names something that is not a directory.
    #[error(
        "{0} is not a run directory (it is a file): give the directory the run was trained in"
    )]
    NotADirectory(PathBuf),
    /// The film strip would be PNG data under another format's name.
    #[error("cannot render to {0}: the film strip is a PNG, so the file name must end in .png")]
    RenderFormat(PathBuf),
    /// The run's config.toml is missing, unreadable or invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The checkpoint is missing, truncated, or of another layout than the config's.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The checkpoint is sound but of another network than the run's config.toml describes:
    /// the two files are of different runs.
    #[error(
        "checkpoint {path} holds a network for {holds}, but {config} describes one for \
         {expected}: the two files are of different runs (or config.toml was edited); evaluate \
         the run directory the checkpoint was trained in"
    )]
    OtherRunsCheckpoint {
        path: PathBuf,
        holds: String,
        config: PathBuf,
        expected: String,
    },
    /// The checkpoint's parameters loaded but the policy could not run on them.
    #[error("checkpoint {path}: the policy cannot run: {source}")]
    Model {
        path: PathBuf,
        source: candle_core::Error,
    },
    /// The film strip could not be written.
    #[error("cannot write the rendering {path}: {source}")]
    Render {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What `learner eval` found.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    pub run_dir: PathBuf,
    /// The checkpoint file evaluated.
    pub checkpoint: PathBuf,
    pub env: EnvId,
    /// The checkpoint's policy version and training steps, so a report says what it measured.
    pub policy_version: u64,
    pub global_step: u64,
    pub seed: u64,
    pub episodes: Vec<EpisodeOutcome>,
    /// Where the film strip of the first episode was written.
    pub render: Option<PathBuf>,
}

impl EvalReport {
    pub fn mean_return(&self) -> f64 {
        EvalSummary::of(&self.episodes).mean
    }

    /// Population standard deviation of the returns (NumPy's default, as SB3 reports it).
    pub fn std_return(&self) -> f64 {
        EvalSummary::of(&self.episodes).std
    }

    pub fn mean_length(&self) -> f64 {
        mean(self.episodes.iter().map(|e| f64::from(e.length)))
    }
}

impl fmt::Display for EvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ({}): policy version {}, {} training steps; deterministic policy, seed {}",
            self.checkpoint.display(),
            self.env.name(),
            self.policy_version,
            self.global_step,
            self.seed
        )?;
        for (i, e) in self.episodes.iter().enumerate() {
            writeln!(
                f,
                "episode {:>3}: return {:>9.2}  length {:>4}",
                i + 1,
                e.episode_return,
                e.length
            )?;
        }
        writeln!(
            f,
            "mean return {:.2} ± {:.2} (std) over {} episodes, mean length {:.1}",
            self.mean_return(),
            self.std_return(),
            self.episodes.len(),
            self.mean_length()
        )?;
        if let Some(path) = &self.render {
            writeln!(f, "film strip of episode 1: {}", path.display())?;
        }
        Ok(())
    }
}

/// Evaluates the checkpoint `args` names in `args.run_dir`, with the config it was trained with.
pub fn run(args: &EvalArgs) -> Result<EvalReport, EvalError> {
    let run_dir = &args.run_dir;
    if !run_dir.exists() {
        return Err(EvalError::NoRunDir(run_dir.clone()));
    }
    if !run_dir.is_dir() {
        return Err(EvalError::NotADirectory(run_dir.clone()));
    }
    if let Some(path) = &args.render {
        let png = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !png {
            return Err(EvalError::RenderFormat(path.clone()));
        }
    }
    let config = Config::resolve(
        None,
        Some(&run_dir.join(CONFIG_FILE_NAME)),
        &Overrides::default(),
    )?;
    let env_id = config.run().env;
    let ppo = config.ppo();
    let layout = ppo.param_layout(env_id);
    let checkpoint_path = run_dir.join(args.checkpoint.file_name());
    let (tensors, stats) =
        checkpoint::load(&checkpoint_path, &layout).map_err(|error| match error {
            // The resume's advice (pass the run's own flags) does not apply: eval takes none.
            CheckpointError::Mismatch {
                path,
                holds,
                expected,
            } => EvalError::OtherRunsCheckpoint {
                path,
                holds: checkpoint::describe(&holds),
                config: run_dir.join(CONFIG_FILE_NAME),
                expected: checkpoint::describe(&expected),
            },
            other => EvalError::Checkpoint(other),
        })?;
    let model_error = |source| EvalError::Model {
        path: checkpoint_path.clone(),
        source,
    };
    let policy = DeterministicPolicy::new(env_id, &layout, &tensors, &stats.obs, ppo)
        .map_err(model_error)?;
    let mut film = Vec::new();
    let episodes = policy
        .run(args.seed, args.episodes, |episode, env, outcome| {
            if episode == 0 && args.render.is_some() {
                film.push(Snapshot {
                    step: outcome.length,
                    episode_return: outcome.episode_return,
                    segments: env.segments(),
                });
            }
        })
        .map_err(model_error)?;
    if let Some(path) = &args.render {
        let image = render::film_strip(env_id, &film, args.frames as usize);
        render::write_png(path, &image).map_err(|source| EvalError::Render {
            path: path.clone(),
            source,
        })?;
    }
    Ok(EvalReport {
        run_dir: run_dir.clone(),
        checkpoint: checkpoint_path,
        env: env_id,
        policy_version: stats.policy_version,
        global_step: stats.global_step,
        seed: args.seed,
        episodes,
        render: args.render.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::eval::CheckpointChoice;
    use candle_core::{Device, Tensor};
    use learner::config::Preset;
    use learner::train::checkpoint::CheckpointStats;
    use model::normalize::RunningMeanStd;
    use protocol::ParamLayout;

    fn args(run_dir: PathBuf) -> EvalArgs {
        EvalArgs {
            run_dir,
            checkpoint: CheckpointChoice::Latest,
            episodes: 1,
            seed: 0,
            render: None,
            frames: 8,
        }
    }

    /// A run directory with the study preset's config on the pendulum, and a checkpoint of
    /// zero parameters for `hidden` (not necessarily the config's layout).
    fn run_dir(hidden: &[usize]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let config = Config::preset(Preset::Study).validate().unwrap();
        let toml = config.to_toml_string().unwrap();
        std::fs::write(dir.path().join(CONFIG_FILE_NAME), toml).unwrap();
        let env = config.run().env;
        let layout = ParamLayout::new(env.obs_dim(), env.act_dim(), hidden);
        let params: Vec<Tensor> = layout
            .specs()
            .iter()
            .map(|s| {
                Tensor::zeros(s.shape.as_slice(), candle_core::DType::F32, &Device::Cpu).unwrap()
            })
            .collect();
        let stats = CheckpointStats {
            obs: RunningMeanStd::new(env.obs_dim()),
            reward_var: 1.0,
            policy_version: 3,
            global_step: 4096,
            resume_state: Vec::new(),
            actor_snapshots: Vec::new(),
            eval: None,
        };
        let path = dir.path().join(learner::train::CHECKPOINT_FILE);
        checkpoint::save(&path, &layout, &params, &stats).unwrap();
        dir
    }

    /// A missing run directory is an error naming it, not a panic.
    #[test]
    fn missing_run_dir_is_named() {
        let missing = PathBuf::from("/nonexistent/run-dir-for-eval");
        let error = run(&args(missing.clone())).unwrap_err();
        assert!(
            matches!(&error, EvalError::NoRunDir(p) if *p == missing),
            "{error:?}"
        );
        assert!(error.to_string().contains("/nonexistent/run-dir-for-eval"));
    }

    /// A run directory without a config names the config file.
    #[test]
    fn missing_config_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let error = run(&args(dir.path().to_owned())).unwrap_err();
        assert!(matches!(error, EvalError::Config(_)), "{error:?}");
        assert!(error.to_string().contains(CONFIG_FILE_NAME), "{error}");
    }

    /// A missing, truncated or other-layout checkpoint is a one-line error naming the file;
    /// the other layout's names the config it disagrees with and gives no resume advice.
    #[test]
    fn bad_checkpoints_are_named() {
        let dir = run_dir(&[8]);
        let path = dir.path().join(learner::train::CHECKPOINT_FILE);
        let other_layout = run(&args(dir.path().to_owned())).unwrap_err();
        assert!(
            matches!(other_layout, EvalError::OtherRunsCheckpoint { .. }),
            "{other_layout:?}"
        );
        let message = other_layout.to_string();
        assert!(
            message.contains("hidden sizes [8]")
                && message.contains("hidden sizes [64, 64]")
                && message.contains(CONFIG_FILE_NAME)
                && !message.contains("resume"),
            "{message}"
        );
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let truncated = run(&args(dir.path().to_owned())).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        let missing = run(&args(dir.path().to_owned())).unwrap_err();
        let mut messages = vec![message];
        for error in [truncated, missing] {
            assert!(matches!(error, EvalError::Checkpoint(_)), "{error:?}");
            messages.push(error.to_string());
        }
        for message in messages {
            assert!(message.contains(&path.display().to_string()), "{message}");
            assert!(!message.contains('\n'), "{message}");
        }
    }

    /// A file given as the run directory, and a film strip under a name other than .png, are
    /// refused before anything runs, each naming the path.
    #[test]
    fn a_file_as_run_dir_and_a_non_png_strip_are_refused() {
        let dir = run_dir(&Config::preset(Preset::Study).ppo.hidden_sizes);
        let file = dir.path().join(learner::train::CHECKPOINT_FILE);
        let not_a_dir = run(&args(file.clone())).unwrap_err();
        assert!(
            matches!(not_a_dir, EvalError::NotADirectory(_)),
            "{not_a_dir:?}"
        );
        let mut eval_args = args(dir.path().to_owned());
        let jpg = dir.path().join("strip.jpg");
        eval_args.render = Some(jpg.clone());
        let message = run(&eval_args).unwrap_err().to_string();
        assert!(
            message.contains("strip.jpg") && message.contains(".png"),
            "{message}"
        );
        assert!(!jpg.exists());
    }

    /// `--checkpoint best` evaluates the best evaluation's file, and names it when it is missing.
    #[test]
    fn best_checkpoint_is_evaluated_by_name() {
        let dir = run_dir(&Config::preset(Preset::Study).ppo.hidden_sizes);
        let latest = dir.path().join(learner::train::CHECKPOINT_FILE);
        let best = dir.path().join(learner::train::BEST_CHECKPOINT_FILE);
        let mut eval_args = args(dir.path().to_owned());
        eval_args.checkpoint = CheckpointChoice::Best;
        let missing = run(&eval_args).unwrap_err();
        assert!(matches!(missing, EvalError::Checkpoint(_)), "{missing:?}");
        assert!(missing.to_string().contains(&best.display().to_string()));
        std::fs::rename(&latest, &best).unwrap();
        let report = run(&eval_args).unwrap();
        assert_eq!(report.checkpoint, best);
        assert!(report
            .to_string()
            .contains(learner::train::BEST_CHECKPOINT_FILE));
    }

    /// A checkpoint of the config's layout evaluates: a full pendulum episode (1000 steps, never
    /// terminated), and a film strip when asked.
    #[test]
    fn evaluates_a_matching_checkpoint() {
        let dir = run_dir(&Config::preset(Preset::Study).ppo.hidden_sizes);
        let png = dir.path().join("strip.png");
        let mut eval_args = args(dir.path().to_owned());
        eval_args.episodes = 2;
        eval_args.render = Some(png.clone());
        let report = run(&eval_args).unwrap();
        assert_eq!(report.episodes.len(), 2);
        assert!(report.episodes.iter().all(|e| e.length == 1000));
        assert_eq!((report.policy_version, report.global_step), (3, 4096));
        assert!(report.std_return().is_finite());
        let png = std::fs::read(png).unwrap();
        assert_eq!(png[1..4], *b"PNG");
    }
}
