//! Spawning, watching and reaping the actor processes (tokio owns the children).
//!
//! Each child is awaited by its own tokio task, so it is reaped (`waitpid`) the moment it
//! exits: an unreaped zombie would still look alive to iceoryx2's dead-node detection.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tokio::runtime::Handle;
use tokio::sync::oneshot;

/// A child that exited, as the supervisor saw it.
#[derive(Debug, Clone)]
pub struct ChildExit {
    pub actor_id: u32,
    pub incarnation: u32,
    pub pid: u32,
    pub success: bool,
    /// Exit code or signal, for the log.
    pub status: String,
}

struct Running {
    pid: u32,
    incarnation: u32,
    kill: Option<oneshot::Sender<()>>,
}

/// What every actor of this learner is started with.
#[derive(Debug, Clone)]
pub struct ActorLaunch {
    pub binary: PathBuf,
    pub run_id: String,
    pub env: protocol::EnvId,
    pub seed: u64,
    pub log_json: bool,
}

pub struct Supervisor {
    handle: Handle,
    launch: ActorLaunch,
    running: HashMap<u32, Running>,
    exits_tx: mpsc::Sender<ChildExit>,
    exits_rx: mpsc::Receiver<ChildExit>,
}

impl Supervisor {
    pub fn new(handle: Handle, launch: ActorLaunch) -> Self {
        let (exits_tx, exits_rx) = mpsc::channel();
        Self {
            handle,
            launch,
            running: HashMap::new(),
            exits_tx,
            exits_rx,
        }
    }

    /// Start actor `actor_id`; returns its pid.
    pub fn spawn(&mut self, actor_id: u32, incarnation: u32) -> std::io::Result<u32> {
        let _runtime = self.handle.enter();
        let args = protocol::ActorArgs {
            seed: self.launch.seed,
            incarnation,
            log_json: self.launch.log_json,
            ..protocol::ActorArgs::new(&self.launch.run_id, actor_id, self.launch.env)
        };
        let mut command = tokio::process::Command::new(&self.launch.binary);
        command
            .args(args.to_args())
            .env("RAYON_NUM_THREADS", "1")
            // Own process group: a Ctrl-C in the terminal reaches the learner only, which then
            // stops the actors in order instead of racing them.
            .process_group(0)
            .kill_on_drop(true)
            .stdin(std::process::Stdio::null());
        let mut child = command.spawn()?;
        let pid = child.id().unwrap_or(0);
        let (kill_tx, kill_rx) = oneshot::channel::<()>();
        let exits = self.exits_tx.clone();
        self.handle.spawn(async move {
            let status = tokio::select! {
                status = child.wait() => status,
                _ = kill_rx => {
                    let _ = child.start_kill();
                    child.wait().await
                }
            };
            let (success, status) = match status {
                Ok(s) => (s.success(), describe(s)),
                Err(e) => (false, format!("wait failed: {e}")),
            };
            let _ = exits.send(ChildExit {
                actor_id,
                incarnation,
                pid,
                success,
                status,
            });
        });
        self.running.insert(
            actor_id,
            Running {
                pid,
                incarnation,
                kill: Some(kill_tx),
            },
        );
        Ok(pid)
    }

    /// Children that exited since the last call (already reaped).
    pub fn poll_exits(&mut self) -> Vec<ChildExit> {
        let exits: Vec<ChildExit> = self.exits_rx.try_iter().collect();
        for exit in &exits {
            if self
                .running
                .get(&exit.actor_id)
                .is_some_and(|r| r.incarnation == exit.incarnation)
            {
                self.running.remove(&exit.actor_id);
            }
        }
        exits
    }

    pub fn pid_of(&self, actor_id: u32) -> Option<u32> {
        self.running.get(&actor_id).map(|r| r.pid)
    }

    pub fn running(&self) -> usize {
        self.running.len()
    }

    /// Kill one actor (a hung one) and let its task reap it.
    pub fn kill(&mut self, actor_id: u32) {
        if let Some(kill) = self.running.get_mut(&actor_id).and_then(|r| r.kill.take()) {
            let _ = kill.send(());
        }
    }

    /// Wait up to `grace` for every child to exit by itself, then kill and reap the rest.
    pub fn shutdown(&mut self, grace: Duration) -> Vec<ChildExit> {
        let mut exits = self.poll_exits();
        let deadline = Instant::now() + grace;
        while !self.running.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            if let Ok(exit) = self.exits_rx.recv_timeout(left) {
                self.running.remove(&exit.actor_id);
                exits.push(exit);
            }
        }
        let stragglers: Vec<u32> = self.running.keys().copied().collect();
        for id in &stragglers {
            self.kill(*id);
        }
        while !self.running.is_empty() {
            match self.exits_rx.recv_timeout(Duration::from_secs(5)) {
                Ok(exit) => {
                    self.running.remove(&exit.actor_id);
                    exits.push(exit);
                }
                Err(_) => break,
            }
        }
        exits
    }
}

fn describe(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("killed by signal {signal}"),
        _ => "unknown status".into(),
    }
}
