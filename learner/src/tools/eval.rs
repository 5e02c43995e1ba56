//! `learner eval`: runs a run's latest checkpoint with the deterministic policy (the Gaussian
//! mean; the env clips it to [−1, 1] as in training) in one env in this process, no actors, and
//! reports each episode's return and length. With `--render` it films the first episode
//! ([`crate::tools::render`]).

use crate::cli::EvalArgs;
use crate::config::{Config, ConfigError, Overrides, CONFIG_FILE_NAME};
use crate::tools::render::{self, Snapshot};
use crate::train::checkpoint::{self, CheckpointError};
use envs::Env;
use model::normalize::ObsNormalization;
use model::policy::{ActorCritic, PolicyRunner};
use protocol::{EnvId, ParamLayout};
use rng::Rng;
use std::fmt;
use std::path::PathBuf;
use thiserror::Error;

/// Why a run could not be evaluated; each message names the file at fault.
#[derive(Debug, Error)]
pub enum EvalError {
    /// The run directory does not exist (or is not a directory).
    #[error("run directory {0} does not exist")]
    NoRunDir(PathBuf),
    /// The run's config.toml is missing, unreadable or invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The checkpoint is missing, truncated, or of another layout than the config's.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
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

/// One evaluated episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeOutcome {
    /// Undiscounted sum of the raw rewards.
    pub episode_return: f64,
    pub length: u32,
}

/// What `learner eval` found.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    pub run_dir: PathBuf,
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
        mean(self.episodes.iter().map(|e| e.episode_return))
    }

    /// Population standard deviation of the returns (NumPy's default, as SB3 reports it).
    pub fn std_return(&self) -> f64 {
        let m = self.mean_return();
        mean(self.episodes.iter().map(|e| (e.episode_return - m).powi(2))).sqrt()
    }

    pub fn mean_length(&self) -> f64 {
        mean(self.episodes.iter().map(|e| f64::from(e.length)))
    }
}

fn mean(values: impl ExactSizeIterator<Item = f64>) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    values.sum::<f64>() / n as f64
}

impl fmt::Display for EvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ({}): policy version {}, {} training steps; deterministic policy, seed {}",
            self.run_dir.display(),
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

/// Evaluates the checkpoint in `args.run_dir` with the config it was trained with.
pub fn run(args: &EvalArgs) -> Result<EvalReport, EvalError> {
    let run_dir = &args.run_dir;
    if !run_dir.is_dir() {
        return Err(EvalError::NoRunDir(run_dir.clone()));
    }
    let config = Config::resolve(
        None,
        Some(&run_dir.join(CONFIG_FILE_NAME)),
        &Overrides::default(),
    )?;
    let env_id = config.run().env;
    let ppo = config.ppo();
    let layout = ParamLayout::new(env_id.obs_dim(), env_id.act_dim(), &ppo.hidden_sizes);
    let checkpoint_path = run_dir.join(crate::train::CHECKPOINT_FILE);
    let (tensors, stats) = checkpoint::load(&checkpoint_path, &layout)?;
    let model_error = |source| EvalError::Model {
        path: checkpoint_path.clone(),
        source,
    };
    let model = ActorCritic::from_tensors(&layout, &tensors, ppo.tanh_mean).map_err(model_error)?;
    let policy = PolicyRunner::new(model, env_id.obs_dim()).map_err(model_error)?;
    let norm = ObsNormalization {
        enabled: ppo.normalize_obs,
        mean: stats.obs.mean_f32(),
        var: stats.obs.var_f32(),
        eps: ppo.norm_eps as f32,
        clip: ppo.obs_clip as f32,
    };

    let mut env = envs::make(env_id);
    let mut rng = Rng::new(args.seed);
    let mut episodes = Vec::with_capacity(args.episodes as usize);
    let mut film = None;
    for i in 0..args.episodes {
        let record = i == 0 && args.render.is_some();
        let (outcome, snapshots) =
            run_episode(env.as_mut(), &policy, &norm, &mut rng, record).map_err(model_error)?;
        episodes.push(outcome);
        if record {
            film = Some(snapshots);
        }
    }
    if let (Some(path), Some(snapshots)) = (&args.render, film) {
        let image = render::film_strip(env_id, &snapshots, args.frames as usize);
        render::write_png(path, &image).map_err(|source| EvalError::Render {
            path: path.clone(),
            source,
        })?;
    }
    Ok(EvalReport {
        run_dir: run_dir.clone(),
        env: env_id,
        policy_version: stats.policy_version,
        global_step: stats.global_step,
        seed: args.seed,
        episodes,
        render: args.render.clone(),
    })
}

/// One episode with the mean action until it terminates or is truncated; with `record`, the
/// state after reset and after every step.
fn run_episode(
    env: &mut dyn Env,
    policy: &PolicyRunner,
    norm: &ObsNormalization,
    rng: &mut Rng,
    record: bool,
) -> candle_core::Result<(EpisodeOutcome, Vec<Snapshot>)> {
    let id = env.id();
    let mut obs = vec![0.0; id.obs_dim()];
    let mut obs_norm = vec![0.0; id.obs_dim()];
    let mut action = vec![0.0; id.act_dim()];
    env.reset(rng, &mut obs);
    let mut outcome = EpisodeOutcome {
        episode_return: 0.0,
        length: 0,
    };
    let mut snapshots = Vec::new();
    let mut snapshot = |env: &dyn Env, outcome: &EpisodeOutcome| {
        if record {
            snapshots.push(Snapshot {
                step: outcome.length,
                episode_return: outcome.episode_return,
                segments: env.segments(),
            });
        }
    };
    snapshot(env, &outcome);
    loop {
        norm.apply(&obs, &mut obs_norm);
        policy.mean_action(&obs_norm, &mut action)?;
        let step = env.step(&action, &mut obs);
        outcome.episode_return += f64::from(step.reward);
        outcome.length += 1;
        snapshot(env, &outcome);
        if step.terminated || step.truncated {
            return Ok((outcome, snapshots));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use crate::train::checkpoint::CheckpointStats;
    use candle_core::{Device, Tensor, Var};
    use model::normalize::RunningMeanStd;

    fn args(run_dir: PathBuf) -> EvalArgs {
        EvalArgs {
            run_dir,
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
        let vars: Vec<Var> = layout
            .specs()
            .iter()
            .map(|s| {
                Var::from_tensor(
                    &Tensor::zeros(s.shape.as_slice(), candle_core::DType::F32, &Device::Cpu)
                        .unwrap(),
                )
                .unwrap()
            })
            .collect();
        let stats = CheckpointStats {
            obs: RunningMeanStd::new(env.obs_dim()),
            reward_var: 1.0,
            policy_version: 3,
            global_step: 4096,
            resume_state: Vec::new(),
            actor_snapshots: Vec::new(),
        };
        let path = dir.path().join(crate::train::CHECKPOINT_FILE);
        checkpoint::save(&path, &layout, &vars, &stats).unwrap();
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

    /// A missing, truncated or other-layout checkpoint is a one-line error naming the file.
    #[test]
    fn bad_checkpoints_are_named() {
        let dir = run_dir(&[8]);
        let path = dir.path().join(crate::train::CHECKPOINT_FILE);
        let other_layout = run(&args(dir.path().to_owned())).unwrap_err();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let truncated = run(&args(dir.path().to_owned())).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        let missing = run(&args(dir.path().to_owned())).unwrap_err();
        for error in [other_layout, truncated, missing] {
            let message = error.to_string();
            assert!(matches!(error, EvalError::Checkpoint(_)), "{error:?}");
            assert!(message.contains(&path.display().to_string()), "{message}");
            assert!(!message.contains('\n'), "{message}");
        }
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
