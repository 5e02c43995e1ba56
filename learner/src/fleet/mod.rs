//! The fleet of actors: admission (hello, goodbye, snapshots), supervision (reap, replace,
//! kill the hung), the weights broadcast and the collection of one iteration's N batches.
//!
//! - `admission`: control messages: who is admitted under which id, and their snapshots.
//! - `supervision`: spawned children and actors started elsewhere, dead or hung.
//! - [`broadcast`]: the weights message of a version, and the stop.
//! - [`snapshots`]: the episode snapshots a checkpoint keeps and a resumed run hands back.
//! - [`ports`], [`supervisor`]: the learner's iceoryx2 ports; actor processes under tokio.

mod admission;
pub mod broadcast;
pub mod ports;
pub mod restarts;
pub mod snapshots;
mod supervision;
pub mod supervisor;

use crate::error::LearnerError;
use admission::{Admitted, ReceivedSnapshot};
use broadcast::{Roster, Weights};
use ports::LearnerPorts;
use protocol::{EnvId, RolloutLayout, RunNames, WeightsHeader, MAX_ACTORS};
use restarts::{RestartLog, RestartPolicy};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use supervisor::Supervisor;
use tracing::{info, warn};

/// Batch bookkeeping: every batch consumed or discarded is counted.
#[derive(Debug, Default, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    pub consumed: u64,
    pub discarded: u64,
    pub non_finite_steps: u64,
    pub restarts: u64,
}

/// One received batch, copied out of shared memory.
pub struct Received {
    pub payload: Vec<f32>,
    /// (return, length) of each episode that ended in the batch.
    pub episodes: Vec<(f32, f32)>,
    pub collect_seconds: f32,
    /// The process that produced the batch.
    pub pid: u32,
    pub node_id: u128,
}

/// How often the learner checks that actors started elsewhere are alive.
const LIVENESS_CHECK_INTERVAL: Duration = Duration::from_millis(500);

/// What the fleet needs to know of the run, fixed for its whole life.
pub struct FleetRun {
    pub names: RunNames,
    pub env: EnvId,
    /// T: steps of every batch.
    pub steps: usize,
    /// E: environments (lanes) of every batch.
    pub envs_per_actor: usize,
    /// N: actor ids 0..N.
    pub actors: usize,
    /// Actor ids 0..spawned are the learner's children; the others are started elsewhere
    /// (systemd, compose, another host): the learner cannot respawn them.
    pub spawned: usize,
    /// How often an actor id may be replaced.
    pub restarts: RestartPolicy,
    /// No batch for this long: the missing actors count as hung.
    pub batch_timeout: Duration,
    /// The header that stops every actor at the end of the run.
    pub stop: WeightsHeader,
}

/// The actors of the run, the ports to them, and what the learner knows of them.
pub struct Fleet {
    run: FleetRun,
    ports: LearnerPorts,
    supervisor: Supervisor,
    /// Admitted actors: id → incarnation.
    connected: BTreeMap<u32, Admitted>,
    /// Current incarnation of each actor id: processes that held the id before in this run.
    incarnations: Vec<u32>,
    /// Whether a process was ever admitted under each id (an external actor's next one is a
    /// replacement, a new incarnation).
    ever_admitted: Vec<bool>,
    restart_log: RestartLog,
    /// Replacements waiting out their backoff: (actor id, when to start it).
    pending_spawns: Vec<(u32, Instant)>,
    /// An actor was admitted or refused since the weights were last published: re-send them,
    /// so the newcomer gets its version and a refused one sees why.
    roster_changed: bool,
    /// The newest episode snapshot of each admitted actor.
    snapshots: BTreeMap<u32, ReceivedSnapshot>,
    /// A resumed run's snapshots, by actor id, each handed to the first process admitted under
    /// that id, to continue with when collecting `restore_version`.
    pending_restores: Vec<Option<Vec<u8>>>,
    restore_batch: u64,
    /// An actor was found dead: clean its iceoryx2 resources once what it sent is received
    /// (cleaning first would cut off a batch it completed before dying).
    dead_nodes_to_clean: bool,
}

impl Fleet {
    /// The process admitted for each actor id, as the weights header carries them.
    pub fn roster(&self) -> Roster {
        let mut roster = Roster {
            pids: [0; MAX_ACTORS],
            nodes: [0; MAX_ACTORS],
            incarnations: [0; MAX_ACTORS],
        };
        for (id, admitted) in &self.connected {
            roster.pids[*id as usize] = admitted.pid;
            roster.nodes[*id as usize] = admitted.node_id;
        }
        roster.incarnations[..self.run.actors].copy_from_slice(&self.incarnations);
        roster
    }

    /// The fleet of `run` over `ports`; spawned actors are started by `supervisor`.
    pub fn new(run: FleetRun, ports: LearnerPorts, supervisor: Supervisor) -> Self {
        let actors = run.actors;
        Self {
            run,
            ports,
            supervisor,
            connected: BTreeMap::new(),
            incarnations: vec![0; actors],
            ever_admitted: vec![false; actors],
            restart_log: RestartLog::new(actors),
            pending_spawns: Vec::new(),
            roster_changed: false,
            snapshots: BTreeMap::new(),
            pending_restores: Vec::new(),
            restore_batch: 0,
            dead_nodes_to_clean: false,
        }
    }

    pub fn names(&self) -> &RunNames {
        &self.run.names
    }

    /// Whether actor `id` is started elsewhere rather than spawned by the learner.
    fn is_external(&self, id: u32) -> bool {
        id as usize >= self.run.spawned
    }

    /// Start the actor processes of ids 0..spawned (the others are started elsewhere).
    pub fn spawn_all(&mut self, actor_binary: &std::path::Path) -> Result<(), LearnerError> {
        for id in 0..self.run.spawned as u32 {
            let pid = self
                .supervisor
                .spawn(id, 0)
                .map_err(|source| LearnerError::Spawn {
                    actor_id: id,
                    binary: actor_binary.to_owned(),
                    source,
                })?;
            info!(actor = id, pid, "actor spawned");
        }
        Ok(())
    }

    /// Ask every actor for the batch `work` names, with its weights.
    pub fn broadcast(&mut self, work: &Weights) -> Result<(), LearnerError> {
        self.publish(work)?;
        self.roster_changed = false;
        Ok(())
    }

    /// Wait for the batch `work` names (already broadcast) from every actor. `None` when `stop`
    /// was raised. The work is re-sent whenever the roster changes (to an actor that joined
    /// meanwhile; the others ignore a batch they already collected).
    pub fn collect(
        &mut self,
        work: &Weights,
        stop: &AtomicBool,
        counters: &mut Counters,
    ) -> Result<Option<Vec<Received>>, LearnerError> {
        let (env, steps, timeout) = (self.run.env, self.run.steps, self.run.batch_timeout);
        let (batch, version) = (work.header.batch, work.header.policy_version);
        let layout = RolloutLayout::with_envs(env, steps, self.run.envs_per_actor);
        let mut received: BTreeMap<u32, Received> = BTreeMap::new();
        let mut last_progress = Instant::now();
        let mut last_liveness_check = Instant::now();
        while received.len() < self.run.actors {
            if stop.load(Ordering::SeqCst) {
                return Ok(None);
            }
            let wakeup = self.ports.wait(Duration::from_millis(100))?;
            if wakeup.control {
                self.handle_control()?;
            }
            let run_tag = self.run.names.tag();
            self.ports.receive_rollouts(|header, payload| {
                let verdict = header
                    .validate(run_tag, env, &layout, (batch, version))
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
                            "batch discarded: a second one of this batch, or not from the admitted process"
                        );
                    }
                    Err(e) => {
                        counters.discarded += 1;
                        warn!(actor = header.actor_id, batch_seq = header.batch_seq, "batch discarded: {e}");
                    }
                }
            })?;
            if std::mem::take(&mut self.dead_nodes_to_clean) {
                self.ports.cleanup_dead_nodes();
            }
            self.check_children(counters)?;
            // Actors started elsewhere are nobody's children: their death shows in iceoryx2.
            if self.run.spawned < self.run.actors
                && last_liveness_check.elapsed() >= LIVENESS_CHECK_INTERVAL
            {
                last_liveness_check = Instant::now();
                let ids: Vec<u32> = self
                    .connected
                    .keys()
                    .copied()
                    .filter(|&id| self.is_external(id))
                    .collect();
                for id in ids {
                    self.forget_if_dead(id);
                }
            }
            if self.roster_changed {
                self.roster_changed = false;
                self.publish(work)?;
            }
            if last_progress.elapsed() > timeout {
                let (external, spawned): (Vec<u32>, Vec<u32>) = (0..self.run.actors as u32)
                    .filter(|id| !received.contains_key(id))
                    .partition(|&id| self.is_external(id));
                if !external.is_empty() {
                    self.kill_hung_external(&external, batch)?;
                }
                let hung: Vec<u32> = spawned
                    .into_iter()
                    .filter(|&id| !self.replacement_pending(id))
                    .collect();
                for id in hung {
                    warn!(
                        actor = id,
                        batch,
                        "no batch within {:.0} s: killing the actor as hung",
                        timeout.as_secs_f64()
                    );
                    self.supervisor.kill(id);
                }
                last_progress = Instant::now();
            }
        }
        // Each actor sent its snapshot before its batch: whatever is not yet read is queued.
        self.handle_control()?;
        Ok(Some(received.into_values().collect()))
    }

    /// Stop every actor (for good when `run_over`, else until the run resumes), wait for their
    /// goodbyes, reap them, and release the run's shared memory: whatever happened, before the
    /// services go away.
    pub fn shut_down(mut self, run_over: bool) {
        if let Err(e) = self.publish_stop(run_over) {
            warn!("could not broadcast stop: {e}");
        }
        // The stop must be read before this publisher goes away, or it goes away with it.
        self.await_goodbyes(Duration::from_secs(10));
        for exit in self.supervisor.shutdown(Duration::from_secs(10)) {
            info!(actor = exit.actor_id, pid = exit.pid, status = %exit.status, "actor exited");
        }
        self.ports.cleanup_dead_nodes();
        let names = self.run.names.clone();
        drop(self);
        protocol::transport::remove_run_files_if_unused(&names);
    }
}
