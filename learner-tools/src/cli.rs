//! The tools' command line: `learner-tools TOOL ARGS…`, which `learner TOOL ARGS…` runs, so
//! every usage line and error reads `learner TOOL`. Each tool owns its arguments.

use clap::{Parser, Subcommand};

use crate::bench::BenchArgs;
use crate::eval::EvalArgs;
use crate::plot::PlotArgs;
use crate::study::StudyArgs;
use crate::trajectory::TrajectoryArgs;

/// The `learner-tools` binary's arguments.
#[derive(Debug, Parser)]
#[command(
    name = "learner",
    bin_name = "learner",
    version,
    about = "The learner's tools: bench, eval, plot, study, trajectory (run as `learner TOOL`)."
)]
pub struct ToolsCli {
    /// The tool to run.
    #[command(subcommand)]
    pub command: Tool,
}

/// The tools.
#[derive(Debug, Clone, PartialEq, Subcommand)]
pub enum Tool {
    /// Measure environment and update throughput.
    Bench(BenchArgs),
    /// Run a trained policy without exploration noise and report its returns.
    Eval(EvalArgs),
    /// Draw learning curves of run directories: the mean over seeds with a min–max band.
    Plot(PlotArgs),
    /// Train a grid of settings × environments × seeds (resumably) and write its results chapter.
    Study(StudyArgs),
    /// Run an environment open-loop from a forced state; one JSON line per step.
    Trajectory(TrajectoryArgs),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::CheckpointChoice;
    use crate::plot::XAxis;
    use clap::error::ErrorKind;
    use clap::CommandFactory;

    fn parse(args: &[&str]) -> Tool {
        ToolsCli::try_parse_from(std::iter::once("learner").chain(args.iter().copied()))
            .unwrap()
            .command
    }

    fn parse_error(args: &[&str]) -> clap::Error {
        ToolsCli::try_parse_from(std::iter::once("learner").chain(args.iter().copied()))
            .unwrap_err()
    }

    /// clap's own consistency checks pass (unique ids, aliases and conflicts that exist).
    #[test]
    fn command_is_consistent() {
        ToolsCli::command().debug_assert();
    }

    /// The learner binary's subcommands list the same tools, with the same descriptions, as
    /// this binary parses.
    #[test]
    fn the_learner_lists_these_tools() {
        let ours: Vec<_> = ToolsCli::command()
            .get_subcommands()
            .map(|c| {
                (
                    c.get_name().to_string(),
                    c.get_about().map(|a| a.to_string()),
                )
            })
            .collect();
        let learners: Vec<_> = learner::cli::Cli::command()
            .get_subcommands()
            .filter(|c| c.get_name() != "names")
            .map(|c| {
                (
                    c.get_name().to_string(),
                    c.get_about().map(|a| a.to_string()),
                )
            })
            .collect();
        assert_eq!(ours, learners);
    }

    /// The tools and their arguments parse.
    #[test]
    fn tools_parse() {
        assert_eq!(
            parse(&["bench", "--json", "--quick"]),
            Tool::Bench(BenchArgs {
                json: true,
                quick: true
            })
        );
        assert_eq!(
            parse(&["bench"]),
            Tool::Bench(BenchArgs {
                json: false,
                quick: false
            })
        );
        let eval = |run_dir: &str, checkpoint, episodes, seed, render: Option<&str>, frames| {
            Tool::Eval(EvalArgs {
                run_dir: run_dir.into(),
                checkpoint,
                episodes,
                seed,
                render: render.map(Into::into),
                frames,
            })
        };
        let latest = CheckpointChoice::Latest;
        assert_eq!(
            parse(&["eval", "runs/a", "--episodes", "5"]),
            eval("runs/a", latest, 5, 0, None, 8)
        );
        assert_eq!(
            parse(&["eval", "runs/a"]),
            eval("runs/a", latest, 10, 0, None, 8)
        );
        assert_eq!(
            parse(&["eval", "runs/a", "--seed", "3", "--render", "a.png", "--frames", "4"]),
            eval("runs/a", latest, 10, 3, Some("a.png"), 4)
        );
        assert_eq!(
            parse(&["eval", "runs/a", "--checkpoint", "best"]),
            eval("runs/a", CheckpointChoice::Best, 10, 0, None, 8)
        );
        assert_eq!(
            parse(&[
                "trajectory",
                "--env",
                "ant",
                "--state",
                "-0.1,0",
                "--actions",
                "a.txt"
            ]),
            Tool::Trajectory(TrajectoryArgs {
                env: "ant".into(),
                state: Some("-0.1,0".into()),
                actions: Some("a.txt".into()),
                from_states: None,
                solver_iterations: None,
                through_ends: false,
            })
        );
        assert_eq!(
            parse(&["plot", "runs/a", "runs/b", "-o", "c.svg", "--x", "wall"]),
            Tool::Plot(PlotArgs {
                runs: vec!["runs/a".into(), "runs/b".into()],
                output: "c.svg".into(),
                x: XAxis::Wall,
                metric: crate::plot::TRAIN_RETURN.into()
            })
        );
        assert_eq!(
            parse(&["study", "studies/a.toml", "--aggregate-only"]),
            Tool::Study(StudyArgs {
                grid: "studies/a.toml".into(),
                runs: None,
                out: "docs/results".into(),
                aggregate_only: true,
                envs: Vec::new(),
                settings: Vec::new(),
            })
        );
        assert_eq!(
            parse(&[
                "study",
                "a.toml",
                "--runs",
                "r",
                "--out",
                "o",
                "--env",
                "ant",
                "--setting",
                "clip",
                "--setting",
                "sb3"
            ]),
            Tool::Study(StudyArgs {
                grid: "a.toml".into(),
                runs: Some("r".into()),
                out: "o".into(),
                aggregate_only: false,
                envs: vec!["ant".into()],
                settings: vec!["clip".into(), "sb3".into()],
            })
        );
        for (args, kind) in [
            (&["study"][..], ErrorKind::MissingRequiredArgument),
            (
                &["plot", "-o", "c.png"][..],
                ErrorKind::MissingRequiredArgument,
            ),
            (
                &["eval", "runs/a", "--frames", "4"][..],
                ErrorKind::MissingRequiredArgument,
            ),
            (
                &["eval", "runs/a", "--episodes", "0"][..],
                ErrorKind::ValueValidation,
            ),
        ] {
            assert_eq!(parse_error(args).kind(), kind, "{args:?}");
        }
    }
}
