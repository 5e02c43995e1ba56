//! `actor bench`: the stages of `learner bench` that run the actor's own code, measured in an
//! actor process (single-threaded candle, as in a run): the bare simulator, the actor loop
//! ([`Collector::collect`]) and the exact-resume snapshot.

use crate::rollout::{Collector, Lane, RestoreError};
use candle_core::{Device, Tensor};
use envs::{Env, StepResult};
use model::init::initial_params;
use model::normalize::ObsNormalization;
use model::policy::{ActorCritic, PolicyRunner};
use protocol::bench::{
    ActorBenchReport, ActorBenchSpec, ActorLoopRate, ForwardTiming, SnapshotTiming,
};
use protocol::{EnvId, EpisodeSnapshot, ParamLayout, ProtocolError, RolloutLayout};
use rng::Rng;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Why a measurement could not be made.
#[derive(Debug, Error)]
pub enum BenchError {
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// The bench's own snapshot did not restore.
    #[error("snapshot: {0}")]
    Restore(#[from] RestoreError),
    #[error("the spec's {0} must be finite and >= 0")]
    Budget(&'static str),
}

/// Measure every stage for every environment.
pub fn measure(spec: &ActorBenchSpec) -> Result<ActorBenchReport, BenchError> {
    let budget = |name, seconds: f64| {
        (seconds.is_finite() && seconds >= 0.0)
            .then(|| Duration::from_secs_f64(seconds))
            .ok_or(BenchError::Budget(name))
    };
    let simulator_budget = budget("simulator_budget_s", spec.simulator_budget_s)?;
    let actor_budget = budget("actor_budget_s", spec.actor_budget_s)?;
    let mut report = ActorBenchReport {
        simulator: Default::default(),
        actor_loop: Default::default(),
        snapshot: Default::default(),
        forward: Default::default(),
    };
    for env in EnvId::ALL {
        report
            .simulator
            .insert(env, simulator_rate(env, spec.seed, simulator_budget));
        let mut rates = std::collections::BTreeMap::new();
        for &lanes in &spec.envs_per_actor {
            rates.insert(lanes, actor_loop_rate(spec, env, lanes, actor_budget)?);
        }
        report.actor_loop.insert(env, rates);
        report.snapshot.insert(env, snapshot_timing(spec, env)?);
        report.forward.insert(env, forward_timing(spec, env)?);
    }
    Ok(report)
}

/// Calls `chunk` until `budget` has passed (at least once); returns steps per second.
fn steps_per_second<E>(
    budget: Duration,
    chunk_steps: usize,
    mut chunk: impl FnMut() -> Result<(), E>,
) -> Result<f64, E> {
    let start = Instant::now();
    let mut steps = 0;
    loop {
        chunk()?;
        steps += chunk_steps;
        if start.elapsed() >= budget {
            return Ok(steps as f64 / start.elapsed().as_secs_f64());
        }
    }
}

/// Best (shortest) of `reps` timed calls, in µs: the work is deterministic, so the fastest run
/// is the one least disturbed by the rest of the machine.
fn best_us<E>(reps: usize, mut once: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let start = Instant::now();
        once()?;
        best = best.min(start.elapsed().as_secs_f64() * 1e6);
    }
    Ok(best)
}

/// Bare simulator steps per second, uniform random actions in [−1, 1], resetting when an
/// episode ends.
fn simulator_rate(env: EnvId, seed: u64, budget: Duration) -> f64 {
    const CHUNK: usize = 256;
    let mut sim = envs::make(env);
    let mut rng = Rng::new(seed);
    let mut obs = vec![0.0; env.obs_dim()];
    let mut action = vec![0.0; env.act_dim()];
    sim.reset(&mut rng, &mut obs);
    let rate = steps_per_second::<std::convert::Infallible>(budget, CHUNK, || {
        for _ in 0..CHUNK {
            for a in &mut action {
                *a = rng.uniform_range(-1.0, 1.0) as f32;
            }
            let step = sim.step(&action, &mut obs);
            if step.terminated || step.truncated {
                sim.reset(&mut rng, &mut obs);
            }
        }
        Ok(())
    });
    rate.unwrap_or_else(|never| match never {})
}

/// The initial policy of a run on `env`, its (identity) normalization, and the RNG after
/// drawing it.
fn initial_policy(
    spec: &ActorBenchSpec,
    env: EnvId,
) -> Result<(PolicyRunner, ObsNormalization, Rng), BenchError> {
    let p = &spec.policy;
    let d = env.obs_dim();
    let (model, rng) = initial_model(spec, env)?;
    let norm = ObsNormalization {
        enabled: p.normalize_obs,
        mean: vec![0.0; d],
        var: vec![1.0; d],
        eps: p.norm_eps as f32,
        clip: p.obs_clip as f32,
    };
    let runner = PolicyRunner::new(model, d)?.with_sde_sample_freq(p.sde_sample_freq);
    Ok((runner, norm, rng))
}

/// The initial network of a run on `env` as candle tensors, and the RNG after drawing it.
fn initial_model(spec: &ActorBenchSpec, env: EnvId) -> Result<(ActorCritic, Rng), BenchError> {
    let p = &spec.policy;
    let layout = ParamLayout::new(env.obs_dim(), env.act_dim(), &p.hidden_sizes)
        .with_activation(p.activation)
        .with_state_dependent_noise(p.state_dependent_noise);
    let mut rng = Rng::new(spec.seed);
    let flat = initial_params(&layout, p.ortho_init, p.init_log_std, &mut rng);
    let model = ActorCritic::from_flat(&layout, &flat, p.tanh_mean, &Device::Cpu)?;
    Ok((model, rng))
}

/// An environment that adds the time of its `step` and `reset` calls to a shared clock, so the
/// actor loop's simulator share is timed on the loop's own trajectory.
struct TimedEnv {
    env: Box<dyn Env>,
    nanos: Arc<AtomicU64>,
}

impl TimedEnv {
    fn timed<T>(&mut self, call: impl FnOnce(&mut dyn Env) -> T) -> T {
        let start = Instant::now();
        let out = call(self.env.as_mut());
        let spent = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.nanos.fetch_add(spent, Ordering::Relaxed);
        out
    }
}

impl Env for TimedEnv {
    fn id(&self) -> EnvId {
        self.env.id()
    }

    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        self.timed(|env| env.reset(rng, obs));
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepResult {
        self.timed(|env| env.step(action, obs))
    }
}

/// The actor loop, [`Collector::collect`] of T steps over `lanes` environments into a plain
/// payload: steps per second, and the environments' own time per step (which includes the
/// two clock reads around each call, tens of nanoseconds).
fn actor_loop_rate(
    spec: &ActorBenchSpec,
    env: EnvId,
    lanes: usize,
    budget: Duration,
) -> Result<ActorLoopRate, BenchError> {
    let steps = spec.steps_per_actor;
    let (policy, norm, mut rng) = initial_policy(spec, env)?;
    let rollout = RolloutLayout::with_envs(env, steps, lanes);
    let mut payload = vec![0.0f32; rollout.len()];
    let seed = rng.next_u64();
    let simulator_nanos = Arc::new(AtomicU64::new(0));
    let lanes = (0..lanes)
        .map(|k| {
            let timed = TimedEnv {
                env: envs::make(env),
                nanos: Arc::clone(&simulator_nanos),
            };
            Lane::new(Box::new(timed), Rng::derive(seed, k as u64))
        })
        .collect();
    let mut collector = Collector::new(lanes);
    // The lanes' first resets happen at construction, outside the timed loop.
    simulator_nanos.store(0, Ordering::Relaxed);
    let mut collected = 0usize;
    let steps_per_s = steps_per_second::<BenchError>(budget, steps, || {
        collector.collect(&policy, &norm, rollout.view_mut(&mut payload)?)?;
        collected += steps;
        Ok(())
    })?;
    let simulator_s = simulator_nanos.load(Ordering::Relaxed) as f64 * 1e-9;
    Ok(ActorLoopRate {
        steps_per_s,
        simulator_us_per_step: simulator_s / collected as f64 * 1e6,
    })
}

/// One observation through the initial policy and value networks, µs per call: the actor's
/// plain forward and candle's tensors (from the slice to the vectors the actor used to read).
fn forward_timing(spec: &ActorBenchSpec, env: EnvId) -> Result<ForwardTiming, BenchError> {
    const CALLS: usize = 200;
    let (model, mut rng) = initial_model(spec, env)?;
    let d = env.obs_dim();
    let policy = PolicyRunner::new(model.clone(), d)?;
    let obs: Vec<f32> = (0..d).map(|_| rng.normal() as f32).collect();
    let per_call = |us: f64| us / CALLS as f64;
    let plain_us = best_us::<BenchError>(20, || {
        for _ in 0..CALLS {
            std::hint::black_box(policy.forward(std::hint::black_box(&obs), 1)?);
        }
        Ok(())
    })?;
    let candle_us = best_us::<BenchError>(20, || {
        for _ in 0..CALLS {
            let input = Tensor::from_slice(std::hint::black_box(&obs), (1, d), &Device::Cpu)?;
            let means = model.mean(&input)?.flatten_all()?.to_vec1::<f32>()?;
            let values = model.value(&input)?.to_vec1::<f32>()?;
            std::hint::black_box((means, values));
        }
        Ok(())
    })?;
    Ok(ForwardTiming {
        plain_us: per_call(plain_us),
        candle_us: per_call(candle_us),
    })
}

/// Snapshot costs once the initial policy's episode has run `snapshot_steps` steps (or at the
/// longest episode within 20 000 steps).
fn snapshot_timing(spec: &ActorBenchSpec, env: EnvId) -> Result<SnapshotTiming, BenchError> {
    let (policy, norm, rng) = initial_policy(spec, env)?;
    let one_step = RolloutLayout::new(env, 1);
    let mut payload = vec![0.0f32; one_step.len()];
    let mut collector = Collector::new(vec![Lane::new(envs::make(env), rng)]);
    let lane = |c: &Collector| c.lanes()[0].snapshot();
    let mut longest: Option<EpisodeSnapshot> = None;
    for _ in 0..20_000 {
        collector.collect(&policy, &norm, one_step.view_mut(&mut payload)?)?;
        let length = collector.lanes()[0].episode_length();
        if longest.as_ref().is_none_or(|s| length > s.episode_length) {
            longest = Some(lane(&collector));
        }
        if length >= spec.snapshot_steps {
            break;
        }
    }
    let snapshot = longest.unwrap_or_else(|| lane(&collector));
    let bytes = snapshot.encode();
    let encode_us = best_us::<std::convert::Infallible>(50, || {
        std::hint::black_box(snapshot.encode());
        Ok(())
    })
    .unwrap_or_else(|never| match never {});
    let replay_us = best_us::<BenchError>(3, || {
        let decoded = EpisodeSnapshot::decode(&bytes).map_err(RestoreError::from)?;
        std::hint::black_box(Lane::restore(envs::make(env), &decoded)?);
        Ok(())
    })?;
    Ok(SnapshotTiming {
        episode_steps: snapshot.episode_length,
        bytes: bytes.len(),
        encode_us,
        replay_ms: replay_us * 1e-3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::bench::PolicySpec;

    /// Invariant: every stage of every environment reports a positive, finite figure, the
    /// simulator is a part of the actor loop's time, and a snapshot is of at most the asked
    /// length.
    #[test]
    fn every_stage_measures_every_env() {
        let spec = ActorBenchSpec {
            seed: 1,
            steps_per_actor: 16,
            envs_per_actor: vec![1, 4],
            simulator_budget_s: 0.0,
            actor_budget_s: 0.0,
            snapshot_steps: 5,
            policy: PolicySpec {
                hidden_sizes: vec![8, 8],
                tanh_mean: true,
                activation: protocol::Activation::Tanh,
                state_dependent_noise: false,
                sde_sample_freq: 0,
                ortho_init: false,
                init_log_std: -0.35,
                normalize_obs: true,
                norm_eps: 1e-8,
                obs_clip: 10.0,
            },
        };
        let report = measure(&spec).unwrap();
        for env in EnvId::ALL {
            let lanes = &report.actor_loop[&env];
            assert_eq!(lanes.keys().copied().collect::<Vec<_>>(), [1, 4]);
            for rate in [
                report.simulator[&env],
                lanes[&1].steps_per_s,
                lanes[&4].steps_per_s,
            ] {
                assert!(rate.is_finite() && rate > 0.0, "{env}: {rate}");
            }
            for actor_loop in [lanes[&1], lanes[&4]] {
                let loop_us_per_step = 1e6 / actor_loop.steps_per_s;
                let simulator_us = actor_loop.simulator_us_per_step;
                assert!(
                    simulator_us > 0.0 && simulator_us < loop_us_per_step,
                    "{env}: the simulator's share {simulator_us} µs of a {loop_us_per_step} µs step"
                );
            }
            let forward = &report.forward[&env];
            for us in [forward.plain_us, forward.candle_us] {
                assert!(us.is_finite() && us > 0.0, "{env}: {forward:?}");
            }
            let s = &report.snapshot[&env];
            assert!(s.episode_steps >= 1 && s.episode_steps <= 5, "{env}: {s:?}");
            assert!(
                s.bytes > 0 && s.encode_us > 0.0 && s.replay_ms > 0.0,
                "{env}: {s:?}"
            );
        }
        let bad = ActorBenchSpec {
            actor_budget_s: f64::NAN,
            ..spec
        };
        assert!(matches!(measure(&bad), Err(BenchError::Budget(_))));
    }
}
