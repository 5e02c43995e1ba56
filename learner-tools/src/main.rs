//! `learner-tools TOOL ARGS…`: the tools of `learner TOOL ARGS…` (which runs this binary); parses
//! the tool's arguments and calls its `run`.

use clap::Parser;
use learner_tools::cli::{Tool, ToolsCli};
use std::io::Write;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = ToolsCli::parse();
    protocol::transport::quiet_iceoryx_logs();
    match cli.command {
        Tool::Bench(args) => match learner_tools::bench::run(&args) {
            Ok(report) if args.json => match serde_json::to_string(&report) {
                Ok(json) => {
                    println!("{json}");
                    ExitCode::SUCCESS
                }
                Err(e) => fail(&format!("cannot write the bench report: {e}")),
            },
            Ok(report) => {
                print!("{report}");
                ExitCode::SUCCESS
            }
            Err(e) => fail(&format!("bench failed: {e}")),
        },
        Tool::Eval(args) => match learner_tools::eval::run(&args) {
            Ok(report) => {
                print!("{report}");
                ExitCode::SUCCESS
            }
            Err(e) => fail(&format!("eval failed: {e}")),
        },
        Tool::Plot(args) => match learner_tools::plot::run(&args) {
            Ok(summary) => {
                println!("{summary}");
                ExitCode::SUCCESS
            }
            Err(e) => fail(&format!("plot failed: {e}")),
        },
        Tool::Study(args) => study_command(&args),
        Tool::Trajectory(args) => {
            match learner_tools::trajectory::run(
                &args,
                &mut std::io::stdin().lock(),
                &mut std::io::stdout().lock(),
            ) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(2)
                }
            }
        }
    }
}

fn fail(message: &str) -> ExitCode {
    eprintln!("error: {message}");
    ExitCode::FAILURE
}

/// `learner study`: the study on this thread, SIGINT and SIGTERM turned into its stop request
/// (the current run is checkpointed, the study ends before the next one).
fn study_command(args: &learner_tools::study::StudyArgs) -> ExitCode {
    let runtime = match learner::host::runtime() {
        Ok(rt) => rt,
        Err(e) => return fail(&format!("cannot start the runtime: {e}")),
    };
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let result = runtime.block_on(async {
        tokio::spawn(async move {
            learner::host::termination_requested().await;
            eprintln!("stop requested: the current run checkpoints, then the study stops");
            let _ = stop_tx.send(true);
        });
        learner_tools::study::run(args, stop_rx, &mut std::io::stdout()).await
    });
    runtime.shutdown_background();
    match result {
        Ok(summary) => {
            // The runs and files are done; stdout closed early (`| head`) loses only this list.
            let _ = write!(std::io::stdout(), "{summary}");
            match summary.outcome {
                learner_tools::study::runner::Outcome::Complete => ExitCode::SUCCESS,
                learner_tools::study::runner::Outcome::Stopped { .. } => ExitCode::from(130),
            }
        }
        Err(learner_tools::study::StudyError::Grid(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
        Err(e) => fail(&format!("study failed: {e}")),
    }
}
