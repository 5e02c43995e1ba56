//! Support for the end-to-end tests: build the real binaries once, give every test its own run
//! id and directory, run with a hard timeout, and find leftovers (processes, shared memory).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The workspace root (this crate lives in `tests/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Build `learner`, `learner-tools` and `actor` in release once per test binary; returns the directory holding
/// them. Training in debug candle is far too slow, so the tests always use release binaries.
pub fn binaries() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .current_dir(workspace_root())
            .args([
                "build",
                "--release",
                "--bins",
                "-p",
                "actor",
                "-p",
                "learner",
                "-p",
                "learner-tools",
            ])
            .status()
            .expect("cargo runs");
        assert!(status.success(), "building the binaries failed");
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| workspace_root().join("target"));
        target.join("release")
    })
}

pub fn learner_bin() -> PathBuf {
    binaries().join("learner")
}

pub fn actor_bin() -> PathBuf {
    binaries().join("actor")
}

/// A unique run id for one test.
pub fn run_id(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("t-{test}-{}-{nanos}", std::process::id())
}

/// What a finished process printed, and how it ended.
#[derive(Debug)]
pub struct Finished {
    pub status: std::process::ExitStatus,
    pub stdout: String,
    pub stderr: String,
}

/// A child process that is killed and reaped if the test fails (panics) before waiting for it,
/// so a failed test leaves no process behind.
pub struct Spawned(Option<Child>);

impl Spawned {
    pub fn id(&self) -> u32 {
        self.0.as_ref().map_or(0, Child::id)
    }

    /// The child, for its pipes and to wait for it (it is still killed if the test fails).
    pub fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("not waited for yet")
    }
}

impl From<Child> for Spawned {
    fn from(child: Child) -> Self {
        Spawned(Some(child))
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Start `program` with its output going to files (a pipe nobody reads would block a chatty
/// process once its buffer fills).
pub fn spawn_logged(
    program: &Path,
    args: &[&str],
    log_dir: &Path,
    name: &str,
) -> (Spawned, PathBuf, PathBuf) {
    let out_path = log_dir.join(format!("{name}.stdout"));
    let err_path = log_dir.join(format!("{name}.stderr"));
    let child = Command::new(program)
        .args(args)
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).expect("stdout file"))
        .stderr(std::fs::File::create(&err_path).expect("stderr file"))
        .spawn()
        .expect("process starts");
    (Spawned(Some(child)), out_path, err_path)
}

/// Wait for a child with a hard timeout; kill it (and fail) if it runs over.
pub fn wait_with_timeout(
    mut spawned: Spawned,
    limit: Duration,
    out: &Path,
    err: &Path,
) -> Finished {
    let mut child = spawned.0.take().expect("not waited for yet");
    let start = Instant::now();
    let status = loop {
        match child.try_wait().expect("try_wait") {
            Some(status) => break status,
            None if start.elapsed() > limit => {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "process ran over {limit:?}; stderr:\n{}",
                    std::fs::read_to_string(err).unwrap_or_default()
                );
            }
            // std has no timed wait on a child; a short poll keeps the test's hard limit.
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    Finished {
        status,
        stdout: std::fs::read_to_string(out).unwrap_or_default(),
        stderr: std::fs::read_to_string(err).unwrap_or_default(),
    }
}

/// Run the learner with `args` to completion (hard timeout), capturing its output.
pub fn run_learner(args: &[&str], limit: Duration) -> Finished {
    let logs = tempfile_dir();
    let (child, out, err) = spawn_logged(&learner_bin(), args, &logs, "learner");
    let finished = wait_with_timeout(child, limit, &out, &err);
    let _ = std::fs::remove_dir_all(&logs);
    finished
}

fn tempfile_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "e2e-logs-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    ));
    std::fs::create_dir_all(&dir).expect("log dir");
    dir
}

/// Pids of live processes whose command line mentions `needle` (zombies excluded).
pub fn processes_mentioning(needle: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return pids;
    };
    for entry in entries.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        if pid == std::process::id() {
            continue;
        }
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
        let zombie = std::fs::read_to_string(entry.path().join("stat"))
            .map(|s| {
                s.rsplit(')')
                    .next()
                    .is_some_and(|rest| rest.trim_start().starts_with('Z'))
            })
            .unwrap_or(false);
        if cmdline.contains(needle) && !zombie {
            pids.push(pid);
        }
    }
    pids
}

/// Files iceoryx2 created for this run that still exist.
pub fn shared_memory_files(run_id: &str) -> Vec<PathBuf> {
    let names = protocol::RunNames::new(run_id).expect("test run ids are valid");
    protocol::transport::run_files(&names)
}

/// Every file iceoryx2 made for run `run_id` that exists now, on this host and in every private
/// domain of the run (remote actors' bridges), wherever iceoryx2 puts them.
pub fn every_file_of_run(run_id: &str) -> Vec<PathBuf> {
    let top = [
        "/dev/shm",
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/nodes",
        "/tmp/iceoryx2/services",
    ];
    let node_dirs: Vec<PathBuf> = std::fs::read_dir("/tmp/iceoryx2/nodes")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    top.iter()
        .map(PathBuf::from)
        .chain(node_dirs)
        .filter_map(|dir| std::fs::read_dir(dir).ok())
        .flatten()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_str()
                .and_then(protocol::RunNames::of_file)
                .is_some_and(|names| names.run_id() == run_id)
        })
        .map(|e| e.path())
        .collect()
}

/// Assert that nothing of the run is left: no process, no shared-memory file.
pub fn assert_no_leftovers(run_id: &str) {
    let processes = processes_mentioning(run_id);
    assert!(
        processes.is_empty(),
        "processes of run {run_id} remain: {processes:?}"
    );
    let files = shared_memory_files(run_id);
    assert!(
        files.is_empty(),
        "shared-memory files of run {run_id} remain: {files:?}"
    );
}

/// Parse `metrics.jsonl` into JSON objects.
pub fn read_metrics(run_dir: &Path) -> Vec<serde_json::Value> {
    let text =
        std::fs::read_to_string(run_dir.join("metrics.jsonl")).expect("metrics.jsonl exists");
    text.lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect()
}

/// Mean of `charts/episodic_return` over the last `n` iterations that finished episodes.
pub fn mean_recent_return(metrics: &[serde_json::Value], n: usize) -> Option<f64> {
    let returns: Vec<f64> = metrics
        .iter()
        .filter_map(|m| m["charts/episodic_return"].as_f64())
        .collect();
    let recent = &returns[returns.len().saturating_sub(n)..];
    (!recent.is_empty()).then(|| recent.iter().sum::<f64>() / recent.len() as f64)
}

/// Assert that a swing-up run learned: the mean return of its last ten iterations is above
/// `floor` (a random policy gets about -900) and at least `gain` above that of its first five.
pub fn assert_swingup_learned(metrics: &[serde_json::Value], floor: f64, gain: f64) {
    let first = mean_recent_return(&metrics[..5], 5).expect("early episodes finished");
    let last = mean_recent_return(metrics, 10).expect("episodes finished");
    assert!(
        last > floor,
        "mean return of the last iterations is {last:.1} (first {first:.1}); a random policy gets about -900"
    );
    assert!(
        last > first + gain,
        "return did not improve: {first:.1} -> {last:.1}"
    );
}

/// Poll `path` until it contains `needle` (a log line the test waits for), up to `limit`.
pub fn wait_for_line(path: &Path, needle: &str, limit: Duration) -> String {
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if text.contains(needle) {
            return text;
        }
        assert!(
            start.elapsed() < limit,
            "{needle:?} did not appear in {} within {limit:?}:\n{text}",
            path.display()
        );
        // The log is a file; there is no event to wait on.
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The pid of the running actor `actor_id` of `run_id`.
pub fn actor_pid(run_id: &str, actor_id: u32) -> Option<u32> {
    processes_mentioning(&format!("--run-id {run_id} --actor-id {actor_id} "))
        .into_iter()
        .next()
}

/// The scheduler state letter of a process (`R` running, `S` sleeping, `T` stopped, …).
pub fn process_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit(')').next()?.trim_start().chars().next()
}

pub use nix::sys::signal::Signal;

/// Send `signal` to `pid`, which must exist.
pub fn signal(pid: u32, signal: Signal) {
    let sent = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), signal);
    assert_eq!(sent, Ok(()), "kill({pid}, {signal}) failed");
}

/// Send `signal` to `pid` if it still exists; false if it is already gone.
pub fn try_signal(pid: u32, signal: Signal) -> bool {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), signal).is_ok()
}

/// A temporary directory for one test's run directory and logs.
pub fn scratch_dir() -> ScratchDir {
    ScratchDir(tempfile_dir())
}

/// A test's temporary directory: removed when it goes out of scope, except while the test is
/// panicking, when it is kept (its path printed) so that the run's logs can be read.
pub struct ScratchDir(PathBuf);

impl std::ops::Deref for ScratchDir {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept for inspection: {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A directory under `base` that outlives every test of the binary (a run shared through a
/// static, which is never dropped): emptied when made, so that each test run overwrites the last
/// one's instead of leaving another behind. `base` is the test crate's `CARGO_TARGET_TMPDIR`.
pub fn shared_dir(base: &Path, name: &str) -> PathBuf {
    let dir = base.join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("shared test dir");
    dir
}

/// A free TCP port on loopback, for a learner to listen on (free when asked; the learner binds
/// it a moment later).
pub fn free_tcp_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    listener.local_addr().expect("address").port()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scratch_dir_is_removed_after_a_pass_and_kept_after_a_panic() {
        let passed = scratch_dir();
        std::fs::write(passed.join("log"), "x").unwrap();
        let passed_path = passed.to_path_buf();
        drop(passed);
        assert!(!passed_path.exists());

        let failed_path = std::thread::spawn(|| {
            let failed = scratch_dir();
            let path = failed.to_path_buf();
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let _held = failed;
                panic!("a failing test");
            }));
            assert!(result.is_err());
            path
        })
        .join()
        .unwrap();
        assert!(failed_path.exists(), "kept for its logs");
        std::fs::remove_dir_all(failed_path).unwrap();
    }

    #[test]
    fn a_shared_dir_starts_empty() {
        let base = scratch_dir();
        let first = shared_dir(&base, "run");
        std::fs::write(first.join("metrics.jsonl"), "{}").unwrap();
        let again = shared_dir(&base, "run");
        assert_eq!(first, again);
        assert_eq!(std::fs::read_dir(&again).unwrap().count(), 0);
    }
}
