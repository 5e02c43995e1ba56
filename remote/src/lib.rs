//! Actors on other hosts: the run's iceoryx2 channels carried over zenoh (TCP), authenticated.
//!
//! Neither the learner nor the actor loop knows about the network. Each side runs a bridge:
//!
//! - [`learner_side::LearnerBridge`], in the learner process (`--listen`): for every remote actor
//!   process it holds a *proxy* iceoryx2 node in the learner's run, publishes that actor's control
//!   messages and batches into the run's services from it (the learner reads them as a local
//!   actor's), and forwards the weights and restore messages to the network. When the remote
//!   process's zenoh liveliness token goes (it died, its host died, its link is cut past the
//!   lease), the proxy node goes, and the learner sees what it sees when a local actor dies.
//! - [`actor_side::ActorBridge`], in a remote actor process (`--connect`): it plays the learner
//!   in a private iceoryx2 domain of its own (the services, and a node of the learner's name
//!   while the real learner is reachable), so the actor loop runs unchanged.
//!
//! The learner's view of a batch does not depend on how it came; local actors stay zero-copy.
//! Node ids are the one thing rewritten at the boundary: the learner knows a remote actor by its
//! proxy's node id, the actor itself by its own.
//!
//! Every frame is authenticated with the run's key ([`frame`]) and good once ([`session`]): a
//! keyless peer or a relay on the path that sends again what it saw admits nobody, evicts
//! nobody and trains nothing; it is counted (`stale`) and logged. Liveliness tokens are zenoh's
//! and not authenticated: a forged one admits nobody (admission is an authenticated hello) and
//! evicts nobody (only the token of an admitted session counts, and a copy of it only delays
//! noticing that the process died, which the learner's batch deadline bounds).
//!
//! May depend on: `protocol`, iceoryx2, zenoh (its tests: `rng`). Never on `actor` or `learner`.

pub mod actor_side;
pub mod codec;
pub mod frame;
#[cfg(test)]
mod fuzz_tests;
pub mod keys;
pub mod learner_side;
pub mod session;

// The property tests measure what the decoders allocate.
#[cfg(test)]
#[global_allocator]
static ALLOCATIONS: rng::fuzz::LargestAllocation = rng::fuzz::LargestAllocation;

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RemoteError {
    #[error("key file {path}: {detail}")]
    KeyFile { path: String, detail: String },
    #[error("remote actors: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Transport(#[from] protocol::transport::TransportError),
    #[error("remote actors: {0}")]
    Protocol(#[from] protocol::ProtocolError),
    /// A thread of the learner's bridge ended with this error: no remote actor can be heard.
    #[error("the bridge to remote actors stopped: {0}; the run stopped with a checkpoint, continue it with --resume")]
    BridgeFailed(String),
}

pub(crate) fn zenoh_error(what: &str, e: impl std::fmt::Display) -> RemoteError {
    RemoteError::Zenoh(format!("{what}: {e}"))
}

/// Waits up to 100 ms for an event on `listener` (the bridge threads check their stop flag
/// between waits). A signal arriving meanwhile (SIGSTOP/SIGCONT, SIGTERM for the main thread)
/// only ends the wait early.
pub(crate) fn wait_for_event(
    listener: &protocol::ports::EventListener,
    what: &str,
) -> Result<(), protocol::transport::TransportError> {
    use iceoryx2::port::listener::ListenerWaitError;
    match listener.timed_wait(|_| {}, std::time::Duration::from_millis(100)) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(protocol::transport::TransportError::new(what, e)),
    }
}

/// A bridge thread: `body` runs until it returns; an error it ends with is logged and handed to
/// `on_error`.
pub(crate) fn spawn_thread(
    name: &str,
    body: impl FnOnce() -> Result<(), RemoteError> + Send + 'static,
    on_error: impl FnOnce(&RemoteError) + Send + 'static,
) -> Result<std::thread::JoinHandle<()>, RemoteError> {
    let thread_name = name.to_owned();
    std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || {
            if let Err(e) = body() {
                tracing::error!(thread = thread_name, "remote actor bridge stopped: {e}");
                on_error(&e);
            }
        })
        .map_err(|e| RemoteError::Config(format!("cannot start the {name} thread: {e}")))
}

/// Logs a discarded message, but one sender repeating the same fault (an actor with a wrong
/// key repeats its hello twice a second, a replayer sends a thousand old frames) at most every
/// [`DiscardLog::EVERY`], with the count. The fault is the reason up to its first `:` (so
/// "replayed or out of order: number 5, …" and "…: number 6, …" are one fault).
#[derive(Default)]
pub(crate) struct DiscardLog {
    /// (sender key, fault) → (when last logged, discards since).
    seen: std::collections::HashMap<(String, String), (std::time::Instant, u64)>,
}

impl DiscardLog {
    const EVERY: std::time::Duration = std::time::Duration::from_secs(10);

    pub(crate) fn log(&mut self, key: &str, bytes: usize, reason: &str) {
        let now = std::time::Instant::now();
        let entry = self
            .seen
            .entry((key.to_owned(), fault(reason).to_owned()))
            .or_insert((now - Self::EVERY, 0));
        entry.1 += 1;
        if now.duration_since(entry.0) >= Self::EVERY {
            tracing::warn!(
                key,
                bytes,
                repeats = entry.1,
                "discarded a network message: {reason}"
            );
            *entry = (now, 0);
        }
    }
}

fn fault(reason: &str) -> &str {
    reason.split(':').next().unwrap_or(reason)
}

/// The shortest secret accepted.
pub const MIN_KEY_BYTES: usize = 16;

/// The run's shared secret: the key file's bytes, trailing whitespace removed. The file must be
/// readable by its owner only (as ssh asks of private keys) and hold at least
/// [`MIN_KEY_BYTES`].
pub fn read_key_file(path: &Path) -> Result<Vec<u8>, RemoteError> {
    use std::os::unix::fs::PermissionsExt;
    let error = |detail: String| RemoteError::KeyFile {
        path: path.display().to_string(),
        detail,
    };
    let metadata = std::fs::metadata(path).map_err(|e| error(e.to_string()))?;
    if !metadata.is_file() {
        return Err(error(
            "is not a file: give the file holding the run's secret".into(),
        ));
    }
    let mode = metadata.permissions().mode();
    if mode & 0o077 != 0 {
        return Err(error(format!(
            "mode {:o} lets other users read it; `chmod 600` it",
            mode & 0o777
        )));
    }
    let mut secret = std::fs::read(path).map_err(|e| error(e.to_string()))?;
    while secret.last().is_some_and(u8::is_ascii_whitespace) {
        secret.pop();
    }
    if secret.len() < MIN_KEY_BYTES {
        return Err(error(format!(
            "{} bytes; a key needs at least {MIN_KEY_BYTES} (the learner writes a fresh one of 64 hex digits when the file does not exist)",
            secret.len()
        )));
    }
    Ok(secret)
}

/// Writes a fresh key (32 random bytes as 64 hex digits) to `path`, mode 0600; fails if the file
/// exists.
pub fn create_key_file(path: &Path) -> Result<(), RemoteError> {
    use std::io::{Read, Write};
    use std::os::unix::fs::OpenOptionsExt;
    let error = |e: std::io::Error| RemoteError::KeyFile {
        path: path.display().to_string(),
        detail: e.to_string(),
    };
    let mut random = [0u8; 32];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut random))
        .map_err(error)?;
    let hex: String = random.iter().map(|b| format!("{b:02x}")).collect();
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(error)?;
    writeln!(file, "{hex}").map_err(error)
}

/// What crossed the network, for the logs and metrics.
#[derive(Debug, Default)]
pub struct BridgeStats {
    /// Rollout batches received from remote actors and handed to the learner.
    pub batches: AtomicU64,
    /// Frames discarded: unauthenticated, of another run or version, malformed, oversized or
    /// stale.
    pub discarded: AtomicU64,
    /// Of those, authentic frames that were not fresh: replayed, out of order, or of a learner
    /// process that has ended ([`session::Stale`]).
    pub stale: AtomicU64,
    /// Bytes of the frames received.
    pub bytes: AtomicU64,
    /// Why a bridge thread ended, if one did.
    failure: std::sync::Mutex<Option<String>>,
}

impl BridgeStats {
    pub fn batches(&self) -> u64 {
        self.batches.load(Ordering::Relaxed)
    }
    pub fn discarded(&self) -> u64 {
        self.discarded.load(Ordering::Relaxed)
    }
    pub fn stale(&self) -> u64 {
        self.stale.load(Ordering::Relaxed)
    }
    /// The error a bridge thread ended with, if one did.
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().expect("bridge failure").clone()
    }
    fn fail(&self, e: &RemoteError) {
        *self.failure.lock().expect("bridge failure") = Some(e.to_string());
    }
    fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// Invariant: a created key reads back; a key file others can read, or a short one, is
    /// refused with the reason and the path, never the key.
    #[test]
    fn key_files_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.key");
        create_key_file(&path).unwrap();
        let key = read_key_file(&path).unwrap();
        assert_eq!(key.len(), 64);
        assert!(
            create_key_file(&path).is_err(),
            "an existing key is never overwritten"
        );

        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let err = read_key_file(&path).unwrap_err().to_string();
        assert!(
            err.contains("chmod 600") && err.contains("run.key"),
            "{err}"
        );
        assert!(!err.contains(std::str::from_utf8(&key).unwrap()), "{err}");

        let short = dir.path().join("short.key");
        std::fs::write(&short, "abc\n").unwrap();
        std::fs::set_permissions(&short, std::fs::Permissions::from_mode(0o600)).unwrap();
        let err = read_key_file(&short).unwrap_err().to_string();
        assert!(err.contains("3 bytes"), "{err}");

        let err = read_key_file(dir.path()).unwrap_err().to_string();
        assert!(err.contains("is not a file"), "{err}");
    }
}
