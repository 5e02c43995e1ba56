//! Supervision: spawned children that exit are reaped and replaced within the restart budget;
//! actors started elsewhere that hang are killed where this host can signal them, so their
//! service manager restarts them.

use super::{Counters, Fleet};
use crate::error::LearnerError;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tracing::{info, warn};

impl Fleet {
    /// Reap-and-replace: every child that exited is cleaned up (its iceoryx2 ports and files)
    /// and restarted with the same id, a new incarnation and so a fresh seed, within budget.
    pub(super) fn check_children(&mut self, counters: &mut Counters) -> Result<(), LearnerError> {
        let exits = self.supervisor.poll_exits();
        if exits.is_empty() {
            return Ok(());
        }
        self.ports.cleanup_dead_nodes();
        for exit in exits {
            let id = exit.actor_id;
            if exit.incarnation != self.incarnations[id as usize] {
                continue;
            }
            self.connected.remove(&id);
            warn!(actor = id, pid = exit.pid, status = %exit.status, "actor exited during the run");
            if self.restarts[id as usize] >= self.run.max_restarts {
                return Err(LearnerError::ActorDied {
                    actor_id: id,
                    status: exit.status,
                    why: format!(
                        "it already restarted {} times (system.max_actor_restarts)",
                        self.run.max_restarts
                    ),
                });
            }
            self.restarts[id as usize] += 1;
            self.incarnations[id as usize] += 1;
            counters.restarts += 1;
            let incarnation = self.incarnations[id as usize];
            let pid =
                self.supervisor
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

    /// Actors started elsewhere that sent no batch of `version` within `timeout`: killed when
    /// they are on this host's PID namespace (their service manager restarts them and the
    /// replacement is admitted once the node is seen dead), within the restart budget. One
    /// already gone keeps the run waiting for its replacement; one that never connected, or a
    /// live one in another PID namespace (nothing here can stop it), ends the run.
    pub(super) fn kill_hung_external(
        &mut self,
        missing: &[u32],
        batch: u64,
    ) -> Result<(), LearnerError> {
        let timeout = self.run.batch_timeout;
        let timed_out = |detail: String| LearnerError::Timeout {
            what: format!("batch {batch} from actors {missing:?}{detail}"),
            seconds: timeout.as_secs_f64(),
        };
        for &id in missing {
            let Some(admitted) = self.connected.get(&id).copied() else {
                // Gone (dead, or a remote link lost): its replacement, or the same process
                // once its link is back, is admitted as the id's next incarnation.
                if self.ever_admitted[id as usize] {
                    warn!(
                        actor = id,
                        batch,
                        "actor {id} is gone and no process has taken its place within {:.0} s; still waiting for one",
                        timeout.as_secs_f64()
                    );
                    continue;
                }
                return Err(timed_out(format!(" (actor {id} never connected)")));
            };
            if !admitted.same_pid_namespace {
                return Err(timed_out(format!(
                    " (actor {id}, pid {}, runs in another PID namespace and cannot be stopped from here)",
                    admitted.pid
                )));
            }
            if self.restarts[id as usize] >= self.run.max_restarts {
                return Err(LearnerError::ActorDied {
                    actor_id: id,
                    status: "hung".into(),
                    why: format!(
                        "it was already replaced {} times (system.max_actor_restarts)",
                        self.run.max_restarts
                    ),
                });
            }
            // Checked just before the signal: a live node means the pid is still that process.
            if !protocol::transport::node_value_alive(&self.ports.config, admitted.node_id) {
                continue;
            }
            warn!(
                actor = id,
                batch,
                "no batch within {:.0} s: killing the actor (pid {}) as hung; its service manager restarts it",
                timeout.as_secs_f64(),
                admitted.pid
            );
            // Already gone between the check and the signal: the next liveness check sees it.
            let _ = kill(Pid::from_raw(admitted.pid as i32), Signal::SIGKILL);
            self.restarts[id as usize] += 1;
        }
        Ok(())
    }
}
