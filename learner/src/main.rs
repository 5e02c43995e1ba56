//! `learner`: parses arguments, sets up logging and signals, calls [`learner::train::train`];
//! a tool's subcommand becomes the `learner-tools` binary beside this one, with its arguments.

use clap::Parser;
use learner::cli::{Cli, Command};
use learner::config::{LogFormat, Progress, UpdateBackend};
use learner::train::{actor_binary, train, RunContext};
use std::ffi::OsString;
use std::io::IsTerminal;
use std::os::unix::process::CommandExt;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

fn main() -> ExitCode {
    let cli = Cli::parse();
    protocol::transport::quiet_iceoryx_logs();
    match cli.command {
        Some(Command::Names) => {
            let mut out = std::io::stdout().lock();
            match learner::config::print_names(&mut out) {
                Ok(()) => ExitCode::SUCCESS,
                // A reader that has seen enough (`learner names | head`) is not a failure.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
                Err(e) => fail(&format!("cannot print the names: {e}")),
            }
        }
        Some(tool) => match tool.tool() {
            Some((name, args)) => run_tool(name, args),
            None => fail(&format!("{tool:?} is not a tool")),
        },
        None => train_command(&cli),
    }
}

/// Replaces this process with `learner-tools NAME ARGS…`: the tool's exit status, signals and
/// output are then the command's own.
fn run_tool(name: &str, args: &[OsString]) -> ExitCode {
    let tools = match learner::host::sibling_binary("learner-tools", "PPO_TOOLS_BIN") {
        Ok(path) => path,
        Err(e) => return fail(&format!("`learner {name}` runs in learner-tools: {e}")),
    };
    let error = std::process::Command::new(&tools)
        .arg(name)
        .args(args)
        .exec();
    fail(&format!("cannot run {}: {error}", tools.display()))
}

fn fail(message: &str) -> ExitCode {
    eprintln!("error: {message}");
    ExitCode::FAILURE
}

fn train_command(cli: &Cli) -> ExitCode {
    let (config, resume) = match cli.train.resolve_run() {
        Ok(resolved) => resolved,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let json = config.system().log_format == LogFormat::Json;
    protocol::logging::init(json);
    // Automatic (0) keeps a RAYON_NUM_THREADS the caller set, else one thread: for these layer
    // widths a pool costs more than it saves (`learner bench` measures both). Set before any
    // candle call. Under the fused backend `learner_threads` is the fused update's, and
    // candle's few remaining ops stay on one thread.
    let system = config.system();
    match system.learner_threads {
        0 if std::env::var_os("RAYON_NUM_THREADS").is_some() => {}
        n if n > 0 && system.update_backend == UpdateBackend::Candle => {
            std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        }
        _ => std::env::set_var("RAYON_NUM_THREADS", "1"),
    }
    let progress = match config.system().progress {
        Progress::Always => true,
        Progress::Never => false,
        Progress::Auto => std::io::stderr().is_terminal() && !json,
    };
    let actor_binary = match actor_binary() {
        Ok(path) => path,
        Err(e) => return fail(&e),
    };
    let runtime = match learner::host::runtime() {
        Ok(rt) => rt,
        Err(e) => return fail(&format!("cannot start the runtime: {e}")),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let ctx = RunContext {
        actor_binary,
        log_json: json,
        progress,
        resume,
        auto_resume: cli.train.auto_resume,
        stop_after_iterations: cli.train.stop_after_iterations,
    };
    let result = runtime.block_on(async {
        let signal_stop = stop.clone();
        tokio::spawn(async move {
            learner::host::termination_requested().await;
            tracing::warn!("termination requested: finishing the current step, then checkpointing");
            signal_stop.store(true, Ordering::SeqCst);
        });
        let handle = tokio::runtime::Handle::current();
        let train_stop = stop.clone();
        tokio::task::spawn_blocking(move || train(config, ctx, handle, train_stop)).await
    });
    runtime.shutdown_background();
    match result {
        Ok(Ok(summary)) => {
            tracing::info!(
                run_dir = %summary.run_dir.display(),
                iterations = summary.iterations,
                global_step = summary.global_step,
                last_return = summary.last_return.map(|r| learner::train::metrics::rounded(r, 1)),
                interrupted = summary.interrupted,
                "run finished"
            );
            ExitCode::SUCCESS
        }
        Ok(Err(e)) => {
            tracing::error!("{e}");
            ExitCode::FAILURE
        }
        Err(e) => fail(&format!("the training thread failed: {e}")),
    }
}
