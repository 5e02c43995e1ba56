//! What one `learner bench` measured: one value that serializes to the `--json` report and
//! prints as the table, every derived figure computed once when the report is made.

use protocol::bench::{ActorLoopRate, ForwardTiming, SnapshotTiming};
use protocol::EnvId;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;

/// Env steps per second of Stable-Baselines3's PPO with the study's hyperparameters and PyBullet
/// on the 2-core machine of `shared/reference/PYBULLET.md` (an Intel Xeon). Not measured by this
/// bench: quoted; none for the planar walkers, the other pendulums and Reacher (not measured
/// there).
pub fn sb3_train_steps_per_s(env: EnvId) -> Option<f64> {
    match env {
        EnvId::PendulumSwingup => Some(1_100.0),
        EnvId::Ant => Some(720.0),
        EnvId::Hopper
        | EnvId::Walker2d
        | EnvId::HalfCheetah
        | EnvId::InvertedPendulum
        | EnvId::InvertedDoublePendulum
        | EnvId::Reacher => None,
    }
}

/// Env steps per second on one core of the machine of `shared/specs/ENVS.md` (an Intel Xeon;
/// the planar walkers': PyBullet on the 2-core AMD EPYC this project's docs measure on, random
/// actions): (JSON name, label, figure). Not measured by this bench: quoted
/// (`tools/pybullet-check/speed.py` measures PyBullet's on the bench's machine); none for the
/// balance and double pendulums and Reacher, measured only beside ours (docs/fidelity.md).
fn env_references(env: EnvId) -> &'static [(&'static str, &'static str, f64)] {
    match env {
        EnvId::PendulumSwingup => &[("pybullet", "PyBullet", 33_000.0)],
        EnvId::InvertedPendulum | EnvId::InvertedDoublePendulum | EnvId::Reacher => &[],
        EnvId::Ant => &[
            ("pybullet", "PyBullet", 2_400.0),
            ("mujoco", "MuJoCo Ant-v5", 5_000.0),
        ],
        EnvId::Hopper => &[("pybullet", "PyBullet", 2_500.0)],
        EnvId::Walker2d | EnvId::HalfCheetah => &[("pybullet", "PyBullet", 1_750.0)],
    }
}

/// Everything one `learner bench` measured. The JSON keys are the field names; per-environment
/// sections are objects keyed by the environment's `--env` name.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    pub quick: bool,
    /// Where it ran: `"2 cores, <CPU model>"`. Timings hold for that machine only.
    pub machine: String,
    pub wall_s: f64,
    /// T of the actor-loop and transport stages.
    pub steps_per_actor: usize,
    pub simulator: BTreeMap<EnvId, SimulatorRate>,
    /// By environment, then by E (environments per actor).
    pub actor_loop: BTreeMap<EnvId, BTreeMap<usize, ActorLoop>>,
    pub transport: BTreeMap<EnvId, TransportTiming>,
    pub snapshot: BTreeMap<EnvId, SnapshotTiming>,
    /// One observation through the policy and value networks, the actor's way and candle's.
    pub forward: BTreeMap<EnvId, ForwardTiming>,
    /// The PPO update at the study preset, by environment.
    pub learner: BTreeMap<EnvId, UpdateTiming>,
    /// Training runs; per environment the first is the default command, the baseline.
    pub train: Vec<TrainThroughput>,
}

/// The bare simulator, beside the quoted figures of other engines.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulatorRate {
    pub steps_per_s: f64,
    /// By reference name (`pybullet`, `mujoco`).
    pub references: BTreeMap<&'static str, QuotedRate>,
}

/// Another engine's figure, quoted, and how many times faster this simulator is.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QuotedRate {
    pub steps_per_s: f64,
    pub speedup: f64,
}

/// The actor loop (all of an actor's environments together), split into the simulator's own
/// time, measured inside the loop, and the rest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActorLoop {
    pub steps_per_s: f64,
    /// The environments' `step` and `reset` within the loop, per env step.
    pub simulator_us_per_step: f64,
    /// What the policy and bookkeeping add to each simulator step.
    pub overhead_us_per_step: f64,
}

/// Median time to move one rollout batch over iceoryx2 and by memcpy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransportTiming {
    pub payload_bytes: usize,
    /// Loan, write the payload, send; receive and copy the payload out, as the learner does.
    pub publish_us: f64,
    pub publish_gb_per_s: f64,
    /// `copy_from_slice` of the same bytes into a preallocated buffer.
    pub memcpy_us: f64,
    pub memcpy_gb_per_s: f64,
    pub publish_over_memcpy: f64,
    /// A remote actor's batch: framed and authenticated, over zenoh (TCP on loopback),
    /// verified and decoded back into floats.
    pub zenoh_us: f64,
    pub zenoh_over_publish: f64,
}

impl TransportTiming {
    pub fn new(payload_bytes: usize, publish_us: f64, memcpy_us: f64, zenoh_us: f64) -> Self {
        Self {
            payload_bytes,
            publish_us,
            publish_gb_per_s: payload_bytes as f64 / publish_us / 1e3,
            memcpy_us,
            memcpy_gb_per_s: payload_bytes as f64 / memcpy_us / 1e3,
            publish_over_memcpy: publish_us / memcpy_us,
            zenoh_us,
            zenoh_over_publish: zenoh_us / publish_us,
        }
    }
}

/// Median wall time of one PPO update (K epochs over N·T samples in minibatches of M).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UpdateTiming {
    pub samples: usize,
    pub epochs: usize,
    pub minibatch_size: usize,
    pub timed_updates: usize,
    /// The candle reference (`--update-backend candle`), one thread: the baseline.
    pub update_s_1thread: f64,
    /// The same on candle's default thread pool.
    pub update_s_default: f64,
    /// The fused update (`--update-backend fused`, the default), one thread.
    pub update_s_fused: f64,
    /// How many times faster the fused update is than the candle reference on one thread.
    pub fused_speedup: f64,
    /// The fused update with the value network on a second thread (what training uses while
    /// the actors wait for the update).
    pub update_s_fused_two_threads: f64,
    /// How many times faster that is than the candle reference on one thread.
    pub fused_two_threads_speedup: f64,
    /// The thread count candle uses when `RAYON_NUM_THREADS` is as the caller left it.
    pub default_threads: usize,
    /// The `--learner-threads` to pick for the candle update: the faster of the two.
    pub fastest_learner_threads: usize,
}

/// A short real training run: spawn, connect, iterate, checkpoint, stop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainThroughput {
    pub env: EnvId,
    pub actors: usize,
    /// Of the actors, those that joined over zenoh (TCP on loopback).
    pub remote_actors: usize,
    pub envs_per_actor: usize,
    pub policy_lag: u64,
    pub iterations: u64,
    pub global_step: u64,
    /// The whole `train` call, start-up and shutdown included, as a user waits for it.
    pub wall_s: f64,
    pub steps_per_s: f64,
    /// `None` where no SB3 figure is quoted for the env.
    pub reference_sb3_steps_per_s: Option<f64>,
    pub speedup_vs_sb3: Option<f64>,
}

impl TrainThroughput {
    pub fn new(
        (env, actors, remote_actors, envs_per_actor, policy_lag): (EnvId, usize, usize, usize, u64),
        iterations: u64,
        global_step: u64,
        wall_s: f64,
    ) -> Self {
        let steps_per_s = global_step as f64 / wall_s;
        Self {
            env,
            actors,
            remote_actors,
            envs_per_actor,
            policy_lag,
            iterations,
            global_step,
            wall_s,
            steps_per_s,
            reference_sb3_steps_per_s: sb3_train_steps_per_s(env),
            speedup_vs_sb3: sb3_train_steps_per_s(env).map(|sb3| steps_per_s / sb3),
        }
    }
}

impl SimulatorRate {
    pub fn new(env: EnvId, steps_per_s: f64) -> Self {
        let references = env_references(env)
            .iter()
            .map(|&(name, _, figure)| {
                let quoted = QuotedRate {
                    steps_per_s: figure,
                    speedup: steps_per_s / figure,
                };
                (name, quoted)
            })
            .collect();
        Self {
            steps_per_s,
            references,
        }
    }
}

impl ActorLoop {
    pub fn new(rate: ActorLoopRate) -> Self {
        Self {
            steps_per_s: rate.steps_per_s,
            simulator_us_per_step: rate.simulator_us_per_step,
            overhead_us_per_step: 1e6 / rate.steps_per_s - rate.simulator_us_per_step,
        }
    }
}

impl UpdateTiming {
    pub fn new(
        (samples, epochs, minibatch_size): (usize, usize, usize),
        timed_updates: usize,
        (update_s_1thread, update_s_fused, update_s_fused_two_threads): (f64, f64, f64),
        (update_s_default, default_threads): (f64, usize),
    ) -> Self {
        let fastest_learner_threads = if update_s_1thread <= update_s_default {
            1
        } else {
            default_threads
        };
        Self {
            samples,
            epochs,
            minibatch_size,
            timed_updates,
            update_s_1thread,
            update_s_default,
            update_s_fused,
            fused_speedup: update_s_1thread / update_s_fused,
            update_s_fused_two_threads,
            fused_two_threads_speedup: update_s_1thread / update_s_fused_two_threads,
            default_threads,
            fastest_learner_threads,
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
    writeln!(f, "  {name:<30} {value:>14}   {note}")
}

impl BenchReport {
    fn write_actor_stages(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = self.steps_per_actor;
        writeln!(f, "Simulator: uniform random actions, 1 thread")?;
        for (env, sim) in &self.simulator {
            let quoted: Vec<String> = env_references(*env)
                .iter()
                .map(|(name, label, figure)| {
                    format!(
                        "{label} {} ({:.1}x)",
                        si(*figure),
                        sim.references[name].speedup
                    )
                })
                .collect();
            let quoted = if quoted.is_empty() {
                "no quoted reference (tools/pybullet-check/speed.py measures PyBullet's)".into()
            } else {
                format!(
                    "reference, quoted from another machine: {}",
                    quoted.join(", ")
                )
            };
            row(
                f,
                env.name(),
                &format!("{} steps/s", si(sim.steps_per_s)),
                &quoted,
            )?;
        }
        writeln!(
            f,
            "Actor loop: simulator + policy + value + normalization, T = {t}, 1 thread, E environments per actor (the simulator timed inside the loop)"
        )?;
        for (env, by_envs) in &self.actor_loop {
            let baseline = by_envs.get(&1).map(|a| a.steps_per_s);
            for (envs, actor) in by_envs {
                let speedup = baseline.map_or(String::new(), |b| {
                    format!(", {:.1}x E = 1", actor.steps_per_s / b)
                });
                row(
                    f,
                    &format!("{} E = {envs}", env.name()),
                    &format!("{} steps/s", si(actor.steps_per_s)),
                    &format!(
                        "{:.1} µs/step besides the simulator's {:.1} µs{speedup}",
                        actor.overhead_us_per_step, actor.simulator_us_per_step
                    ),
                )?;
            }
        }
        writeln!(
            f,
            "Policy and value forward of one observation (the actor's inference per step), µs per call"
        )?;
        for (env, x) in &self.forward {
            row(
                f,
                env.name(),
                &format!("{:.1} µs", x.plain_us),
                &format!(
                    "candle's GEMM called directly (candle's bits); through candle tensors {:.1} µs, the baseline ({:.1}x)",
                    x.candle_us,
                    x.candle_us / x.plain_us
                ),
            )?;
        }
        writeln!(
            f,
            "Exact-resume snapshot of an episode in progress: encoded with every batch, replayed once at a resume (best of several)"
        )?;
        for (env, x) in &self.snapshot {
            let share =
                self.actor_loop
                    .get(env)
                    .and_then(|by| by.get(&1))
                    .map_or(String::new(), |a| {
                        let batch_us = t as f64 / a.steps_per_s * 1e6;
                        format!(
                            "{:.3}% of collecting a batch; ",
                            100.0 * x.encode_us / batch_us
                        )
                    });
            row(
                f,
                &format!(
                    "{} ({} steps, {:.1} kB)",
                    env.name(),
                    x.episode_steps,
                    x.bytes as f64 / 1e3
                ),
                &format!("{:.1} µs", x.encode_us),
                &format!("{share}replay at resume {:.1} ms", x.replay_ms),
            )?;
        }
        Ok(())
    }

    fn write_learner_stages(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (env, u) in &self.learner {
            writeln!(
                f,
                "Learner update, {env}: N·T = {}, K = {}, M = {}, median of {}",
                u.samples, u.epochs, u.minibatch_size, u.timed_updates
            )?;
            row(
                f,
                "candle, 1 thread",
                &format!("{:.3} s", u.update_s_1thread),
                "the reference (--update-backend candle): baseline",
            )?;
            row(
                f,
                &format!("candle, {} threads", u.default_threads),
                &format!("{:.3} s", u.update_s_default),
                &format!(
                    "{:.2}x the baseline; candle's best: --learner-threads {}",
                    u.update_s_1thread / u.update_s_default,
                    u.fastest_learner_threads
                ),
            )?;
            row(
                f,
                "fused, 1 thread",
                &format!("{:.3} s", u.update_s_fused),
                &format!(
                    "{:.1}x the baseline (the default backend; training under --policy-lag 1)",
                    u.fused_speedup
                ),
            )?;
            row(
                f,
                "fused, 2 threads",
                &format!("{:.3} s", u.update_s_fused_two_threads),
                &format!(
                    "{:.1}x the baseline, the networks side by side (training by default)",
                    u.fused_two_threads_speedup
                ),
            )?;
        }
        let Some(first) = self.train.first() else {
            return Ok(());
        };
        writeln!(
            f,
            "Training: study preset, N actor processes (R of them remote), {} iterations each, start-up and shutdown included",
            first.iterations
        )?;
        for r in &self.train {
            let baseline = self.train.iter().find(|b| b.env == r.env);
            let all_local = self.train.iter().find(|b| {
                (
                    b.env,
                    b.actors,
                    b.envs_per_actor,
                    b.policy_lag,
                    b.remote_actors,
                ) == (r.env, r.actors, r.envs_per_actor, r.policy_lag, 0)
            });
            let versus = match (baseline, all_local) {
                (_, Some(b)) if r.remote_actors > 0 => format!(
                    "{:.2}x the same {} actors all local; ",
                    r.steps_per_s / b.steps_per_s,
                    r.actors
                ),
                (Some(b), _) if !std::ptr::eq(b, r) => {
                    format!(
                        "{:.1}x the default command; ",
                        r.steps_per_s / b.steps_per_s
                    )
                }
                _ => "the default command; ".to_string(),
            };
            let sb3 = match (r.reference_sb3_steps_per_s, r.speedup_vs_sb3) {
                (Some(sb3), Some(speedup)) => {
                    format!("SB3 {} steps/s quoted ({speedup:.1}x)", si(sb3))
                }
                _ => "no SB3 figure quoted".to_string(),
            };
            row(
                f,
                &format!(
                    "{} N={} R={} E={} L={}",
                    r.env.name(),
                    r.actors,
                    r.remote_actors,
                    r.envs_per_actor,
                    r.policy_lag
                ),
                &format!("{} steps/s", si(r.steps_per_s)),
                &format!("{versus}{sb3}"),
            )?;
        }
        Ok(())
    }
}

/// The human table: one section per stage, each number beside its baseline.
impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = self.steps_per_actor;
        writeln!(f, "Machine: {}", self.machine)?;
        if self.quick {
            writeln!(f, "quick bench: every stage shortened, numbers are rough")?;
        }
        self.write_actor_stages(f)?;
        writeln!(
            f,
            "Transport: one batch of T = {t} steps of each size over iceoryx2 (loan, write, send, receive, read), median"
        )?;
        for (env, x) in &self.transport {
            row(
                f,
                &format!("{} ({:.0} kB)", env.name(), x.payload_bytes as f64 / 1e3),
                &format!("{:.1} µs", x.publish_us),
                &format!(
                    "{:.1} GB/s; memcpy {:.1} µs, {:.1} GB/s ({:.1}x faster)",
                    x.publish_gb_per_s, x.memcpy_us, x.memcpy_gb_per_s, x.publish_over_memcpy
                ),
            )?;
            row(
                f,
                "  over zenoh (TCP loopback)",
                &format!("{:.1} µs", x.zenoh_us),
                &format!(
                    "a remote actor's batch: framed, HMAC, sent, verified, decoded; {:.1}x iceoryx2",
                    x.zenoh_over_publish
                ),
            )?;
        }
        self.write_learner_stages(f)?;
        writeln!(f, "bench took {:.1} s", self.wall_s)
    }
}
