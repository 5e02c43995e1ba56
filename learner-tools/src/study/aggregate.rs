//! From finished run directories to the chapter's numbers: each run's final evaluation (the
//! deterministic policy of its final checkpoint) and its series' statistics, then per setting
//! the mean and spread over seeds.

use super::grid::{Grid, Setting};
use super::provenance::Session;
use super::series::Series;
use super::stats::{self, Solved, Source};
use super::{RunSpec, StudyError};
use crate::eval::EvalArgs;
use protocol::EnvId;

/// Episodes of each run's final evaluation.
pub const EVAL_EPISODES: u32 = 10;
/// The final evaluation of seed s runs with seed `EVAL_SEED_BASE + s`: fixed, so a re-aggregation
/// gives the same numbers, and apart from the training seeds.
pub const EVAL_SEED_BASE: u64 = 10_000;

/// One finished run, measured.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub env: EnvId,
    /// Index into the grid's settings.
    pub setting: usize,
    pub seed: u64,
    pub series: Series,
    /// Mean and population std of the final evaluation's episode returns.
    pub eval_mean: f64,
    pub eval_std: f64,
    /// The last `eval/episodic_return` the run logged, if it evaluated while training.
    pub last_eval: Option<f64>,
    pub train_last: Option<f64>,
    pub solved_on: Source,
    pub solved: Option<Solved>,
    pub sessions: Vec<Session>,
}

impl RunResult {
    /// Measures the finished run `run`.
    pub fn measure(run: &RunSpec) -> Result<Self, StudyError> {
        let series = Series::read(&run.dir)?;
        let report = crate::eval::run(&EvalArgs {
            run_dir: run.dir.clone(),
            episodes: EVAL_EPISODES,
            seed: EVAL_SEED_BASE + run.seed,
            render: None,
            frames: 8,
            checkpoint: crate::eval::CheckpointChoice::Latest,
        })?;
        let (solved_on, solved) = stats::solved(&series, stats::solved_threshold(run.env));
        Ok(Self {
            env: run.env,
            setting: run.setting,
            seed: run.seed,
            eval_mean: report.mean_return(),
            eval_std: report.std_return(),
            last_eval: stats::last_eval(&series),
            train_last: stats::train_last(&series),
            solved_on,
            solved,
            sessions: Session::read_all(&run.dir),
            series,
        })
    }

    pub fn steps(&self) -> u64 {
        self.series.steps()
    }

    pub fn wall_s(&self) -> f64 {
        self.series.wall_s()
    }

    /// Env steps per wall second over the whole run, start-up included.
    pub fn steps_per_s(&self) -> Option<f64> {
        (self.wall_s() > 0.0).then(|| self.steps() as f64 / self.wall_s())
    }
}

/// One setting on one environment, over its finished seeds.
#[derive(Debug, Clone)]
pub struct Summary<'a> {
    pub setting: &'a Setting,
    pub runs: Vec<&'a RunResult>,
    /// Mean and sample std over seeds of the final evaluation mean.
    pub eval: (Option<f64>, Option<f64>),
    pub last_eval: (Option<f64>, Option<f64>),
    pub train_last: (Option<f64>, Option<f64>),
    /// Seeds that solved, and their mean steps and wall seconds to it.
    pub solved: (usize, Option<f64>, Option<f64>),
    pub steps_per_s: Option<f64>,
}

impl<'a> Summary<'a> {
    /// Each setting of `grid` on `env`, in the grid's order, from `results`.
    pub fn all(grid: &'a Grid, env: EnvId, results: &'a [RunResult]) -> Vec<Self> {
        grid.settings
            .iter()
            .enumerate()
            .map(|(index, setting)| {
                let runs: Vec<&RunResult> = results
                    .iter()
                    .filter(|r| r.env == env && r.setting == index)
                    .collect();
                Self::of(setting, runs)
            })
            .collect()
    }

    fn of(setting: &'a Setting, runs: Vec<&'a RunResult>) -> Self {
        let spread = |values: Vec<f64>| (stats::mean(&values), stats::sample_std(&values));
        let solved: Vec<&Solved> = runs.iter().filter_map(|r| r.solved.as_ref()).collect();
        let solved_steps: Vec<f64> = solved.iter().map(|s| s.step as f64).collect();
        let solved_wall: Vec<f64> = solved.iter().map(|s| s.wall_s).collect();
        let rates: Vec<f64> = runs.iter().filter_map(|r| r.steps_per_s()).collect();
        Self {
            setting,
            eval: spread(runs.iter().map(|r| r.eval_mean).collect()),
            last_eval: spread(runs.iter().filter_map(|r| r.last_eval).collect()),
            train_last: spread(runs.iter().filter_map(|r| r.train_last).collect()),
            solved: (
                solved.len(),
                stats::mean(&solved_steps),
                stats::mean(&solved_wall),
            ),
            steps_per_s: stats::mean(&rates),
            runs,
        }
    }
}
