//! TRPO's policy step, the parts that do not depend on how the networks are computed (Schulman
//! et al. 2015, the study's Algorithm 1): the conjugate-gradient solve of F·s = g, the scale of
//! the full step, and the backtracking line search with its acceptance rule. The Fisher-vector
//! product and the surrogate's evaluations come from the backend ([`crate::ppo::fused`]).

use crate::config::PpoConfig;

/// TRPO's settings, resolved once from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrpoSettings {
    /// δ: the mean KL(π_old ‖ π_θ) that the quadratic model allows a full step.
    pub max_kl: f64,
    pub cg_iterations: usize,
    /// Added to the Fisher-vector product (F + damping·I), which keeps the system well posed where
    /// the batch constrains some directions little.
    pub cg_damping: f64,
    /// Trial steps: the full step times `line_search_shrink^k` for k = 0 .. steps − 1.
    pub line_search_steps: usize,
    pub line_search_shrink: f64,
    /// The least share of the linearly expected improvement gᵀ·step a step must achieve; 0 accepts
    /// any positive improvement (as Baselines' `trpo_mpi`).
    pub line_search_accept_ratio: f64,
}

impl Default for TrpoSettings {
    /// The study's Algorithm 1, the settings of every preset.
    fn default() -> Self {
        Self {
            max_kl: 0.01,
            cg_iterations: 10,
            cg_damping: 0.1,
            line_search_steps: 10,
            line_search_shrink: 0.5,
            line_search_accept_ratio: 0.1,
        }
    }
}

impl TrpoSettings {
    /// The `[ppo]` table's TRPO settings.
    pub fn from_config(ppo: &PpoConfig) -> Self {
        Self {
            max_kl: ppo.max_kl,
            cg_iterations: ppo.cg_iterations,
            cg_damping: ppo.cg_damping,
            line_search_steps: ppo.line_search_steps,
            line_search_shrink: ppo.line_search_shrink,
            line_search_accept_ratio: ppo.line_search_accept_ratio,
        }
    }
}

/// What a TRPO policy step reports besides the PPO diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrpoStats {
    /// Trial steps the line search refused ([`LineSearch::backtracks`]).
    pub backtracks: usize,
    /// No trial step was accepted: θ_old was kept.
    pub rejected: bool,
    /// L(θ_new) − L(θ_old) of the accepted step; 0 when rejected.
    pub surrogate_improvement: f64,
}

/// Conjugate gradient stops once rᵀr falls below this (the residual's squared norm, Baselines'
/// `residual_tol`).
pub const CG_RESIDUAL_TOLERANCE: f64 = 1e-10;

/// Approximately solves A·x = b for a symmetric positive-definite A given as the product
/// `apply(v, out)` (out = A·v), with at most `iterations` conjugate-gradient steps from x = 0.
/// Stops early when the squared residual is below [`CG_RESIDUAL_TOLERANCE`], or when a search
/// direction has no positive curvature (rounding on a nearly singular A).
pub fn conjugate_gradient(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    b: &[f64],
    iterations: usize,
) -> Vec<f64> {
    let mut x = vec![0.0; b.len()];
    let mut residual = b.to_vec();
    let mut direction = b.to_vec();
    let mut product = vec![0.0; b.len()];
    let mut squared = dot(&residual, &residual);
    for _ in 0..iterations {
        if squared < CG_RESIDUAL_TOLERANCE {
            break;
        }
        apply(&direction, &mut product);
        let curvature = dot(&direction, &product);
        if curvature <= 0.0 || !curvature.is_finite() {
            break;
        }
        let alpha = squared / curvature;
        for ((x, r), (&p, &ap)) in x
            .iter_mut()
            .zip(residual.iter_mut())
            .zip(direction.iter().zip(&product))
        {
            *x += alpha * p;
            *r -= alpha * ap;
        }
        let next = dot(&residual, &residual);
        let beta = next / squared;
        for (p, &r) in direction.iter_mut().zip(&residual) {
            *p = r + beta * *p;
        }
        squared = next;
    }
    x
}

/// Σ aᵢ·bᵢ.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// β of the full step β·s: the step whose quadratic KL model ½(βs)ᵀF(βs) equals δ, i.e.
/// β = sqrt(2δ / sᵀFs). None when sᵀFs is not positive and finite (no direction to step in).
pub fn full_step_scale(s_fisher_s: f64, max_kl: f64) -> Option<f64> {
    (s_fisher_s.is_finite() && s_fisher_s > 0.0).then(|| (2.0 * max_kl / s_fisher_s).sqrt())
}

/// What the line search learns of one trial step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// Mean KL(π_old ‖ π_trial) over the batch.
    pub kl: f64,
    /// L(θ_trial) − L(θ_old).
    pub improvement: f64,
}

/// Why a trial step is taken or refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Accept,
    /// Its mean KL is above 1.5·δ (or not finite).
    KlTooLarge,
    /// The surrogate did not increase (or is not finite).
    NoImprovement,
    /// It increased by less than `line_search_accept_ratio` of the expected improvement.
    BelowExpected,
}

/// The acceptance rule of a trial step whose linear model predicts an improvement of `expected`
/// (gᵀ·step): KL ≤ 1.5·δ, a positive improvement, and at least the accept ratio of `expected`.
pub fn judge(trial: Trial, expected: f64, settings: &TrpoSettings) -> Verdict {
    // NOTE: 1.5·δ, not δ: the quadratic model underestimates the KL of a full step, and
    // Baselines and sb3-contrib allow the same slack.
    if !trial.kl.is_finite() || trial.kl > 1.5 * settings.max_kl {
        Verdict::KlTooLarge
    } else if !trial.improvement.is_finite() || trial.improvement <= 0.0 {
        Verdict::NoImprovement
    } else if trial.improvement < settings.line_search_accept_ratio * expected {
        Verdict::BelowExpected
    } else {
        Verdict::Accept
    }
}

/// The outcome of a line search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSearch {
    /// The accepted step as a fraction of the full step, with its trial; None keeps θ_old.
    pub accepted: Option<(f64, Trial)>,
    /// Trial steps refused: k of the accepted one, or all of them when none was accepted.
    pub backtracks: usize,
}

/// Tries the full step times `shrink^k` for k = 0 .. steps − 1 and accepts the first that
/// [`judge`] accepts. `evaluate(fraction)` computes the trial at θ_old + fraction·full step;
/// `expected_full` is gᵀ·(full step).
pub fn line_search(
    settings: &TrpoSettings,
    expected_full: f64,
    mut evaluate: impl FnMut(f64) -> Trial,
) -> LineSearch {
    let mut fraction = 1.0;
    for k in 0..settings.line_search_steps {
        let trial = evaluate(fraction);
        if judge(trial, fraction * expected_full, settings) == Verdict::Accept {
            return LineSearch {
                accepted: Some((fraction, trial)),
                backtracks: k,
            };
        }
        fraction *= settings.line_search_shrink;
    }
    LineSearch {
        accepted: None,
        backtracks: settings.line_search_steps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// x of A·x = b by Gaussian elimination with partial pivoting, the reference for CG.
    fn direct_solve(a: &[Vec<f64>], b: &[f64]) -> Vec<f64> {
        let n = b.len();
        let mut m: Vec<Vec<f64>> = a
            .iter()
            .zip(b)
            .map(|(row, &bi)| row.iter().copied().chain([bi]).collect())
            .collect();
        for col in 0..n {
            let pivot = (col..n)
                .max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))
                .unwrap();
            m.swap(col, pivot);
            let pivot_row = m[col].clone();
            for row in m.iter_mut().skip(col + 1) {
                let factor = row[col] / pivot_row[col];
                for (x, p) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                    *x -= factor * p;
                }
            }
        }
        let mut x = vec![0.0; n];
        for row in (0..n).rev() {
            let tail: f64 = (row + 1..n).map(|k| m[row][k] * x[k]).sum();
            x[row] = (m[row][n] - tail) / m[row][row];
        }
        x
    }

    /// CG on a 6×6 SPD system (BᵀB + I of a fixed B) reaches the direct solve within 6
    /// iterations, and with fewer it is still only an approximation.
    #[test]
    fn conjugate_gradient_matches_a_direct_solve() {
        let n = 6;
        let b_matrix: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| ((i * 7 + j * 3) as f64 * 0.37).sin())
                    .collect()
            })
            .collect();
        let a: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        let gram: f64 = (0..n).map(|k| b_matrix[k][i] * b_matrix[k][j]).sum();
                        gram + f64::from(u8::from(i == j))
                    })
                    .collect()
            })
            .collect();
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 1.3).cos() - 0.2).collect();
        let apply = |v: &[f64], out: &mut [f64]| {
            for (row, o) in a.iter().zip(out.iter_mut()) {
                *o = dot(row, v);
            }
        };
        let expected = direct_solve(&a, &rhs);
        let solved = conjugate_gradient(apply, &rhs, 10);
        for (x, e) in solved.iter().zip(&expected) {
            assert!((x - e).abs() < 1e-8 * (1.0 + e.abs()), "{x} vs {e}");
        }
        let rough = conjugate_gradient(apply, &rhs, 2);
        let error: f64 = rough
            .iter()
            .zip(&expected)
            .map(|(x, e)| (x - e).abs())
            .sum();
        assert!(
            error > 1e-4,
            "two iterations solve a 6-dimensional system: {error}"
        );
    }

    /// A zero right-hand side gives a zero step without dividing by zero.
    #[test]
    fn conjugate_gradient_of_zero_is_zero() {
        let x = conjugate_gradient(|v, out| out.copy_from_slice(v), &[0.0; 4], 10);
        assert_eq!(x, vec![0.0; 4]);
    }

    /// β puts the quadratic KL model of the full step at δ.
    #[test]
    fn full_step_scale_meets_the_trust_region() {
        let beta = full_step_scale(8.0, 0.01).unwrap();
        assert!((0.5 * beta * beta * 8.0 - 0.01).abs() < 1e-15);
        assert_eq!(full_step_scale(0.0, 0.01), None);
        assert_eq!(full_step_scale(f64::NAN, 0.01), None);
    }

    /// Each clause of the acceptance rule refuses on its own: too much KL, no improvement, less
    /// than the accept ratio of the expected improvement; exactly 1.5·δ is allowed.
    #[test]
    fn judge_refuses_each_way() {
        let s = TrpoSettings::default();
        let trial = |kl, improvement| Trial { kl, improvement };
        assert_eq!(judge(trial(0.016, 1.0), 1.0, &s), Verdict::KlTooLarge);
        assert_eq!(judge(trial(f64::NAN, 1.0), 1.0, &s), Verdict::KlTooLarge);
        assert_eq!(judge(trial(0.015, 1.0), 1.0, &s), Verdict::Accept);
        assert_eq!(judge(trial(0.001, 0.0), 1.0, &s), Verdict::NoImprovement);
        assert_eq!(
            judge(trial(0.001, f64::NAN), 1.0, &s),
            Verdict::NoImprovement
        );
        assert_eq!(judge(trial(0.001, 0.09), 1.0, &s), Verdict::BelowExpected);
        assert_eq!(judge(trial(0.001, 0.1), 1.0, &s), Verdict::Accept);
        let baselines = TrpoSettings {
            line_search_accept_ratio: 0.0,
            ..s
        };
        assert_eq!(judge(trial(0.001, 1e-9), 1.0, &baselines), Verdict::Accept);
    }

    /// The search halves the step until one passes: the full step breaks the trust region, the
    /// half step improves by less than 0.1 of its expected improvement, the quarter step is
    /// taken, after 2 backtracks; its expected improvement is a quarter of the full one's.
    #[test]
    fn line_search_backtracks_to_the_first_acceptable_step() {
        let s = TrpoSettings::default();
        let mut tried = Vec::new();
        let search = line_search(&s, 2.0, |fraction| {
            tried.push(fraction);
            match tried.len() {
                1 => Trial {
                    kl: 0.02,
                    improvement: 1.5,
                },
                // Expected 1.0 at the half step: 0.09 is below its tenth.
                2 => Trial {
                    kl: 0.008,
                    improvement: 0.09,
                },
                // Expected 0.5: 0.06 clears 0.05.
                _ => Trial {
                    kl: 0.002,
                    improvement: 0.06,
                },
            }
        });
        assert_eq!(tried, [1.0, 0.5, 0.25]);
        assert_eq!(search.backtracks, 2);
        let (fraction, trial) = search.accepted.unwrap();
        assert_eq!(fraction, 0.25);
        assert_eq!(trial.improvement, 0.06);
    }

    /// When no step passes, θ_old is kept and every trial counts as a backtrack.
    #[test]
    fn line_search_without_an_acceptable_step_keeps_theta_old() {
        let s = TrpoSettings {
            line_search_steps: 4,
            line_search_shrink: 0.8,
            ..TrpoSettings::default()
        };
        let mut tried = Vec::new();
        let search = line_search(&s, 1.0, |fraction| {
            tried.push(fraction);
            Trial {
                kl: 0.001,
                improvement: -1.0,
            }
        });
        assert_eq!(search.accepted, None);
        assert_eq!(search.backtracks, 4);
        assert_eq!(tried.len(), 4);
        assert!((tried[3] - 0.8f64.powi(3)).abs() < 1e-15);
    }
}
