//! The stages of `learner bench` and the order they run in (see the module above).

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

/// The training runs, each `learner --actors 2` with these flags: per environment the first is
/// the default command (Algorithm 2 exactly, one environment per actor), the baseline of the
/// others.
const TRAIN_MODES: [TrainMode; 7] = [
    TrainMode::local(EnvId::PendulumSwingup, 1, 0),
    TrainMode::local(EnvId::PendulumSwingup, 16, 0),
    TrainMode::local(EnvId::PendulumSwingup, 16, 1),
    TrainMode::local(EnvId::Ant, 1, 0),
    TrainMode::local(EnvId::Ant, 4, 1),
    // Remote actors (zenoh over TCP on loopback) against as many local ones: 4 actors, the
    // last 2 remote, beside 4 local.
    TrainMode {
        actors: 4,
        ..TrainMode::local(EnvId::Ant, 1, 0)
    },
    TrainMode {
        actors: 4,
        remote_actors: 2,
        ..TrainMode::local(EnvId::Ant, 1, 0)
    },
];

/// One training run's flags beside the study preset.
#[derive(Debug, Clone, Copy)]
struct TrainMode {
    env: EnvId,
    actors: usize,
    /// Of the actors, how many join over zenoh (`actor --connect`) instead of being spawned.
    remote_actors: usize,
    envs_per_actor: usize,
    policy_lag: u64,
}

impl TrainMode {
    const fn local(env: EnvId, envs_per_actor: usize, policy_lag: u64) -> Self {
        Self {
            env,
            actors: 2,
            remote_actors: 0,
            envs_per_actor,
            policy_lag,
        }
    }
}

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

/// What `actor bench` measures: the study preset's initial policy, T of a study run.
fn actor_bench_spec(config: &ValidConfig, sizes: &Sizes) -> ActorBenchSpec {
    let ppo = config.ppo();
    ActorBenchSpec {
        seed: SEED,
        steps_per_actor: config.derived().steps_per_actor,
        envs_per_actor: ENVS_PER_ACTOR.to_vec(),
        simulator_budget_s: sizes.simulator_budget_s,
        actor_budget_s: sizes.actor_budget_s,
        snapshot_steps: sizes.snapshot_steps,
        policy: PolicySpec {
            hidden_sizes: ppo.hidden_sizes.clone(),
            tanh_mean: ppo.tanh_mean,
            ortho_init: ppo.ortho_init,
            init_log_std: config.derived().init_log_std,
            normalize_obs: ppo.normalize_obs,
            norm_eps: ppo.norm_eps,
            obs_clip: ppo.obs_clip,
        },
    }
}

/// Runs `actor bench` (one actor process, as a run starts it) and reads its JSON report.
fn actor_bench(actor_binary: &Path, spec: &ActorBenchSpec) -> Result<ActorBenchReport, BenchError> {
    let spec = serde_json::to_string(spec).map_err(|e| BenchError::ActorBench(e.to_string()))?;
    let output = std::process::Command::new(actor_binary)
        .args(protocol::ActorBenchArgs { spec }.to_args())
        .stdin(std::process::Stdio::null())
        .output()
        .map_err(|source| BenchError::Io {
            what: format!("cannot run {}", actor_binary.display()),
            source,
        })?;
    if !output.status.success() {
        return Err(BenchError::ActorBench(format!(
            "{} ({})",
            String::from_utf8_lossy(&output.stderr).trim(),
            output.status
        )));
    }
    serde_json::from_slice(&output.stdout)
        .map_err(|e| BenchError::ActorBench(format!("unreadable report: {e}")))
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
    protocol::transport::remove_run_files(&names);
    timed
}

fn publish_and_receive_us(names: &RunNames, len: usize, reps: usize) -> Result<f64, BenchError> {
    let config = protocol::transport::iceoryx_config(names)?;
    // Declaration order is reverse drop order: ports, then services, then the node.
    let node = protocol::transport::build_node(&config, "ppo-bench", SignalHandlingMode::Disabled)?;
    protocol::transport::restrict_global_segment(&config)?;
    let services = RunServices::create(&node, names, Capacity { actors: 1 })?;
    let publisher = services.rollout_publisher(len)?;
    let subscriber = services.rollout_subscriber()?;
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

/// A free TCP port on loopback.
fn free_port() -> Result<u16, BenchError> {
    let io = |source| BenchError::Io {
        what: "cannot find a free TCP port".into(),
        source,
    };
    let listener = std::net::TcpListener::bind("127.0.0.1:0").map_err(io)?;
    Ok(listener.local_addr().map_err(io)?.port())
}

/// Median µs of one rollout batch of `layout` from a remote actor's bridge to the learner's, as
/// they send it: frame (header fields, payload floats, HMAC), a zenoh put over TCP on loopback
/// between two sessions of this process, then verify and decode back into floats.
fn zenoh_us(layout: &RolloutLayout, reps: usize) -> Result<f64, BenchError> {
    use remote::codec::{bytes_to_floats, decode_rollout_header, encode_rollout_header};
    use remote::frame::{Kind, RunKey};
    use zenoh::Wait;
    let zenoh = |e: zenoh::Error| BenchError::Zenoh(e.to_string());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let config = |listen: &[String], connect: &[String]| {
        remote::keys::session_config(listen, connect).map_err(|e| BenchError::Zenoh(e.to_string()))
    };
    let learner = zenoh::open(config(std::slice::from_ref(&endpoint), &[])?)
        .wait()
        .map_err(zenoh)?;
    let actor = zenoh::open(config(&[], std::slice::from_ref(&endpoint))?)
        .wait()
        .map_err(zenoh)?;
    let key_expr = "ppo/bench/up/0";
    let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
    let _subscriber = learner
        .declare_subscriber(key_expr)
        .callback(move |sample| {
            let _ = tx.send(sample.payload().to_bytes().into_owned());
        })
        .wait()
        .map_err(zenoh)?;
    let publisher = actor
        .declare_publisher(key_expr)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(zenoh)?;
    let key = RunKey::derive(b"the bench's secret, 16 bytes or more", "bench");
    let header = RolloutHeader::default();
    let payload = payload_pattern(layout.len());
    let mut received = vec![0.0f32; layout.len()];
    // The subscription reaches the publisher's session a moment after it is declared.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        publisher.put(vec![0u8]).wait().map_err(zenoh)?;
        if rx.recv_timeout(Duration::from_millis(50)).is_ok() {
            break;
        }
        if Instant::now() > deadline {
            return Err(BenchError::NotReceived);
        }
    }
    while rx.try_recv().is_ok() {}
    let timed = median_us::<BenchError>(reps, || {
        let frame = key.encode(
            Kind::Rollout,
            0,
            &[
                &encode_rollout_header(&header),
                &remote::codec::floats_to_bytes(&payload),
            ],
        );
        publisher.put(frame).wait().map_err(zenoh)?;
        let bytes = rx
            .recv_timeout(Duration::from_secs(10))
            .map_err(|_| BenchError::NotReceived)?;
        let frame = key
            .decode(&bytes)
            .map_err(|e| BenchError::Zenoh(e.to_string()))?;
        let (_, floats) = decode_rollout_header(frame.body).ok_or(BenchError::NotReceived)?;
        bytes_to_floats(floats, &mut received);
        std::hint::black_box(&mut received);
        Ok(())
    });
    let _ = actor.close().wait();
    let _ = learner.close().wait();
    timed
}

/// Transport and memcpy of one batch of T steps, at each environment's size.
fn transport_timings(
    steps: usize,
    reps: usize,
) -> Result<BTreeMap<EnvId, TransportTiming>, BenchError> {
    EnvId::ALL
        .into_iter()
        .map(|env| {
            let layout = RolloutLayout::new(env, steps);
            let timing = TransportTiming::new(
                layout.len() * std::mem::size_of::<f32>(),
                publish_us(&layout, reps)?,
                memcpy_us(layout.len(), reps),
                zenoh_us(&layout, reps)?,
            );
            Ok((env, timing))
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

/// Median seconds of `updates` PPO updates with `backend` on one synthetic batch of N·T rows of
/// `config`'s environment; candle's thread count is whatever `RAYON_NUM_THREADS` says now, the
/// fused update's is `fused_threads`.
fn update_seconds(
    config: &ValidConfig,
    backend: UpdateBackend,
    fused_threads: usize,
    updates: usize,
) -> Result<f64, BenchError> {
    let env = config.run().env;
    let ppo = config.ppo();
    let layout = ParamLayout::new(env.obs_dim(), env.act_dim(), &ppo.hidden_sizes);
    let mut rng = Rng::new(SEED);
    let mut learner = learner::train::state::fresh_learner(config, &layout, &mut rng)?;
    let model = learner.model(ppo.tanh_mean)?;
    let batch = synthetic_batch(&model, &layout, config.derived().batch_size, &mut rng)?;
    let settings = learner::ppo::update::UpdateSettings::from_config(config);
    let mut times = Vec::with_capacity(updates);
    for _ in 0..updates.max(1) {
        let start = Instant::now();
        match backend {
            UpdateBackend::Candle => {
                learner.update(&batch, &settings, ppo.learning_rate, &mut rng)?
            }
            UpdateBackend::Fused => learner.update_fused_on(
                &batch,
                &settings,
                ppo.learning_rate,
                &mut rng,
                fused_threads,
            )?,
        };
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}

/// A study-preset training run of `iterations` on pendulum-swingup, in a temporary run
/// directory that is removed afterwards.
fn train_throughput(
    mode: &TrainMode,
    iterations: u64,
    actor_binary: &Path,
) -> Result<TrainThroughput, BenchError> {
    let run_id = unique_run_id("train");
    let names = RunNames::new(&run_id)?;
    let run_dir = std::env::temp_dir().join(&run_id);
    let study = study_config()?;
    let samples = study.derived().batch_size as u64;
    let mut config = study.into_config();
    let env = mode.env;
    config.run.env = env;
    config.system.envs_per_actor = mode.envs_per_actor;
    config.system.policy_lag = mode.policy_lag;
    config.system.actors = mode.actors;
    config.system.remote_actors = mode.remote_actors;
    let key_file = run_dir.with_extension("key");
    if mode.remote_actors > 0 {
        config.system.listen = Some(format!("tcp/127.0.0.1:{}", free_port()?));
        config.system.key_file = Some(key_file.clone());
        remote::create_key_file(&key_file).map_err(|e| BenchError::Zenoh(e.to_string()))?;
    }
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
        actor_logs.set("warn,zenoh=error");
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
        actor_binary: actor_binary.to_owned(),
        log_json: false,
        progress: false,
        resume: None,
        auto_resume: false,
        stop_after_iterations: None,
    };
    let start = Instant::now();
    let remote_actors = start_remote_actors(&config, actor_binary, &key_file)?;
    let summary = train(
        config,
        ctx,
        runtime.handle().clone(),
        Arc::new(AtomicBool::new(false)),
    );
    let wall_s = start.elapsed().as_secs_f64();
    for mut actor in remote_actors {
        // Stopped by the learner at the end of the run; one that is not is not waited for.
        let deadline = Instant::now() + Duration::from_secs(10);
        while matches!(actor.try_wait(), Ok(None)) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = actor.kill();
        let _ = actor.wait();
    }
    let _ = std::fs::remove_file(&key_file);
    // Waits for the runtime's threads, so the environment is put back with no reader left.
    runtime.shutdown_timeout(Duration::from_secs(1));
    // `train` cleans up after itself except when it fails before its actors are up.
    protocol::transport::remove_run_files(&names);
    let removed = std::fs::remove_dir_all(&run_dir);
    let summary = summary?;
    removed.map_err(|source| BenchError::Io {
        what: format!("cannot remove the run directory {}", run_dir.display()),
        source,
    })?;
    Ok(TrainThroughput::new(
        (
            env,
            actors,
            mode.remote_actors,
            mode.envs_per_actor,
            mode.policy_lag,
        ),
        summary.iterations,
        summary.global_step,
        wall_s,
    ))
}

/// The remote actors of a training run (its last `remote_actors` ids), as another host would
/// start them: `actor --connect` with the run's key; they wait for the learner to listen.
fn start_remote_actors(
    config: &ValidConfig,
    actor_binary: &Path,
    key_file: &Path,
) -> Result<Vec<std::process::Child>, BenchError> {
    let system = config.system();
    let Some(endpoint) = &system.listen else {
        return Ok(Vec::new());
    };
    let run_id = config.run().run_id.clone().unwrap_or_default();
    (system.actors - system.remote_actors..system.actors)
        .map(|id| {
            let args = protocol::ActorArgs {
                seed: config.run().seed,
                connect: Some(endpoint.clone()),
                key_file: Some(key_file.to_owned()),
                ..protocol::ActorArgs::new(&run_id, id as u32, config.run().env)
            };
            std::process::Command::new(actor_binary)
                .args(args.to_args())
                .stdin(std::process::Stdio::null())
                .spawn()
                .map_err(|source| BenchError::Io {
                    what: format!("cannot start remote actor {id}"),
                    source,
                })
        })
        .collect()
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
            assert_eq!(keys, ["ant", "pendulum-swingup"], "{stage}");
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
