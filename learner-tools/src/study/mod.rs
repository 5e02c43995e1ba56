//! `learner study GRID.toml`: trains a grid of settings × environments × seeds, one child
//! `learner` after another, and writes the results chapter from the runs.
//!
//! The grid file is read and checked in full, and every existing run directory classified,
//! before anything trains ([`grid`], [`state`]). Each run lives in
//! `<runs>/<env>/<setting>/seed-<seed>`; a finished run is skipped, an interrupted one resumed,
//! others started ([`runner`]), so the same command continues a stopped study. The chapter is
//! then written from the finished runs alone ([`aggregate`], [`report`], [`heatmap`]): written
//! again without training, every file comes out byte for byte the same.
//!
//! - [`grid`]: the grid file and each run's config.
//! - [`state`]: finished, interrupted or fresh, from a run directory.
//! - [`runner`]: the child processes, progress lines and ETA, stop requests.
//! - [`series`], [`stats`]: a run's metrics and the chapter's statistics.
//! - [`intervals`]: interval estimates (IQM, stratified bootstrap, probability of improvement,
//!   performance profiles, Mann–Whitney and Holm, censored times to threshold).
//! - [`aggregate`]: each run's final evaluation and numbers, per setting over seeds.
//! - [`report`], [`heatmap`], `format`: the Markdown, the heat map, how numbers read.
//! - [`figures`]: learning curves (IQM and bootstrap band) and performance profiles from data.
//! - [`provenance`]: the commit and machine each training session ran on.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use thiserror::Error;
use tokio::sync::watch;

use crate::eval::EvalError;
use crate::plot::{self, PlotError, XAxis, TRAIN_RETURN};
use learner::config::{ConfigError, ValidConfig};
use protocol::EnvId;

pub mod aggregate;
pub mod figures;
mod format;
pub mod grid;
pub mod heatmap;
pub mod intervals;
pub mod provenance;
pub mod report;
pub mod runner;
pub mod series;
pub mod state;
pub mod stats;
#[cfg(test)]
pub(crate) mod tests;

use aggregate::RunResult;
use grid::{Grid, GridError};
use runner::Outcome;
use series::SeriesError;
use state::{classify, RunState, StateError};

/// Arguments of `learner study`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct StudyArgs {
    /// The grid file (`studies/*.toml`): seeds, environments and settings.
    pub grid: PathBuf,
    /// Where the runs live (default: `runs/study/<grid name>`).
    #[arg(long, value_name = "DIR")]
    pub runs: Option<PathBuf>,
    /// Where the chapter (`<grid name>.md`), its figures and its raw data go.
    #[arg(long, value_name = "DIR", default_value = DEFAULT_OUT)]
    pub out: PathBuf,
    /// Train nothing: write the chapter from the runs finished so far.
    #[arg(long)]
    pub aggregate_only: bool,
}

/// Where the chapter goes unless `--out` says otherwise.
pub const DEFAULT_OUT: &str = "docs/results";
/// The child learner's output, in its run directory.
pub const LOG_FILE: &str = "learner.log";
/// The config the study generates for a run and starts it with, in its run directory.
pub const STUDY_CONFIG_FILE: &str = "study-config.toml";

/// Why a study stopped with an error; each message names the grid, run or file at fault.
#[derive(Debug, Error)]
pub enum StudyError {
    #[error(transparent)]
    Grid(#[from] GridError),
    #[error(transparent)]
    State(#[from] StateError),
    #[error(transparent)]
    Series(#[from] SeriesError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A finished run could not be evaluated.
    #[error("final evaluation: {0}")]
    Eval(Box<EvalError>),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A file or directory could not be written or read.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The child learner could not be started.
    #[error("cannot start {}: {source}", binary.display())]
    Spawn {
        binary: PathBuf,
        source: std::io::Error,
    },
    /// The child learner failed; the end of its log says why.
    #[error("run {run} failed ({status}); the end of {}:\n{tail}", log.display())]
    ChildFailed {
        run: String,
        status: String,
        log: PathBuf,
        tail: String,
    },
    /// The child exited 0 without finishing the run, and no stop was asked for.
    #[error("run {run} ended without reaching its budget, and no stop was asked for: see {}", log.display())]
    NotFinished { run: String, log: PathBuf },
    /// The settings of an environment are not one curve each in the learning-curve plot.
    #[error("{env}: the learning curves group the runs into {groups} curves for {settings} settings: two settings differ only in what `learner plot` ignores")]
    Curves {
        env: &'static str,
        groups: usize,
        settings: usize,
    },
    /// Nothing to write a chapter from.
    #[error(
        "no run of the grid has finished yet: run `learner study` without --aggregate-only first"
    )]
    NothingFinished,
}

impl From<EvalError> for StudyError {
    fn from(error: EvalError) -> Self {
        Self::Eval(Box::new(error))
    }
}

/// One run of the grid.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub env: EnvId,
    /// Index into the grid's settings.
    pub setting: usize,
    pub setting_name: String,
    pub seed: u64,
    pub dir: PathBuf,
    /// The config the grid gives it, with its run directory.
    pub config: ValidConfig,
}

impl RunSpec {
    /// "pendulum-swingup clip seed 1", for progress lines and messages.
    pub fn name(&self) -> String {
        format!(
            "{} {} seed {}",
            self.env.name(),
            self.setting_name,
            self.seed
        )
    }
}

/// Every run of `grid` under `runs_dir`, environment by environment, then seed by seed, so a
/// study cut short has every setting of the first seeds.
pub fn plan(grid: &Grid, runs_dir: &Path) -> Result<Vec<RunSpec>, GridError> {
    let mut runs = Vec::new();
    for env in &grid.envs {
        for &seed in &grid.seeds {
            for (index, setting) in grid.settings.iter().enumerate() {
                let dir = runs_dir
                    .join(env.name.name())
                    .join(&setting.name)
                    .join(format!("seed-{seed}"));
                let config = grid.run_config(env, setting, seed, Some(dir.clone()))?;
                runs.push(RunSpec {
                    env: env.name,
                    setting: index,
                    setting_name: setting.name.clone(),
                    seed,
                    dir,
                    config,
                });
            }
        }
    }
    Ok(runs)
}

/// The files of a chapter: `<out>/<grid>.md` and, beside it, `<out>/<grid>/`.
#[derive(Debug, Clone)]
pub struct Assets {
    out: PathBuf,
    grid: String,
}

impl Assets {
    pub fn new(out: &Path, grid: &str) -> Self {
        Self {
            out: out.to_path_buf(),
            grid: grid.to_string(),
        }
    }

    pub fn chapter(&self) -> PathBuf {
        self.out.join(format!("{}.md", self.grid))
    }

    fn dir(&self) -> PathBuf {
        self.out.join(&self.grid)
    }

    pub fn curves(&self, env: EnvId) -> PathBuf {
        self.dir().join(format!("{}-curves.png", env.name()))
    }

    pub fn wall_curves(&self, env: EnvId) -> PathBuf {
        self.dir().join(format!("{}-curves-wall.png", env.name()))
    }

    pub fn heatmap(&self, env: EnvId) -> PathBuf {
        self.dir().join(format!("{}-heatmap.png", env.name()))
    }

    /// A run's data: iteration, steps, wall seconds, train and eval return.
    pub fn raw(&self, env: EnvId, setting: &str, seed: u64) -> PathBuf {
        self.dir()
            .join("raw")
            .join(env.name())
            .join(setting)
            .join(format!("seed-{seed}.csv"))
    }

    /// How the chapter names the raw files, relative to itself.
    pub fn raw_pattern(&self) -> String {
        format!("{}/raw/<env>/<setting>/seed-<seed>.csv", self.grid)
    }

    /// `path` relative to the chapter, as a Markdown link.
    pub fn link(&self, path: &Path) -> String {
        let relative = path.strip_prefix(&self.out).unwrap_or(path);
        relative
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join("/")
    }
}

/// What a study did.
#[derive(Debug, Clone, PartialEq)]
pub struct StudySummary {
    pub outcome: Outcome,
    /// The files written, chapter first; none when the study stopped before aggregating.
    pub written: Vec<PathBuf>,
}

impl fmt::Display for StudySummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.outcome {
            Outcome::Stopped { finished, total } => writeln!(
                f,
                "stopped: {finished} of {total} runs finished; the same command continues the study"
            ),
            Outcome::Complete => {
                writeln!(f, "wrote {} files:", self.written.len())?;
                for path in &self.written {
                    writeln!(f, "  {}", path.display())?;
                }
                Ok(())
            }
        }
    }
}

/// The command that reproduces this chapter, as its header names it.
fn command(args: &StudyArgs) -> String {
    let mut command = format!("learner study {}", args.grid.display());
    if let Some(runs) = &args.runs {
        command += &format!(" --runs {}", runs.display());
    }
    if args.out != Path::new(DEFAULT_OUT) {
        command += &format!(" --out {}", args.out.display());
    }
    command
}

/// Runs the study `args` asks for: checks the grid and every run directory, trains what is not
/// finished (unless `--aggregate-only`), then writes the chapter. `stop` turning true asks the
/// study to stop after the current run (which is checkpointed); progress lines go to `out`.
pub async fn run(
    args: &StudyArgs,
    mut stop: watch::Receiver<bool>,
    out: &mut dyn Write,
) -> Result<StudySummary, StudyError> {
    let grid = Grid::load(&args.grid)?;
    // Refused before the runs train for hours, not when the chapter is written.
    if args.out.exists() && !args.out.is_dir() {
        return Err(StudyError::Io {
            path: args.out.clone(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotADirectory,
                "--out must name a directory (the chapter and its figures go in it), not a file",
            ),
        });
    }
    let runs_dir = args
        .runs
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs/study").join(&grid.name));
    let runs = plan(&grid, &runs_dir)?;
    let states = runs
        .iter()
        .map(|run| classify(&run.dir, &run.config))
        .collect::<Result<Vec<_>, _>>()?;
    if !args.aggregate_only {
        let outcome = runner::train(&runs, &states, &mut stop, out).await?;
        if outcome != Outcome::Complete {
            return Ok(StudySummary {
                outcome,
                written: Vec::new(),
            });
        }
    }
    let written = write_chapter(
        &grid,
        &runs,
        &command(args),
        &runs_dir,
        &Assets::new(&args.out, &grid.name),
    )?;
    Ok(StudySummary {
        outcome: Outcome::Complete,
        written,
    })
}

/// Measures the finished runs and writes the chapter, its figures and its raw data; returns the
/// files written.
pub fn write_chapter(
    grid: &Grid,
    runs: &[RunSpec],
    command: &str,
    runs_dir: &Path,
    assets: &Assets,
) -> Result<Vec<PathBuf>, StudyError> {
    let mut results = Vec::new();
    let mut missing = Vec::new();
    let mut finished = Vec::new();
    for run in runs {
        match classify(&run.dir, &run.config)? {
            RunState::Finished { .. } => {
                results.push(RunResult::measure(run)?);
                finished.push(run);
            }
            _ => missing.push(run.name()),
        }
    }
    if results.is_empty() {
        return Err(StudyError::NothingFinished);
    }
    let mut written = Vec::new();
    let chapter = report::markdown(&report::Chapter {
        grid,
        command: command.to_string(),
        runs_dir: runs_dir.display().to_string(),
        results: &results,
        missing,
        assets,
    });
    write_file(&assets.chapter(), chapter.as_bytes(), &mut written)?;
    for (run, result) in finished.iter().zip(&results) {
        let path = assets.raw(run.env, &run.setting_name, run.seed);
        write_file(&path, result.series.csv().as_bytes(), &mut written)?;
    }
    for env in &grid.envs {
        let of_env: Vec<(&&RunSpec, &RunResult)> = finished
            .iter()
            .zip(&results)
            .filter(|(run, _)| run.env == env.name)
            .collect();
        if of_env.is_empty() {
            continue;
        }
        for (x, path) in [
            (XAxis::Steps, assets.curves(env.name)),
            (XAxis::Wall, assets.wall_curves(env.name)),
        ] {
            let figure = curves(grid, env.name, &of_env, x)?;
            write_file(
                &path,
                &plot::encode(&figure, plot::Format::Png)?,
                &mut written,
            )?;
        }
        if let Some(axes) = &grid.heatmap {
            let map = heatmap_of(grid, axes, env.name, &results);
            write_file(
                &assets.heatmap(env.name),
                &heatmap::png(&map)?,
                &mut written,
            )?;
        }
    }
    Ok(written)
}

/// The learning curves of one environment's runs: one curve per setting, named by its label.
fn curves(
    grid: &Grid,
    env: EnvId,
    runs: &[(&&RunSpec, &RunResult)],
    x: XAxis,
) -> Result<plot::Figure, StudyError> {
    let mut ordered = runs.to_vec();
    ordered.sort_by_key(|(run, _)| (run.setting, run.seed));
    let dirs: Vec<PathBuf> = ordered.iter().map(|(run, _)| run.dir.clone()).collect();
    let mut labels: Vec<&str> = ordered
        .iter()
        .map(|(run, _)| grid.settings[run.setting].label.as_str())
        .collect();
    labels.dedup();
    let mut figure = plot::figure(&dirs, x, TRAIN_RETURN)?;
    if figure.groups.len() != labels.len() {
        return Err(StudyError::Curves {
            env: env.name(),
            groups: figure.groups.len(),
            settings: labels.len(),
        });
    }
    for (group, label) in figure.groups.iter_mut().zip(labels) {
        group.label = label.to_string();
    }
    figure.title = format!(
        "{} ({}): training return, mean over seeds, min–max band",
        env.name(),
        grid.name
    );
    Ok(figure)
}

/// The heat map of one environment's final evaluation means.
fn heatmap_of(
    grid: &Grid,
    axes: &grid::HeatmapAxes,
    env: EnvId,
    results: &[RunResult],
) -> heatmap::Heatmap {
    let (xs, ys) = grid.heatmap_values(axes);
    let summaries = aggregate::Summary::all(grid, env, results);
    let cells = ys
        .iter()
        .map(|y| {
            xs.iter()
                .map(|x| {
                    summaries
                        .iter()
                        .find(|s| {
                            grid.setting_value(s.setting, &axes.x).as_ref() == Some(x)
                                && grid.setting_value(s.setting, &axes.y).as_ref() == Some(y)
                        })
                        .and_then(|s| s.eval.0)
                        .map(|value| heatmap::HeatCell {
                            value,
                            low: value,
                            high: value,
                        })
                })
                .collect()
        })
        .collect();
    let seeds = grid.seeds.len();
    heatmap::Heatmap {
        title: format!(
            "{} ({}): final eval return, mean over {seeds} seeds",
            env.name(),
            grid.name
        ),
        x_label: axes.x.clone(),
        y_label: axes.y.clone(),
        x_values: xs.iter().map(|v| v.text.clone()).collect(),
        y_values: ys.iter().map(|v| v.text.clone()).collect(),
        cells,
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a stop mid-write never
/// leaves a torn file; records the path.
fn write_file(path: &Path, bytes: &[u8], written: &mut Vec<PathBuf>) -> Result<(), StudyError> {
    let io = |source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    let temporary = path.with_file_name(name);
    std::fs::write(&temporary, bytes).map_err(io)?;
    std::fs::rename(&temporary, path).map_err(io)?;
    written.push(path.to_path_buf());
    Ok(())
}
