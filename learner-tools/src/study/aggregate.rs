//! From a chapter's raw data to its numbers: each run's score (its final evaluation: the
//! deterministic policy of its last iteration, evaluated by the trainer) and its series'
//! statistics, then per setting and environment the interval estimates over seeds.

use super::grid::{Grid, Setting};
use super::intervals::{self, Bootstrap, Interval, TimeToThreshold};
use super::provenance::Session;
use super::raw::RawRun;
use super::series::Series;
use super::stats::{self, Solved, Source};
use super::RunSpec;
use protocol::EnvId;

/// One finished run, measured.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub env: EnvId,
    /// Index into the grid's settings.
    pub setting: usize,
    pub seed: u64,
    pub series: Series,
    /// The run's score: the mean return of its final evaluation, if it evaluated.
    pub score: Option<f64>,
    /// The final evaluation's episode returns.
    pub final_returns: Vec<f64>,
    pub train_last: Option<f64>,
    pub solved_on: Source,
    pub solved: Option<Solved>,
    pub sessions: Vec<Session>,
    /// Where it trained.
    pub run_dir: String,
}

impl RunResult {
    /// Measures the run `run` from its raw data.
    pub fn measure(run: &RunSpec, raw: RawRun) -> Self {
        let series = raw.series;
        let (score, final_returns) = match series.final_eval() {
            Some((mean, returns)) => (Some(mean), returns.to_vec()),
            None => (None, Vec::new()),
        };
        let (solved_on, solved) = stats::solved(&series, stats::solved_threshold(run.env));
        Self {
            env: run.env,
            setting: run.setting,
            seed: run.seed,
            score,
            final_returns,
            train_last: stats::train_last(&series),
            solved_on,
            solved,
            sessions: raw.record.sessions,
            run_dir: raw.record.run_dir,
            series,
        }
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

    /// The population std of the final evaluation's episode returns.
    pub fn final_std(&self) -> Option<f64> {
        let returns = &self.final_returns;
        (!returns.is_empty()).then(|| {
            let m = intervals::mean(returns);
            (returns.iter().map(|r| (r - m).powi(2)).sum::<f64>() / returns.len() as f64).sqrt()
        })
    }
}

/// One setting on one environment, over its finished seeds.
#[derive(Debug, Clone)]
pub struct Summary<'a> {
    pub setting: &'a Setting,
    /// Index into the grid's settings.
    pub index: usize,
    pub runs: Vec<&'a RunResult>,
    /// The scores of the runs that have one, in seed order.
    pub scores: Vec<f64>,
    /// IQM and mean of the scores with their intervals, and the median.
    pub score: Option<intervals::Summary>,
    /// The median of the scores with its percentile interval (coarse with few runs: its
    /// replicates take only the sample's own values).
    pub median: Option<Interval>,
    /// The same of the training return of the last iterations.
    pub train_last: Option<intervals::Summary>,
    /// Env steps to solved, the runs that never did censored at their last step.
    pub steps_to_solved: TimeToThreshold,
    /// Wall seconds to solved, likewise.
    pub wall_to_solved: TimeToThreshold,
    pub steps_per_s: Option<f64>,
}

impl<'a> Summary<'a> {
    /// Each setting of `grid` on `env`, in the grid's order, from `results`; setting i's
    /// intervals on bootstrap stream (env index, i) of `boot`.
    pub fn all(
        grid: &'a Grid,
        env: EnvId,
        results: &'a [RunResult],
        boot: &Bootstrap,
    ) -> Vec<Self> {
        let env_index = grid.envs.iter().position(|e| e.name == env).unwrap_or(0) as u64;
        grid.settings
            .iter()
            .enumerate()
            .map(|(index, setting)| {
                let mut runs: Vec<&RunResult> = results
                    .iter()
                    .filter(|r| r.env == env && r.setting == index)
                    .collect();
                runs.sort_by_key(|r| r.seed);
                let stream = boot.stream(env_index * 1000 + index as u64);
                Self::of(setting, index, runs, &stream)
            })
            .collect()
    }

    fn of(setting: &'a Setting, index: usize, runs: Vec<&'a RunResult>, boot: &Bootstrap) -> Self {
        let scores: Vec<f64> = runs.iter().filter_map(|r| r.score).collect();
        let train: Vec<f64> = runs.iter().filter_map(|r| r.train_last).collect();
        let solved_steps: Vec<Option<f64>> = runs
            .iter()
            .map(|r| r.solved.map(|s| s.step as f64))
            .collect();
        let solved_wall: Vec<Option<f64>> =
            runs.iter().map(|r| r.solved.map(|s| s.wall_s)).collect();
        let rates: Vec<f64> = runs.iter().filter_map(|r| r.steps_per_s()).collect();
        Self {
            setting,
            index,
            score: intervals::summarize(&scores, boot),
            median: intervals::stratified_bootstrap(&[&scores], &boot.stream(2), |r| {
                intervals::median(&r[0])
            }),
            train_last: intervals::summarize(&train, &boot.stream(1)),
            steps_to_solved: intervals::time_to_threshold(&solved_steps),
            wall_to_solved: intervals::time_to_threshold(&solved_wall),
            steps_per_s: stats::mean(&rates),
            scores,
            runs,
        }
    }
}
