//! `learner bench`: the throughput of every stage of the system, each beside its baseline, in
//! one run, so a slow stage is visible at once.
//!
//! Stages, in the order they run (all single-threaded unless noted):
//! 1. `env`: the bare simulator with uniform random actions, beside PyBullet's and MuJoCo's
//!    figures for this machine (quoted from `shared/specs/ENVS.md`, not measured here).
//! 2. `actor`: the actor loop ([`Collector::collect`]: simulator, policy forward with sampling,
//!    value, normalization) with a fresh study-preset network, beside the bare simulator.
//! 3. `transport`: one rollout batch over iceoryx2 (loan, write, send, receive, read), beside a
//!    plain copy of the same bytes.
//! 4. `learner`: one PPO update at the study preset on a synthetic batch, with one thread and
//!    with the default thread count.
//! 5. `train`: a short real training run with spawned actor processes, beside SB3's figure.
//!
//! [`BenchReport::to_json`] lists the flat keys of the JSON report.

use crate::batch::TrainingBatch;
use crate::cli::BenchArgs;
use crate::config::{Config, ConfigError, Overrides, Progress, ValidConfig};
use crate::init::initial_params;
use crate::run::{train, LearnerError, RunContext};
use actor::env::Env;
use actor::policy::{gaussian_log_prob, ActorCritic, PolicyRunner};
use actor::rng::Rng;
use actor::rollout::{Collector, CollectorSnapshot, ObsNormalization, RestoreError};
use actor::transport::{Capacity, Ipc, RunServices, TransportError};
use candle_core::{Device, Tensor};
use iceoryx2::prelude::*;
use protocol::{EnvId, ParamLayout, ProtocolError, RolloutHeader, RolloutLayout, RunNames};
use serde_json::{Map, Value};
use std::convert::Infallible;
use std::ffi::OsString;
use std::fmt;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Stable-Baselines3's PPO on pendulum-swingup with the study's hyperparameters, on this machine.
const SB3_TRAIN_STEPS_PER_S: f64 = 1_100.0;

/// Seed of every random choice of the bench, so two runs do the same work.
const SEED: u64 = 1;

/// Why the bench could not finish.
#[derive(Debug, Error)]
pub enum BenchError {
    /// The study preset did not validate with the bench's changes.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A run id or a rollout layout was refused.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// An iceoryx2 call of the transport measurement failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A candle operation of the actor or learner measurement failed.
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
    /// The training run failed.
    #[error("training run: {0}")]
    Train(#[from] LearnerError),
    /// The `actor` binary the training run spawns is not there.
    #[error("{0}")]
    ActorBinaryMissing(String),
    /// A file or the async runtime could not be set up or cleaned.
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    /// A snapshot of the bench's own collector did not restore.
    #[error("snapshot: {0}")]
    Restore(#[from] RestoreError),
    /// The subscriber found nothing right after the publisher sent a batch.
    #[error("the rollout batch just published was not received")]
    NotReceived,
}

/// How long each stage runs: the full bench, `--quick`, and the unit test.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    /// Stepping time per environment.
    env_budget: Duration,
    /// Collecting time per environment; at least one batch of T steps.
    actor_budget: Duration,
    /// Timed transfers per payload, after a tenth as many untimed ones.
    transport_reps: usize,
    /// Timed updates per thread setting.
    update_iterations: usize,
    /// Iterations of the training run.
    train_iterations: u64,
    /// Episode length at which the snapshot is measured (at most 999: episodes end at 1000).
    snapshot_steps: u32,
}

impl Sizes {
    const FULL: Sizes = Sizes {
        env_budget: Duration::from_secs(1),
        actor_budget: Duration::from_secs(1),
        transport_reps: 2000,
        update_iterations: 3,
        train_iterations: 40,
        snapshot_steps: 999,
    };
    const QUICK: Sizes = Sizes {
        env_budget: Duration::from_millis(50),
        actor_budget: Duration::ZERO,
        transport_reps: 50,
        update_iterations: 1,
        train_iterations: 4,
        snapshot_steps: 50,
    };
}

/// Steps per second of one environment, or why it could not be built.
#[derive(Debug, Clone, PartialEq)]
pub enum Rate {
    StepsPerS(f64),
    /// `actor::env::make` does not build this environment yet; the reason is its panic message.
    Skipped(String),
}

/// One environment's rate at a stage.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvRate {
    pub env: EnvId,
    pub rate: Rate,
}

/// Median time to move one rollout batch (the size of `env`'s) over iceoryx2 and by memcpy.
#[derive(Debug, Clone, PartialEq)]
pub struct TransportTiming {
    pub env: EnvId,
    pub payload_bytes: usize,
    /// Loan, write the payload, send; receive and copy the payload out, as the learner does.
    pub publish_us: f64,
    /// `copy_from_slice` of the same bytes into a preallocated buffer.
    pub memcpy_us: f64,
}

/// Median wall time of one PPO update (K epochs over N·T samples in minibatches of M).
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateTiming {
    pub samples: usize,
    pub epochs: usize,
    pub minibatch_size: usize,
    pub timed_updates: usize,
    pub one_thread_s: f64,
    pub default_s: f64,
    /// The thread count candle uses when `RAYON_NUM_THREADS` is as the caller left it.
    pub default_threads: usize,
}

/// A short real training run: spawn, connect, iterate, checkpoint, stop.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainThroughput {
    pub env: EnvId,
    pub actors: usize,
    pub iterations: u64,
    pub global_step: u64,
    /// The whole `run::train` call, start-up and shutdown included, as a user waits for it.
    pub wall_s: f64,
}

/// The exact-resume snapshot of one environment's collector mid-episode: encoded with every
/// batch, replayed once when a resumed run hands it back.
#[derive(Debug, Clone, PartialEq)]
pub struct SnapshotTiming {
    pub env: EnvId,
    /// Steps of the episode in progress.
    pub episode_steps: u32,
    pub bytes: usize,
    pub encode_us: f64,
    pub replay_ms: f64,
}

/// Everything one `learner bench` measured.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    pub quick: bool,
    pub wall_s: f64,
    /// T of the actor and transport stages.
    pub steps_per_actor: usize,
    pub envs: Vec<EnvRate>,
    pub actors: Vec<EnvRate>,
    pub transport: Vec<TransportTiming>,
    pub snapshots: Vec<SnapshotTiming>,
    pub update: UpdateTiming,
    pub train: TrainThroughput,
}

/// Run every stage; `--quick` shortens each so the whole bench takes a few seconds.
pub fn run(args: &BenchArgs) -> Result<BenchReport, BenchError> {
    let started = Instant::now();
    let sizes = if args.quick {
        Sizes::QUICK
    } else {
        Sizes::FULL
    };
    let actor_binary = crate::run::actor_binary().map_err(BenchError::ActorBinaryMissing)?;
    // NOTE: candle reads RAYON_NUM_THREADS at every matmul; actors run with 1 (the supervisor
    // sets it), so the single-process stages do too unless the caller chose otherwise.
    let rayon_threads = ScopedVar::capture("RAYON_NUM_THREADS");
    if rayon_threads.original.is_none() {
        rayon_threads.set("1");
    }
    let config = study_config()?;
    let envs = env_rates(sizes.env_budget);
    let actors = actor_rates(&config, sizes.actor_budget)?;
    let transport = transport_timings(config.derived().steps_per_actor, sizes.transport_reps)?;
    let snapshots = snapshot_timings(&config, sizes.snapshot_steps)?;
    rayon_threads.set("1");
    let one_thread_s = update_seconds(&config, sizes.update_iterations)?;
    rayon_threads.restore();
    let default_threads = candle_core::utils::get_num_threads();
    let default_s = update_seconds(&config, sizes.update_iterations)?;
    // The training run uses the threads `learner` picks by default (automatic: one, unless the
    // caller set RAYON_NUM_THREADS).
    if rayon_threads.original.is_none() {
        rayon_threads.set("1");
    }
    let train = train_throughput(sizes.train_iterations, actor_binary)?;
    Ok(BenchReport {
        quick: args.quick,
        wall_s: started.elapsed().as_secs_f64(),
        steps_per_actor: config.derived().steps_per_actor,
        envs,
        actors,
        transport,
        snapshots,
        update: update_timing(&config, &sizes, one_thread_s, default_s, default_threads),
        train,
    })
}

/// The study preset, as `learner` trains without flags.
fn study_config() -> Result<ValidConfig, ConfigError> {
    Config::resolve(None, None, &Overrides::default())
}

fn update_timing(
    config: &ValidConfig,
    sizes: &Sizes,
    one_thread_s: f64,
    default_s: f64,
    default_threads: usize,
) -> UpdateTiming {
    UpdateTiming {
        samples: config.derived().batch_size,
        epochs: config.ppo().epochs,
        minibatch_size: config.derived().minibatch_size,
        timed_updates: sizes.update_iterations,
        one_thread_s,
        default_s,
        default_threads,
    }
}

/// An environment variable changed for a stretch of the bench and put back as the caller had it.
struct ScopedVar {
    key: &'static str,
    original: Option<OsString>,
}

impl ScopedVar {
    fn capture(key: &'static str) -> Self {
        Self {
            key,
            original: std::env::var_os(key),
        }
    }

    /// NOTE: only called while no other thread of the process runs: before the training run
    /// starts its runtime, or after it has stopped.
    fn set(&self, value: &str) {
        std::env::set_var(self.key, value);
    }

    fn restore(&self) {
        match &self.original {
            Some(value) => std::env::set_var(self.key, value),
            None => std::env::remove_var(self.key),
        }
    }
}

impl Drop for ScopedVar {
    fn drop(&mut self) {
        self.restore();
    }
}

/// `actor::env::make` panics with `unimplemented!` for an environment not written yet; that is
/// a skip with the panic's message, not a failure of the bench.
fn try_make(env: EnvId) -> Result<Box<dyn Env>, String> {
    // NOTE: the default hook would print the expected panic as if it were a crash.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let made = std::panic::catch_unwind(|| actor::env::make(env));
    std::panic::set_hook(hook);
    made.map_err(|payload| {
        payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| (*s).to_owned()))
            .unwrap_or_else(|| "actor::env::make panicked".to_owned())
    })
}

/// Calls `step` in chunks until `budget` has passed (at least one chunk); returns steps per second.
fn steps_per_second<E>(
    budget: Duration,
    chunk_steps: usize,
    mut step: impl FnMut() -> Result<(), E>,
) -> Result<f64, E> {
    let start = Instant::now();
    let mut steps = 0;
    loop {
        step()?;
        steps += chunk_steps;
        if start.elapsed() >= budget {
            return Ok(steps as f64 / start.elapsed().as_secs_f64());
        }
    }
}

/// Bare simulator steps per second of every environment, uniform random actions in [−1, 1],
/// resetting when an episode ends.
fn env_rates(budget: Duration) -> Vec<EnvRate> {
    const CHUNK: usize = 256;
    EnvId::ALL
        .into_iter()
        .map(|env| {
            let rate = match try_make(env) {
                Err(why) => Rate::Skipped(why),
                Ok(mut sim) => {
                    let mut rng = Rng::new(SEED);
                    let mut obs = vec![0.0; env.obs_dim()];
                    let mut action = vec![0.0; env.act_dim()];
                    sim.reset(&mut rng, &mut obs);
                    let Ok(per_s) = steps_per_second::<Infallible>(budget, CHUNK, || {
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
                    Rate::StepsPerS(per_s)
                }
            };
            EnvRate { env, rate }
        })
        .collect()
}

/// Actor-loop steps per second: [`Collector::collect`] of T steps into a plain payload, with a
/// freshly initialised network of `config` and the identity observation normalization.
/// The initial policy of a study run on `env`, its (identity) normalization, and the RNG after
/// drawing it.
fn initial_policy(
    config: &ValidConfig,
    env: EnvId,
) -> Result<(PolicyRunner, ObsNormalization, Rng), BenchError> {
    let ppo = config.ppo();
    let d = env.obs_dim();
    let layout = ParamLayout::new(d, env.act_dim(), &ppo.hidden_sizes);
    let mut rng = Rng::new(SEED);
    let flat = initial_params(
        &layout,
        ppo.ortho_init,
        config.derived().init_log_std,
        &mut rng,
    );
    let model = ActorCritic::from_flat(&layout, &flat, ppo.tanh_mean, &Device::Cpu)?;
    let norm = ObsNormalization {
        enabled: ppo.normalize_obs,
        mean: vec![0.0; d],
        var: vec![1.0; d],
        eps: ppo.norm_eps as f32,
        clip: ppo.obs_clip as f32,
    };
    Ok((PolicyRunner::new(model, d)?, norm, rng))
}

/// Snapshot costs of each buildable environment, taken once the initial policy's episode has
/// run `episode_steps` steps (or at the longest episode within 20 000 steps).
fn snapshot_timings(
    config: &ValidConfig,
    episode_steps: u32,
) -> Result<Vec<SnapshotTiming>, BenchError> {
    let mut timings = Vec::new();
    for env in EnvId::ALL {
        let Ok(sim) = try_make(env) else { continue };
        let (policy, norm, rng) = initial_policy(config, env)?;
        let one_step = RolloutLayout::new(env, 1);
        let mut payload = vec![0.0f32; one_step.len()];
        let mut collector = Collector::new(sim, rng);
        let mut longest: Option<CollectorSnapshot> = None;
        for _ in 0..20_000 {
            collector.collect(&policy, &norm, one_step.view_mut(&mut payload)?)?;
            if longest
                .as_ref()
                .is_none_or(|s| collector.episode_length() > s.episode_length)
            {
                longest = Some(collector.snapshot());
            }
            if collector.episode_length() >= episode_steps {
                break;
            }
        }
        let snapshot = longest.unwrap_or_else(|| collector.snapshot());
        let bytes = snapshot.encode();
        let encode_us = median_us::<Infallible>(50, || {
            std::hint::black_box(snapshot.encode());
            Ok(())
        })
        .unwrap_or_else(|never| match never {});
        let replay_ms = 1e-3
            * median_us::<BenchError>(3, || {
                let decoded = CollectorSnapshot::decode(&bytes)?;
                // `try_make` built this env above, so `make` does not panic.
                let sim = actor::env::make(env);
                std::hint::black_box(Collector::restore(sim, &decoded)?);
                Ok(())
            })?;
        timings.push(SnapshotTiming {
            env,
            episode_steps: snapshot.episode_length,
            bytes: bytes.len(),
            encode_us,
            replay_ms,
        });
    }
    Ok(timings)
}

fn actor_rates(config: &ValidConfig, budget: Duration) -> Result<Vec<EnvRate>, BenchError> {
    let steps = config.derived().steps_per_actor;
    EnvId::ALL
        .into_iter()
        .map(|env| {
            let sim = match try_make(env) {
                Err(why) => {
                    return Ok(EnvRate {
                        env,
                        rate: Rate::Skipped(why),
                    })
                }
                Ok(sim) => sim,
            };
            let (policy, norm, rng) = initial_policy(config, env)?;
            let rollout = RolloutLayout::new(env, steps);
            let mut payload = vec![0.0f32; rollout.len()];
            let mut collector = Collector::new(sim, rng);
            let per_s = steps_per_second::<BenchError>(budget, steps, || {
                collector.collect(&policy, &norm, rollout.view_mut(&mut payload)?)?;
                Ok(())
            })?;
            Ok(EnvRate {
                env,
                rate: Rate::StepsPerS(per_s),
            })
        })
        .collect()
}

/// A run id no other run or bench on this host uses.
fn unique_run_id(stage: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("bench-{stage}-{}-{nanos}", std::process::id())
}

/// A payload with no two neighbouring floats equal, so no copy can be elided.
fn payload_pattern(len: usize) -> Vec<f32> {
    (0..len).map(|i| i as f32).collect()
}

fn median(mut samples: Vec<f64>) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples.get(samples.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Median of `reps` timed calls of `once`, in µs, after `reps / 10 + 1` untimed ones that fault
/// in the pages and warm the caches.
fn median_us<E>(reps: usize, mut once: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    for _ in 0..reps / 10 + 1 {
        once()?;
    }
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let start = Instant::now();
        once()?;
        times.push(start.elapsed().as_secs_f64() * 1e6);
    }
    Ok(median(times))
}

/// Median µs of copying `len` floats into a preallocated buffer: the floor of any transport.
fn memcpy_us(len: usize, reps: usize) -> f64 {
    let source = payload_pattern(len);
    let mut dest = vec![0.0f32; len];
    let Ok(us) = median_us::<Infallible>(reps, || {
        dest.copy_from_slice(std::hint::black_box(&source));
        std::hint::black_box(&mut dest);
        Ok(())
    });
    us
}

/// Median µs of one rollout batch of `layout` through the run's rollout service, publisher and
/// subscriber in this process; removes the run's files afterwards, whatever happened.
fn publish_us(layout: &RolloutLayout, reps: usize) -> Result<f64, BenchError> {
    let names = RunNames::new(&unique_run_id("transport"))?;
    let timed = publish_and_receive_us(&names, layout.len(), reps);
    actor::transport::remove_run_files(&names);
    timed
}

fn publish_and_receive_us(names: &RunNames, len: usize, reps: usize) -> Result<f64, BenchError> {
    let config = actor::transport::iceoryx_config(names)?;
    let node_name =
        NodeName::new("ppo-bench").map_err(|e| TransportError::new("bench node name", e))?;
    // Declaration order is reverse drop order: ports, then services, then the node.
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| TransportError::new("bench node", e))?;
    let services = RunServices::create(&node, names, Capacity { actors: 1 })?;
    let publisher = services
        .rollouts
        .publisher_builder()
        .initial_max_slice_len(len)
        .max_loaned_samples(1)
        .create()
        .map_err(|e| TransportError::new("bench rollout publisher", e))?;
    let subscriber = services
        .rollouts
        .subscriber_builder()
        .buffer_size(2)
        .create()
        .map_err(|e| TransportError::new("bench rollout subscriber", e))?;
    let source = payload_pattern(len);
    let mut received = vec![0.0f32; len];
    median_us::<BenchError>(reps, || {
        let mut sample = publisher
            .loan_slice(len)
            .map_err(|e| TransportError::new("bench rollout loan", e))?;
        *sample.user_header_mut() = RolloutHeader::default();
        sample.payload_mut().copy_from_slice(&source);
        sample
            .send()
            .map_err(|e| TransportError::new("bench rollout send", e))?;
        let sample = subscriber
            .receive()
            .map_err(|e| TransportError::new("bench rollout receive", e))?
            .ok_or(BenchError::NotReceived)?;
        received.copy_from_slice(sample.payload());
        std::hint::black_box(&mut received);
        Ok(())
    })
}

/// Transport and memcpy of one batch of T steps, at the pendulum's size and at the Ant's (the
/// Ant's layout needs no simulator, so it is measured even while the Ant is not built).
fn transport_timings(steps: usize, reps: usize) -> Result<Vec<TransportTiming>, BenchError> {
    EnvId::ALL
        .into_iter()
        .map(|env| {
            let layout = RolloutLayout::new(env, steps);
            Ok(TransportTiming {
                env,
                payload_bytes: layout.len() * std::mem::size_of::<f32>(),
                publish_us: publish_us(&layout, reps)?,
                memcpy_us: memcpy_us(layout.len(), reps),
            })
        })
        .collect()
}

/// `rows` samples as a first iteration would have them: normal observations, actions drawn
/// from `model` (so the ratio starts at 1), its log-probs and values, normal advantages.
fn synthetic_batch(
    model: &ActorCritic,
    layout: &ParamLayout,
    rows: usize,
    rng: &mut Rng,
) -> Result<TrainingBatch, BenchError> {
    let obs: Vec<f32> = (0..rows * layout.obs_dim)
        .map(|_| rng.normal() as f32)
        .collect();
    let input = Tensor::from_slice(&obs, (rows, layout.obs_dim), &Device::Cpu)?;
    let means = model.mean(&input)?.to_vec2::<f32>()?;
    let old_values = model.value(&input)?.to_vec1::<f32>()?;
    let log_std = model.log_std.to_vec1::<f32>()?;
    let mut actions = Vec::with_capacity(rows * layout.act_dim);
    let mut old_log_probs = Vec::with_capacity(rows);
    for mean in &means {
        let action: Vec<f32> = mean
            .iter()
            .zip(&log_std)
            .map(|(m, ls)| m + ls.exp() * rng.normal() as f32)
            .collect();
        old_log_probs.push(gaussian_log_prob(mean, &log_std, &action));
        actions.extend(action);
    }
    let advantages: Vec<f32> = (0..rows).map(|_| rng.normal() as f32).collect();
    let returns = old_values
        .iter()
        .zip(&advantages)
        .map(|(v, a)| v + a)
        .collect();
    Ok(TrainingBatch {
        obs,
        actions,
        old_log_probs,
        old_values,
        advantages,
        returns,
        rows,
    })
}

/// Median seconds of `updates` calls of [`Learner::update`] on one synthetic batch of N·T rows
/// of `config`'s environment; the thread count is whatever `RAYON_NUM_THREADS` says now.
fn update_seconds(config: &ValidConfig, updates: usize) -> Result<f64, BenchError> {
    let env = config.run().env;
    let ppo = config.ppo();
    let layout = ParamLayout::new(env.obs_dim(), env.act_dim(), &ppo.hidden_sizes);
    let mut rng = Rng::new(SEED);
    let mut learner = crate::run::fresh_learner(config, &layout, &mut rng)?;
    let model = learner.model(ppo.tanh_mean)?;
    let batch = synthetic_batch(&model, &layout, config.derived().batch_size, &mut rng)?;
    let settings = crate::run::update_settings(config);
    let mut times = Vec::with_capacity(updates);
    for _ in 0..updates.max(1) {
        let start = Instant::now();
        learner.update(&batch, &settings, ppo.learning_rate, &mut rng)?;
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}

/// A study-preset training run of `iterations` on pendulum-swingup, in a temporary run
/// directory that is removed afterwards.
fn train_throughput(iterations: u64, actor_binary: PathBuf) -> Result<TrainThroughput, BenchError> {
    let run_id = unique_run_id("train");
    let names = RunNames::new(&run_id)?;
    let run_dir = std::env::temp_dir().join(&run_id);
    let study = study_config()?;
    let samples = study.derived().batch_size as u64;
    let mut config = study.into_config();
    let env = EnvId::PendulumSwingup;
    config.run.env = env;
    config.run.total_steps = iterations * samples;
    config.run.run_id = Some(run_id);
    config.run.run_dir = Some(run_dir.clone());
    config.system.progress = Progress::Never;
    config.system.checkpoint_every = 0;
    let config = config.validate()?;
    let actors = config.system().actors;
    // The actors inherit the environment: keep their info lines out of the report.
    let actor_logs = ScopedVar::capture("RUST_LOG");
    if actor_logs.original.is_none() {
        actor_logs.set("warn");
    }
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(|source| BenchError::Io {
            what: "cannot start the runtime".into(),
            source,
        })?;
    let ctx = RunContext {
        actor_binary,
        log_json: false,
        progress: false,
        resume: None,
        stop_after_iterations: None,
    };
    let start = Instant::now();
    let summary = train(
        config,
        ctx,
        runtime.handle().clone(),
        Arc::new(AtomicBool::new(false)),
    );
    let wall_s = start.elapsed().as_secs_f64();
    // Waits for the runtime's threads, so the environment is put back with no reader left.
    runtime.shutdown_timeout(Duration::from_secs(1));
    // `train` cleans up after itself except when it fails before its actors are up.
    actor::transport::remove_run_files(&names);
    let removed = std::fs::remove_dir_all(&run_dir);
    let summary = summary?;
    removed.map_err(|source| BenchError::Io {
        what: format!("cannot remove the run directory {}", run_dir.display()),
        source,
    })?;
    Ok(TrainThroughput {
        env,
        actors,
        iterations: summary.iterations,
        global_step: summary.global_step,
        wall_s,
    })
}

/// Env steps per second on one core of this machine, quoted from `shared/specs/ENVS.md`:
/// (JSON name, label, figure). Not measured by this bench.
fn env_references(env: EnvId) -> &'static [(&'static str, &'static str, f64)] {
    match env {
        EnvId::PendulumSwingup => &[("pybullet", "PyBullet", 33_000.0)],
        EnvId::Ant => &[
            ("pybullet", "PyBullet", 2_400.0),
            ("mujoco", "MuJoCo Ant-v5", 5_000.0),
        ],
    }
}

impl TransportTiming {
    pub fn publish_gb_per_s(&self) -> f64 {
        self.payload_bytes as f64 / self.publish_us / 1e3
    }

    pub fn memcpy_gb_per_s(&self) -> f64 {
        self.payload_bytes as f64 / self.memcpy_us / 1e3
    }
}

impl TrainThroughput {
    pub fn steps_per_s(&self) -> f64 {
        self.global_step as f64 / self.wall_s
    }
}

impl BenchReport {
    /// The per-step time the actor loop adds to the bare simulator, in µs.
    fn actor_overhead_us(&self, env: EnvId) -> Option<f64> {
        let rate = |rates: &[EnvRate]| {
            rates
                .iter()
                .find(|r| r.env == env)
                .and_then(|r| match r.rate {
                    Rate::StepsPerS(x) => Some(x),
                    Rate::Skipped(_) => None,
                })
        };
        Some((1.0 / rate(&self.actors)? - 1.0 / rate(&self.envs)?) * 1e6)
    }

    /// One flat JSON object. Keys, `<env>` being each environment's `--env` name:
    /// - `bench.quick`, `bench.wall_s`, `bench.steps_per_actor`
    /// - `env.<env>.steps_per_s` and `env.<env>.speedup_vs_<ref>`, or `env.<env>.skipped` (the
    ///   reason); always `env.<env>.reference_<ref>_steps_per_s` (`<ref>`: `pybullet`, and
    ///   `mujoco` for the Ant)
    /// - `actor.<env>.steps_per_s` and `actor.<env>.overhead_us_per_step`, or `actor.<env>.skipped`
    /// - `transport.<env>.payload_bytes`, `.publish_us`, `.publish_gb_per_s`, `.memcpy_us`,
    ///   `.memcpy_gb_per_s`, `.publish_over_memcpy` (a batch of T steps of that environment's size)
    /// - `learner.update_s_1thread`, `learner.update_s_default`, `learner.default_threads`,
    ///   `learner.fastest_learner_threads` (the `--learner-threads` to pick)
    /// - `train.<env>.steps_per_s`, `.global_step`, `.wall_s`, `.actors`, `.iterations`,
    ///   `.reference_sb3_steps_per_s`, `.speedup_vs_sb3`
    pub fn to_json(&self) -> Value {
        let mut out = Map::new();
        let mut put = |key: String, value: Value| {
            out.insert(key, value);
        };
        put("bench.quick".into(), self.quick.into());
        put("bench.wall_s".into(), self.wall_s.into());
        put("bench.steps_per_actor".into(), self.steps_per_actor.into());
        for EnvRate { env, rate } in &self.envs {
            for (name, _, figure) in env_references(*env) {
                put(
                    format!("env.{env}.reference_{name}_steps_per_s"),
                    (*figure).into(),
                );
                if let Rate::StepsPerS(x) = rate {
                    put(format!("env.{env}.speedup_vs_{name}"), (x / figure).into());
                }
            }
            match rate {
                Rate::StepsPerS(x) => put(format!("env.{env}.steps_per_s"), (*x).into()),
                Rate::Skipped(why) => put(format!("env.{env}.skipped"), why.clone().into()),
            }
        }
        for EnvRate { env, rate } in &self.actors {
            match rate {
                Rate::StepsPerS(x) => put(format!("actor.{env}.steps_per_s"), (*x).into()),
                Rate::Skipped(why) => put(format!("actor.{env}.skipped"), why.clone().into()),
            }
            if let Some(us) = self.actor_overhead_us(*env) {
                put(format!("actor.{env}.overhead_us_per_step"), us.into());
            }
        }
        for t in &self.transport {
            let env = t.env;
            put(
                format!("transport.{env}.payload_bytes"),
                t.payload_bytes.into(),
            );
            put(format!("transport.{env}.publish_us"), t.publish_us.into());
            put(
                format!("transport.{env}.publish_gb_per_s"),
                t.publish_gb_per_s().into(),
            );
            put(format!("transport.{env}.memcpy_us"), t.memcpy_us.into());
            put(
                format!("transport.{env}.memcpy_gb_per_s"),
                t.memcpy_gb_per_s().into(),
            );
            put(
                format!("transport.{env}.publish_over_memcpy"),
                (t.publish_us / t.memcpy_us).into(),
            );
        }
        for x in &self.snapshots {
            let env = x.env;
            put(
                format!("snapshot.{env}.episode_steps"),
                x.episode_steps.into(),
            );
            put(format!("snapshot.{env}.bytes"), x.bytes.into());
            put(format!("snapshot.{env}.encode_us"), x.encode_us.into());
            put(format!("snapshot.{env}.replay_ms"), x.replay_ms.into());
        }
        let u = &self.update;
        put("learner.update_s_1thread".into(), u.one_thread_s.into());
        put("learner.update_s_default".into(), u.default_s.into());
        put("learner.default_threads".into(), u.default_threads.into());
        put(
            "learner.fastest_learner_threads".into(),
            u.fastest_threads().into(),
        );
        let t = &self.train;
        let env = t.env;
        put(format!("train.{env}.steps_per_s"), t.steps_per_s().into());
        put(format!("train.{env}.global_step"), t.global_step.into());
        put(format!("train.{env}.wall_s"), t.wall_s.into());
        put(format!("train.{env}.actors"), t.actors.into());
        put(format!("train.{env}.iterations"), t.iterations.into());
        put(
            format!("train.{env}.reference_sb3_steps_per_s"),
            SB3_TRAIN_STEPS_PER_S.into(),
        );
        put(
            format!("train.{env}.speedup_vs_sb3"),
            (t.steps_per_s() / SB3_TRAIN_STEPS_PER_S).into(),
        );
        Value::Object(out)
    }
}

impl UpdateTiming {
    /// The thread count of the faster setting.
    pub fn fastest_threads(&self) -> usize {
        if self.one_thread_s <= self.default_s {
            1
        } else {
            self.default_threads
        }
    }
}

/// 412345 as "412.3k", 1234567 as "1.23M".
fn si(x: f64) -> String {
    if x >= 1e6 {
        format!("{:.2}M", x / 1e6)
    } else if x >= 1e3 {
        format!("{:.1}k", x / 1e3)
    } else {
        format!("{x:.0}")
    }
}

/// One line of the table: a name, a value and what it is compared with.
fn row(f: &mut fmt::Formatter<'_>, name: &str, value: &str, note: &str) -> fmt::Result {
    writeln!(f, "  {name:<24} {value:>16}   {note}")
}

/// The human table: one section per stage, each number beside its baseline.
impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = self.steps_per_actor;
        if self.quick {
            writeln!(f, "quick bench: every stage shortened, numbers are rough")?;
        }
        writeln!(f, "Simulator: uniform random actions, 1 thread")?;
        for EnvRate { env, rate } in &self.envs {
            let quoted: Vec<String> = env_references(*env)
                .iter()
                .map(|(_, label, figure)| match rate {
                    Rate::StepsPerS(x) => format!("{label} {} ({:.1}x)", si(*figure), x / figure),
                    Rate::Skipped(_) => format!("{label} {}", si(*figure)),
                })
                .collect();
            let quoted = format!("reference, quoted from ENVS.md: {}", quoted.join(", "));
            match rate {
                Rate::StepsPerS(x) => row(f, env.name(), &format!("{} steps/s", si(*x)), &quoted)?,
                Rate::Skipped(why) => row(f, env.name(), "skipped", &format!("{why}; {quoted}"))?,
            }
        }
        writeln!(
            f,
            "Actor loop: simulator + policy + value + normalization, T = {t}, 1 thread"
        )?;
        for EnvRate { env, rate } in &self.actors {
            match (rate, self.actor_overhead_us(*env)) {
                (Rate::StepsPerS(x), Some(us)) => row(
                    f,
                    env.name(),
                    &format!("{} steps/s", si(*x)),
                    &format!("{us:.1} µs/step more than the bare simulator"),
                )?,
                (Rate::StepsPerS(x), None) => {
                    row(f, env.name(), &format!("{} steps/s", si(*x)), "")?
                }
                (Rate::Skipped(why), _) => row(f, env.name(), "skipped", why)?,
            }
        }
        writeln!(
            f,
            "Transport: one batch of T = {t} steps of each size over iceoryx2 (loan, write, send, receive, read), median"
        )?;
        for x in &self.transport {
            row(
                f,
                &format!("{} ({:.0} kB)", x.env.name(), x.payload_bytes as f64 / 1e3),
                &format!("{:.1} µs", x.publish_us),
                &format!(
                    "{:.1} GB/s; memcpy {:.1} µs, {:.1} GB/s ({:.1}x faster)",
                    x.publish_gb_per_s(),
                    x.memcpy_us,
                    x.memcpy_gb_per_s(),
                    x.publish_us / x.memcpy_us
                ),
            )?;
        }
        writeln!(
            f,
            "Exact-resume snapshot of an episode in progress: encoded with every batch, replayed once at a resume"
        )?;
        for x in &self.snapshots {
            let batch = self.actors.iter().find_map(|r| match r {
                EnvRate {
                    env,
                    rate: Rate::StepsPerS(per_s),
                } if *env == x.env => Some(t as f64 / per_s * 1e6),
                _ => None,
            });
            let share = batch.map_or(String::new(), |us| {
                format!("{:.3}% of collecting a batch; ", 100.0 * x.encode_us / us)
            });
            row(
                f,
                &format!(
                    "{} ({} steps, {:.1} kB)",
                    x.env.name(),
                    x.episode_steps,
                    x.bytes as f64 / 1e3
                ),
                &format!("{:.1} µs", x.encode_us),
                &format!("{share}replay at resume {:.1} ms", x.replay_ms),
            )?;
        }
        let u = &self.update;
        writeln!(
            f,
            "Learner update: N·T = {}, K = {}, M = {}, median of {}",
            u.samples, u.epochs, u.minibatch_size, u.timed_updates
        )?;
        let fastest = |threads| {
            if u.fastest_threads() == threads {
                "fastest"
            } else {
                ""
            }
        };
        row(
            f,
            "1 thread",
            &format!("{:.3} s", u.one_thread_s),
            fastest(1),
        )?;
        row(
            f,
            &format!("default ({} threads)", u.default_threads),
            &format!("{:.3} s", u.default_s),
            fastest(u.default_threads),
        )?;
        writeln!(f, "  pick: --learner-threads {}", u.fastest_threads())?;
        let r = &self.train;
        writeln!(
            f,
            "Training: {}, {} actor processes, {} iterations, {} steps in {:.1} s (start-up and shutdown included)",
            r.env, r.actors, r.iterations, r.global_step, r.wall_s
        )?;
        row(
            f,
            r.env.name(),
            &format!("{} steps/s", si(r.steps_per_s())),
            &format!(
                "reference: SB3 {} steps/s, study hyperparameters, this machine ({:.1}x)",
                si(SB3_TRAIN_STEPS_PER_S),
                r.steps_per_s() / SB3_TRAIN_STEPS_PER_S
            ),
        )?;
        writeln!(f, "bench took {:.1} s", self.wall_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A study config shrunk to N·T = 128 (T = 64), K = 1, so every stage runs in milliseconds.
    fn tiny_config() -> ValidConfig {
        let mut config = study_config().unwrap().into_config();
        config.ppo.samples_per_iteration = Some(128);
        config.ppo.epochs = 1;
        config.validate().unwrap()
    }

    /// Invariant: the memcpy and transport timings are positive and finite, and the JSON report
    /// is one flat object with exactly the documented keys, all numbers finite.
    #[test]
    fn bench_timings_are_positive_and_json_keys_are_documented() {
        actor::transport::quiet_iceoryx_logs();
        let config = tiny_config();
        let steps = config.derived().steps_per_actor;
        let transport = transport_timings(steps, 5).unwrap();
        for t in &transport {
            for x in [
                t.publish_us,
                t.memcpy_us,
                t.publish_gb_per_s(),
                t.memcpy_gb_per_s(),
            ] {
                assert!(x.is_finite() && x > 0.0, "{t:?}");
            }
        }
        let envs = env_rates(Duration::ZERO);
        let report = BenchReport {
            quick: true,
            wall_s: 1.0,
            steps_per_actor: steps,
            actors: actor_rates(&config, Duration::ZERO).unwrap(),
            transport,
            snapshots: snapshot_timings(&config, 5).unwrap(),
            update: update_timing(
                &config,
                &Sizes::QUICK,
                update_seconds(&config, 1).unwrap(),
                update_seconds(&config, 1).unwrap(),
                candle_core::utils::get_num_threads(),
            ),
            // Training spawns the actor binary, which unit tests do not build; its keys come
            // from the same code whatever the numbers.
            train: TrainThroughput {
                env: EnvId::PendulumSwingup,
                actors: 2,
                iterations: 1,
                global_step: 128,
                wall_s: 0.5,
            },
            envs,
        };
        let Value::Object(json) = report.to_json() else {
            panic!("the report is not a JSON object")
        };
        let mut expected: Vec<String> = [
            "bench.quick",
            "bench.wall_s",
            "bench.steps_per_actor",
            "learner.update_s_1thread",
            "learner.update_s_default",
            "learner.default_threads",
            "learner.fastest_learner_threads",
        ]
        .map(String::from)
        .into();
        for env in EnvId::ALL {
            let measured = try_make(env).is_ok();
            let refs: &[&str] = match env {
                EnvId::PendulumSwingup => &["pybullet"],
                EnvId::Ant => &["pybullet", "mujoco"],
            };
            for r in refs {
                expected.push(format!("env.{env}.reference_{r}_steps_per_s"));
                if measured {
                    expected.push(format!("env.{env}.speedup_vs_{r}"));
                }
            }
            let stage_keys: &[&str] = if measured {
                &[
                    "env.{}.steps_per_s",
                    "actor.{}.steps_per_s",
                    "actor.{}.overhead_us_per_step",
                    "snapshot.{}.episode_steps",
                    "snapshot.{}.bytes",
                    "snapshot.{}.encode_us",
                    "snapshot.{}.replay_ms",
                ]
            } else {
                &["env.{}.skipped", "actor.{}.skipped"]
            };
            expected.extend(stage_keys.iter().map(|k| k.replace("{}", env.name())));
            for metric in [
                "payload_bytes",
                "publish_us",
                "publish_gb_per_s",
                "memcpy_us",
                "memcpy_gb_per_s",
                "publish_over_memcpy",
            ] {
                expected.push(format!("transport.{env}.{metric}"));
            }
        }
        for metric in [
            "steps_per_s",
            "global_step",
            "wall_s",
            "actors",
            "iterations",
            "reference_sb3_steps_per_s",
            "speedup_vs_sb3",
        ] {
            expected.push(format!("train.pendulum-swingup.{metric}"));
        }
        expected.sort();
        let mut keys: Vec<String> = json.keys().cloned().collect();
        keys.sort();
        assert_eq!(keys, expected);
        for (key, value) in &json {
            match value {
                Value::Number(n) => assert!(n.as_f64().is_some_and(f64::is_finite), "{key}"),
                Value::String(_) => assert!(key.ends_with(".skipped"), "{key}"),
                Value::Bool(_) => assert_eq!(key, "bench.quick"),
                other => panic!("{key} is {other}, not a flat value"),
            }
        }
        assert!(!report.to_string().is_empty());
    }
}
