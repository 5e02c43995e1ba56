//! The stages of `learner bench` and the order they run in (see the module above).

//!
//! - `actor_side`: what `actor bench` measures in an actor process.
//! - `transport`: a batch over iceoryx2 and over zenoh.
//! - `update`: one PPO update, fused and candle.
//! - `train`: short training runs with spawned actors.

mod actor_side;
mod train;
mod transport;
mod update;

use actor_side::{actor_bench, actor_bench_spec};
use train::{train_throughput, TRAIN_MODES};
use transport::{free_port, transport_timings};
use update::update_seconds;

use super::report::{
    ActorLoop, BenchReport, SimulatorRate, TrainThroughput, TransportTiming, UpdateTiming,
};
use super::BenchArgs;
use candle_core::{Device, Tensor};
use iceoryx2::prelude::*;
use learner::config::{Config, ConfigError, Overrides, Progress, UpdateBackend, ValidConfig};
use learner::error::LearnerError;
use learner::train::batch::TrainingBatch;
use learner::train::{train, RunContext};
use model::policy::{gaussian_log_prob, ActorCritic};
use protocol::bench::{ActorBenchReport, ActorBenchSpec, PolicySpec};
use protocol::ports::{Capacity, RunServices};
use protocol::transport::TransportError;
use protocol::{EnvId, ParamLayout, ProtocolError, RolloutHeader, RolloutLayout, RunNames};
use rng::Rng;
use std::collections::BTreeMap;
use std::convert::Infallible;
use std::ffi::OsString;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Seed of every random choice of the bench, so two runs do the same work.
const SEED: u64 = 1;

/// The actor loop is measured for each of these environments per actor (1 is the baseline).
const ENVS_PER_ACTOR: [usize; 3] = [1, 4, 16];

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
    /// `actor bench` failed or printed something that is not its report.
    #[error("actor bench: {0}")]
    ActorBench(String),
    /// The subscriber found nothing right after the publisher sent a batch.
    #[error("the rollout batch just published was not received")]
    NotReceived,
    /// The zenoh measurement or the remote actors of a training run failed.
    #[error("{0}")]
    Zenoh(String),
}

/// How long each stage runs: the full bench, `--quick`, and the unit test.
#[derive(Debug, Clone, Copy)]
struct Sizes {
    /// Stepping time per environment, in s.
    simulator_budget_s: f64,
    /// Collecting time per environment, in s; at least one batch of T steps.
    actor_budget_s: f64,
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
        simulator_budget_s: 1.0,
        actor_budget_s: 1.0,
        transport_reps: 2000,
        update_iterations: 3,
        train_iterations: 40,
        snapshot_steps: 999,
    };
    const QUICK: Sizes = Sizes {
        simulator_budget_s: 0.05,
        actor_budget_s: 0.0,
        transport_reps: 50,
        update_iterations: 1,
        train_iterations: 4,
        snapshot_steps: 50,
    };
}

/// Run every stage; `--quick` shortens each so the whole bench takes a few seconds.
pub fn run(args: &BenchArgs) -> Result<BenchReport, BenchError> {
    let started = Instant::now();
    let sizes = if args.quick {
        Sizes::QUICK
    } else {
        Sizes::FULL
    };
    let actor_binary = learner::train::actor_binary().map_err(BenchError::ActorBinaryMissing)?;
    // NOTE: candle reads RAYON_NUM_THREADS at every matmul; actors run with 1 (the supervisor
    // sets it), so the single-process stages do too unless the caller chose otherwise.
    let rayon_threads = ScopedVar::capture("RAYON_NUM_THREADS");
    if rayon_threads.original.is_none() {
        rayon_threads.set("1");
    }
    let config = study_config()?;
    let actor_side = actor_bench(&actor_binary, &actor_bench_spec(&config, &sizes))?;
    let transport = transport_timings(config.derived().steps_per_actor, sizes.transport_reps)?;
    let reps = sizes.update_iterations;
    let mut learner = BTreeMap::new();
    for env in EnvId::ALL {
        let config = study_config_for(env)?;
        rayon_threads.set("1");
        let candle_s = update_seconds(&config, UpdateBackend::Candle, 1, reps)?;
        let fused_s = update_seconds(&config, UpdateBackend::Fused, 1, reps)?;
        let fused_two_s = update_seconds(&config, UpdateBackend::Fused, 2, reps)?;
        rayon_threads.restore();
        let default_threads = candle_core::utils::get_num_threads();
        let default_s = update_seconds(&config, UpdateBackend::Candle, 1, reps)?;
        let d = config.derived();
        let timing = UpdateTiming::new(
            (d.batch_size, config.ppo().epochs, d.minibatch_size),
            reps,
            (candle_s, fused_s, fused_two_s),
            (default_s, default_threads),
        );
        learner.insert(env, timing);
    }
    // The training run uses the threads `learner` picks by default (automatic: one, unless the
    // caller set RAYON_NUM_THREADS).
    if rayon_threads.original.is_none() {
        rayon_threads.set("1");
    }
    let train = TRAIN_MODES
        .iter()
        .map(|mode| train_throughput(mode, sizes.train_iterations, &actor_binary))
        .collect::<Result<Vec<_>, _>>()?;
    let d = config.derived();
    Ok(report(
        args.quick,
        started.elapsed().as_secs_f64(),
        d.steps_per_actor,
        actor_side,
        transport,
        learner,
        train,
    ))
}

/// The report of the measured figures; derived figures are computed here, once.
fn report(
    quick: bool,
    wall_s: f64,
    steps_per_actor: usize,
    actor_side: ActorBenchReport,
    transport: BTreeMap<EnvId, TransportTiming>,
    learner: BTreeMap<EnvId, UpdateTiming>,
    train: Vec<TrainThroughput>,
) -> BenchReport {
    let simulator = actor_side
        .simulator
        .iter()
        .map(|(&env, &rate)| (env, SimulatorRate::new(env, rate)))
        .collect();
    let actor_loop = actor_side
        .actor_loop
        .iter()
        .map(|(&env, by_envs)| {
            let rows = by_envs
                .iter()
                .map(|(&envs, &rate)| (envs, ActorLoop::new(rate)))
                .collect();
            (env, rows)
        })
        .collect();
    BenchReport {
        quick,
        machine: crate::study::provenance::this_machine(),
        wall_s,
        steps_per_actor,
        simulator,
        actor_loop,
        transport,
        snapshot: actor_side.snapshot,
        forward: actor_side.forward,
        learner,
        train,
    }
}

/// The study preset, as `learner` trains without flags.
fn study_config() -> Result<ValidConfig, ConfigError> {
    Config::resolve(None, None, &Overrides::default())
}

/// The study preset on `env`.
fn study_config_for(env: EnvId) -> Result<ValidConfig, ConfigError> {
    let mut config = study_config()?.into_config();
    config.run.env = env;
    config.validate()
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

/// A run id no other run or bench on this host uses: the pid and the clock's nanoseconds
/// within the second, short enough for the run-id limit (`bench-transport-…` is 33 at most).
fn unique_run_id(stage: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("bench-{stage}-{}-{nanos}", std::process::id())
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

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::bench::{ActorLoopRate, ForwardTiming, SnapshotTiming};
    use serde_json::Value;

    /// A study config shrunk to N·T = 128 (T = 64), K = 1, so every stage runs in milliseconds.
    fn tiny_config() -> ValidConfig {
        let mut config = study_config().unwrap().into_config();
        config.ppo.samples_per_iteration = Some(128);
        config.ppo.epochs = 1;
        config.validate().unwrap()
    }

    /// Invariant: the memcpy, transport and update timings are positive and finite, derived
    /// figures follow from the measured ones, and the JSON report has one section per stage
    /// with every environment in each, all numbers finite.
    #[test]
    fn bench_timings_are_positive_and_the_report_is_complete() {
        protocol::transport::quiet_iceoryx_logs();
        let config = tiny_config();
        let steps = config.derived().steps_per_actor;
        let transport = transport_timings(steps, 5).unwrap();
        for t in transport.values() {
            for x in [
                t.publish_us,
                t.memcpy_us,
                t.publish_gb_per_s,
                t.memcpy_gb_per_s,
            ] {
                assert!(x.is_finite() && x > 0.0, "{t:?}");
            }
        }
        let update_s = update_seconds(&config, UpdateBackend::Candle, 1, 1).unwrap();
        let fused_s = update_seconds(&config, UpdateBackend::Fused, 1, 1).unwrap();
        let fused_two_s = update_seconds(&config, UpdateBackend::Fused, 2, 1).unwrap();
        assert!(update_s.is_finite() && update_s > 0.0);
        assert!(fused_s.is_finite() && fused_s > 0.0);
        assert!(fused_two_s.is_finite() && fused_two_s > 0.0);
        // The actor side and the training run spawn the binaries, which unit tests do not
        // build; their sections come from the same code whatever the numbers.
        let per_env = |x: f64| EnvId::ALL.into_iter().map(|e| (e, x)).collect();
        let snapshot = SnapshotTiming {
            episode_steps: 5,
            bytes: 100,
            encode_us: 1.0,
            replay_ms: 1.0,
        };
        let by_envs = |x: f64| {
            let rate = |e: usize| ActorLoopRate {
                steps_per_s: x * e as f64,
                simulator_us_per_step: 400.0 / e as f64,
            };
            ENVS_PER_ACTOR.iter().map(|&e| (e, rate(e))).collect()
        };
        let actor_side = ActorBenchReport {
            simulator: per_env(2000.0),
            actor_loop: EnvId::ALL
                .into_iter()
                .map(|e| (e, by_envs(1000.0)))
                .collect(),
            snapshot: EnvId::ALL
                .into_iter()
                .map(|e| (e, snapshot.clone()))
                .collect(),
            forward: EnvId::ALL
                .into_iter()
                .map(|e| {
                    let timing = ForwardTiming {
                        plain_us: 2.0,
                        candle_us: 10.0,
                    };
                    (e, timing)
                })
                .collect(),
        };
        let timing = UpdateTiming::new(
            (128, 1, 64),
            1,
            (update_s, fused_s, fused_two_s),
            (2.0 * update_s, 2),
        );
        assert_eq!(timing.fastest_learner_threads, 1);
        assert_eq!(timing.fused_speedup, update_s / fused_s);
        assert_eq!(timing.fused_two_threads_speedup, update_s / fused_two_s);
        let learner = EnvId::ALL
            .into_iter()
            .map(|e| (e, timing.clone()))
            .collect();
        let train = vec![
            TrainThroughput::new((EnvId::PendulumSwingup, 2, 0, 1, 0), 1, 128, 0.5),
            TrainThroughput::new((EnvId::Ant, 2, 0, 1, 0), 1, 1440, 1.0),
        ];
        let report = report(true, 1.0, steps, actor_side, transport, learner, train);
        assert_eq!(
            report.actor_loop[&EnvId::Ant][&1].overhead_us_per_step,
            600.0
        );
        assert_eq!(
            report.actor_loop[&EnvId::Ant][&4].overhead_us_per_step,
            150.0
        );
        assert_eq!(report.actor_loop[&EnvId::Ant][&4].steps_per_s, 4000.0);
        assert_eq!(
            report.simulator[&EnvId::Ant].references["mujoco"].speedup,
            0.4
        );
        let json = serde_json::to_value(&report).unwrap();
        for stage in [
            "simulator",
            "actor_loop",
            "transport",
            "snapshot",
            "forward",
        ] {
            let keys: Vec<&String> = json[stage].as_object().unwrap().keys().collect();
            let mut every_env: Vec<&str> = EnvId::ALL.map(EnvId::name).to_vec();
            every_env.sort_unstable();
            assert_eq!(keys, every_env, "{stage}");
        }
        fn all_finite(key: &str, value: &Value) {
            match value {
                Value::Number(n) => assert!(n.as_f64().is_some_and(f64::is_finite), "{key}"),
                Value::Object(map) => map.iter().for_each(|(k, v)| all_finite(k, v)),
                Value::Array(items) => items.iter().for_each(|v| all_finite(key, v)),
                Value::Bool(_) | Value::String(_) => {}
                other => panic!("{key} is {other}"),
            }
        }
        all_finite("report", &json);
        assert_eq!(json["train"][0]["steps_per_s"], 256.0);
        // Each environment against SB3's own figure on it, not the swing-up's.
        assert_eq!(json["train"][1]["reference_sb3_steps_per_s"], 720.0);
        assert_eq!(json["train"][1]["speedup_vs_sb3"], 2.0);
        let table = report.to_string();
        for line in [
            "Simulator",
            "Actor loop",
            "Transport",
            "snapshot",
            "Learner update",
            "Training",
        ] {
            assert!(table.contains(line), "no {line} in\n{table}");
        }
        assert!(table.contains("SB3 720 steps/s quoted (2.0x)"), "{table}");
        assert!(
            table.contains("through candle tensors 10.0 µs, the baseline (5.0x)"),
            "{table}"
        );
        assert!(
            table.starts_with(&format!("Machine: {}\n", report.machine))
                && report.machine.contains(" cores, "),
            "{table}"
        );
        assert_eq!(json["machine"], report.machine.as_str());
    }
}
