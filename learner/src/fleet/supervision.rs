//! Supervision: spawned children that exit are reaped and replaced within the restart rate
//! ([`super::restarts`]), each after its backoff;
//! actors started elsewhere that hang are killed where this host can signal them, so their
//! service manager restarts them.

use super::restarts::RestartPolicy;
use super::{Counters, Fleet};
use crate::error::LearnerError;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::time::Instant;
use tracing::{info, warn};

impl Fleet {
    /// Reap-and-replace: every child that exited is cleaned up (its iceoryx2 ports and files)
    /// and, within the restart rate, replaced under the same id by a new incarnation (and so a
    /// fresh seed) once its backoff has passed. Replacements whose backoff is over are started.
    pub(super) fn check_children(&mut self, counters: &mut Counters) -> Result<(), LearnerError> {
        self.spawn_due()?;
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
            let policy = self.run.restarts;
            let admitted = self
                .restart_log
                .admit(&policy, id, Instant::now())
                .map_err(|refused| LearnerError::ActorDied {
                    actor_id: id,
                    status: exit.status.clone(),
                    why: too_many(refused.in_window, &policy),
                })?;
            self.incarnations[id as usize] += 1;
            counters.restarts += 1;
            info!(
                actor = id,
                restarts_in_window = admitted.in_window,
                delay_s = admitted.delay.as_secs_f64(),
                "replacing actor {id} in {:.1} s (restart {} of at most {} within {:.0} s)",
                admitted.delay.as_secs_f64(),
                admitted.in_window,
                policy.burst,
                policy.window.as_secs_f64()
            );
            self.pending_spawns
                .push((id, Instant::now() + admitted.delay));
        }
        self.spawn_due()
    }

    /// Starts every replacement whose backoff has passed.
    fn spawn_due(&mut self) -> Result<(), LearnerError> {
        let now = Instant::now();
        let (due, waiting): (Vec<_>, Vec<_>) = self
            .pending_spawns
            .drain(..)
            .partition(|&(_, at)| at <= now);
        self.pending_spawns = waiting;
        for (id, _) in due {
            let incarnation = self.incarnations[id as usize];
            let pid =
                self.supervisor
                    .spawn(id, incarnation)
                    .map_err(|e| LearnerError::ActorDied {
                        actor_id: id,
                        status: "exited".into(),
                        why: format!("the replacement could not be started: {e}"),
                    })?;
            info!(actor = id, pid, incarnation, "replacement actor spawned");
        }
        Ok(())
    }

    /// Whether a replacement of `id` waits out its backoff (it is not missing, it is coming).
    pub(super) fn replacement_pending(&self, id: u32) -> bool {
        self.pending_spawns
            .iter()
            .any(|&(pending, _)| pending == id)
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
            // Checked just before the signal: a live node means the pid is still that process.
            if !protocol::transport::node_value_alive(&self.ports.config, admitted.node_id) {
                continue;
            }
            // Its service manager restarts it, on its own schedule: only the rate is the run's.
            let policy = self.run.restarts;
            self.restart_log
                .admit(&policy, id, Instant::now())
                .map_err(|refused| LearnerError::ActorDied {
                    actor_id: id,
                    status: "hung".into(),
                    why: too_many(refused.in_window, &policy),
                })?;
            warn!(
                actor = id,
                batch,
                "no batch within {:.0} s: killing the actor (pid {}) as hung; its service manager restarts it",
                timeout.as_secs_f64(),
                admitted.pid
            );
            // Already gone between the check and the signal: the next liveness check sees it.
            let _ = kill(Pid::from_raw(admitted.pid as i32), Signal::SIGKILL);
        }
        Ok(())
    }
}

/// Why an actor id is not replaced again.
fn too_many(in_window: u32, policy: &RestartPolicy) -> String {
    format!(
        "it already restarted {in_window} times within the last {:.0} s (system.max_actor_restarts \
         per system.actor_restart_window_s)",
        policy.window.as_secs_f64()
    )
}
