//! What the learner asks of the host it runs on: its cores, the binaries installed beside this
//! one (the actor, and `learner-tools` for the tools' subcommands), and the signals that ask a
//! command to stop.

use std::path::PathBuf;

/// Cores this process can use; 0 if unknown.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(0, usize::from)
}

/// The binary `name` in the directory of this executable, or the path the environment variable
/// `override_var` names; an error that says how to get it where it is missing.
pub fn sibling_binary(name: &str, override_var: &str) -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os(override_var) {
        return Ok(path.into());
    }
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate this executable: {e}"))?;
    let path = exe.with_file_name(name);
    if path.exists() {
        Ok(path)
    } else {
        Err(format!(
            "the {name} binary is missing at {}; build it with `cargo build --release` or set {override_var}",
            path.display()
        ))
    }
}

/// Returns once SIGINT (Ctrl-C) or SIGTERM arrives: how a person or a service manager asks a
/// training run or a study to stop after checkpointing.
pub async fn termination_requested() {
    use tokio::signal::unix::{signal, SignalKind};
    match signal(SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        }
        Err(_) => {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// The tokio runtime of a command: one worker for children, signals and timers, as the work
/// itself runs on threads of its own (training on a blocking thread, the study's runs as child
/// processes).
pub fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
}
