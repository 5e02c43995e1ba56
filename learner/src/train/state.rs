//! The training loop's state: one value, the same one a checkpoint saves and a resume loads.

use super::batch::Normalizers;
use super::checkpoint::{self, Checkpoint, CheckpointStats};
use super::evaluator::EvalState;
use super::CHECKPOINT_FILE;
use crate::config::ValidConfig;
use crate::error::LearnerError;
use crate::fleet::Counters;
use crate::ppo::optim::{Adam, AdamConfig};
use crate::ppo::update::Learner;
use candle_core::{Device, Var};
use model::init::initial_params;
use model::normalize::{RewardScaler, RunningMeanStd};
use protocol::ParamLayout;
use rng::Rng;
use std::path::Path;

/// Everything the loop carries from one iteration to the next.
pub struct TrainState {
    /// Iterations done.
    pub iteration: u64,
    pub global_step: u64,
    /// Version of the parameters in `learner`: the next batches are collected with it.
    pub policy_version: u64,
    /// Parameters, Adam and the KL penalty's β.
    pub learner: Learner,
    /// The stream of minibatch shuffles.
    pub rng: Rng,
    pub norms: Normalizers,
    pub counters: Counters,
    /// Each actor's episode snapshot after its batch of the last trained version, by id.
    pub actor_snapshots: Vec<Option<Vec<u8>>>,
    /// When the next evaluation is due and the best so far, in runs that evaluate.
    pub eval: Option<EvalState>,
}

/// What a checkpoint carries beyond parameters and observation statistics, so a resumed run
/// continues where the last one stopped (bincode; its field order is the file format).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct ResumeState {
    iteration: u64,
    global_step: u64,
    policy_version: u64,
    kl_beta: f64,
    rng: Rng,
    norms: Normalizers,
    adam: crate::ppo::optim::AdamState,
    counters: Counters,
    /// The resolved config the run was trained with, so the checkpoint is complete by itself.
    config_toml: String,
}

impl TrainState {
    /// The state a run starts from: initial parameters drawn from the run's seed.
    pub fn fresh(config: &ValidConfig, layout: &ParamLayout) -> Result<Self, LearnerError> {
        let ppo = config.ppo();
        let env = config.run().env;
        let actors = config.system().actors;
        let mut rng = Rng::new(config.run().seed);
        let learner = fresh_learner(config, layout, &mut rng)?;
        Ok(Self {
            iteration: 0,
            global_step: 0,
            policy_version: 0,
            learner,
            rng,
            norms: Normalizers {
                normalize_obs: ppo.normalize_obs,
                normalize_reward: ppo.normalize_reward,
                obs_clip: ppo.obs_clip as f32,
                eps: ppo.norm_eps as f32,
                obs: RunningMeanStd::new(env.obs_dim()),
                // One discounted-return stream per environment: N·E of them.
                reward: RewardScaler::new(
                    actors * config.system().envs_per_actor,
                    ppo.gamma,
                    ppo.norm_eps,
                    ppo.reward_clip,
                ),
            },
            counters: Counters::default(),
            actor_snapshots: vec![None; actors],
            eval: config
                .system()
                .eval_every
                .map(|every| EvalState::new(0, every)),
        })
    }

    /// The state the checkpoint at `path` saved. Its layout must be `layout`.
    pub fn resume(
        config: &ValidConfig,
        layout: &ParamLayout,
        path: &Path,
    ) -> Result<Self, LearnerError> {
        let mut learner = Self::fresh(config, layout)?.learner;
        let (params, stats) = checkpoint::load(path, &learner.layout)?;
        let invalid = |detail: String| checkpoint::CheckpointError::Invalid {
            path: path.to_owned(),
            detail,
        };
        if stats.resume_state.is_empty() {
            return Err(invalid("it holds no resume state (written by an older version): it can be evaluated, not resumed".into()).into());
        }
        let (state, _): (ResumeState, usize) =
            bincode::serde::decode_from_slice(&stats.resume_state, bincode::config::standard())
                .map_err(|e| invalid(format!("resume state: {e}")))?;
        // Each environment of the run has a reward-normalization stream of its own; a resume
        // with another count of them would feed the streams rewards they do not hold.
        let saved_streams = state.norms.reward.returns.len();
        let system = config.system();
        let streams = system.actors * system.envs_per_actor;
        if saved_streams != streams {
            return Err(crate::config::ConfigError::Disagree {
                field: "system.actors × system.envs_per_actor",
                value: format!("{} × {} = {streams}", system.actors, system.envs_per_actor),
                other: format!(
                    "the {saved_streams} environments of the run being resumed: resume it with \
                     its own --actors and --envs-per-actor (its config.toml has them)"
                ),
            }
            .into());
        }
        for (var, tensor) in learner.vars.iter().zip(&params) {
            var.set(tensor)?;
        }
        learner
            .adam
            .load_state(&state.adam)
            .map_err(|e| invalid(format!("optimizer state: {e}")))?;
        learner.kl_beta = state.kl_beta;
        let mut actor_snapshots = stats.actor_snapshots;
        actor_snapshots.resize(config.system().actors, None);
        // A run that starts evaluating at a resume evaluates first at the next multiple.
        let eval = stats.eval.or_else(|| {
            config
                .system()
                .eval_every
                .map(|every| EvalState::new(state.global_step, every))
        });
        Ok(Self {
            iteration: state.iteration,
            global_step: state.global_step,
            policy_version: state.policy_version,
            learner,
            rng: state.rng,
            norms: state.norms,
            counters: state.counters,
            actor_snapshots,
            eval,
        })
    }

    /// Write the state as `run_dir`'s checkpoint, atomically; `config_toml` is the run's
    /// resolved config, kept inside so the file is complete by itself.
    pub fn save(&self, run_dir: &Path, config_toml: &str) -> Result<(), LearnerError> {
        let path = run_dir.join(CHECKPOINT_FILE);
        self.checkpoint(&path, config_toml)?
            .save(&path, &self.learner.layout)?;
        Ok(())
    }

    /// The checkpoint of this state, in memory, its parameters copied so that later updates
    /// leave it as it is; `path` names the file in errors.
    pub fn checkpoint(&self, path: &Path, config_toml: &str) -> Result<Checkpoint, LearnerError> {
        let state = ResumeState {
            iteration: self.iteration,
            global_step: self.global_step,
            policy_version: self.policy_version,
            kl_beta: self.learner.kl_beta,
            rng: self.rng.clone(),
            norms: self.norms.clone(),
            adam: self.learner.adam.state()?,
            counters: self.counters.clone(),
            config_toml: config_toml.to_owned(),
        };
        let resume_state = bincode::serde::encode_to_vec(&state, bincode::config::standard())
            .map_err(|e| checkpoint::CheckpointError::Invalid {
                path: path.to_owned(),
                detail: e.to_string(),
            })?;
        let stats = CheckpointStats {
            obs: self.norms.obs.clone(),
            reward_var: self.norms.reward.return_stats.var[0],
            policy_version: self.policy_version,
            global_step: self.global_step,
            resume_state,
            actor_snapshots: self.actor_snapshots.clone(),
            eval: self.eval.clone(),
        };
        let params = self
            .learner
            .vars
            .iter()
            .map(|var| var.as_tensor().copy())
            .collect::<candle_core::Result<_>>()?;
        Ok(Checkpoint { params, stats })
    }
}

/// The default command's configuration, parameter layout and fresh state, for tests.
#[cfg(test)]
pub fn default_fresh() -> (ValidConfig, ParamLayout, TrainState) {
    let config = crate::config::Config::resolve(None, None, &crate::config::Overrides::default())
        .expect("the default configuration is valid");
    let layout = config.param_layout();
    let state = TrainState::fresh(&config, &layout).expect("a fresh state");
    (config, layout, state)
}

/// A learner with freshly initialised parameters and optimizer, as a run starts.
pub fn fresh_learner(
    config: &ValidConfig,
    layout: &ParamLayout,
    rng: &mut Rng,
) -> candle_core::Result<Learner> {
    let ppo = config.ppo();
    let flat = initial_params(layout, ppo.ortho_init, config.derived().init_log_std, rng);
    let vars = model::policy::split_flat(layout, &flat, &Device::Cpu)?
        .iter()
        .map(Var::from_tensor)
        .collect::<candle_core::Result<Vec<_>>>()?;
    let adam = Adam::new(
        vars.clone(),
        AdamConfig {
            beta1: ppo.adam_beta1,
            beta2: ppo.adam_beta2,
            eps: ppo.adam_eps,
        },
    )?;
    Ok(Learner {
        layout: layout.clone(),
        vars,
        adam,
        kl_beta: ppo.kl_beta_init,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, Overrides};
    use crate::train::evaluation::EvalSummary;
    use crate::train::evaluator::EvalRecord;

    fn config(eval_every: Option<u64>) -> ValidConfig {
        let mut overrides = Overrides::default();
        overrides.system.eval_every = eval_every;
        Config::resolve(None, None, &overrides).unwrap()
    }

    fn layout(config: &ValidConfig) -> ParamLayout {
        config.param_layout()
    }

    /// A resume with another number of environments (actors × envs per actor) than the run
    /// had is refused with the counts, not fed to the reward streams (it panicked there).
    #[test]
    fn resume_with_other_environment_counts_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let two_actors = config(None);
        let layout = layout(&two_actors);
        TrainState::fresh(&two_actors, &layout)
            .unwrap()
            .save(dir.path(), "")
            .unwrap();
        let path = dir.path().join(CHECKPOINT_FILE);
        for (actors, envs) in [(4, 1), (2, 2)] {
            let mut overrides = Overrides::default();
            overrides.system.actors = Some(actors);
            overrides.system.envs_per_actor = Some(envs);
            let other = Config::resolve(None, None, &overrides).unwrap();
            let message = TrainState::resume(&other, &layout, &path)
                .err()
                .expect("refused")
                .to_string();
            assert!(
                message.contains(&format!("{actors} × {envs} = {}", actors * envs))
                    && message.contains("the 2 environments of the run being resumed"),
                "{message}"
            );
        }
        assert!(TrainState::resume(&two_actors, &layout, &path).is_ok());
    }

    /// Invariant: a checkpoint keeps the evaluations' schedule and best, and a resume restores
    /// them; a run that does not evaluate keeps none, and one that starts evaluating at a resume
    /// first evaluates at the next multiple of eval_every after the checkpoint's step.
    #[test]
    fn resume_restores_the_evaluation_state() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(CHECKPOINT_FILE);
        let evaluating = config(Some(10_000));
        let layout = layout(&evaluating);
        let mut state = TrainState::fresh(&evaluating, &layout).unwrap();
        assert_eq!(state.eval, Some(EvalState::new(0, 10_000)));
        state.global_step = 30_720;
        state.eval = Some(EvalState {
            next_due: 40_000,
            best: Some(EvalRecord {
                iteration: 9,
                global_step: 20_480,
                policy_version: 10,
                summary: EvalSummary {
                    mean: 412.5,
                    std: 30.0,
                },
            }),
        });
        state.save(dir.path(), "").unwrap();
        let resumed = TrainState::resume(&evaluating, &layout, &path).unwrap();
        assert_eq!(resumed.eval, state.eval);

        let plain = config(None);
        let mut state = TrainState::fresh(&plain, &layout).unwrap();
        assert_eq!(state.eval, None);
        state.global_step = 30_720;
        state.save(dir.path(), "").unwrap();
        assert_eq!(checkpoint::load(&path, &layout).unwrap().1.eval, None);
        let resumed = TrainState::resume(&evaluating, &layout, &path).unwrap();
        assert_eq!(resumed.eval, Some(EvalState::new(30_720, 10_000)));
        assert_eq!(resumed.eval.unwrap().next_due, 40_000);
    }

    /// Invariant: a checkpoint's resume state decodes to every field it was written from: the
    /// counts, β, the RNG stream (its next draws), both normalizers, Adam's step and moments and
    /// the counters, all changed from a fresh run's; written again from the resumed state, the
    /// encoded resume state and every parameter are the same bytes.
    #[test]
    fn the_resume_state_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(CHECKPOINT_FILE);
        let config = config(None);
        let layout = layout(&config);
        let mut state = TrainState::fresh(&config, &layout).unwrap();
        let fresh = TrainState::fresh(&config, &layout).unwrap();
        state.iteration = 41;
        state.global_step = 86_016;
        state.policy_version = 42;
        state.learner.kl_beta = 0.375;
        for _ in 0..7 {
            state.rng.next_u64();
        }
        let observations: Vec<f32> = (0..5 * layout.obs_dim).map(|i| (i as f32).sin()).collect();
        state.norms.obs.update(&observations);
        state.norms.reward.returns[0] = 2.5;
        state.norms.reward.return_stats.update(&[0.5f64, 1.5, 4.0]);
        let mut adam = state.learner.adam.state().unwrap();
        adam.step = 410;
        for (m, v) in adam.first_moments.iter_mut().zip(&mut adam.second_moments) {
            m.iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = 1e-3 * i as f64);
            v.iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = 1e-6 * (i + 1) as f64);
        }
        state.learner.adam.load_state(&adam).unwrap();
        // As the optimizer holds them (its moments are f32).
        let adam = state.learner.adam.state().unwrap();
        assert_ne!(adam.step, 0);
        state.counters = Counters {
            consumed: 84,
            discarded: 3,
            non_finite_steps: 2,
            restarts: 1,
        };
        let config_toml = "[run]\nseed = 1\n";
        let written = state.checkpoint(&path, config_toml).unwrap();
        written.save(&path, &layout).unwrap();

        let resumed = TrainState::resume(&config, &layout, &path).unwrap();
        assert_eq!(
            (
                resumed.iteration,
                resumed.global_step,
                resumed.policy_version
            ),
            (41, 86_016, 42)
        );
        assert_eq!(resumed.learner.kl_beta, 0.375);
        assert_ne!(resumed.learner.kl_beta, fresh.learner.kl_beta);
        let (mut ours, mut theirs) = (resumed.rng.clone(), state.rng.clone());
        assert_eq!(
            (0..3).map(|_| ours.next_u64()).collect::<Vec<_>>(),
            (0..3).map(|_| theirs.next_u64()).collect::<Vec<_>>()
        );
        assert_ne!(resumed.rng, fresh.rng);
        assert_eq!(resumed.norms, state.norms);
        assert_ne!(resumed.norms, fresh.norms);
        assert!(
            resumed.learner.adam.state().unwrap() == adam,
            "Adam's step or moments changed"
        );
        assert_eq!(resumed.counters, state.counters);

        let again = resumed.checkpoint(&path, config_toml).unwrap();
        assert_eq!(again.stats.resume_state, written.stats.resume_state);
        for (a, b) in again.params.iter().zip(&written.params) {
            let (a, b): (Vec<f32>, Vec<f32>) = (
                a.flatten_all().unwrap().to_vec1().unwrap(),
                b.flatten_all().unwrap().to_vec1().unwrap(),
            );
            assert_eq!(a, b);
        }
    }
}
