//! Advantage estimation and batch statistics on plain slices.
//!
//! Inputs and outputs are `f32` (what actors send and the networks use); sums run in `f64` so a
//! long backward recursion does not accumulate rounding. A batch is one actor's trajectory in
//! time order; call these once per actor stream.

use crate::config::AdvantageStd;

/// Generalized advantage estimation, GAE(λ), with terminated and truncated kept apart.
///
/// Step `t` has reward `rewards[t]`, value `values[t]` = V(s_t), and `next_values[t]`, the value
/// of the state that followed it: V(s_{t+1}) normally, V(final observation) when `truncated[t]`
/// or when `t` is the batch's last step (the caller fills it; it is ignored when
/// `terminated[t]`).
///
/// * `delta_t = r_t + γ·next_values[t]·(1 − terminated_t) − V_t`: a terminated step has no
///   future, a truncated one bootstraps from the value of the state where time ran out.
/// * `A_t = delta_t + γλ·(1 − ended_t)·A_{t+1}` with `ended_t = terminated_t || truncated_t`:
///   the recursion never crosses an episode boundary, and the batch's last step has no
///   `A_{t+1}`.
///
/// Returns `(advantages, returns)` with `returns = advantages + values`, the value target.
///
/// # Panics
/// If the slices differ in length.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    assert_eq!(values.len(), n, "values length");
    assert_eq!(next_values.len(), n, "next_values length");
    assert_eq!(terminated.len(), n, "terminated length");
    assert_eq!(truncated.len(), n, "truncated length");
    let (gamma, lambda) = (f64::from(gamma), f64::from(lambda));

    let mut advantages = vec![0.0f32; n];
    let mut returns = vec![0.0f32; n];
    let mut following_advantage = 0.0f64;
    for t in (0..n).rev() {
        let value = f64::from(values[t]);
        let bootstrap = if terminated[t] {
            0.0
        } else {
            gamma * f64::from(next_values[t])
        };
        let delta = f64::from(rewards[t]) + bootstrap - value;
        let ended = terminated[t] || truncated[t];
        let carried = if ended {
            0.0
        } else {
            gamma * lambda * following_advantage
        };
        let advantage = delta + carried;
        advantages[t] = advantage as f32;
        returns[t] = (advantage + value) as f32;
        following_advantage = advantage;
    }
    (advantages, returns)
}

/// The study's rewards-to-go: the discounted sum of the rewards from `t` to the end of its
/// episode, walking the rewards backwards, with [`gae`]'s inputs and bootstrap:
///
/// * after a terminated step nothing follows;
/// * after a truncated step, and after the batch's last step (whose episode the batch cuts),
///   `next_values[t]`, the value of the state that followed, stands for the rewards the batch
///   does not hold, as GAE bootstraps there;
/// * otherwise the next step's rewards-to-go follows.
///
/// This is GAE's return with λ = 1.
///
/// # Panics
/// If the slices differ in length.
pub fn rewards_to_go(
    rewards: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    gamma: f32,
) -> Vec<f32> {
    let n = rewards.len();
    assert_eq!(next_values.len(), n, "next_values length");
    assert_eq!(terminated.len(), n, "terminated length");
    assert_eq!(truncated.len(), n, "truncated length");
    let gamma = f64::from(gamma);
    let mut out = vec![0.0f32; n];
    let mut following_return = 0.0f64;
    for t in (0..n).rev() {
        let after = if terminated[t] {
            0.0
        } else if truncated[t] || t + 1 == n {
            f64::from(next_values[t])
        } else {
            following_return
        };
        following_return = f64::from(rewards[t]) + gamma * after;
        out[t] = following_return as f32;
    }
    out
}

/// The study's advantage estimator: `A_t = rewards_to_go_t − V(s_t)`, with the rewards-to-go as
/// the value target. Takes [`gae`]'s inputs but λ and returns `(advantages, returns)` like it,
/// so the two are interchangeable in the training step.
///
/// # Panics
/// If the slices differ in length.
pub fn rewards_to_go_advantages(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    truncated: &[bool],
    gamma: f32,
) -> (Vec<f32>, Vec<f32>) {
    assert_eq!(values.len(), rewards.len(), "values length");
    let returns = rewards_to_go(rewards, next_values, terminated, truncated, gamma);
    let advantages = returns
        .iter()
        .zip(values)
        .map(|(&ret, &value)| (f64::from(ret) - f64::from(value)) as f32)
        .collect();
    (advantages, returns)
}

/// Normalizes advantages in place to zero mean and unit variance:
/// `(a − mean) / (std + eps)`.
///
/// SB3 uses `AdvantageStd::Sample` with `eps = 1e-8`; the study uses
/// `AdvantageStd::Population` with `eps = 1e-10`. Fewer than two values are left unchanged, as
/// SB3 does, because their std carries no information (and the unbiased one is undefined).
pub fn normalize_advantages(advantages: &mut [f32], std: AdvantageStd, eps: f64) {
    let n = advantages.len();
    if n < 2 {
        return;
    }
    let mean = advantages.iter().map(|&a| f64::from(a)).sum::<f64>() / n as f64;
    let squared_deviations: f64 = advantages
        .iter()
        .map(|&a| (f64::from(a) - mean).powi(2))
        .sum();
    let divisor = match std {
        AdvantageStd::Sample => (n - 1) as f64,
        AdvantageStd::Population => n as f64,
    };
    let scale = (squared_deviations / divisor).sqrt() + eps;
    for a in advantages.iter_mut() {
        *a = ((f64::from(*a) - mean) / scale) as f32;
    }
}

/// Fraction of the returns' variance the value function explains:
/// `1 − Var(returns − values) / Var(returns)` (population variances). 1 is perfect, 0 is no
/// better than predicting the mean, negative is worse. NaN when the returns are constant
/// (SB3 and CleanRL report NaN there too) or the slices are empty.
///
/// # Panics
/// If the slices differ in length.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    assert_eq!(values.len(), returns.len(), "values and returns length");
    let returns_variance = population_variance(returns.iter().map(|&r| f64::from(r)));
    if returns_variance == 0.0 || returns_variance.is_nan() {
        return f32::NAN;
    }
    let residuals = returns
        .iter()
        .zip(values)
        .map(|(&r, &v)| f64::from(r) - f64::from(v));
    (1.0 - population_variance(residuals) / returns_variance) as f32
}

/// Two-pass population variance; NaN for no values.
fn population_variance(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let (count, sum) = values
        .clone()
        .fold((0usize, 0.0f64), |(n, s), x| (n + 1, s + x));
    if count == 0 {
        return f64::NAN;
    }
    let mean = sum / count as f64;
    values.map(|x| (x - mean).powi(2)).sum::<f64>() / count as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::golden::{extra, f32s, f64s, golden};
    use serde_json::Value;

    fn flags(value: &Value) -> Vec<bool> {
        f64s(value).into_iter().map(|x| x != 0.0).collect()
    }

    /// Relative tolerance with an absolute floor of the same size, for values near zero.
    fn assert_close(actual: &[f32], expected: &[f64], tol: f64, what: &str) {
        assert_eq!(actual.len(), expected.len(), "{what}: length");
        for (i, (&a, &e)) in actual.iter().zip(expected).enumerate() {
            let err = (f64::from(a) - e).abs();
            assert!(
                err <= tol * e.abs().max(1.0),
                "{what}[{i}]: got {a}, expected {e} (error {err:e})"
            );
        }
    }

    /// Our inputs from SB3's: `episode_starts[t + 1]` (or `last_done` for the last step) means
    /// step `t` terminated; the value after step `t` is `values[t + 1]` or `last_value`.
    fn ours_from_sb3(
        values: &[f32],
        episode_starts: &[bool],
        last_value: f32,
        last_done: bool,
    ) -> (Vec<f32>, Vec<bool>) {
        let n = values.len();
        let next_values = (0..n)
            .map(|t| if t + 1 < n { values[t + 1] } else { last_value })
            .collect();
        let terminated = (0..n)
            .map(|t| {
                if t + 1 < n {
                    episode_starts[t + 1]
                } else {
                    last_done
                }
            })
            .collect();
        (next_values, terminated)
    }

    /// GAE matches SB3 for every (γ, λ) in the golden file once its episode_starts/last_done
    /// inputs are converted to our per-step terminated flags and next values.
    #[test]
    fn gae_matches_golden() {
        let golden = golden();
        let block = &golden["gae"];
        let rewards = f32s(&block["rewards"]);
        let values = f32s(&block["values"]);
        let starts = flags(&block["episode_starts"]);
        let last_value = block["last_value"].as_f64().unwrap() as f32;
        let last_done = block["last_done"].as_f64().unwrap() != 0.0;
        let (next_values, terminated) = ours_from_sb3(&values, &starts, last_value, last_done);
        let truncated = vec![false; rewards.len()];

        let results = block["results"].as_object().unwrap();
        assert_eq!(results.len(), 3);
        for (key, expected) in results {
            let (gamma, lambda) = parse_gamma_lambda(key);
            let (advantages, returns) = gae(
                &rewards,
                &values,
                &next_values,
                &terminated,
                &truncated,
                gamma,
                lambda,
            );
            assert_close(
                &advantages,
                &f64s(&expected["advantages"]),
                1e-5,
                &format!("{key} advantages"),
            );
            assert_close(
                &returns,
                &f64s(&expected["returns"]),
                1e-5,
                &format!("{key} returns"),
            );
        }
    }

    fn parse_gamma_lambda(key: &str) -> (f32, f32) {
        let mut gamma = None;
        let mut lambda = None;
        for part in key.split(',') {
            let (name, value) = part.split_once('=').expect("name=value");
            let value: f32 = value.parse().expect("number");
            match name {
                "gamma" => gamma = Some(value),
                "lambda" => lambda = Some(value),
                other => panic!("unexpected key {other}"),
            }
        }
        (gamma.expect("gamma"), lambda.expect("lambda"))
    }

    /// A terminated step ignores the value after it; a truncated step bootstraps from it; both
    /// stop the λ-recursion, so the step before the boundary never sees the next episode.
    #[test]
    fn gae_terminated_does_not_bootstrap_truncated_does() {
        let rewards = [1.0, 1.0, 1.0];
        let values = [0.5, 0.5, 0.5];
        let (gamma, lambda) = (0.9, 0.8);
        let run = |next_after_first: f32, terminated: bool, truncated: bool| {
            gae(
                &rewards,
                &values,
                &[next_after_first, 0.5, 0.0],
                &[terminated, false, true],
                &[truncated, false, false],
                gamma,
                lambda,
            )
            .0
        };

        let terminated_low = run(-100.0, true, false);
        let terminated_high = run(100.0, true, false);
        assert_eq!(terminated_low, terminated_high);
        assert!((terminated_low[0] - (1.0 - 0.5)).abs() < 1e-6);

        let truncated_low = run(-100.0, false, true);
        let truncated_high = run(100.0, false, true);
        assert!((truncated_high[0] - (1.0 + 0.9 * 100.0 - 0.5)).abs() < 1e-4);
        assert!((truncated_low[0] - (1.0 - 0.9 * 100.0 - 0.5)).abs() < 1e-4);

        // Neither boundary lets the later steps' advantages flow back into step 0.
        let mut later_rewards = rewards;
        later_rewards[1] = 50.0;
        let terminated_other = gae(
            &later_rewards,
            &values,
            &[100.0, 0.5, 0.0],
            &[true, false, true],
            &[false, false, false],
            gamma,
            lambda,
        )
        .0;
        let truncated_other = gae(
            &later_rewards,
            &values,
            &[100.0, 0.5, 0.0],
            &[false, false, true],
            &[true, false, false],
            gamma,
            lambda,
        )
        .0;
        assert_eq!(terminated_other[0], terminated_high[0]);
        assert_eq!(truncated_other[0], truncated_high[0]);
    }

    /// Our truncation handling equals SB3's: bootstrapping through `next_values` on a truncated
    /// step gives the same advantages as folding `γ·V(final)` into the reward and marking the
    /// step terminated.
    #[test]
    fn gae_truncation_equals_sb3_reward_folding() {
        let rewards = [0.3, -0.2, 0.7, 0.1, -0.4];
        let values = [0.2, 0.4, -0.1, 0.3, 0.6];
        let final_value = 2.5;
        let last_value = -0.7;
        let gamma = 0.99;
        let next_values = [0.4, final_value, 0.3, 0.6, last_value];
        let ours = gae(
            &rewards,
            &values,
            &next_values,
            &[false; 5],
            &[false, true, false, false, false],
            gamma,
            0.95,
        );

        let mut folded = rewards;
        folded[1] += gamma * final_value;
        let sb3 = gae(
            &folded,
            &values,
            &next_values,
            &[false, true, false, false, false],
            &[false; 5],
            gamma,
            0.95,
        );
        for (a, b) in ours.0.iter().zip(&sb3.0) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    /// Rewards-to-go match the golden block (per episode, nothing bootstrapped): its episode
    /// ends as terminations, and a value of 0 after the batch's last step.
    #[test]
    fn rewards_to_go_matches_golden() {
        let golden = golden();
        let block = &golden["rewards_to_go"];
        let rewards = f32s(&block["rewards"]);
        let starts = flags(&block["episode_starts"]);
        let n = rewards.len();
        let terminated: Vec<bool> = (0..n).map(|t| t + 1 < n && starts[t + 1]).collect();
        let got = rewards_to_go(&rewards, &vec![0.0; n], &terminated, &vec![false; n], 0.99);
        assert_close(&got, &f64s(&block["rewards_to_go"]), 1e-5, "rewards_to_go");
    }

    /// Rewards-to-go bootstrap from the next state's value at a truncation and at the batch's
    /// end, and not at a termination: they match the NumPy reference's forward sums.
    #[test]
    fn rewards_to_go_bootstrap_matches_reference() {
        let extra = extra();
        let block = &extra["rewards_to_go_bootstrap"];
        let (advantages, returns) = rewards_to_go_advantages(
            &f32s(&block["rewards"]),
            &f32s(&block["values"]),
            &f32s(&block["next_values"]),
            &flags(&block["terminated"]),
            &flags(&block["truncated"]),
            block["gamma"].as_f64().unwrap() as f32,
        );
        assert_close(&returns, &f64s(&block["returns"]), 1e-5, "returns");
        assert_close(&advantages, &f64s(&block["advantages"]), 1e-5, "advantages");
    }

    /// Rewards-to-go are GAE's returns at λ = 1, whatever the episode boundaries: both end and
    /// bootstrap in the same places.
    #[test]
    fn rewards_to_go_is_gae_at_lambda_one() {
        let rewards = [0.3, -0.2, 0.7, 0.1, -0.4, 0.9, 0.2];
        let values = [0.2, 0.4, -0.1, 0.3, 0.6, -0.3, 0.5];
        let next_values = [0.4, 2.5, 0.3, 9.0, -0.3, 0.5, -0.7];
        let terminated = [false, false, false, true, false, false, false];
        let truncated = [false, true, false, false, false, false, false];
        let gamma = 0.95;
        let (gae_advantages, gae_returns) = gae(
            &rewards,
            &values,
            &next_values,
            &terminated,
            &truncated,
            gamma,
            1.0,
        );
        let (advantages, returns) = rewards_to_go_advantages(
            &rewards,
            &values,
            &next_values,
            &terminated,
            &truncated,
            gamma,
        );
        assert_close(
            &returns,
            &gae_returns
                .iter()
                .map(|&r| f64::from(r))
                .collect::<Vec<_>>(),
            1e-6,
            "returns",
        );
        assert_close(
            &advantages,
            &gae_advantages
                .iter()
                .map(|&a| f64::from(a))
                .collect::<Vec<_>>(),
            1e-6,
            "advantages",
        );
    }

    /// Rewards-to-go advantages are the returns minus the values, and the returns are the
    /// rewards-to-go themselves.
    #[test]
    fn rewards_to_go_advantages_subtract_values() {
        let rewards = [1.0, 2.0, 3.0];
        let values = [0.5, 0.25, -1.0];
        let next_values = [0.25, 7.0, 0.0];
        let terminated = [false, true, true];
        let (advantages, returns) = rewards_to_go_advantages(
            &rewards,
            &values,
            &next_values,
            &terminated,
            &[false; 3],
            0.5,
        );
        assert_eq!(returns, vec![2.0, 2.0, 3.0]);
        assert_eq!(advantages, vec![1.5, 1.75, 4.0]);
    }

    /// Both normalization variants of the golden file: SB3's (sample std + 1e-8) and the
    /// study's (population std + 1e-10).
    #[test]
    fn advantage_normalization_matches_golden() {
        let golden = golden();
        let block = &golden["ppo_losses"];
        let raw = f32s(&block["advantages"]);

        let mut sb3 = raw.clone();
        normalize_advantages(&mut sb3, AdvantageStd::Sample, 1e-8);
        assert_close(&sb3, &f64s(&block["adv_normalized_sb3"]), 1e-5, "sb3");

        let mut study = raw;
        normalize_advantages(&mut study, AdvantageStd::Population, 1e-10);
        assert_close(
            &study,
            &f64s(&block["adv_normalized_pop_1e-10"]),
            1e-5,
            "population",
        );
    }

    /// A single advantage is left as is instead of becoming NaN or 0.
    #[test]
    fn normalizing_one_advantage_leaves_it() {
        let mut one = [3.0f32];
        normalize_advantages(&mut one, AdvantageStd::Sample, 1e-8);
        assert_eq!(one, [3.0]);
    }

    /// Explained variance: 1 for a perfect value function, 0 for predicting the mean, negative
    /// when worse than the mean, NaN for constant returns.
    #[test]
    fn explained_variance_reference_points() {
        let returns = [1.0, 2.0, 3.0, 6.0];
        assert!((explained_variance(&returns, &returns) - 1.0).abs() < 1e-7);
        assert!(explained_variance(&[3.0; 4], &returns).abs() < 1e-7);
        assert!(explained_variance(&[6.0, 3.0, 2.0, 1.0], &returns) < 0.0);
        assert!(explained_variance(&[0.0; 3], &[2.0; 3]).is_nan());
    }
}
