//! `learner plot`: learning curves of run directories, as PNG or SVG.
//!
//! Each run's `metrics.jsonl` gives one metric (by default `charts/episodic_return`, the
//! training return, with `eval/episodic_return` beside it where the run evaluated) over env
//! steps or wall seconds. Runs whose config.toml differ only by seed form a group, drawn as the
//! mean over its seeds with a shaded min–max band; the legend names each group by the settings
//! that differ between the groups. The published references of the environment are drawn as
//! horizontal lines when the metric is a return.
//!
//! - [`runs`]: one run directory read (config, environment, curves).
//! - [`groups`]: grouping by config, less the seed, and the legend names.
//! - [`band`]: mean and min–max on a common x grid.
//! - `draw`: the figure, through plotters, with an embedded font; `text`: the PNG's text.

use std::path::{Path, PathBuf};

use thiserror::Error;

use protocol::EnvId;

pub mod band;
pub(crate) mod draw;
pub mod groups;
pub mod runs;
mod text;

use band::Band;
use runs::Run;

/// Arguments of `learner plot`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct PlotArgs {
    /// Run directories; those whose config.toml differ only by seed are drawn as one curve.
    #[arg(required = true, value_name = "RUN_DIR")]
    pub runs: Vec<PathBuf>,
    /// The image to write: .png or .svg.
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,
    /// What the curves are drawn against: env steps or wall seconds.
    #[arg(long, value_enum, default_value_t = XAxis::Steps)]
    pub x: XAxis,
    /// The metric of metrics.jsonl to draw; the train return also draws the eval return where
    /// a run logged it.
    #[arg(long, default_value = TRAIN_RETURN)]
    pub metric: String,
}

/// The metric `learner plot` draws unless told otherwise.
pub const TRAIN_RETURN: &str = learner::train::metric_names::EPISODIC_RETURN;
/// The deterministic policy's return, drawn beside the training return where a run logged it.
pub const EVAL_RETURN: &str = learner::train::metric_names::EVAL_RETURN;

/// What the curves are drawn against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum XAxis {
    /// Env steps (`global_step`).
    #[default]
    Steps,
    /// Seconds since the run started (`system/wall_s`, added up over resumed sessions).
    Wall,
}

/// Why a plot could not be made; each message names the file or argument at fault.
#[derive(Debug, Error)]
pub enum PlotError {
    /// No run directory was given.
    #[error("no run directory given")]
    NoRuns,
    /// The output is neither .png nor .svg.
    #[error("cannot tell the format of {0}: the file name must end in .png or .svg")]
    UnknownExtension(PathBuf),
    /// A run's config.toml or metrics.jsonl is missing or unreadable.
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A run's config.toml is not TOML.
    #[error("{path} is not a valid config: {source}")]
    Config {
        path: PathBuf,
        source: toml::de::Error,
    },
    /// A run's config.toml has no `[run] env`.
    #[error("{0} names no environment (`[run] env`)")]
    NoEnv(PathBuf),
    /// A run's metrics.jsonl has no line yet.
    #[error("{0} is empty: the run has not finished an iteration")]
    EmptyMetrics(PathBuf),
    /// A line of a metrics.jsonl is not a metrics object.
    #[error("{path}, line {line}: {why}")]
    BadLine {
        path: PathBuf,
        line: usize,
        why: String,
    },
    /// The metric asked for has no number in any line of a run.
    #[error("{path} has no value of `{metric}`")]
    NoValues { path: PathBuf, metric: String },
    /// Runs of different environments cannot share one plot (their returns and references differ).
    #[error("{first} trains {first_env} but {other} trains {other_env}: plot each environment on its own")]
    MixedEnvs {
        first: PathBuf,
        first_env: String,
        other: PathBuf,
        other_env: String,
    },
    /// The runs of a group share no range of x, so they have no mean.
    #[error("the runs {runs} share no range of x to average over")]
    NoOverlap { runs: String },
    /// plotters failed to draw.
    #[error("cannot draw the plot: {0}")]
    Draw(String),
    /// A figure's data is not drawable as given (a setting without runs, x not increasing).
    #[error("cannot draw {0}")]
    BadData(String),
    /// A figure has more curves than its palette has distinguishable colours.
    #[error("{curves} curves in one figure, but its palette tells only {colours} apart: split the figure")]
    TooManyCurves { curves: usize, colours: usize },
    /// The output file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The output formats, by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Svg,
}

impl Format {
    pub fn of(path: &Path) -> Result<Self, PlotError> {
        let extension = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match extension.as_deref() {
            Some("png") => Ok(Self::Png),
            Some("svg") => Ok(Self::Svg),
            _ => Err(PlotError::UnknownExtension(path.to_path_buf())),
        }
    }
}

/// A horizontal line at a published return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub value: f64,
    pub label: &'static str,
}

/// The published references of `env` (EXPERIMENTS, "How a result is measured"): PyBullet's
/// "solved" threshold and the zoo's PPO result.
pub fn references(env: EnvId) -> &'static [Reference] {
    match env {
        EnvId::Reacher => &[
            Reference {
                value: 18.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 17.09,
                label: "rl-zoo3 PPO",
            },
        ],
        EnvId::InvertedDoublePendulum => &[
            Reference {
                value: 9100.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 7703.0,
                label: "SB2-zoo PPO2",
            },
        ],
        EnvId::InvertedPendulum => &[
            Reference {
                value: 950.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 1000.0,
                label: "the maximum",
            },
        ],
        EnvId::PendulumSwingup => &[
            Reference {
                value: 800.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 867.0,
                label: "SB2-zoo PPO2",
            },
        ],
        EnvId::Ant => &[
            Reference {
                value: 2500.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 2866.0,
                label: "rl-zoo3 PPO",
            },
        ],
        EnvId::HalfCheetah => &[
            Reference {
                value: 3000.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 2925.0,
                label: "rl-zoo3 PPO",
            },
        ],
        EnvId::Hopper => &[
            Reference {
                value: 2500.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 2575.0,
                label: "rl-zoo3 PPO",
            },
        ],
        EnvId::Walker2d => &[
            Reference {
                value: 2500.0,
                label: "PyBullet solved",
            },
            Reference {
                value: 2110.0,
                label: "rl-zoo3 PPO",
            },
        ],
    }
}

/// One group's curves as drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupCurves {
    pub label: String,
    pub runs: usize,
    pub train: Band,
    /// Empty when no run of the group logged an eval return.
    pub eval: Band,
}

/// Everything a figure shows, apart from how.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    pub title: String,
    pub x_label: &'static str,
    pub y_label: String,
    /// The name of the train curve's metric in the legend ("train" beside "eval").
    pub metric_name: String,
    pub groups: Vec<GroupCurves>,
    pub references: Vec<Reference>,
}

/// Reads the runs, groups them and writes the figure to `args.output`; returns a one-line
/// summary.
pub fn run(args: &PlotArgs) -> Result<String, PlotError> {
    let format = Format::of(&args.output)?;
    let figure = figure(&args.runs, args.x, &args.metric)?;
    write(&args.output, &encode(&figure, format)?)?;
    Ok(format!(
        "wrote {}: {} runs in {} groups",
        args.output.display(),
        args.runs.len(),
        figure.groups.len()
    ))
}

/// The bytes of `figure` drawn as a file of `format`.
pub fn encode(figure: &Figure, format: Format) -> Result<Vec<u8>, PlotError> {
    match format {
        Format::Png => draw::png(figure),
        Format::Svg => Ok(draw::svg(figure)?.into_bytes()),
    }
}

/// The figure of `metric` over `x` for the run directories `dirs`.
pub fn figure(dirs: &[PathBuf], x: XAxis, metric: &str) -> Result<Figure, PlotError> {
    let eval = (metric == TRAIN_RETURN).then_some(EVAL_RETURN);
    let runs = dirs
        .iter()
        .map(|dir| Run::read(dir, x, metric, eval))
        .collect::<Result<Vec<_>, _>>()?;
    let first = runs.first().ok_or(PlotError::NoRuns)?;
    if let Some(other) = runs.iter().find(|run| run.env != first.env) {
        return Err(PlotError::MixedEnvs {
            first: first.dir.clone(),
            first_env: first.env.clone(),
            other: other.dir.clone(),
            other_env: other.env.clone(),
        });
    }
    let groups = groups::group(&runs);
    let labels = groups::labels(&groups);
    let mut curves = Vec::new();
    for (group, label) in groups.iter().zip(labels) {
        let train = Band::of(&group.runs.iter().map(|r| &r.curve).collect::<Vec<_>>());
        if train.is_empty() {
            return Err(PlotError::NoOverlap {
                runs: group
                    .runs
                    .iter()
                    .map(|r| r.dir.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        let evaluated: Vec<_> = group
            .runs
            .iter()
            .map(|r| &r.eval)
            .filter(|c| !c.x.is_empty())
            .collect();
        curves.push(GroupCurves {
            label,
            runs: group.runs.len(),
            train,
            eval: Band::of(&evaluated),
        });
    }
    let is_return = metric.ends_with("episodic_return");
    let references = match EnvId::from_name(&first.env) {
        Some(env) if is_return => references(env).to_vec(),
        _ => Vec::new(),
    };
    let has_eval = curves.iter().any(|c| !c.eval.is_empty());
    Ok(Figure {
        title: format!("{}: {metric}", first.env),
        x_label: match x {
            XAxis::Steps => "env steps",
            XAxis::Wall => "wall seconds",
        },
        y_label: if is_return {
            "episodic return".into()
        } else {
            metric.into()
        },
        metric_name: if has_eval {
            "train".into()
        } else {
            String::new()
        },
        groups: curves,
        references,
    })
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    std::fs::write(path, bytes).map_err(|source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests;
