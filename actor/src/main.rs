//! `actor`: one actor process. Parses arguments, sets up logging, calls [`actor::run::run`];
//! `actor bench --spec JSON` measures the actor-side stages for `learner bench` instead.

use actor::run::{run, ActorExit, ActorOptions};
use clap::Parser;
use protocol::{ActorArgs, ActorBenchArgs};
use std::process::ExitCode;
use std::time::Duration;

/// The exit status of an actor whose learner went away before the run's end (sysexits'
/// EX_TEMPFAIL): not a failure of the actor, but a supervisor that restarts on failure
/// (`Restart=on-failure`, `restart: on-failure`) must start it again, while an actor whose run
/// is over exits 0 and stays down.
const EXIT_REJOIN: u8 = 75;

/// An actor of a PPO run: steps its own simulator with the learner's current policy.
#[derive(Debug, Parser)]
#[command(
    name = "actor",
    version,
    after_help = "`actor bench --spec JSON` prints the actor-side measurements of `learner bench` as JSON."
)]
struct Cli {
    #[command(flatten)]
    args: ActorArgs,
}

/// `actor bench`: what `learner bench` runs in an actor process.
#[derive(Debug, Parser)]
#[command(name = "actor bench")]
struct BenchCli {
    #[command(flatten)]
    args: ActorBenchArgs,
}

fn bench(args: ActorBenchArgs) -> ExitCode {
    let spec = match serde_json::from_str(&args.spec) {
        Ok(spec) => spec,
        Err(e) => {
            eprintln!("error: actor bench: --spec is not a valid bench spec: {e}");
            return ExitCode::from(2);
        }
    };
    let report = actor::bench::measure(&spec)
        .map_err(|e| e.to_string())
        .and_then(|report| serde_json::to_string(&report).map_err(|e| e.to_string()));
    match report {
        Ok(json) => {
            println!("{json}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: actor bench: {e}");
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    // NOTE: each actor runs candle single-threaded: a batch-1 forward is ~5 µs on one thread and
    // ~50 µs with a thread pool, and N actors already use the cores. Set before any candle call.
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let mut argv = std::env::args_os();
    if argv
        .nth(1)
        .is_some_and(|first| first == ActorBenchArgs::SUBCOMMAND)
    {
        return bench(BenchCli::parse_from(std::env::args_os().skip(1)).args);
    }
    let args = Cli::parse().args;
    protocol::transport::quiet_iceoryx_logs();
    protocol::logging::init(args.log_json);
    if let Some(problem) = argument_problem(&args) {
        tracing::error!("{problem}");
        return ExitCode::from(2);
    }
    let mut opts = ActorOptions {
        run_id: args.run_id,
        actor_id: args.actor_id,
        incarnation: args.incarnation,
        env: args.env,
        seed: args.seed,
        connect_timeout: Duration::from_secs_f64(args.connect_timeout_s),
        liveness_interval: Duration::from_millis(500),
        domain: None,
    };
    let outcome = match (&args.connect, &args.key_file) {
        (Some(endpoint), Some(key_file)) => run_remote(&mut opts, endpoint, key_file),
        _ => run(&opts).map_err(|e| e.to_string()),
    };
    if let Ok(names) = opts.names() {
        protocol::transport::remove_run_files_if_unused(&names);
    }
    match outcome {
        Ok(ActorExit::Stopped) => {
            tracing::info!(
                actor = opts.actor_id,
                "stopped by the learner: the run is over"
            );
            ExitCode::SUCCESS
        }
        Ok(ActorExit::Signal) => {
            tracing::info!(actor = opts.actor_id, "stopped by a signal");
            ExitCode::SUCCESS
        }
        Ok(ActorExit::Suspended) => {
            tracing::info!(
                actor = opts.actor_id,
                "stopped by the learner before the run's end; exiting with {EXIT_REJOIN} so \
                 a supervisor starts this actor again for the resumed run"
            );
            ExitCode::from(EXIT_REJOIN)
        }
        Ok(ActorExit::LearnerGone) => {
            tracing::warn!(
                actor = opts.actor_id,
                "the learner vanished; exiting with {EXIT_REJOIN} so a supervisor starts this \
                 actor again to join the restarted learner"
            );
            ExitCode::from(EXIT_REJOIN)
        }
        Err(e) => {
            tracing::error!(actor = opts.actor_id, "actor failed: {e}");
            ExitCode::FAILURE
        }
    }
}

/// What is wrong with the arguments clap cannot check alone, named as the user gave it.
fn argument_problem(args: &ActorArgs) -> Option<String> {
    let timeout = args.connect_timeout_s;
    if !(0.0..=protocol::MAX_TIMEOUT_S).contains(&timeout) {
        return Some(format!(
            "--connect-timeout-s must be a number from 0 to {:e}, got {timeout}",
            protocol::MAX_TIMEOUT_S
        ));
    }
    if let Err(e) = protocol::RunNames::new(&args.run_id) {
        return Some(format!("--run-id: {e}"));
    }
    if let Some(problem) = args
        .connect
        .as_deref()
        .and_then(remote::keys::endpoint_problem)
    {
        return Some(format!("--connect: {problem}"));
    }
    None
}

/// An actor on another host than its learner: a bridge plays the learner in a private
/// iceoryx2 domain and carries everything over zenoh. When the learner goes away (a restart),
/// the actor waits for it to come back and joins again.
fn run_remote(
    opts: &mut ActorOptions,
    endpoint: &str,
    key_file: &std::path::Path,
) -> Result<ActorExit, String> {
    let secret = remote::read_key_file(key_file).map_err(|e| e.to_string())?;
    let domain = format!("r{}", std::process::id());
    opts.domain = Some(domain);
    let names = opts.names().map_err(|e| e.to_string())?;
    // Each remote actor makes its own domain: one killed on this host (no learner here cleans
    // up) leaves its files, so each start removes those that no live process uses.
    for stale in protocol::transport::clean_stale_runs(&names) {
        tracing::info!(run_id = %stale, "removed the shared memory a killed earlier process left behind");
    }
    let bridge = remote::actor_side::ActorBridge::start(
        remote::actor_side::ActorBridgeOptions {
            names,
            connect: vec![endpoint.to_owned()],
            secret,
            actor_id: opts.actor_id,
        },
        opts.connect_timeout,
    )
    .map_err(|e| format!("{endpoint}: {e}"))?;
    loop {
        match run(opts).map_err(|e| e.to_string())? {
            // A suspended run's learner is about to go; it comes back as a restarted one.
            ActorExit::LearnerGone | ActorExit::Suspended => {
                tracing::warn!(
                    actor = opts.actor_id,
                    "the learner is unreachable or stopping; waiting {:.0} s for it to come back",
                    opts.connect_timeout.as_secs_f64()
                );
                if let Some(failure) = bridge.failure() {
                    return Err(format!("the bridge to the learner failed: {failure}"));
                }
                if !bridge.wait_for_learner(opts.connect_timeout) {
                    return Ok(ActorExit::LearnerGone);
                }
            }
            exit => return Ok(exit),
        }
    }
}
