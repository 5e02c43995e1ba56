//! The transport under the ports: the iceoryx2 configuration of a run, its nodes and their
//! liveness, and the run's shared-memory files (finding, restricting and removing them). The
//! services and ports themselves are [`crate::ports`].

use crate::{EventKind, RunNames};
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{AliveNodeView, NodeView};
use iceoryx2::prelude::*;
use std::path::Path;
use std::time::Duration;
use thiserror::Error;

/// The iceoryx2 service variant of every process of a run: shared memory between processes.
pub type Ipc = ipc::Service;

/// An iceoryx2 call failed; the string says which resource and why.
#[derive(Debug, Error)]
#[error("shared memory ({what}): {detail}")]
pub struct TransportError {
    /// The resource: a service, port or node, or the run.
    pub what: String,
    /// What iceoryx2 (or the file system) said, or what to do about it.
    pub detail: String,
}

impl TransportError {
    /// The error of `what`, with iceoryx2's error as the detail.
    pub fn new(what: impl Into<String>, detail: impl std::fmt::Debug) -> Self {
        Self {
            what: what.into(),
            detail: format!("{detail:?}"),
        }
    }
}

/// The iceoryx2 configuration of a run: its own file prefix, so its files are easy to find.
pub fn iceoryx_config(names: &RunNames) -> Result<Config, TransportError> {
    let mut config = Config::global_config().clone();
    config.global.prefix = FileName::new(names.file_prefix().as_bytes())
        .map_err(|e| TransportError::new("file prefix", e))?;
    Ok(config)
}

/// A run's service name ([`RunNames`]) as iceoryx2 takes it.
pub fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(name).map_err(|e| TransportError::new(name, e))
}

/// The iceoryx2 event id of `kind`.
pub fn event_id(kind: EventKind) -> EventId {
    EventId::new(kind as usize)
}

/// The id of the first live node of this run that `wanted` picks, if there is one.
fn find_alive(
    config: &Config,
    wanted: impl Fn(&AliveNodeView<Ipc>) -> bool,
) -> Option<UniqueNodeId> {
    let mut found = None;
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Alive(view) = &state {
            if wanted(view) {
                found = Some(*view.id());
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    found
}

/// The id of the live node named `name`, if there is one.
pub fn find_alive_node(config: &Config, name: &str) -> Option<UniqueNodeId> {
    find_alive(config, |view| {
        view.details()
            .as_ref()
            .is_some_and(|d| d.name().as_str() == name)
    })
}

/// The inode of this process's PID namespace, from `/proc/self/ns/pid` (`pid:[N]`); 0 where
/// it cannot be read. Two processes with the same one see the same pids.
pub fn pid_namespace() -> u64 {
    std::fs::read_link("/proc/self/ns/pid")
        .ok()
        .and_then(|link| {
            let text = link.to_string_lossy().into_owned();
            text.strip_prefix("pid:[")?.strip_suffix(']')?.parse().ok()
        })
        .unwrap_or(0)
}

/// Whether the node with id `value` (a [`UniqueNodeId::value`]) is alive; a node that is dead
/// or already cleaned up is not, nor one whose state cannot be read now.
pub fn node_value_alive(config: &Config, value: u128) -> bool {
    node_value_liveness(config, value) == NodeLiveness::Alive
}

/// The liveness of the node with id `value` (a [`UniqueNodeId::value`]).
pub fn node_value_liveness(config: &Config, value: u128) -> NodeLiveness {
    let mut liveness = NodeLiveness::Gone;
    let listed = Node::<Ipc>::list(config, |state| {
        if state.node_id().value() != value {
            return CallbackProgression::Continue;
        }
        liveness = state_liveness(&state);
        CallbackProgression::Stop
    });
    if listed.is_err() {
        return NodeLiveness::Unknown;
    }
    liveness
}

fn state_liveness(state: &NodeState<Ipc>) -> NodeLiveness {
    match state {
        NodeState::Alive(_) => NodeLiveness::Alive,
        NodeState::Dead(_) => NodeLiveness::Gone,
        NodeState::Inaccessible(_) | NodeState::Undefined(_) => NodeLiveness::Unknown,
    }
}

/// What iceoryx2 says of one node's process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeLiveness {
    /// Its process runs.
    Alive,
    /// Dead (its files may remain) or already cleaned up.
    Gone,
    /// Its state could not be read this time: listing the nodes failed (another process was
    /// removing a dead node's files meanwhile, or a signal interrupted it), or its monitor is
    /// in an undefined or inaccessible state. Ask again.
    Unknown,
}

/// The liveness of this very node (not merely one of the same name: a restarted learner
/// reuses the name).
pub fn node_liveness(config: &Config, id: &UniqueNodeId) -> NodeLiveness {
    match Node::<Ipc>::state_of(config, *id) {
        Ok(Some(state)) => state_liveness(&state),
        Ok(None) => NodeLiveness::Gone,
        Err(_) => NodeLiveness::Unknown,
    }
}

/// A node of an actor process: iceoryx2 handles its termination signals.
pub fn create_node(config: &Config, name: &str) -> Result<Node<Ipc>, TransportError> {
    let node = build_node(config, name, SignalHandlingMode::HandleTerminationRequests)?;
    restrict_global_segment(config)?;
    Ok(node)
}

/// The node `name` of a run. A failure iceoryx2 reports only as `InternalError` is, most
/// often, a directory it must write that this user cannot (a docker volume or a `/tmp/iceoryx2`
/// created by another user): the error then names that directory.
pub fn build_node(
    config: &Config,
    name: &str,
    signals: SignalHandlingMode,
) -> Result<Node<Ipc>, TransportError> {
    let node_name = NodeName::new(name).map_err(|e| TransportError::new(name, e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(signals)
        .create::<Ipc>()
        .map_err(|e| match unwritable_directory(config) {
            Some(detail) => TransportError {
                what: format!("node {name}"),
                detail,
            },
            None => TransportError::new(format!("node {name}"), e),
        })
}

/// The first directory iceoryx2 writes a node's files to that this process cannot write, and
/// why; `None` when each can be written (or created).
fn unwritable_directory(config: &Config) -> Option<String> {
    let root = config.global.root_path().to_string();
    let dirs = [
        root.clone(),
        config.global.node_dir().to_string(),
        config.global.service_dir().to_string(),
        "/dev/shm".to_owned(),
    ];
    dirs.iter().find_map(|dir| {
        let dir = Path::new(dir);
        // A directory still to be created is as writable as its nearest existing ancestor.
        let existing = dir.ancestors().find(|d| d.exists())?;
        let probe = existing.join(format!(".ppo-write-probe-{}", std::process::id()));
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&probe)
        {
            Ok(_) => {
                // Best effort: a leftover probe is an empty file named after this pid.
                let _ = std::fs::remove_file(&probe);
                None
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => None,
            Err(e) => Some(format!(
                "iceoryx2 cannot write {} ({e}) as uid {}: {} and /dev/shm must be writable by \
                 the user that runs the learner and its actors (under docker: volumes owned by \
                 that user)",
                existing.display(),
                current_uid(),
                root,
            )),
        }
    })
}

/// The effective uid.
fn current_uid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// Makes the run's iceoryx2 global management segment readable and writable by its owner only,
/// and refuses one that another user owns. Call it after creating a node of the run.
///
/// NOTE: iceoryx2 0.10 creates that segment (`/dev/shm/<prefix>…node.0_10_0.global_mgmt`, the
/// node counter of a prefix) with `enable_global_access(true)` hard-coded
/// (`GlobalManagementSegment::open_or_create`): mode 0666 whatever the config says (its config
/// has no permission setting for it), where every other file of a run is 0600 or 0400. So any
/// user could write the counter every node of the run reads. The first node restricts it right
/// after creating it; a file of another user under the run's name (squatted before the run
/// started) is an error, not something to join.
pub fn restrict_global_segment(config: &Config) -> Result<(), TransportError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let prefix = config.global.prefix.to_string();
    let me = current_uid();
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if !(name.starts_with(&prefix) && name.ends_with(".global_mgmt")) {
            continue;
        }
        let path = entry.path();
        let meta = std::fs::metadata(&path)
            .map_err(|e| TransportError::new(path.display().to_string(), e))?;
        if meta.uid() != me {
            return Err(TransportError {
                what: path.display().to_string(),
                detail: format!(
                    "owned by uid {}, not this user (uid {me}): another user's file holds this \
                     run's name; give another --run-id",
                    meta.uid()
                ),
            });
        }
        if meta.mode() & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
                .map_err(|e| TransportError::new(path.display().to_string(), e))?;
        }
    }
    Ok(())
}

/// Remove what iceoryx2 leaves behind for a run once no process of it is alive: the global
/// management segment under `/dev/shm` and any file of the run's prefix. Returns how many
/// files were removed.
pub fn remove_run_files(names: &RunNames) -> usize {
    let mut removed = 0;
    for path in run_files(names) {
        if std::fs::remove_file(&path).is_err() {
            continue;
        }
        removed += 1;
        // A dead node's directory goes with its last file (remove_dir fails on one not empty).
        if let Some(dir) = path
            .parent()
            .filter(|d| d.parent() == Some(Path::new(NODES_DIR)))
        {
            let _ = std::fs::remove_dir(dir);
        }
    }
    removed
}

/// Where iceoryx2 keeps one directory per node (named by its id) with the node's details.
const NODES_DIR: &str = "/tmp/iceoryx2/nodes";

/// The files inside every node's directory: a node that died uncleaned leaves its details
/// there, under its run's prefix.
fn node_dir_entries() -> impl Iterator<Item = std::fs::DirEntry> {
    let node_dirs = std::fs::read_dir(NODES_DIR).into_iter().flatten().flatten();
    node_dirs
        .filter_map(|dir| std::fs::read_dir(dir.path()).ok())
        .flatten()
        .flatten()
}

/// Files of this run that exist now, wherever iceoryx2 puts them.
pub fn run_files(names: &RunNames) -> Vec<std::path::PathBuf> {
    let prefix = names.file_prefix();
    let top_level = [
        "/dev/shm",
        "/tmp/iceoryx2",
        NODES_DIR,
        "/tmp/iceoryx2/services",
    ]
    .into_iter()
    .filter_map(|dir| std::fs::read_dir(dir).ok())
    .flatten()
    .flatten();
    top_level
        .chain(node_dir_entries())
        .filter(|e| {
            e.file_name()
                .to_str()
                .is_some_and(|n| n.starts_with(&prefix))
        })
        .map(|e| e.path())
        .collect()
}

/// Quiet iceoryx2's own logger (it warns about a missing config file on every start); our
/// errors carry its messages.
pub fn quiet_iceoryx_logs() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}

/// After this process's node is gone: remove the run's files if no live node of the run
/// remains (the last process out turns off the light). Returns how many files were removed.
pub fn remove_run_files_if_unused(names: &RunNames) -> usize {
    let Ok(config) = iceoryx_config(names) else {
        return 0;
    };
    // A node whose state cannot be read now may be alive: its files stay (a later run's
    // stale-run cleanup takes them once nothing of the run is alive).
    let mut any_alive = false;
    let listed = Node::<Ipc>::list(&config, |state| {
        if state_liveness(&state) != NodeLiveness::Gone {
            any_alive = true;
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    if listed.is_err() || any_alive {
        0
    } else {
        remove_run_files(names)
    }
}

/// Files younger than this are never taken for leftovers.
const STALE_AGE: Duration = Duration::from_secs(30);

/// Clean up what crashed earlier runs left on this host: for every other run id with files in
/// `/dev/shm` but no live node, remove its dead nodes' stale resources (iceoryx2's cleanup) and
/// then its files. A remote actor's private domain counts as a run of its own (`run.domain`):
/// a remote actor killed on its host leaves one, and every restart makes a new one. Returns the
/// run ids (`run` or `run.domain`) cleaned.
pub fn clean_stale_runs(own: &RunNames) -> Vec<String> {
    // Shared memory, and what dead nodes left in their directories (a run can leave only that).
    let shm = std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten();
    let entries = shm.chain(node_dir_entries());
    // A run that is just starting has files before its first node is listed: leave young ones.
    let settled = |e: &std::fs::DirEntry| {
        e.metadata()
            .and_then(|m| m.modified())
            .is_ok_and(|t| t.elapsed().is_ok_and(|age| age > STALE_AGE))
    };
    let mut runs: Vec<RunNames> = entries
        .filter(settled)
        .filter_map(|e| e.file_name().to_str().and_then(RunNames::of_file))
        .filter(|names| names != own)
        .collect();
    runs.sort_by_key(RunNames::file_prefix);
    runs.dedup();
    runs.into_iter()
        .filter(remove_if_stale)
        .map(|names| names.key())
        .collect()
}

/// If no node of `names` is alive: remove its dead nodes' stale resources and its files; true
/// when files were removed.
fn remove_if_stale(names: &RunNames) -> bool {
    let Ok(config) = iceoryx_config(names) else {
        return false;
    };
    let mut alive = false;
    let mut dead = Vec::new();
    let listed = Node::<Ipc>::list(&config, |state| {
        match state {
            NodeState::Alive(_) | NodeState::Inaccessible(_) => alive = true,
            NodeState::Dead(view) => dead.push(view),
            NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    });
    if listed.is_err() || alive {
        return false;
    }
    for view in dead {
        let _ = view.try_remove_stale_resources();
    }
    remove_run_files(names) > 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_node_is_alive_until_it_goes_and_its_id_stays_its_own() {
        let names = RunNames::new(&format!("live-{}", std::process::id())).unwrap();
        let config = iceoryx_config(&names).unwrap();
        let node = create_node(&config, "live-test").unwrap();
        let id = *node.id();
        assert_eq!(node_liveness(&config, &id), NodeLiveness::Alive);
        assert_eq!(
            node_value_liveness(&config, id.value()),
            NodeLiveness::Alive
        );
        assert!(node_value_alive(&config, id.value()));
        assert_eq!(
            node_value_liveness(&config, id.value() ^ 1),
            NodeLiveness::Gone,
            "no node has that id"
        );
        drop(node);
        assert_eq!(node_liveness(&config, &id), NodeLiveness::Gone);
        assert_eq!(node_value_liveness(&config, id.value()), NodeLiveness::Gone);
        remove_run_files(&names);
    }

    /// Invariant: no file of a run is accessible to other users: a node's global management
    /// segment, which iceoryx2 creates world-writable, is owner-only once the node exists.
    #[test]
    fn global_segment_is_owner_only() {
        use std::os::unix::fs::MetadataExt;
        let names = RunNames::new(&format!("perm-{}", std::process::id())).unwrap();
        let config = iceoryx_config(&names).unwrap();
        let node = create_node(&config, "perm-test").unwrap();
        let segments: Vec<_> = run_files(&names)
            .into_iter()
            .filter(|p| p.to_string_lossy().ends_with(".global_mgmt"))
            .collect();
        let modes: Vec<u32> = segments
            .iter()
            .map(|p| std::fs::metadata(p).unwrap().mode() & 0o777)
            .collect();
        drop(node);
        remove_run_files(&names);
        assert_eq!(segments.len(), 1, "{segments:?}");
        assert_eq!(modes, [0o600]);
    }

    #[test]
    fn a_node_that_cannot_write_its_directory_names_it() {
        // Under a regular file nothing can be created, not even by root (CI runs as root).
        let blocker = std::env::temp_dir().join(format!("ppo-not-a-dir-{}", std::process::id()));
        std::fs::write(&blocker, b"").unwrap();
        let names = RunNames::new(&format!("unwritable-{}", std::process::id())).unwrap();
        let mut config = iceoryx_config(&names).unwrap();
        let root = format!("{}/iceoryx2", blocker.display());
        config
            .global
            .set_root_path(&iceoryx2::prelude::Path::new(root.as_bytes()).unwrap());
        let error = build_node(&config, "blocked", SignalHandlingMode::Disabled).unwrap_err();
        std::fs::remove_file(&blocker).unwrap();
        let message = error.to_string();
        assert!(
            message.contains(&format!("cannot write {}", blocker.display()))
                && message.contains(&root)
                && message.contains("/dev/shm"),
            "{message}"
        );
    }

    /// The names `RunNames::key` gave `key`.
    fn names_of_key(key: &str) -> Option<RunNames> {
        match key.split_once('.') {
            None => RunNames::new(key).ok(),
            Some((run_id, domain)) => RunNames::new(run_id).ok()?.in_domain(domain).ok(),
        }
    }

    /// Not a test on its own: the child process of `a_killed_process_leaves_a_stale_domain`, which
    /// runs it with `PPO_TEST_DIE_IN_DOMAIN=run.domain`: it makes a node there and exits
    /// without dropping it, as a killed remote actor does.
    #[test]
    #[ignore]
    fn exit_holding_a_node() {
        let Ok(key) = std::env::var("PPO_TEST_DIE_IN_DOMAIN") else {
            return;
        };
        let config = iceoryx_config(&names_of_key(&key).unwrap()).unwrap();
        let node = create_node(&config, "dying").unwrap();
        std::mem::forget(node);
        std::process::exit(3);
    }

    #[test]
    fn a_killed_process_leaves_a_stale_domain() {
        let key = format!("dead-{}.r1", std::process::id());
        let status = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "transport::tests::exit_holding_a_node",
                "--ignored",
            ])
            .env("PPO_TEST_DIE_IN_DOMAIN", &key)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .unwrap();
        assert_eq!(status.code(), Some(3), "the child made its node and exited");
        let names = names_of_key(&key).unwrap();
        let left = run_files(&names);
        let node_dir = left
            .iter()
            .filter_map(|p| p.parent())
            .find(|d| d.parent() == Some(Path::new(NODES_DIR)))
            .expect("the dead node left its directory")
            .to_path_buf();
        assert!(remove_if_stale(&names));
        assert!(run_files(&names).is_empty());
        assert!(!node_dir.exists(), "its directory went with its files");

        let live = RunNames::new(&format!("alive-{}", std::process::id()))
            .unwrap()
            .in_domain("r2")
            .unwrap();
        let config = iceoryx_config(&live).unwrap();
        let node = create_node(&config, "living").unwrap();
        assert!(
            !remove_if_stale(&live),
            "a domain with a live node is not stale"
        );
        assert!(!run_files(&live).is_empty());
        drop(node);
        remove_run_files(&live);
    }
}
