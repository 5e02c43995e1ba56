//! The learner's training loop, Algorithm 2 of the PPO paper: broadcast θ_old (version v),
//! wait for the N batches of version v, run K epochs of PPO, v ← v + 1; until the step budget
//! is spent.
//!
//! - [`state`]: the loop's state, one value, which is also what a checkpoint holds.
//! - [`batch`]: N rollouts → one training batch (normalization, rewards, advantages).
//! - [`checkpoint`], [`metrics`]: safetensors checkpoints and `metrics.jsonl`, whose names are
//!   [`metric_names`].
//! - [`tensorboard`]: the metrics as TensorBoard event files (`--tensorboard`).
//! - [`run_dir`]: the run directory's lifecycle (a fresh start, an earlier run's files, a resume).
//! - [`evaluation`]: the deterministic policy's episodes, for `learner eval` and for
//!   [`evaluator`], which evaluates during training on a thread of its own.
//!
//! All wiring happens in [`train`], once, at start-up. Shutdown is injected (`stop`), so tests
//! can drive it; iceoryx2 and candle live on this (blocking) thread, tokio owns children and
//! signals.

pub mod batch;
pub mod checkpoint;
pub mod evaluation;
pub mod evaluator;
pub mod metric_names;
pub mod metrics;
pub mod run_dir;
pub mod state;
pub mod tensorboard;

use crate::config::{SystemConfig, UpdateBackend, ValidConfig};
use crate::error::LearnerError;
use crate::fleet::broadcast::Weights;
use crate::fleet::ports::LearnerPorts;
use crate::fleet::restarts::RestartPolicy;
use crate::fleet::snapshots::usable_snapshots;
use crate::fleet::supervisor::{ActorLaunch, Supervisor};
use crate::fleet::{Fleet, FleetRun, Received};
use crate::ppo::update::UpdateSettings;
use evaluator::{Evaluator, Released};
use metrics::{IterationMetrics, MetricsWriter};
use protocol::weights::WeightsLayout;
use protocol::{ParamLayout, RolloutLayout, RunNames};
use state::TrainState;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{error, info, info_span};

use run_dir::{check_writable, prepare_run_dir, record_resumed_config};
pub use run_dir::{configured_run_dir, default_run_id, EarlierRunFiles};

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
    /// `--auto-resume` found no checkpoint to continue: a fresh start that sets an earlier
    /// run's files aside instead of refusing them (a service's learner that died before its
    /// first checkpoint must come back).
    pub auto_resume: bool,
    /// Train at most this many iterations in this session, then checkpoint and exit (the run
    /// continues with `resume`).
    pub stop_after_iterations: Option<u64>,
}

/// The checkpoint's file name inside a run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";

/// The file name of the checkpoint of the best evaluation, beside the latest.
pub const BEST_CHECKPOINT_FILE: &str = "checkpoint-best.safetensors";

/// The file of a run directory that holds one JSON object per iteration ([`metrics`]).
pub const METRICS_FILE: &str = "metrics.jsonl";

/// Train until the budget is spent or `stop` is raised. Blocking; call from a blocking thread.
pub fn train(
    config: ValidConfig,
    ctx: RunContext,
    handle: tokio::runtime::Handle,
    stop: Arc<AtomicBool>,
) -> Result<RunSummary, LearnerError> {
    let command_started = Instant::now();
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
        let earlier = if ctx.auto_resume {
            EarlierRunFiles::SetAside
        } else {
            EarlierRunFiles::Refuse
        };
        prepare_run_dir(&run_dir, &config, earlier)?;
    } else {
        check_writable(&run_dir)?;
    }
    info!(run_id = %run_id, run_dir = %run_dir.display(), config = %config.to_toml_string()?.replace('\n', "; "), "starting run");

    let layout = config.param_layout();
    let state = match &ctx.resume {
        None => TrainState::fresh(&config, &layout)?,
        Some(resume_dir) => {
            let state = TrainState::resume(&config, &layout, &resume_dir.join(CHECKPOINT_FILE))?;
            // Only a resume that can go on records its settings: a refused one leaves the
            // run's config.toml as it was.
            record_resumed_config(&run_dir, &config)?;
            info!(
                iteration = state.iteration,
                global_step = state.global_step,
                policy_version = state.policy_version,
                "resuming from the checkpoint"
            );
            state
        }
    };
    let ports = LearnerPorts::create(
        &names,
        config.system().actors,
        WeightsLayout::new(layout.clone()).len(),
    )?;
    let bridge = start_remote_bridge(&config, &names, &ports.config, &stop)?;
    let supervisor = Supervisor::new(
        handle,
        ActorLaunch {
            binary: ctx.actor_binary.clone(),
            run_id: run_id.clone(),
            env,
            seed: config.run().seed,
            log_json: ctx.log_json,
        },
    );
    let mut fleet = Fleet::new(fleet_run(&config, names.clone()), ports, supervisor);
    if ctx.resume.is_some() {
        // A resume continues with the batch of the next iteration.
        fleet.hand_out_on_admission(
            state.iteration,
            usable_snapshots(env, &state.actor_snapshots),
        );
    }
    let update_threads = fused_update_threads(config.system(), crate::host::cores());
    if config.system().update_backend == UpdateBackend::Fused {
        info!(
            update_threads,
            "the fused update's threads (learner_threads; automatic: 2 while the actors wait for it, 1 under policy lag)"
        );
    }
    let run = Run {
        config_toml: config.to_toml_string()?,
        settings: UpdateSettings::from_config(&config),
        update_threads,
        layout,
        config,
        names,
        run_dir,
        ctx,
        command_started,
        remote: bridge.as_ref().map(|b| b.stats()),
    };
    let outcome = run.iterate(state, &mut fleet, &stop);
    // Whatever happened, stop the actors and reap them before the services go away; remote
    // actors' goodbyes come through the bridge, so it goes last.
    let names = fleet.names().clone();
    fleet.shut_down(matches!(&outcome, Ok(summary) if !summary.interrupted));
    if let Some(bridge) = bridge {
        drop(bridge);
        protocol::transport::remove_run_files_if_unused(&names);
    }
    if let Err(e) = &outcome {
        error!("run failed: {e}");
    }
    outcome
}

/// The bridge to actors on other hosts, when `system.listen` names an endpoint; the key file
/// is created (mode 0600) when it does not exist.
fn start_remote_bridge(
    config: &ValidConfig,
    names: &RunNames,
    iceoryx: &iceoryx2::prelude::Config,
    stop: &Arc<AtomicBool>,
) -> Result<Option<remote::learner_side::LearnerBridge>, LearnerError> {
    let system = config.system();
    let Some(listen) = &system.listen else {
        return Ok(None);
    };
    let key_file = system
        .key_file
        .as_ref()
        .expect("validated: system.listen comes with system.key_file");
    if !key_file.exists() {
        remote::create_key_file(key_file)?;
        info!(key_file = %key_file.display(), "created the run's key: copy this file to every remote actor's host");
    }
    let bridge =
        remote::learner_side::LearnerBridge::start(remote::learner_side::LearnerBridgeOptions {
            names: names.clone(),
            iceoryx: iceoryx.clone(),
            listen: vec![listen.clone()],
            secret: remote::read_key_file(key_file)?,
            actors: system.actors,
            abort: stop.clone(),
        })?;
    Ok(Some(bridge))
}

/// The fleet's view of the run.
fn fleet_run(config: &ValidConfig, names: RunNames) -> FleetRun {
    let system = config.system();
    FleetRun {
        stop: Weights::stop(config, &names),
        names,
        env: config.run().env,
        steps: config.derived().steps_per_actor,
        envs_per_actor: system.envs_per_actor,
        actors: system.actors,
        spawned: if system.external {
            0
        } else {
            system.actors - system.remote_actors
        },
        restarts: RestartPolicy {
            burst: system.max_actor_restarts,
            window: Duration::from_secs_f64(system.actor_restart_window_s),
            backoff: Duration::from_secs_f64(system.actor_restart_backoff_s),
        },
        batch_timeout: Duration::from_secs_f64(system.batch_timeout_s),
    }
}

/// Threads of the fused update: `learner_threads` if set, else two (the value network's half of
/// each minibatch step beside the policy's, the same result bit for bit) when the actors wait
/// for the update (no policy lag) and the machine has a second core, else one: under lag the
/// actors collect during the update and need the cores.
pub fn fused_update_threads(system: &SystemConfig, cores: usize) -> usize {
    match system.learner_threads {
        0 if system.policy_lag == 0 && cores >= 2 => 2,
        0 => 1,
        n => n.min(2),
    }
}

/// What stays fixed while the loop runs.
struct Run {
    config: ValidConfig,
    names: RunNames,
    run_dir: PathBuf,
    /// The resolved config as written into every checkpoint.
    config_toml: String,
    /// What the bridge to remote actors counted, when the run listens for them.
    remote: Option<std::sync::Arc<remote::BridgeStats>>,
    settings: UpdateSettings,
    /// Threads of the fused update ([`fused_update_threads`]).
    update_threads: usize,
    layout: ParamLayout,
    ctx: RunContext,
    /// When `train` was called: `system/wall_s` counts from here, start-up included.
    command_started: Instant,
}

impl Run {
    /// Iterate from `state` until the budget is spent, `stop` is raised or this session's
    /// iterations are done; checkpoint every `checkpoint_every` iterations and at the end.
    fn iterate(
        &self,
        mut state: TrainState,
        fleet: &mut Fleet,
        stop: &AtomicBool,
    ) -> Result<RunSummary, LearnerError> {
        // Opened before any actor starts: a file that cannot be written is refused at once.
        let metrics_path = self.run_dir.join(METRICS_FILE);
        let out = MetricsWriter::open(&metrics_path, state.iteration).map_err(|source| {
            LearnerError::RunDir {
                path: metrics_path.clone(),
                source,
            }
        })?;
        fleet.spawn_all(&self.ctx.actor_binary)?;
        let events = if self.config.system().tensorboard {
            let dir = self.run_dir.join(tensorboard::DIR);
            let writer =
                tensorboard::EventWriter::create(&dir).map_err(|source| LearnerError::RunDir {
                    path: dir.clone(),
                    source,
                })?;
            Some(writer)
        } else {
            None
        };
        let total_steps = self.config.run().total_steps;
        let mut lines = Lines {
            out,
            events,
            progress: progress_bar(self.ctx.progress, total_steps),
            run_dir: self.run_dir.clone(),
        };
        let mut evaluator = Evaluator::new(&self.config, &self.layout, &self.run_dir);
        if let Some(evaluator) = &evaluator {
            evaluator.log_plan(&self.run_dir);
        }
        let first_iteration = state.iteration;
        let iterations = self.config.derived().iterations;
        let started = Instant::now();
        let mut last_return = None;
        let mut interrupted = false;
        let pipelined = self.config.system().policy_lag == 1;
        let mut throughput = metrics::Throughput::default();
        // The batch the actors are collecting, once it is broadcast.
        let mut in_flight: Option<Weights> = None;
        while state.iteration < iterations {
            let span = info_span!(
                "iteration",
                iteration = state.iteration,
                policy_version = state.policy_version
            );
            let _enter = span.enter();
            let iter_start = Instant::now();
            let work = match in_flight.take() {
                Some(work) => work,
                None => {
                    let work = self.work(&state, state.iteration)?;
                    fleet.broadcast(&work)?;
                    work
                }
            };
            let Some(rollouts) = fleet.collect(&work, stop, &mut state.counters)? else {
                interrupted = true;
                break;
            };
            let collect_s = iter_start.elapsed().as_secs_f64();
            let actor_nodes: Vec<u128> = rollouts.iter().map(|r| r.node_id).collect();
            state.actor_snapshots = fleet.take_snapshots(state.iteration, &actor_nodes);
            let session_ends = self
                .ctx
                .stop_after_iterations
                .is_some_and(|n| state.iteration + 1 - first_iteration >= n);
            if pipelined && state.iteration + 1 < iterations && !session_ends {
                // θ_v collects batch v + 1 while it is trained on batch v.
                let next = self.work(&state, state.iteration + 1)?;
                fleet.broadcast(&next)?;
                in_flight = Some(next);
            }
            let mut metrics = self.train_on(&mut state, &work, rollouts)?;
            metrics.policy_lag = (state.policy_version - 1 - work.header.policy_version) as f64;
            metrics.collect_s = collect_s;
            metrics.wall_s = self.command_started.elapsed().as_secs_f64();
            throughput.add(&metrics);
            metrics.sps = state.global_step as f64 / started.elapsed().as_secs_f64();
            if metrics.episodic_return.is_some() {
                last_return = metrics.episodic_return;
            }
            if let Some(bar) = &lines.progress {
                bar.set_position(state.global_step.min(total_steps));
                bar.set_message(format!(
                    "return {}",
                    metrics
                        .episodic_return
                        .map_or("-".into(), |r| format!("{r:.1}"))
                ));
            }
            state.iteration += 1;
            self.end_iteration(&mut state, metrics, evaluator.as_mut(), &mut lines)?;
            if stop.load(Ordering::SeqCst) {
                interrupted = true;
                break;
            }
            if let Some(n) = self.ctx.stop_after_iterations {
                if state.iteration - first_iteration >= n && state.iteration < iterations {
                    info!(
                        iterations = n,
                        "stopping as asked by --stop-after-iterations; continue with --resume"
                    );
                    interrupted = true;
                    break;
                }
            }
        }
        if let Some(evaluator) = &mut evaluator {
            let released = evaluator.release(&mut state)?;
            self.write_released(released, &mut lines)?;
        }
        if let Some(bar) = &lines.progress {
            bar.finish_and_clear();
        }
        let system = self.config.system();
        let update_threads = match system.update_backend {
            UpdateBackend::Fused => self.update_threads,
            UpdateBackend::Candle => candle_core::utils::get_num_threads(),
        };
        throughput.log(
            pipelined,
            metrics::Host {
                cores: crate::host::cores(),
                local_actors: system.actors - system.remote_actors,
                update_threads,
            },
        );
        state.save(&self.run_dir, &self.config_toml)?;
        if let Some(failure) = self.remote.as_ref().and_then(|r| r.failure()) {
            return Err(remote::RemoteError::BridgeFailed(failure).into());
        }
        Ok(RunSummary {
            run_id: self.names.run_id().to_owned(),
            run_dir: self.run_dir.clone(),
            iterations: state.policy_version,
            global_step: state.global_step,
            last_return,
            interrupted,
        })
    }

    /// After the iteration `metrics` describes (`state` has counted it): starts evaluating the
    /// version it trained when an evaluation is due, then writes its line and, when due, the
    /// checkpoint, or leaves them to the running evaluation to hold.
    fn end_iteration(
        &self,
        state: &mut TrainState,
        metrics: IterationMetrics,
        evaluator: Option<&mut Evaluator>,
        lines: &mut Lines,
    ) -> Result<(), LearnerError> {
        let every = self.config.system().checkpoint_every;
        let checkpoint_due = every > 0 && state.iteration.is_multiple_of(every);
        let Some(evaluator) = evaluator else {
            lines.write(&metrics)?;
            if checkpoint_due {
                state.save(&self.run_dir, &self.config_toml)?;
            }
            return Ok(());
        };
        if evaluator.is_due(state, state.iteration == self.config.derived().iterations) {
            // One evaluation at a time: the one before is waited for.
            let released = evaluator.release(state)?;
            self.write_released(released, lines)?;
            evaluator.launch(state, metrics.iteration, &self.config_toml)?;
        }
        if let Some(metrics) = evaluator.hold_line(metrics) {
            lines.write(&metrics)?;
        }
        if checkpoint_due {
            let path = self.run_dir.join(CHECKPOINT_FILE);
            let checkpoint = state.checkpoint(&path, &self.config_toml)?;
            if let Some(checkpoint) = evaluator.hold_checkpoint(checkpoint) {
                checkpoint.save(&path, &self.layout)?;
            }
        }
        if evaluator.is_finished() {
            let released = evaluator.release(state)?;
            self.write_released(released, lines)?;
        }
        Ok(())
    }

    /// Writes what a finished evaluation held: the lines, then the checkpoint.
    fn write_released(&self, released: Released, lines: &mut Lines) -> Result<(), LearnerError> {
        for metrics in &released.lines {
            lines.write(metrics)?;
        }
        if let Some(checkpoint) = released.checkpoint {
            checkpoint.save(&self.run_dir.join(CHECKPOINT_FILE), &self.layout)?;
        }
        Ok(())
    }

    /// Batch `batch`, to collect with the current parameters.
    fn work(&self, state: &TrainState, batch: u64) -> Result<Weights, LearnerError> {
        Weights::new(
            &self.config,
            &self.names,
            (batch, state.policy_version),
            &state.learner,
            &state.norms,
        )
    }

    /// K epochs of PPO on the N batches of iteration `state.iteration`, collected as `work`
    /// asked; advances the version and the step count. The metrics' wall times of collection
    /// are the caller's to fill in.
    fn train_on(
        &self,
        state: &mut TrainState,
        work: &Weights,
        rollouts: Vec<Received>,
    ) -> Result<IterationMetrics, LearnerError> {
        let ppo = self.config.ppo();
        let env = self.config.run().env;
        let steps = self.config.derived().steps_per_actor;
        let iterations = self.config.derived().iterations;
        let episodes: Vec<(f32, f32)> = rollouts
            .iter()
            .flat_map(|r| r.episodes.iter().copied())
            .collect();
        let actor_pids: Vec<u32> = rollouts.iter().map(|r| r.pid).collect();
        let actor_collect_s = rollouts
            .iter()
            .map(|r| f64::from(r.collect_seconds))
            .fold(0.0, f64::max);

        let update_start = Instant::now();
        let lr = if ppo.anneal_lr {
            ppo.learning_rate * (1.0 - state.iteration as f64 / iterations as f64)
        } else {
            ppo.learning_rate
        };
        let settings = scheduled_settings(&self.settings, &self.config, state.iteration);
        let layout = RolloutLayout::with_envs(env, steps, self.config.system().envs_per_actor);
        let payloads: Vec<(RolloutLayout, Vec<f32>)> =
            rollouts.into_iter().map(|r| (layout, r.payload)).collect();
        let batch = batch::assemble(
            &payloads,
            &mut state.norms,
            work.collected_with(),
            ppo.gamma as f32,
            ppo.advantage,
            ppo.gae_lambda as f32,
        )?;
        let learner = &mut state.learner;
        let stats = match self.config.system().update_backend {
            UpdateBackend::Fused => learner.update_fused_on(
                &batch,
                &settings,
                lr,
                &mut state.rng,
                self.update_threads,
            )?,
            UpdateBackend::Candle => learner.update(&batch, &settings, lr, &mut state.rng)?,
        };
        // A few of the batch's observations suffice: one overflowing row is a diverged network.
        let probe = &batch.obs[..batch.rows.min(64) * env.obs_dim()];
        if let Some(parameter) = learner.non_finite(probe, ppo.tanh_mean)? {
            return Err(LearnerError::Diverged {
                iteration: state.iteration,
                parameter,
                learning_rate: lr,
            });
        }
        if stats.skipped_steps > 0 {
            tracing::warn!(
                iteration = state.iteration,
                skipped = stats.skipped_steps,
                of = stats.minibatch_steps,
                "minibatch steps skipped for a non-finite gradient norm"
            );
        }
        let update_s = update_start.elapsed().as_secs_f64();

        state.global_step += (self.config.system().actors * steps) as u64;
        state.policy_version += 1;
        tracing::debug!(actor_collect_s, "slowest actor's collection time");
        Ok(IterationMetrics {
            iteration: state.iteration,
            global_step: state.global_step,
            policy_version: state.policy_version,
            episodic_return: mean(episodes.iter().map(|e| f64::from(e.0))),
            episodic_length: mean(episodes.iter().map(|e| f64::from(e.1))),
            episodes: episodes.len(),
            sps: 0.0,
            wall_s: 0.0,
            collect_s: 0.0,
            update_s,
            policy_lag: 0.0,
            learning_rate: lr,
            clip_range: settings.clip,
            stats,
            batches_consumed: state.counters.consumed,
            batches_discarded: state.counters.discarded,
            non_finite_steps: state.counters.non_finite_steps,
            actor_restarts: state.counters.restarts,
            actor_pids,
            remote: self.remote.as_ref().map(|r| metrics::RemoteCounts {
                batches: r.batches(),
                discarded: r.discarded(),
            }),
            eval: None,
            eval_returns: Vec::new(),
            eval_s: None,
        })
    }
}

/// Where the iteration lines go: `metrics.jsonl`, and the log around the progress bar.
struct Lines {
    out: MetricsWriter,
    /// The TensorBoard copy of every line (`--tensorboard`).
    events: Option<tensorboard::EventWriter>,
    progress: Option<indicatif::ProgressBar>,
    run_dir: PathBuf,
}

impl Lines {
    fn write(&mut self, metrics: &IterationMetrics) -> Result<(), LearnerError> {
        self.out
            .write(metrics)
            .map_err(|source| LearnerError::RunDir {
                path: self.run_dir.clone(),
                source,
            })?;
        if let Some(events) = &mut self.events {
            let scalars = metrics.scalars();
            let scalars = scalars.iter().map(|(name, value)| (name.as_str(), *value));
            events
                .write_scalars(metrics.global_step, scalars)
                .map_err(|source| LearnerError::RunDir {
                    path: self.run_dir.clone(),
                    source,
                })?;
        }
        match &self.progress {
            Some(bar) => bar.suspend(|| metrics.log()),
            None => metrics.log(),
        }
        Ok(())
    }
}

/// The `actor` binary beside this one (cargo builds both into the same directory), unless
/// `PPO_ACTOR_BIN` names another.
pub fn actor_binary() -> Result<PathBuf, String> {
    crate::host::sibling_binary("actor", "PPO_ACTOR_BIN")
}

/// The update settings of `iteration` (0-based): `base` with its clip range annealed where the
/// config asks, to ε·(1 − steps collected / total steps) after this iteration's batch (SB3's
/// progress_remaining, 0 on a last batch that reaches the total).
fn scheduled_settings(
    base: &UpdateSettings,
    config: &ValidConfig,
    iteration: u64,
) -> UpdateSettings {
    if !config.ppo().anneal_clip {
        return base.clone();
    }
    let total = config.run().total_steps;
    let collected = (iteration + 1)
        .saturating_mul(config.derived().batch_size as u64)
        .min(total);
    UpdateSettings {
        clip: base.clip * (1.0 - collected as f64 / total as f64),
        ..base.clone()
    }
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

#[cfg(test)]
mod update_threads_tests {
    use super::fused_update_threads;
    use crate::config::SystemConfig;

    /// Automatic: two threads only while the actors wait for the update and a second core
    /// exists; a chosen count is kept, at most the two networks.
    #[test]
    fn the_fused_update_takes_the_second_core_only_while_the_actors_wait() {
        let system = |learner_threads, policy_lag| SystemConfig {
            learner_threads,
            policy_lag,
            ..SystemConfig::default()
        };
        assert_eq!(fused_update_threads(&system(0, 0), 2), 2);
        assert_eq!(fused_update_threads(&system(0, 0), 1), 1);
        assert_eq!(fused_update_threads(&system(0, 1), 2), 1);
        assert_eq!(fused_update_threads(&system(1, 0), 2), 1);
        assert_eq!(fused_update_threads(&system(2, 1), 1), 2);
        assert_eq!(fused_update_threads(&system(8, 0), 16), 2);
    }
}

#[cfg(test)]
mod clip_schedule_tests {
    use super::scheduled_settings;
    use crate::config::{Config, Overrides};
    use crate::ppo::update::UpdateSettings;

    /// Annealed, iteration i trains with ε·(1 − min((i + 1)·N·T, total)/total): 0.4 → 0.3 →
    /// … → 0 over four batches, and 0 on a last batch past the total; without the switch ε stays.
    #[test]
    fn the_clip_range_decays_after_each_batch_as_sb3s() {
        let config = |anneal: bool, total: u64| {
            let mut overrides = Overrides::default();
            overrides.ppo.clip = Some(0.4);
            overrides.ppo.anneal_clip = Some(anneal);
            overrides.ppo.samples_per_iteration = Some(2048);
            overrides.run.total_steps = Some(total);
            Config::resolve(None, None, &overrides).unwrap()
        };
        let clip_at = |config, iteration| {
            let base = UpdateSettings::from_config(config);
            scheduled_settings(&base, config, iteration).clip
        };
        let annealed = config(true, 5 * 2048);
        let clips: Vec<f64> = (0..5).map(|i| clip_at(&annealed, i)).collect();
        for (clip, expected) in clips.iter().zip([0.32, 0.24, 0.16, 0.08, 0.0]) {
            assert!((clip - expected).abs() < 1e-12, "{clips:?}");
        }
        let ragged = config(true, 3 * 2048 + 100);
        assert_eq!(clip_at(&ragged, 3), 0.0);
        let constant = config(false, 5 * 2048);
        assert!((0..5).all(|i| clip_at(&constant, i) == 0.4));
    }
}
