//! Admission: the control messages of the run. A hello is admitted when its protocol version,
//! run, environment and id fit and the id is free (or its holder is dead); goodbyes release
//! ids; each admitted actor's newest episode snapshot is kept.

use super::Fleet;
use crate::error::LearnerError;
use protocol::{ActorMessage, RestoreMessage, PROTOCOL_VERSION};
use std::time::{Duration, Instant};
use tracing::{debug, info, warn};

/// The process admitted for one actor id.
#[derive(Debug, Clone, Copy)]
pub(super) struct Admitted {
    pub(super) incarnation: u32,
    pub(super) pid: u32,
    pub(super) node_id: u128,
    /// The actor's PID namespace is the learner's: `pid` may be signalled from here.
    pub(super) same_pid_namespace: bool,
}

/// An actor's state after its batch `batch` (see `ActorMessage::Snapshot`).
pub(super) struct ReceivedSnapshot {
    pub(super) node_id: u128,
    pub(super) batch: u64,
    pub(super) state: Vec<u8>,
}

impl Fleet {
    /// If the process admitted as `actor_id` is gone (its iceoryx2 node is dead), release its
    /// id, so a replacement can be admitted, and mark its resources for cleaning; true when it
    /// was.
    pub(super) fn forget_if_dead(&mut self, actor_id: u32) -> bool {
        let Some(admitted) = self.connected.get(&actor_id).copied() else {
            return false;
        };
        // A node whose state cannot be read now (another process removing a dead node's files
        // meanwhile) is asked again at the next check, not taken for dead.
        let liveness =
            protocol::transport::node_value_liveness(&self.ports.config, admitted.node_id);
        if liveness != protocol::transport::NodeLiveness::Gone {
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

    /// Wait until every admitted actor has said goodbye (or `grace` passes).
    pub(super) fn await_goodbyes(&mut self, grace: Duration) {
        let start = Instant::now();
        while !self.connected.is_empty() && start.elapsed() < grace {
            let drained = self
                .ports
                .wait(Duration::from_millis(100))
                .map_err(LearnerError::from)
                .and_then(|_| self.handle_control());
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

    /// Act on every control message waiting: admit or refuse hellos, release ids on goodbyes,
    /// keep the newest snapshot of each admitted actor.
    pub(super) fn handle_control(&mut self) -> Result<(), LearnerError> {
        let env = self.run.env;
        for message in self.ports.receive_control()? {
            match message {
                Ok(ActorMessage::Hello(hello)) => {
                    let reject = if hello.protocol_version != PROTOCOL_VERSION {
                        Some(format!(
                            "protocol version {} (expected {PROTOCOL_VERSION})",
                            hello.protocol_version
                        ))
                    } else if hello.run_id != self.run.names.run_id() {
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
                    } else if hello.actor_id as usize >= self.run.actors {
                        Some(format!(
                            "actor id {} (the run has {} actors)",
                            hello.actor_id, self.run.actors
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
                            && !self.forget_if_dead(hello.actor_id) =>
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
                            let external = self.is_external(hello.actor_id);
                            if external && self.ever_admitted[id] {
                                self.incarnations[id] += 1;
                            }
                            self.ever_admitted[id] = true;
                            // Spawned: the learner chose it; external: the count of admissions.
                            let incarnation = if external {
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
                                self.ports.publish_restore(&RestoreMessage {
                                    actor_id: hello.actor_id,
                                    node_id: hello.node_id,
                                    batch: self.restore_batch,
                                    state,
                                })?;
                                info!(
                                    actor = hello.actor_id,
                                    "handed the actor its episode snapshot"
                                );
                            }
                            self.roster_changed = true;
                            if self.connected.len() == self.run.actors {
                                info!(actors = self.run.actors, "all actors connected");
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
                    batch,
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
                                batch,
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
}
