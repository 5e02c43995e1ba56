//! The learner process, Algorithm 2 of the PPO paper: broadcast θ_old (version v), wait for the
//! N batches of version v, run K epochs of PPO, v ← v + 1; until the step budget is spent.
//!
//! All wiring happens here, once, at start-up. Shutdown is injected (`stop`), so tests can drive
//! it; iceoryx2 and candle live on this (blocking) thread, tokio owns children and signals.

use crate::batch::{self, AdvantageEstimator, Normalizers};
use crate::checkpoint::{self, CheckpointStats};
use crate::config::{self, ValidConfig};
use crate::metrics::{IterationMetrics, MetricsWriter};
use crate::optim::{Adam, AdamConfig};
use crate::ports::LearnerPorts;
use crate::ppo::loss::ValueLossKind;
use crate::supervisor::{ActorLaunch, Supervisor};
use crate::update::{AdvantageNorm, Learner, Objective, UpdateSettings};
use candle_core::{Device, Tensor, Var};
use model::init::initial_params;
use model::normalize::{RewardScaler, RunningMeanStd};
use protocol::weights::WeightsLayout;
use protocol::{
    ActorMessage, Command, EnvId, EpisodeSnapshot, ParamLayout, RestoreMessage, RolloutLayout,
    RunNames, WeightsHeader, MAX_ACTORS, MAX_HIDDEN_LAYERS, PROTOCOL_VERSION,
};
use rng::Rng;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;
use tracing::{debug, error, info, info_span, warn};

#[derive(Debug, Error)]
pub enum LearnerError {
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    #[error(transparent)]
    Transport(#[from] protocol::transport::TransportError),
    #[error(transparent)]
    Protocol(#[from] protocol::ProtocolError),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error("model: {0}")]
    Model(#[from] candle_core::Error),
    /// The run directory cannot be created or written.
    #[error("run directory {path}: {source}")]
    RunDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// An actor could not be started.
    #[error("cannot start actor {actor_id} ({binary}): {source}")]
    Spawn {
        actor_id: u32,
        binary: PathBuf,
        source: std::io::Error,
    },
    /// An actor died and the restart budget is spent (or restarts are impossible).
    #[error("actor {actor_id} died ({status}) and cannot be replaced: {why}")]
    ActorDied {
        actor_id: u32,
        status: String,
        why: String,
    },
    /// A fresh run would overwrite the checkpoint of an earlier one.
    #[error("run directory {} already holds a checkpoint: continue that run with `--resume {}` (or `--auto-resume`), or give another --run-dir", path.display(), path.display())]
    RunExists { path: PathBuf },
    /// Actors did not connect or deliver in time.
    #[error("timed out after {seconds:.0} s waiting for {what}")]
    Timeout { what: String, seconds: f64 },
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub run_id: String,
    pub run_dir: PathBuf,
    pub iterations: u64,
    pub global_step: u64,
    pub last_return: Option<f64>,
    /// The run ended because `stop` was raised, not because the budget was spent.
    pub interrupted: bool,
}

/// Process-level inputs besides the config.
#[derive(Debug, Clone)]
pub struct RunContext {
    pub actor_binary: PathBuf,
    pub log_json: bool,
    pub progress: bool,
    /// Continue the run in this directory from its checkpoint.
    pub resume: Option<PathBuf>,
    /// Train at most this many iterations in this session, then checkpoint and exit (the run
    /// continues with `resume`).
    pub stop_after_iterations: Option<u64>,
}

/// What a checkpoint carries beyond parameters and observation statistics, so a resumed run
/// continues where the last one stopped.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct ResumeState {
    iteration: u64,
    global_step: u64,
    policy_version: u64,
    kl_beta: f64,
    rng: Rng,
    norms: Normalizers,
    adam: crate::optim::AdamState,
    counters: Counters,
    /// The resolved config the run was trained with, so the checkpoint is complete by itself.
    config_toml: String,
}

/// The checkpoint's file name inside a run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";

/// The run directory a config names: `run.run_dir`, else `runs/<run_id>` when the run id is
/// fixed; `None` when both are left to the defaults (a new, unique run id).
pub fn configured_run_dir(config: &ValidConfig) -> Option<PathBuf> {
    let run = config.run();
    run.run_dir
        .clone()
        .or_else(|| run.run_id.as_ref().map(|id| PathBuf::from("runs").join(id)))
}

/// The default run id: environment, UTC time and pid, so concurrent runs never collide.
pub fn default_run_id(env: EnvId) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("{}-{}-{}", env.name(), secs, std::process::id())
}

/// Train until the budget is spent or `stop` is raised. Blocking; call from a blocking thread.
pub fn train(
    config: ValidConfig,
    ctx: RunContext,
    handle: tokio::runtime::Handle,
    stop: Arc<AtomicBool>,
) -> Result<RunSummary, LearnerError> {
    let env = config.run().env;
    let run_id = config
        .run()
        .run_id
        .clone()
        .unwrap_or_else(|| default_run_id(env));
    // A resumed run lives where its checkpoint is, whatever its config.toml says.
    let run_dir = match &ctx.resume {
        Some(dir) => dir.clone(),
        None => configured_run_dir(&config).unwrap_or_else(|| PathBuf::from("runs").join(&run_id)),
    };
    let config = config.with_run_location(run_id.clone(), run_dir.clone())?;
    let names = RunNames::new(&run_id)?;
    if ctx.resume.is_none() {
        if run_dir.join(CHECKPOINT_FILE).exists() {
            return Err(LearnerError::RunExists { path: run_dir });
        }
        prepare_run_dir(&run_dir, &config)?;
    }
    info!(run_id = %run_id, run_dir = %run_dir.display(), config = %config.to_toml_string()?.replace('\n', "; "), "starting run");

    let config_toml = config.to_toml_string()?;
    let ppo = config.ppo();
    let derived = config.derived();
    let actors = config.system().actors;
    let steps = derived.steps_per_actor;
    let layout = ParamLayout::new(env.obs_dim(), env.act_dim(), &ppo.hidden_sizes);
    let weights_layout = WeightsLayout::new(layout.clone());
    let mut rng = Rng::new(config.run().seed);
    let mut learner = fresh_learner(&config, &layout, &mut rng)?;
    let mut norms = Normalizers {
        normalize_obs: ppo.normalize_obs,
        normalize_reward: ppo.normalize_reward,
        obs_clip: ppo.obs_clip as f32,
        eps: ppo.norm_eps as f32,
        obs: RunningMeanStd::new(env.obs_dim()),
        reward: RewardScaler::new(actors, ppo.gamma, ppo.norm_eps, ppo.reward_clip),
    };
    let mut start = ResumeState {
        iteration: 0,
        global_step: 0,
        policy_version: 0,
        kl_beta: ppo.kl_beta_init,
        rng: rng.clone(),
        norms: norms.clone(),
        adam: learner.adam.state()?,
        counters: Counters::default(),
        config_toml: String::new(),
    };
    let mut actor_snapshots: Vec<Option<Vec<u8>>> = vec![None; actors];
    if let Some(resume_dir) = &ctx.resume {
        (start, actor_snapshots) = load_resume(&resume_dir.join(CHECKPOINT_FILE), &mut learner)?;
        actor_snapshots.resize(actors, None);
        rng = start.rng.clone();
        norms = start.norms.clone();
        info!(
            iteration = start.iteration,
            global_step = start.global_step,
            policy_version = start.policy_version,
            "resuming from the checkpoint"
        );
    }
    let settings = update_settings(&config);
    let estimator = match ppo.advantage {
        config::AdvantageKind::Gae => AdvantageEstimator::Gae {
            lambda: ppo.gae_lambda as f32,
        },
        config::AdvantageKind::RewardsToGo => AdvantageEstimator::RewardsToGo,
    };

    let ports = LearnerPorts::create(&names, actors, weights_layout.len())?;
    let mut supervisor = Supervisor::new(
        handle,
        ActorLaunch {
            binary: ctx.actor_binary.clone(),
            run_id: run_id.clone(),
            env,
            seed: config.run().seed,
            log_json: ctx.log_json,
        },
    );
    let mut fleet = Fleet::new(
        actors,
        config.system().external,
        config.system().max_actor_restarts,
    );
    let timeout = Duration::from_secs_f64(config.system().batch_timeout_s);
    // The loop's state at the end of an iteration, written as the checkpoint.
    let checkpoint = |iteration: u64,
                      global_step: u64,
                      policy_version: u64,
                      learner: &Learner,
                      rng: &Rng,
                      norms: &Normalizers,
                      counters: &Counters,
                      actor_snapshots: &[Option<Vec<u8>>]|
     -> Result<(), LearnerError> {
        let state = ResumeState {
            iteration,
            global_step,
            policy_version,
            kl_beta: learner.kl_beta,
            rng: rng.clone(),
            norms: norms.clone(),
            adam: learner.adam.state()?,
            counters: counters.clone(),
            config_toml: config_toml.clone(),
        };
        save_checkpoint(&run_dir, learner, norms, &state, actor_snapshots)
    };
    if ctx.resume.is_some() {
        fleet.hand_out_on_admission(
            start.policy_version,
            usable_snapshots(env, &actor_snapshots),
        );
    }
    let outcome = (|| -> Result<RunSummary, LearnerError> {
        if !config.system().external {
            for id in 0..actors as u32 {
                let pid = supervisor
                    .spawn(id, 0)
                    .map_err(|source| LearnerError::Spawn {
                        actor_id: id,
                        binary: ctx.actor_binary.clone(),
                        source,
                    })?;
                info!(actor = id, pid, "actor spawned");
            }
        }
        let mut metrics_out =
            MetricsWriter::open(&run_dir.join("metrics.jsonl")).map_err(|source| {
                LearnerError::RunDir {
                    path: run_dir.clone(),
                    source,
                }
            })?;
        let progress = progress_bar(ctx.progress, config.run().total_steps);
        let mut global_step = start.global_step;
        let mut version = start.policy_version;
        let mut last_return = None;
        let mut interrupted = false;
        let mut counters = start.counters.clone();
        let iterations = derived.iterations;
        let started = Instant::now();
        let mut iteration = start.iteration;
        while iteration < iterations {
            let span = info_span!("iteration", iteration, policy_version = version);
            let _enter = span.enter();
            let iter_start = Instant::now();
            let header = weights_header(&config, &names, version, Command::Collect, steps);
            publish_weights(&ports, &learner, &norms, header, &fleet.roster())?;
            let republish =
                |roster: &Roster| publish_weights(&ports, &learner, &norms, header, roster);
            let Some(rollouts) = fleet.collect(
                &ports,
                &mut supervisor,
                &names,
                env,
                steps,
                version,
                timeout,
                &stop,
                &mut counters,
                &republish,
            )?
            else {
                interrupted = true;
                break;
            };
            let collect_s = iter_start.elapsed().as_secs_f64();
            let episodes: Vec<(f32, f32)> = rollouts
                .iter()
                .flat_map(|r| r.episodes.iter().copied())
                .collect();
            let actor_pids: Vec<u32> = rollouts.iter().map(|r| r.pid).collect();
            let actor_nodes: Vec<u128> = rollouts.iter().map(|r| r.node_id).collect();
            actor_snapshots = fleet.take_snapshots(version, &actor_nodes);
            let actor_collect_s = rollouts
                .iter()
                .map(|r| f64::from(r.collect_seconds))
                .fold(0.0, f64::max);

            let update_start = Instant::now();
            let lr = if ppo.anneal_lr {
                ppo.learning_rate * (1.0 - iteration as f64 / iterations as f64)
            } else {
                ppo.learning_rate
            };
            let model = learner.model(ppo.tanh_mean)?;
            let payloads: Vec<(RolloutLayout, Vec<f32>)> = rollouts
                .into_iter()
                .map(|r| (RolloutLayout::new(env, steps), r.payload))
                .collect();
            let batch =
                batch::assemble(&payloads, &model, &mut norms, ppo.gamma as f32, estimator)?;
            let stats = learner.update(&batch, &settings, lr, &mut rng)?;
            let update_s = update_start.elapsed().as_secs_f64();

            global_step += (actors * steps) as u64;
            version += 1;
            let episodic_return = mean(episodes.iter().map(|e| f64::from(e.0)));
            if episodic_return.is_some() {
                last_return = episodic_return;
            }
            let metrics = IterationMetrics {
                iteration,
                global_step,
                policy_version: version,
                episodic_return,
                episodic_length: mean(episodes.iter().map(|e| f64::from(e.1))),
                episodes: episodes.len(),
                sps: global_step as f64 / started.elapsed().as_secs_f64(),
                collect_s,
                update_s,
                policy_lag: 0.0,
                learning_rate: lr,
                stats,
                batches_consumed: counters.consumed,
                batches_discarded: counters.discarded,
                non_finite_steps: counters.non_finite_steps,
                actor_restarts: counters.restarts,
                actor_pids,
            };
            metrics_out
                .write(&metrics)
                .map_err(|source| LearnerError::RunDir {
                    path: run_dir.clone(),
                    source,
                })?;
            match &progress {
                Some(bar) => {
                    bar.set_position(global_step.min(config.run().total_steps));
                    bar.set_message(format!(
                        "return {}",
                        episodic_return.map_or("-".into(), |r| format!("{r:.1}"))
                    ));
                    bar.suspend(|| metrics.log());
                }
                None => metrics.log(),
            }
            tracing::debug!(actor_collect_s, "slowest actor's collection time");
            iteration += 1;
            let every = config.system().checkpoint_every;
            if every > 0 && iteration.is_multiple_of(every) {
                checkpoint(
                    iteration,
                    global_step,
                    version,
                    &learner,
                    &rng,
                    &norms,
                    &counters,
                    &actor_snapshots,
                )?;
            }
            if stop.load(Ordering::SeqCst) {
                interrupted = true;
                break;
            }
            if let Some(n) = ctx.stop_after_iterations {
                if iteration - start.iteration >= n && iteration < iterations {
                    info!(
                        iterations = n,
                        "stopping as asked by --stop-after-iterations; continue with --resume"
                    );
                    interrupted = true;
                    break;
                }
            }
        }
        if let Some(bar) = progress {
            bar.finish_and_clear();
        }
        checkpoint(
            iteration,
            global_step,
            version,
            &learner,
            &rng,
            &norms,
            &counters,
            &actor_snapshots,
        )?;
        Ok(RunSummary {
            run_id: run_id.clone(),
            run_dir: run_dir.clone(),
            iterations: version,
            global_step,
            last_return,
            interrupted,
        })
    })();

    // Whatever happened, stop the actors and reap them before the services go away.
    if let Err(e) = publish_stop(&ports, &names, &config, steps) {
        warn!("could not broadcast stop: {e}");
    }
    // The stop must be read before this publisher goes away, or it goes away with it.
    fleet.await_goodbyes(&ports, env, &run_id, Duration::from_secs(10));
    for exit in supervisor.shutdown(Duration::from_secs(10)) {
        info!(actor = exit.actor_id, pid = exit.pid, status = %exit.status, "actor exited");
    }
    ports.cleanup_dead_nodes();
    drop(ports);
    protocol::transport::remove_run_files_if_unused(&names);
    if let Err(e) = &outcome {
        error!("run failed: {e}");
    }
    outcome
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

/// The `actor` binary beside this one (cargo builds both into the same directory), unless
/// `PPO_ACTOR_BIN` names another.
pub fn actor_binary() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os("PPO_ACTOR_BIN") {
        return Ok(path.into());
    }
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate this executable: {e}"))?;
    let path = exe.with_file_name("actor");
    if path.exists() {
        Ok(path)
    } else {
        Err(format!(
            "the actor binary is missing at {}; build it with `cargo build --release --bins` or set PPO_ACTOR_BIN",
            path.display()
        ))
    }
}

fn prepare_run_dir(run_dir: &Path, config: &ValidConfig) -> Result<(), LearnerError> {
    let err = |source| LearnerError::RunDir {
        path: run_dir.to_owned(),
        source,
    };
    std::fs::create_dir_all(run_dir).map_err(err)?;
    let toml = config.to_toml_string()?;
    std::fs::write(run_dir.join("config.toml"), toml).map_err(err)?;
    Ok(())
}

/// The update's settings, resolved once from the config.
pub fn update_settings(config: &ValidConfig) -> UpdateSettings {
    let ppo = config.ppo();
    UpdateSettings {
        epochs: ppo.epochs,
        minibatch_size: config.derived().minibatch_size,
        objective: match ppo.objective {
            config::Objective::Clip => Objective::Clip { epsilon: ppo.clip },
            config::Objective::Cpi => Objective::Cpi,
            config::Objective::KlPenalty => Objective::KlPenalty {
                d_targ: ppo.kl_target,
            },
        },
        value_loss: match ppo.value_loss {
            config::ValueLoss::Huber => ValueLossKind::Huber {
                delta: ppo.huber_delta,
            },
            config::ValueLoss::Mse => ValueLossKind::Mse,
        },
        value_clip: ppo.value_clip,
        vf_coef: ppo.vf_coef,
        ent_coef: ppo.ent_coef,
        max_grad_norm: ppo.max_grad_norm,
        advantage_norm: match (ppo.normalize_advantage, ppo.advantage_norm_scope) {
            (false, _) => AdvantageNorm::Off,
            (true, config::AdvantageNormScope::Minibatch) => AdvantageNorm::Minibatch {
                eps: ppo.advantage_norm_eps,
            },
            (true, config::AdvantageNormScope::Batch) => AdvantageNorm::Batch {
                eps: ppo.advantage_norm_eps,
            },
        },
        target_kl: ppo.target_kl,
        fixed_log_std: ppo.log_std_mode == config::LogStdMode::Fixed,
        tanh_mean: ppo.tanh_mean,
    }
}

fn weights_header(
    config: &ValidConfig,
    names: &RunNames,
    version: u64,
    command: Command,
    steps: usize,
) -> WeightsHeader {
    let ppo = config.ppo();
    let env = config.run().env;
    let mut hidden = [0u32; MAX_HIDDEN_LAYERS];
    for (slot, h) in hidden.iter_mut().zip(&ppo.hidden_sizes) {
        *slot = *h as u32;
    }
    WeightsHeader {
        protocol_version: PROTOCOL_VERSION,
        run_tag: names.tag(),
        policy_version: version,
        command: command as u32,
        env_code: env as u32,
        obs_dim: env.obs_dim() as u32,
        act_dim: env.act_dim() as u32,
        steps_per_actor: steps as u32,
        hidden_layers: ppo.hidden_sizes.len() as u32,
        hidden,
        tanh_mean: u32::from(ppo.tanh_mean),
        normalize_obs: u32::from(ppo.normalize_obs),
        obs_clip: ppo.obs_clip as f32,
        norm_eps: ppo.norm_eps as f32,
        actors: config.system().actors as u32,
        admitted_pids: [0; MAX_ACTORS],
        admitted_nodes: [0; MAX_ACTORS],
        incarnations: [0; MAX_ACTORS],
    }
}

/// Publish the current parameters and observation statistics under `header` (a `Collect`
/// header of this version), naming the admitted process of each actor id.
fn publish_weights(
    ports: &LearnerPorts,
    learner: &Learner,
    norms: &Normalizers,
    mut header: WeightsHeader,
    roster: &Roster,
) -> Result<(), LearnerError> {
    let tensors: Vec<Tensor> = learner.vars.iter().map(|v| v.as_tensor().clone()).collect();
    let params = model::policy::flatten(&tensors)?;
    let (mean, var) = norms.obs_mean_var();
    let reward_var = norms.reward.return_stats.var[0] as f32;
    let layout = WeightsLayout::new(learner.layout.clone());
    header.admitted_pids = roster.pids;
    header.admitted_nodes = roster.nodes;
    header.incarnations = roster.incarnations;
    ports.publish_weights(header, layout.len(), |payload| {
        layout.write(payload, &params, &mean, &var, reward_var)
    })?;
    Ok(())
}

fn publish_stop(
    ports: &LearnerPorts,
    names: &RunNames,
    config: &ValidConfig,
    steps: usize,
) -> Result<(), LearnerError> {
    let header = weights_header(config, names, u64::MAX, Command::Stop, steps);
    ports.publish_weights(header, 0, |_| Ok(()))?;
    Ok(())
}

fn save_checkpoint(
    run_dir: &Path,
    learner: &Learner,
    norms: &Normalizers,
    state: &ResumeState,
    actor_snapshots: &[Option<Vec<u8>>],
) -> Result<(), LearnerError> {
    let (version, global_step) = (state.policy_version, state.global_step);
    let resume_state =
        bincode::serde::encode_to_vec(state, bincode::config::standard()).map_err(|e| {
            checkpoint::CheckpointError::Invalid {
                path: run_dir.join(CHECKPOINT_FILE),
                detail: e.to_string(),
            }
        })?;
    let stats = CheckpointStats {
        obs: norms.obs.clone(),
        reward_var: norms.reward.return_stats.var[0],
        policy_version: version,
        global_step,
        resume_state,
        actor_snapshots: actor_snapshots.to_vec(),
    };
    checkpoint::save(
        &run_dir.join(CHECKPOINT_FILE),
        &learner.layout,
        &learner.vars,
        &stats,
    )?;
    Ok(())
}

/// Restore parameters and optimizer into `learner`; the rest of the state is returned, with the
/// actors' episode snapshots.
#[allow(clippy::type_complexity)]
fn load_resume(
    path: &Path,
    learner: &mut Learner,
) -> Result<(ResumeState, Vec<Option<Vec<u8>>>), LearnerError> {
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
    Ok((state, stats.actor_snapshots))
}

/// The checkpoint's snapshots that a resumed actor can continue from, by actor id. An actor
/// without a usable one starts a fresh episode, and the log says so (the run then departs from
/// an uninterrupted one).
fn usable_snapshots(env: EnvId, snapshots: &[Option<Vec<u8>>]) -> Vec<Option<Vec<u8>>> {
    snapshots
        .iter()
        .enumerate()
        .map(|(id, snapshot)| {
            let Some(bytes) = snapshot else {
                warn!(actor = id, "the checkpoint has no episode snapshot; the actor starts a fresh episode");
                return None;
            };
            let checked = EpisodeSnapshot::decode(bytes).and_then(|s| s.check(env));
            match checked {
                Ok(()) => Some(bytes.clone()),
                Err(e) => {
                    warn!(actor = id, "the checkpoint's episode snapshot is unusable ({e}); the actor starts a fresh episode");
                    None
                }
            }
        })
        .collect()
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

fn progress_bar(enabled: bool, total: u64) -> Option<indicatif::ProgressBar> {
    enabled.then(|| {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} steps {per_sec} eta {eta} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    })
}

/// Batch bookkeeping: every batch consumed or discarded is counted.
#[derive(Debug, Default, Clone, serde::Serialize, serde::Deserialize)]
struct Counters {
    consumed: u64,
    discarded: u64,
    non_finite_steps: u64,
    restarts: u64,
}

/// One received batch, copied out of shared memory.
struct Received {
    payload: Vec<f32>,
    episodes: Vec<(f32, f32)>,
    collect_seconds: f32,
    /// The process that produced the batch.
    pid: u32,
    node_id: u128,
}

/// Who holds each actor id, as the weights header carries it.
struct Roster {
    pids: [u32; MAX_ACTORS],
    nodes: [u128; MAX_ACTORS],
    incarnations: [u32; MAX_ACTORS],
}

/// How often the learner checks that actors started elsewhere are alive.
const LIVENESS_CHECK_INTERVAL: Duration = Duration::from_millis(500);

/// The process admitted for one actor id.
#[derive(Debug, Clone, Copy)]
struct Admitted {
    incarnation: u32,
    pid: u32,
    node_id: u128,
    /// The actor's PID namespace is the learner's: `pid` may be signalled from here.
    same_pid_namespace: bool,
}

/// The actors of the run and what the learner knows of them.
struct Fleet {
    actors: usize,
    /// Actors are started elsewhere (systemd, compose): the learner cannot respawn them.
    external: bool,
    max_restarts: u32,
    /// Admitted actors: id → incarnation.
    connected: BTreeMap<u32, Admitted>,
    /// Current incarnation of each actor id: processes that held the id before in this run.
    incarnations: Vec<u32>,
    /// Whether a process was ever admitted under each id (an external actor's next one is a
    /// replacement, a new incarnation).
    ever_admitted: Vec<bool>,
    restarts: Vec<u32>,
    /// An actor was admitted or refused since the weights were last published: re-send them,
    /// so the newcomer gets its version and a refused one sees why.
    roster_changed: bool,
    /// The newest episode snapshot of each admitted actor.
    snapshots: BTreeMap<u32, ReceivedSnapshot>,
    /// A resumed run's snapshots, by actor id, each handed to the first process admitted under
    /// that id, to continue with when collecting `restore_version`.
    pending_restores: Vec<Option<Vec<u8>>>,
    restore_version: u64,
    /// An actor was found dead: clean its iceoryx2 resources once what it sent is received
    /// (cleaning first would cut off a batch it completed before dying).
    dead_nodes_to_clean: bool,
}

/// An actor's state after its batch of `policy_version` (see `ActorMessage::Snapshot`).
struct ReceivedSnapshot {
    node_id: u128,
    policy_version: u64,
    state: Vec<u8>,
}

impl Fleet {
    /// The process admitted for each actor id, as the weights header carries them.
    fn roster(&self) -> Roster {
        let mut roster = Roster {
            pids: [0; MAX_ACTORS],
            nodes: [0; MAX_ACTORS],
            incarnations: [0; MAX_ACTORS],
        };
        for (id, admitted) in &self.connected {
            roster.pids[*id as usize] = admitted.pid;
            roster.nodes[*id as usize] = admitted.node_id;
        }
        roster.incarnations[..self.actors].copy_from_slice(&self.incarnations);
        roster
    }

    fn new(actors: usize, external: bool, max_restarts: u32) -> Self {
        Self {
            actors,
            external,
            max_restarts,
            connected: BTreeMap::new(),
            incarnations: vec![0; actors],
            ever_admitted: vec![false; actors],
            restarts: vec![0; actors],
            roster_changed: false,
            snapshots: BTreeMap::new(),
            pending_restores: Vec::new(),
            restore_version: 0,
            dead_nodes_to_clean: false,
        }
    }

    /// If the process admitted as `actor_id` is gone (its iceoryx2 node is dead), release its
    /// id, so a replacement can be admitted, and mark its resources for cleaning; true when it
    /// was.
    fn forget_if_dead(&mut self, ports: &LearnerPorts, actor_id: u32) -> bool {
        let Some(admitted) = self.connected.get(&actor_id).copied() else {
            return false;
        };
        if protocol::transport::node_value_alive(&ports.config, admitted.node_id) {
            return false;
        }
        warn!(
            "actor {actor_id} (pid {}) is gone: its iceoryx2 node is dead; its id is free for a replacement",
            admitted.pid
        );
        self.dead_nodes_to_clean = true;
        self.connected.remove(&actor_id);
        self.roster_changed = true;
        true
    }

    /// Actors started elsewhere that sent no batch of `version` within `timeout`: killed when
    /// they are on this host's PID namespace (their service manager restarts them and the
    /// replacement is admitted once the node is seen dead), within the restart budget;
    /// otherwise the run ends with the timeout, since nothing here can replace them.
    fn kill_hung_external(
        &mut self,
        ports: &LearnerPorts,
        missing: &[u32],
        version: u64,
        timeout: Duration,
    ) -> Result<(), LearnerError> {
        let timed_out = |detail: String| LearnerError::Timeout {
            what: format!("batches of policy version {version} from actors {missing:?}{detail}"),
            seconds: timeout.as_secs_f64(),
        };
        for &id in missing {
            let Some(admitted) = self.connected.get(&id).copied() else {
                return Err(timed_out(format!(" (actor {id} never connected)")));
            };
            if !admitted.same_pid_namespace {
                return Err(timed_out(format!(
                    " (actor {id}, pid {}, runs in another PID namespace and cannot be stopped from here)",
                    admitted.pid
                )));
            }
            if self.restarts[id as usize] >= self.max_restarts {
                return Err(LearnerError::ActorDied {
                    actor_id: id,
                    status: "hung".into(),
                    why: format!(
                        "it was already replaced {} times (system.max_actor_restarts)",
                        self.max_restarts
                    ),
                });
            }
            // Checked just before the signal: a live node means the pid is still that process.
            if !protocol::transport::node_value_alive(&ports.config, admitted.node_id) {
                continue;
            }
            warn!(
                actor = id,
                version,
                "no batch within {:.0} s: killing the actor (pid {}) as hung; its service manager restarts it",
                timeout.as_secs_f64(),
                admitted.pid
            );
            // SAFETY: kill(2) with a pid and a signal number has no memory-safety preconditions.
            unsafe {
                libc::kill(admitted.pid as libc::pid_t, libc::SIGKILL);
            }
            self.restarts[id as usize] += 1;
        }
        Ok(())
    }

    /// Hand `snapshots[id]` to the first process admitted as actor `id`, for `policy_version`.
    fn hand_out_on_admission(&mut self, policy_version: u64, snapshots: Vec<Option<Vec<u8>>>) {
        self.restore_version = policy_version;
        self.pending_restores = snapshots;
    }

    /// Each actor's snapshot taken right after its batch of `version`, which the process with
    /// node id `nodes[id]` produced; `None` where that snapshot did not arrive.
    fn take_snapshots(&mut self, version: u64, nodes: &[u128]) -> Vec<Option<Vec<u8>>> {
        (0..self.actors as u32)
            .map(|id| {
                self.snapshots
                    .remove(&id)
                    .filter(|s| {
                        s.policy_version == version && nodes.get(id as usize) == Some(&s.node_id)
                    })
                    .map(|s| s.state)
            })
            .collect()
    }

    /// Wait until every admitted actor has said goodbye (or `grace` passes).
    fn await_goodbyes(&mut self, ports: &LearnerPorts, env: EnvId, run_id: &str, grace: Duration) {
        let start = Instant::now();
        while !self.connected.is_empty() && start.elapsed() < grace {
            let drained = ports
                .wait(Duration::from_millis(100))
                .map_err(LearnerError::from)
                .and_then(|_| self.handle_control(ports, env, run_id));
            if let Err(e) = drained {
                warn!("while waiting for the actors to leave: {e}");
                return;
            }
        }
        if !self.connected.is_empty() {
            let left: Vec<u32> = self.connected.keys().copied().collect();
            warn!(actors = ?left, "actors did not acknowledge the stop");
        }
    }

    fn handle_control(
        &mut self,
        ports: &LearnerPorts,
        env: EnvId,
        run_id: &str,
    ) -> Result<(), LearnerError> {
        for message in ports.receive_control()? {
            match message {
                Ok(ActorMessage::Hello(hello)) => {
                    let reject = if hello.protocol_version != PROTOCOL_VERSION {
                        Some(format!(
                            "protocol version {} (expected {PROTOCOL_VERSION})",
                            hello.protocol_version
                        ))
                    } else if hello.run_id != run_id {
                        Some(format!("run id {:?}", hello.run_id))
                    } else if hello.env != env
                        || hello.obs_dim as usize != env.obs_dim()
                        || hello.act_dim as usize != env.act_dim()
                    {
                        Some(format!(
                            "environment {} with obs_dim {} act_dim {} (the run has {env}, {}, {})",
                            hello.env,
                            hello.obs_dim,
                            hello.act_dim,
                            env.obs_dim(),
                            env.act_dim()
                        ))
                    } else if hello.actor_id as usize >= self.actors {
                        Some(format!(
                            "actor id {} (the run has {} actors)",
                            hello.actor_id, self.actors
                        ))
                    } else {
                        None
                    };
                    match reject {
                        Some(why) => {
                            warn!(
                                actor = hello.actor_id,
                                pid = hello.pid,
                                "actor refused: {why}"
                            );
                            // The refused actor learns it from the next weights header.
                            self.roster_changed = true;
                        }
                        None if self
                            .connected
                            .get(&hello.actor_id)
                            .is_some_and(|a| a.node_id == hello.node_id) =>
                        {
                            debug!(actor = hello.actor_id, pid = hello.pid, "repeated hello");
                        }
                        // A restarted actor (systemd, compose) may say hello before its dead
                        // predecessor is noticed: only a live holder makes it a duplicate.
                        None if self.connected.contains_key(&hello.actor_id)
                            && !self.forget_if_dead(ports, hello.actor_id) =>
                        {
                            warn!(
                                actor = hello.actor_id,
                                pid = hello.pid,
                                "actor refused: actor id {} is already connected",
                                hello.actor_id
                            );
                            self.roster_changed = true;
                        }
                        None => {
                            let id = hello.actor_id as usize;
                            if self.external && self.ever_admitted[id] {
                                self.incarnations[id] += 1;
                            }
                            self.ever_admitted[id] = true;
                            // Spawned: the learner chose it; external: the count of admissions.
                            let incarnation = if self.external {
                                self.incarnations[id]
                            } else {
                                hello.incarnation
                            };
                            info!(
                                actor = hello.actor_id,
                                pid = hello.pid,
                                incarnation,
                                "actor admitted"
                            );
                            self.connected.insert(
                                hello.actor_id,
                                Admitted {
                                    incarnation,
                                    pid: hello.pid,
                                    node_id: hello.node_id,
                                    same_pid_namespace: hello.pid_namespace != 0
                                        && hello.pid_namespace
                                            == protocol::transport::pid_namespace(),
                                },
                            );
                            let pending = self
                                .pending_restores
                                .get_mut(hello.actor_id as usize)
                                .and_then(Option::take);
                            if let Some(state) = pending {
                                // Sent before the weights that admit it, so it is there first.
                                ports.publish_restore(&RestoreMessage {
                                    actor_id: hello.actor_id,
                                    node_id: hello.node_id,
                                    policy_version: self.restore_version,
                                    state,
                                })?;
                                info!(
                                    actor = hello.actor_id,
                                    "handed the actor its episode snapshot"
                                );
                            }
                            self.roster_changed = true;
                            if self.connected.len() == self.actors {
                                info!(actors = self.actors, "all actors connected");
                            }
                        }
                    }
                }
                Ok(ActorMessage::Goodbye {
                    actor_id,
                    incarnation,
                    reason,
                }) => {
                    info!(actor = actor_id, ?reason, "actor said goodbye");
                    if self
                        .connected
                        .get(&actor_id)
                        .is_some_and(|a| a.incarnation == incarnation)
                    {
                        self.connected.remove(&actor_id);
                    }
                }
                Ok(ActorMessage::Snapshot {
                    actor_id,
                    node_id,
                    policy_version,
                    state,
                    ..
                }) => {
                    if self
                        .connected
                        .get(&actor_id)
                        .is_some_and(|a| a.node_id == node_id)
                    {
                        self.snapshots.insert(
                            actor_id,
                            ReceivedSnapshot {
                                node_id,
                                policy_version,
                                state,
                            },
                        );
                    }
                }
                Err(e) => warn!("control message rejected: {e}"),
            }
        }
        Ok(())
    }

    /// Reap-and-replace: every child that exited is cleaned up (its iceoryx2 ports and files)
    /// and restarted with the same id, a new incarnation and so a fresh seed, within budget.
    fn check_children(
        &mut self,
        supervisor: &mut Supervisor,
        ports: &LearnerPorts,
        counters: &mut Counters,
    ) -> Result<(), LearnerError> {
        let exits = supervisor.poll_exits();
        if exits.is_empty() {
            return Ok(());
        }
        ports.cleanup_dead_nodes();
        for exit in exits {
            let id = exit.actor_id;
            if exit.incarnation != self.incarnations[id as usize] {
                continue;
            }
            self.connected.remove(&id);
            warn!(actor = id, pid = exit.pid, status = %exit.status, "actor exited during the run");
            if self.restarts[id as usize] >= self.max_restarts {
                return Err(LearnerError::ActorDied {
                    actor_id: id,
                    status: exit.status,
                    why: format!(
                        "it already restarted {} times (system.max_actor_restarts)",
                        self.max_restarts
                    ),
                });
            }
            self.restarts[id as usize] += 1;
            self.incarnations[id as usize] += 1;
            counters.restarts += 1;
            let incarnation = self.incarnations[id as usize];
            let pid = supervisor
                .spawn(id, incarnation)
                .map_err(|e| LearnerError::ActorDied {
                    actor_id: id,
                    status: exit.status.clone(),
                    why: format!("the replacement could not be started: {e}"),
                })?;
            info!(actor = id, pid, incarnation, "replacement actor spawned");
        }
        Ok(())
    }

    /// Wait for one batch of `version` from every actor. `None` when `stop` was raised.
    /// `republish` re-sends the current weights (to an actor that joined mid-iteration; the
    /// others ignore a version they already collected).
    #[allow(clippy::too_many_arguments)]
    fn collect(
        &mut self,
        ports: &LearnerPorts,
        supervisor: &mut Supervisor,
        names: &RunNames,
        env: EnvId,
        steps: usize,
        version: u64,
        timeout: Duration,
        stop: &AtomicBool,
        counters: &mut Counters,
        republish: &dyn Fn(&Roster) -> Result<(), LearnerError>,
    ) -> Result<Option<Vec<Received>>, LearnerError> {
        self.roster_changed = false;
        let layout = RolloutLayout::new(env, steps);
        let mut received: BTreeMap<u32, Received> = BTreeMap::new();
        let mut last_progress = Instant::now();
        let mut last_liveness_check = Instant::now();
        while received.len() < self.actors {
            if stop.load(Ordering::SeqCst) {
                return Ok(None);
            }
            let wakeup = ports.wait(Duration::from_millis(100))?;
            if wakeup.control {
                self.handle_control(ports, env, names.run_id())?;
            }
            ports.receive_rollouts(|header, payload| {
                let verdict = header
                    .validate(names.tag(), env, steps as u32, version)
                    .and_then(|()| layout.view(payload))
                    .and_then(|view| view.validate(&layout, header.episodes_finished as usize).map(|()| view));
                match verdict {
                    Ok(view)
                        if !received.contains_key(&header.actor_id)
                            && self.connected.get(&header.actor_id).is_some_and(|a| a.node_id == header.node_id) =>
                    {
                        counters.consumed += 1;
                        counters.non_finite_steps += u64::from(header.non_finite_steps);
                        let k = header.episodes_finished as usize;
                        let episodes =
                            view.episode_returns[..k].iter().copied().zip(view.episode_lengths[..k].iter().copied()).collect();
                        received.insert(
                            header.actor_id,
                            Received {
                                payload: payload.to_vec(),
                                episodes,
                                collect_seconds: header.collect_seconds,
                                pid: header.pid,
                                node_id: header.node_id,
                            },
                        );
                        last_progress = Instant::now();
                    }
                    Ok(_) => {
                        counters.discarded += 1;
                        warn!(
                            actor = header.actor_id,
                            pid = header.pid,
                            "batch discarded: a second batch for this version, or not from the admitted process"
                        );
                    }
                    Err(e) => {
                        counters.discarded += 1;
                        warn!(actor = header.actor_id, batch_seq = header.batch_seq, "batch discarded: {e}");
                    }
                }
            })?;
            if std::mem::take(&mut self.dead_nodes_to_clean) {
                ports.cleanup_dead_nodes();
            }
            self.check_children(supervisor, ports, counters)?;
            // Actors started elsewhere are nobody's children: their death shows in iceoryx2.
            if self.external && last_liveness_check.elapsed() >= LIVENESS_CHECK_INTERVAL {
                last_liveness_check = Instant::now();
                let ids: Vec<u32> = self.connected.keys().copied().collect();
                for id in ids {
                    self.forget_if_dead(ports, id);
                }
            }
            if self.roster_changed {
                self.roster_changed = false;
                republish(&self.roster())?;
            }
            if last_progress.elapsed() > timeout {
                let missing: Vec<u32> = (0..self.actors as u32)
                    .filter(|id| !received.contains_key(id))
                    .collect();
                if self.external {
                    self.kill_hung_external(ports, &missing, version, timeout)?;
                    last_progress = Instant::now();
                    continue;
                }
                for id in missing {
                    warn!(
                        actor = id,
                        version,
                        "no batch within {:.0} s: killing the actor as hung",
                        timeout.as_secs_f64()
                    );
                    supervisor.kill(id);
                }
                last_progress = Instant::now();
            }
        }
        // Each actor sent its snapshot before its batch: whatever is not yet read is queued.
        self.handle_control(ports, env, names.run_id())?;
        Ok(Some(received.into_values().collect()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::snapshot::RngState;

    fn snapshot_bytes(env: EnvId, seed: u64) -> Vec<u8> {
        let rng = RngState {
            state: [seed, 1],
            spare_normal: None,
        };
        EpisodeSnapshot {
            format: EpisodeSnapshot::FORMAT,
            env,
            rng,
            episode_rng: rng,
            episode_actions: vec![0.5; 3 * env.act_dim()],
            episode_return: 1.5,
            episode_length: 3,
            obs: vec![0.0; env.obs_dim()],
        }
        .encode()
    }

    /// Invariant: a resumed run hands each actor exactly its own usable snapshot; a garbled,
    /// foreign-environment or missing one makes that actor start fresh instead of failing the
    /// resume.
    #[test]
    fn only_usable_snapshots_are_handed_out() {
        let good = snapshot_bytes(EnvId::PendulumSwingup, 1);
        let other = snapshot_bytes(EnvId::PendulumSwingup, 2);
        let snapshots = vec![
            Some(good.clone()),
            Some(b"garbage".to_vec()),
            None,
            Some(snapshot_bytes(EnvId::Ant, 1)),
            Some(other.clone()),
        ];
        let usable = usable_snapshots(EnvId::PendulumSwingup, &snapshots);
        assert_eq!(usable, vec![Some(good), None, None, None, Some(other)]);
    }
}
