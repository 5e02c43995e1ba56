//! The training loop's state: one value, the same one a checkpoint saves and a resume loads.

use super::batch::Normalizers;
use super::checkpoint::{self, CheckpointStats};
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
        Ok(Self {
            iteration: state.iteration,
            global_step: state.global_step,
            policy_version: state.policy_version,
            learner,
            rng: state.rng,
            norms: state.norms,
            counters: state.counters,
            actor_snapshots,
        })
    }

    /// Write the state as `run_dir`'s checkpoint, atomically; `config_toml` is the run's
    /// resolved config, kept inside so the file is complete by itself.
    pub fn save(&self, run_dir: &Path, config_toml: &str) -> Result<(), LearnerError> {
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
                path: run_dir.join(CHECKPOINT_FILE),
                detail: e.to_string(),
            })?;
        let stats = CheckpointStats {
            obs: self.norms.obs.clone(),
            reward_var: self.norms.reward.return_stats.var[0],
            policy_version: self.policy_version,
            global_step: self.global_step,
            resume_state,
            actor_snapshots: self.actor_snapshots.clone(),
        };
        checkpoint::save(
            &run_dir.join(CHECKPOINT_FILE),
            &self.learner.layout,
            &self.learner.vars,
            &stats,
        )?;
        Ok(())
    }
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
