//! Evaluation during training (`system.eval_every` env steps, `system.eval_episodes` episodes).
//!
//! After each iteration that brings the step count to the next due step (the next multiple of
//! `eval_every`), and after the run's last iteration, the version that iteration trained is
//! evaluated ([`super::evaluation`]: its parameters and its normalizer statistics, those the
//! next batch's weights carry, with the run's [`eval_seed`]) on a thread of its own, while the
//! actors collect the next batches and the learner trains on them. Nothing of training reads or
//! draws anything of the evaluation, so the trained weights and metrics are those of a run
//! without it.
//!
//! Its result belongs in the metrics line of the iteration that trained the evaluated version,
//! so that line and the ones after it wait for the evaluation, in order, and so does a
//! checkpoint due meanwhile: a checkpoint includes every evaluation of the iterations it
//! covers, so a resumed run evaluates at the same steps and keeps the same best. (A run that
//! fails loses what is held, as it loses the iterations after its last checkpoint, which a
//! resume trains again.) One evaluation runs at a time: the next one due waits for it.
//!
//! An evaluation with a higher mean return than every earlier one (a tie keeps the earlier) is
//! the new best: the checkpoint of its iteration is written, atomically, as
//! `checkpoint-best.safetensors` beside the latest, for `learner eval --checkpoint best`.

use super::checkpoint::Checkpoint;
use super::evaluation::{eval_seed, DeterministicPolicy, EpisodeOutcome, EvalSummary};
use super::metrics::IterationMetrics;
use super::state::TrainState;
use super::BEST_CHECKPOINT_FILE;
use crate::config::{PpoConfig, ValidConfig};
use crate::error::LearnerError;
use protocol::{EnvId, ParamLayout};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::Instant;
use tracing::info;

/// What a checkpoint keeps of the evaluations (bincode; the field order is the file format).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalState {
    /// The step count from which the next evaluation is due, a multiple of `eval_every`.
    pub next_due: u64,
    /// The best evaluation so far.
    pub best: Option<EvalRecord>,
}

/// One evaluation: what was evaluated, and its returns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// The iteration that trained the evaluated version, whose metrics line carries the result.
    pub iteration: u64,
    pub global_step: u64,
    pub policy_version: u64,
    pub summary: EvalSummary,
}

impl EvalState {
    /// The state of a run at `global_step` that evaluates every `every` steps from now on.
    pub fn new(global_step: u64, every: u64) -> Self {
        Self {
            next_due: next_multiple(global_step, every),
            best: None,
        }
    }

    /// Whether an evaluation is due after an iteration that brought the step count to
    /// `global_step`; `last`: the run's last iteration, whose version is always evaluated.
    pub fn is_due(&self, global_step: u64, last: bool) -> bool {
        last || global_step >= self.next_due
    }

    /// Keeps `record` as the best if its mean return beats the best so far (a tie keeps the
    /// earlier; a return that is not finite is never the best); whether it did.
    pub fn offer(&mut self, record: EvalRecord) -> bool {
        let mean = record.summary.mean;
        let better = mean.is_finite() && self.best.is_none_or(|best| mean > best.summary.mean);
        if better {
            self.best = Some(record);
        }
        better
    }
}

/// The first multiple of `every` above `step`.
fn next_multiple(step: u64, every: u64) -> u64 {
    (step / every).saturating_add(1).saturating_mul(every)
}

/// The evaluations of one training session.
pub struct Evaluator {
    every: u64,
    episodes: u32,
    seed: u64,
    env: EnvId,
    layout: ParamLayout,
    ppo: PpoConfig,
    best_path: PathBuf,
    pending: Option<Pending>,
}

/// The evaluation that runs, and what waits for it.
struct Pending {
    job: JoinHandle<candle_core::Result<(Vec<EpisodeOutcome>, f64)>>,
    /// The evaluated iteration's checkpoint, written as the best if it is.
    evaluated: Checkpoint,
    iteration: u64,
    /// The evaluated iteration's metrics line and every later one, in order.
    lines: Vec<IterationMetrics>,
    /// The newest checkpoint due since the evaluation started.
    checkpoint: Option<Checkpoint>,
}

/// What a finished evaluation hands back to be written: the lines it held, its result in the
/// first, and the newest checkpoint due meanwhile, with the evaluation in its state.
#[derive(Default)]
pub struct Released {
    pub lines: Vec<IterationMetrics>,
    pub checkpoint: Option<Checkpoint>,
}

impl Evaluator {
    /// The evaluator of a run in `run_dir` with `layout`; `None` when the config does not evaluate.
    pub fn new(config: &ValidConfig, layout: &ParamLayout, run_dir: &Path) -> Option<Self> {
        let system = config.system();
        system.eval_every.map(|every| Self {
            every,
            // Counted in u32 as `learner eval` counts them; no evaluation of more would end.
            episodes: u32::try_from(system.eval_episodes).unwrap_or(u32::MAX),
            seed: eval_seed(config.run().seed),
            env: config.run().env,
            layout: layout.clone(),
            ppo: config.ppo().clone(),
            best_path: run_dir.join(BEST_CHECKPOINT_FILE),
            pending: None,
        })
    }

    /// Says how the run evaluates, and how `learner eval` repeats it.
    pub fn log_plan(&self, run_dir: &Path) {
        info!(
            every = self.every,
            episodes = self.episodes,
            seed = self.seed,
            "evaluating the deterministic policy every {} env steps and after the last iteration; `learner eval {} --checkpoint best --seed {}` repeats the best",
            self.every,
            run_dir.display(),
            self.seed,
        );
    }

    /// Whether an evaluation is due after the iteration `state` has just counted; `last`: the
    /// run's last iteration.
    pub fn is_due(&self, state: &TrainState, last: bool) -> bool {
        state
            .eval
            .as_ref()
            .is_some_and(|eval| eval.is_due(state.global_step, last))
    }

    /// Whether an evaluation has finished and waits to be released.
    pub fn is_finished(&self) -> bool {
        self.pending.as_ref().is_some_and(|p| p.job.is_finished())
    }

    /// Starts evaluating the version `state` holds, trained by iteration `iteration`, and
    /// schedules the next evaluation. The one before must have been released.
    pub fn launch(
        &mut self,
        state: &mut TrainState,
        iteration: u64,
        config_toml: &str,
    ) -> Result<(), LearnerError> {
        debug_assert!(self.pending.is_none(), "one evaluation at a time");
        let evaluated = state.checkpoint(&self.best_path, config_toml)?;
        let global_step = state.global_step;
        self.eval_state(state).next_due = next_multiple(global_step, self.every);
        let (env, layout, ppo) = (self.env, self.layout.clone(), self.ppo.clone());
        let (seed, episodes) = (self.seed, self.episodes);
        let params = evaluated.params.clone();
        let obs = evaluated.stats.obs.clone();
        let job = std::thread::Builder::new()
            .name("evaluation".into())
            .spawn(move || {
                let started = Instant::now();
                let policy = DeterministicPolicy::new(env, &layout, &params, &obs, &ppo)?;
                let outcomes = policy.run(seed, episodes, |_, _, _| {})?;
                Ok((outcomes, started.elapsed().as_secs_f64()))
            })
            .map_err(|e| LearnerError::Evaluation(format!("cannot start its thread: {e}")))?;
        self.pending = Some(Pending {
            job,
            evaluated,
            iteration,
            lines: Vec::new(),
            checkpoint: None,
        });
        Ok(())
    }

    /// `metrics` to write now, or `None` when it waits behind the running evaluation.
    pub fn hold_line(&mut self, metrics: IterationMetrics) -> Option<IterationMetrics> {
        match &mut self.pending {
            Some(pending) => {
                pending.lines.push(metrics);
                None
            }
            None => Some(metrics),
        }
    }

    /// `checkpoint` to write now, or `None` when it waits for the running evaluation (which
    /// then writes only the newest it held).
    pub fn hold_checkpoint(&mut self, checkpoint: Checkpoint) -> Option<Checkpoint> {
        match &mut self.pending {
            Some(pending) => {
                pending.checkpoint = Some(checkpoint);
                None
            }
            None => Some(checkpoint),
        }
    }

    /// Waits for the running evaluation, if any, and records it in `state`: its result goes
    /// into the first line it held, and a new best is written as `checkpoint-best.safetensors`.
    pub fn release(&mut self, state: &mut TrainState) -> Result<Released, LearnerError> {
        let Some(pending) = self.pending.take() else {
            return Ok(Released::default());
        };
        let (outcomes, eval_s) = pending
            .job
            .join()
            .map_err(|_| LearnerError::Evaluation("its thread panicked".into()))??;
        let summary = EvalSummary::of(&outcomes);
        let stats = &pending.evaluated.stats;
        let record = EvalRecord {
            iteration: pending.iteration,
            global_step: stats.global_step,
            policy_version: stats.policy_version,
            summary,
        };
        let eval = self.eval_state(state);
        if eval.offer(record) {
            let mut best = pending.evaluated;
            best.stats.eval = Some(eval.clone());
            best.save(&self.best_path, &self.layout)?;
            info!(
                iteration = record.iteration,
                global_step = record.global_step,
                policy_version = record.policy_version,
                eval_return = format_args!("{:.1}", summary.mean),
                "new best evaluation: {}",
                self.best_path.display()
            );
        }
        let eval = eval.clone();
        let mut lines = pending.lines;
        if let Some(first) = lines.first_mut() {
            first.eval = Some(summary);
            first.eval_returns = outcomes.iter().map(|o| o.episode_return).collect();
            first.eval_s = Some(eval_s);
        }
        let checkpoint = pending.checkpoint.map(|mut checkpoint| {
            checkpoint.stats.eval = Some(eval);
            checkpoint
        });
        Ok(Released { lines, checkpoint })
    }

    /// The evaluation state of `state`, which a run that evaluates always has.
    fn eval_state<'a>(&self, state: &'a mut TrainState) -> &'a mut EvalState {
        let global_step = state.global_step;
        state
            .eval
            .get_or_insert_with(|| EvalState::new(global_step, self.every))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(iteration: u64, mean: f64) -> EvalRecord {
        EvalRecord {
            iteration,
            global_step: 2048 * (iteration + 1),
            policy_version: iteration + 1,
            summary: EvalSummary { mean, std: 1.0 },
        }
    }

    /// Evaluations are due at the first step count at or past each multiple of eval_every, once
    /// per multiple however far an iteration overshoots it, and after the last iteration.
    #[test]
    fn evaluations_are_due_at_each_multiple_and_at_the_end() {
        let every = 5000;
        let mut eval = EvalState::new(0, every);
        let mut due = Vec::new();
        for iteration in 0..12u64 {
            let global_step = 2048 * (iteration + 1);
            if eval.is_due(global_step, iteration == 11) {
                due.push(global_step);
                eval.next_due = next_multiple(global_step, every);
            }
        }
        // 5000, 10000, 15000, 20000 first reached at 6144, 10240, 16384, 20480; 24576 is the end.
        assert_eq!(due, [6144, 10240, 16384, 20480, 24576]);
        assert_eq!(EvalState::new(20480, 10240).next_due, 30720);
        assert_eq!(EvalState::new(20479, 10240).next_due, 20480);
        assert!(!EvalState::new(0, u64::MAX).is_due(u64::MAX - 1, false));
    }

    /// The best is replaced only by a strictly higher, finite mean return.
    #[test]
    fn the_best_changes_only_on_improvement() {
        let mut eval = EvalState::new(0, 10);
        let offered: Vec<bool> = [
            (0, f64::NAN),
            (1, 5.0),
            (2, 3.0),
            (3, 7.0),
            (4, 7.0),
            (5, 2.0),
        ]
        .map(|(iteration, mean)| eval.offer(record(iteration, mean)))
        .into();
        assert_eq!(offered, [false, true, false, true, false, false]);
        assert_eq!(eval.best, Some(record(3, 7.0)));
    }
}
