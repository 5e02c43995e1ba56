//! What one evaluation is: full episodes of the deterministic policy (the Gaussian mean, which
//! the environment clips to [−1, 1] as in training), its observations normalized with the
//! statistics of the evaluated version, frozen, in an environment of its own. The same function
//! runs the evaluations during training ([`super::evaluator`]) and `learner eval`, so both give
//! the same numbers for the same parameters, statistics and seed.

use crate::config::PpoConfig;
use candle_core::Tensor;
use envs::Env;
use model::normalize::{ObsNormalization, RunningMeanStd};
use model::policy::{ActorCritic, PolicyRunner};
use protocol::{EnvId, ParamLayout};
use rng::Rng;
use serde::{Deserialize, Serialize};

/// The stream a run's evaluation seed is derived on: all ones, which no actor's stream (lane,
/// actor id below 64 and incarnation in disjoint bit fields) can be.
const EVAL_STREAM: u64 = u64::MAX;

/// The seed of every evaluation of a run with seed `run_seed` (`learner eval --seed` takes it to
/// repeat them): the first draw of the run seed's evaluation stream, apart from the streams of
/// the actors and of the learner's shuffles, so evaluating changes nothing the run draws.
pub fn eval_seed(run_seed: u64) -> u64 {
    Rng::derive(run_seed, EVAL_STREAM).next_u64()
}

/// One evaluated episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeOutcome {
    /// Undiscounted sum of the raw rewards.
    pub episode_return: f64,
    pub length: u32,
}

/// The returns of an evaluation's episodes: their mean and population standard deviation
/// (NumPy's default, as SB3 reports it); NaN for no episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    pub mean: f64,
    pub std: f64,
}

impl EvalSummary {
    pub fn of(episodes: &[EpisodeOutcome]) -> Self {
        let returns = || episodes.iter().map(|e| e.episode_return);
        let m = mean(returns());
        Self {
            mean: m,
            std: mean(returns().map(|r| (r - m).powi(2))).sqrt(),
        }
    }
}

/// The mean of `values`, NaN for none.
pub fn mean(values: impl ExactSizeIterator<Item = f64>) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    values.sum::<f64>() / n as f64
}

/// The policy an evaluation runs: one version's networks and its frozen normalizer.
pub struct DeterministicPolicy {
    env: EnvId,
    policy: PolicyRunner,
    norm: ObsNormalization,
}

impl DeterministicPolicy {
    /// The version whose parameters are `params` (in `layout` order) and whose observation
    /// statistics are `obs`, as the run's `ppo` settings normalize and shape it.
    pub fn new(
        env: EnvId,
        layout: &ParamLayout,
        params: &[Tensor],
        obs: &RunningMeanStd,
        ppo: &PpoConfig,
    ) -> candle_core::Result<Self> {
        let model = ActorCritic::from_tensors(layout, params, ppo.tanh_mean)?;
        Ok(Self {
            env,
            policy: PolicyRunner::new(model, env.obs_dim())?,
            norm: ObsNormalization {
                enabled: ppo.normalize_obs,
                mean: obs.mean_f32(),
                var: obs.var_f32(),
                eps: ppo.norm_eps as f32,
                clip: ppo.obs_clip as f32,
            },
        })
    }

    /// `episodes` full episodes, one after another in one fresh environment, their initial
    /// states drawn in turn from `Rng::new(seed)`. `watch` sees the environment after each reset
    /// and step, with the episode's index and its outcome so far.
    pub fn run(
        &self,
        seed: u64,
        episodes: u32,
        mut watch: impl FnMut(u32, &dyn Env, &EpisodeOutcome),
    ) -> candle_core::Result<Vec<EpisodeOutcome>> {
        let mut env = envs::make(self.env);
        let mut rng = Rng::new(seed);
        (0..episodes)
            .map(|i| {
                self.episode(env.as_mut(), &mut rng, |env, outcome| {
                    watch(i, env, outcome)
                })
            })
            .collect()
    }

    /// One episode with the mean action until it terminates or is truncated.
    fn episode(
        &self,
        env: &mut dyn Env,
        rng: &mut Rng,
        mut watch: impl FnMut(&dyn Env, &EpisodeOutcome),
    ) -> candle_core::Result<EpisodeOutcome> {
        let mut obs = vec![0.0; self.env.obs_dim()];
        let mut obs_norm = vec![0.0; self.env.obs_dim()];
        let mut action = vec![0.0; self.env.act_dim()];
        env.reset(rng, &mut obs);
        let mut outcome = EpisodeOutcome {
            episode_return: 0.0,
            length: 0,
        };
        watch(env, &outcome);
        loop {
            self.norm.apply(&obs, &mut obs_norm);
            self.policy.mean_action(&obs_norm, &mut action)?;
            let step = env.step(&action, &mut obs);
            outcome.episode_return += f64::from(step.reward);
            outcome.length += 1;
            watch(env, &outcome);
            if step.terminated || step.truncated {
                return Ok(outcome);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the summary is the mean and the population std of the returns.
    #[test]
    fn summary_is_mean_and_population_std() {
        let episodes: Vec<EpisodeOutcome> = [1.0, 3.0]
            .map(|episode_return| EpisodeOutcome {
                episode_return,
                length: 5,
            })
            .into();
        assert_eq!(
            EvalSummary::of(&episodes),
            EvalSummary {
                mean: 2.0,
                std: 1.0
            }
        );
        assert!(EvalSummary::of(&[]).mean.is_nan());
    }

    /// Invariant: the evaluation seed depends on the run seed only, and is none of the seeds the
    /// run's own streams start from.
    #[test]
    fn eval_seed_is_its_own_stream() {
        assert_eq!(eval_seed(1), eval_seed(1));
        assert_ne!(eval_seed(1), eval_seed(2));
        assert_ne!(eval_seed(1), 1);
        assert_ne!(Rng::new(eval_seed(1)), Rng::new(1));
        assert_ne!(Rng::new(eval_seed(1)), Rng::derive(1, 0));
    }
}
