//! Short real training runs with spawned actor processes, in each of the bench's modes.

use super::*;

/// The training runs, each `learner --actors 2` with these flags: per environment the first is
/// the default command (Algorithm 2 exactly, one environment per actor), the baseline of the
/// others.
pub(super) const TRAIN_MODES: [TrainMode; 7] = [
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
pub(super) struct TrainMode {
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

/// A study-preset training run of `iterations` on pendulum-swingup, in a temporary run
/// directory that is removed afterwards.
pub(super) fn train_throughput(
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
pub(super) fn start_remote_actors(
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
