//! The numbers of the chapter, from a run's series (EXPERIMENTS.md, "How a result is
//! measured"): the training return of the last iterations, when the moving mean of the return
//! first reaches the solved threshold, and the normalized score of Table 1.

use protocol::EnvId;

use super::series::{Point, Series};

/// Iterations the "train last-20" return averages over.
pub const LAST_ITERATIONS: usize = 20;
/// Iterations (or evaluations) of the moving mean that decides when a run solved its env.
pub const SOLVED_WINDOW: usize = 10;

/// PyBullet's "solved" threshold of each environment (ENVS.md, SUITE.md).
pub fn solved_threshold(env: EnvId) -> f64 {
    match env {
        EnvId::PendulumSwingup => 800.0,
        EnvId::InvertedPendulum => 950.0,
        EnvId::InvertedDoublePendulum => 9100.0,
        EnvId::Ant | EnvId::Hopper | EnvId::Walker2d => 2500.0,
        EnvId::HalfCheetah => 3000.0,
        EnvId::Reacher => 18.0,
    }
}

/// The mean return of a uniformly random policy, the normalized score's 0 (ENVS.md, "Reference
/// behaviour": swing-up −904 over 10 episodes, Ant 382 over 100 episodes; the planar walkers and
/// the balance and double pendulums and Reacher in PyBullet 3.2.7 over 100 episodes, `check.py
/// walker-statistics`, `pendulum-statistics` and `reacher-statistics`, docs/fidelity.md).
pub fn random_return(env: EnvId) -> f64 {
    match env {
        EnvId::PendulumSwingup => -904.0,
        EnvId::InvertedPendulum => 29.1,
        EnvId::InvertedDoublePendulum => 291.0,
        EnvId::Ant => 382.0,
        EnvId::HalfCheetah => -1249.8,
        EnvId::Hopper => 19.9,
        EnvId::Walker2d => 16.9,
        EnvId::Reacher => -9.57,
    }
}

/// The published PPO result each environment's normalized scores call 1 across environments:
/// the swing-up's SB2-zoo PPO2 (867) and the walkers' rl-zoo3 PPO at 2M steps (Ant 2866,
/// HalfCheetah 2925, Hopper 2575, Walker2D 2110), the double pendulum's SB2-zoo PPO2 (7703)
/// (ENVS.md, SUITE.md, EXPERIMENTS.md). Each is one trained agent's mean over its evaluation
/// episodes.
/// The balance pendulum has no published PyBullet PPO result; its 1 is the most an episode can
/// score, 1000 steps balanced.
pub fn published_reference(env: EnvId) -> (f64, &'static str) {
    match env {
        EnvId::PendulumSwingup => (867.0, "SB2-zoo PPO2"),
        EnvId::InvertedPendulum => (1000.0, "the maximum return"),
        EnvId::InvertedDoublePendulum => (7703.0, "SB2-zoo PPO2"),
        EnvId::Ant => (2866.0, "rl-zoo3 PPO"),
        EnvId::HalfCheetah => (2925.0, "rl-zoo3 PPO"),
        EnvId::Hopper => (2575.0, "rl-zoo3 PPO"),
        EnvId::Walker2d => (2110.0, "rl-zoo3 PPO"),
        EnvId::Reacher => (17.09, "rl-zoo3 PPO at 1M steps"),
    }
}

/// Which return the solved point was measured on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The stochastic policy's training episodes, a mean per iteration.
    Train,
    /// The deterministic evaluations the run logged.
    Eval,
}

impl Source {
    pub fn name(self) -> &'static str {
        match self {
            Source::Train => "train",
            Source::Eval => "eval",
        }
    }
}

/// Where a run first solved its environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solved {
    pub step: u64,
    pub wall_s: f64,
}

pub fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// The sample standard deviation (n − 1), of at least two values.
pub fn sample_std(values: &[f64]) -> Option<f64> {
    let m = mean(values)?;
    let n = values.len();
    (n >= 2).then(|| (values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt())
}

/// The mean training return of the last `LAST_ITERATIONS` iterations in which episodes ended
/// (an iteration without one has no return).
pub fn train_last(series: &Series) -> Option<f64> {
    let returns: Vec<f64> = series.points.iter().filter_map(|p| p.train).collect();
    mean(&returns[returns.len().saturating_sub(LAST_ITERATIONS)..])
}

/// The last evaluation return the run logged.
pub fn last_eval(series: &Series) -> Option<f64> {
    series.points.iter().rev().find_map(|p| p.eval)
}

/// The first point where the mean of the last `SOLVED_WINDOW` values (a full window) reaches
/// `threshold`; measured on the evaluations when the run logged any, else on the training
/// returns.
pub fn solved(series: &Series, threshold: f64) -> (Source, Option<Solved>) {
    let source = if series.evaluated() {
        Source::Eval
    } else {
        Source::Train
    };
    let value = |p: &Point| match source {
        Source::Train => p.train,
        Source::Eval => p.eval,
    };
    let valued: Vec<(&Point, f64)> = series
        .points
        .iter()
        .filter_map(|p| Some((p, value(p)?)))
        .collect();
    let reached = valued.windows(SOLVED_WINDOW).find_map(|window| {
        let sum: f64 = window.iter().map(|(_, v)| v).sum();
        let (point, _) = window[SOLVED_WINDOW - 1];
        (sum / SOLVED_WINDOW as f64 >= threshold).then_some(Solved {
            step: point.global_step,
            wall_s: point.wall_s,
        })
    });
    (source, reached)
}

/// Each score on the scale where a random policy is 0 and the best of `scores` is 1 (the PPO
/// paper's Table 1, per environment); none where a score is missing or no score beats random.
pub fn normalized(scores: &[Option<f64>], random: f64) -> Vec<Option<f64>> {
    let best = scores
        .iter()
        .flatten()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let span = best - random;
    scores
        .iter()
        .map(|score| {
            let score = (*score)?;
            (span > 0.0).then(|| (score - random) / span)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(values: &[(Option<f64>, Option<f64>)]) -> Series {
        Series {
            points: values
                .iter()
                .enumerate()
                .map(|(i, &(train, eval))| Point {
                    iteration: i as u64,
                    global_step: 100 * (i as u64 + 1),
                    wall_s: i as f64 + 1.0,
                    train,
                    eval,
                    eval_returns: Vec::new(),
                })
                .collect(),
        }
    }

    fn train(values: &[f64]) -> Series {
        series(&values.iter().map(|&v| (Some(v), None)).collect::<Vec<_>>())
    }

    /// The last-20 mean takes the last 20 iterations that have a return, skipping the others,
    /// and all of them when there are fewer.
    #[test]
    fn last_20_skips_iterations_without_episodes() {
        let mut values: Vec<(Option<f64>, Option<f64>)> =
            (0..30).map(|i| (Some(i as f64), None)).collect();
        values.push((None, None));
        assert_eq!(
            train_last(&series(&values)),
            Some((10..30).sum::<i32>() as f64 / 20.0)
        );
        assert_eq!(train_last(&train(&[1.0, 2.0, 6.0])), Some(3.0));
        assert_eq!(train_last(&series(&[(None, None)])), None);
    }

    /// Solved is the end of the first full 10-value window whose mean reaches the threshold:
    /// the first value above it is not enough, and a window of exactly the threshold is.
    #[test]
    fn solved_needs_the_moving_mean() {
        let mut values = vec![0.0; 9];
        values.extend([900.0; 10]);
        let (source, solved) = super::solved(&train(&values), 800.0);
        assert_eq!(source, Source::Train);
        // The window ending at index 17 holds one 0 and nine 900s: mean 810; the one before 720.
        assert_eq!(
            solved,
            Some(Solved {
                step: 1800,
                wall_s: 18.0
            })
        );
        let (_, never) = super::solved(&train(&[900.0; 9]), 800.0);
        assert_eq!(never, None, "fewer than 10 values never make a window");
        let mut exact = vec![700.0; 10];
        exact.extend([800.0; 10]);
        let (_, at) = super::solved(&train(&exact), 800.0);
        assert_eq!(at.map(|s| s.step), Some(2000));
        let (_, below) = super::solved(&train(&[799.9; 30]), 800.0);
        assert_eq!(below, None);
    }

    /// With evaluations logged, solved is measured on them (10 evaluations), not on training.
    #[test]
    fn solved_prefers_the_evaluations() {
        let mut values: Vec<(Option<f64>, Option<f64>)> =
            (0..20).map(|_| (Some(900.0), None)).collect();
        for i in (1..20).step_by(2) {
            values[i].1 = Some(850.0);
        }
        let (source, solved) = super::solved(&series(&values), 800.0);
        assert_eq!(source, Source::Eval);
        assert_eq!(
            solved.map(|s| s.step),
            Some(2000),
            "the tenth evaluation, at iteration 19"
        );
        assert_eq!(last_eval(&series(&values)), Some(850.0));
    }

    /// Normalized: random = 0, the best = 1, the rest linear between; missing stays missing;
    /// nothing is defined when no score beats random.
    #[test]
    fn normalization_maps_random_to_0_and_best_to_1() {
        let scores = [Some(-904.0), Some(846.0), None, Some(-29.0)];
        assert_eq!(
            normalized(&scores, -904.0),
            [Some(0.0), Some(1.0), None, Some(0.5)]
        );
        assert_eq!(normalized(&[Some(100.0), Some(50.0)], 200.0), [None, None]);
        let below = normalized(&[Some(-1000.0), Some(96.0)], -904.0);
        assert!((below[0].unwrap() + 0.096).abs() < 1e-12, "{below:?}");
    }

    /// Sample std divides by n − 1 and needs two values.
    #[test]
    fn std_is_the_sample_std() {
        assert_eq!(sample_std(&[1.0, 3.0]), Some(2f64.sqrt()));
        assert_eq!(sample_std(&[1.0]), None);
        assert_eq!(mean(&[]), None);
    }
}
