//! Training end to end.

use e2e::*;
use std::time::Duration;

/// `learner --actors 2` with real actor processes learns the swing-up: the mean return of the
/// last iterations rises far above a random policy's (about −900), and nothing of the run
/// (processes, shared memory) remains afterwards.
#[test]
fn pendulum_learns_over_shared_memory() {
    let run_id = run_id("learn");
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let output = run_learner(
        &[
            "--actors",
            "2",
            "--env",
            "pendulum-swingup",
            "--seed",
            "1",
            "--total-steps",
            "200000",
            "--run-id",
            &run_id,
            "--run-dir",
            run_dir.to_str().unwrap(),
        ],
        Duration::from_secs(600),
    );
    let stderr = &output.stderr;
    assert!(output.status.success(), "learner failed:\n{stderr}");
    let metrics = read_metrics(&run_dir);
    assert!(
        metrics.len() >= 90,
        "expected ~97 iterations, got {}",
        metrics.len()
    );
    assert_swingup_learned(&metrics, -500.0, 200.0);
    assert!(run_dir.join("checkpoint.safetensors").exists());
    assert!(run_dir.join("config.toml").exists());
    // Both actors were separate processes that connected over iceoryx2.
    assert_eq!(stderr.matches("actor admitted").count(), 2, "{stderr}");
    assert_no_leftovers(&run_id);
}

/// `--objective trpo` (the study's Algorithm 1 on the same actors, batches and normalizers)
/// learns the swing-up in 98 iterations (200k env steps, about 5 s): the mean return of the last
/// ten iterations is far above a random policy's (about −900); every iteration reports its line
/// search, and the steps it takes stay within 1.5·δ.
#[test]
fn pendulum_learns_with_trpo() {
    let (run_id, metrics) = train_two_actors(
        "trpo",
        "pendulum-swingup",
        200_000,
        &["--objective", "trpo"],
    );
    assert_eq!(metrics.len(), 98);
    for m in &metrics {
        let kl = m["losses/approx_kl"].as_f64().unwrap();
        assert!((0.0..=0.015).contains(&kl), "{m}");
        assert!(m["losses/trpo_backtracks"].as_u64().is_some(), "{m}");
        assert!(m["losses/surrogate_improvement"].as_f64().is_some(), "{m}");
    }
    let rejected: u64 = metrics
        .iter()
        .map(|m| m["losses/trpo_rejected"].as_u64().unwrap())
        .sum();
    assert!(rejected < 10, "{rejected} iterations kept θ_old");
    assert_swingup_learned(&metrics, -300.0, 300.0);
    assert_no_leftovers(&run_id);
}

/// gSDE (`--use-sde`, a noise matrix per actor environment drawn every 4 steps, the learner's
/// state-dependent Gaussian) with ReLU layers learns the swing-up over shared memory: from a
/// random policy's return (about −900) to the last ten iterations' mean above −400 within 300k
/// env steps, and the noise's log σ trains (the entropy moves).
#[test]
fn pendulum_learns_with_gsde() {
    let gsde = [
        "--use-sde",
        "--sde-sample-freq",
        "4",
        "--init-log-std",
        "-2",
        "--activation",
        "relu",
    ];
    let (run_id, metrics) = train_two_actors("gsde", "pendulum-swingup", 300_000, &gsde);
    let entropy = |m: &serde_json::Value| m["losses/entropy"].as_f64().unwrap();
    let (first, last) = (entropy(&metrics[0]), entropy(&metrics[metrics.len() - 1]));
    assert!((first - last).abs() > 0.1, "entropy {first} -> {last}");
    assert_swingup_learned(&metrics, -400.0, 300.0);
    assert_no_leftovers(&run_id);
}

/// Trains `env` with 2 actors, seed 1, for `iterations` of 2048 env steps, and checks that the
/// mean return of the last ten iterations is above `floor` and above the first five's by 150,
/// and that nothing of the run remains.
fn assert_walker_learns(env: &str, iterations: u64, floor: f64, random: &str) {
    let (run_id, metrics) = train_two_actors(env, env, iterations * 2048, &[]);
    assert_eq!(metrics.len() as u64, iterations);
    let first = mean_recent_return(&metrics[..5], 5).expect("early episodes finished");
    let last = mean_recent_return(&metrics, 10).expect("episodes finished");
    assert!(
        last > floor,
        "{env}: mean return of the last iterations is {last:.1} (first {first:.1}); random actions get {random}"
    );
    assert!(
        last > first + 150.0,
        "{env}: return did not improve: {first:.1} -> {last:.1}"
    );
    assert_no_leftovers(&run_id);
}

/// `learner --actors 2 --env ant` learns: after 60 iterations (123k env steps) the mean return
/// of the last ten is far above a uniformly random policy's (about 380 in this environment, as
/// in PyBullet) and above where it started.
#[test]
fn ant_learns_over_shared_memory() {
    assert_walker_learns("ant", 60, 550.0, "about 380");
}

/// `learner --actors 2 --env hopper` learns: after 30 iterations (61k env steps) the mean return
/// of the last ten is far above a uniformly random policy's (about 20 in this environment, as in
/// PyBullet: it falls within a dozen steps) and above where it started.
#[test]
fn hopper_learns_over_shared_memory() {
    assert_walker_learns("hopper", 30, 200.0, "about 20");
}

/// `learner --actors 2 --env inverted-pendulum` learns to balance: its first iterations' episodes
/// end early (a random policy's last about 29 steps, as in PyBullet), and after 20 iterations
/// (41k env steps) the deterministic policy's final evaluation holds the pole for at least 500
/// of the 1000 steps in every one of its 10 episodes.
#[test]
fn inverted_pendulum_learns_to_balance() {
    let (run_id, metrics) = train_two_actors(
        "balance",
        "inverted-pendulum",
        40_960,
        &["--eval-every", "40960"],
    );
    assert_eq!(metrics.len(), 20);
    let first = mean_recent_return(&metrics[..2], 2).expect("early episodes ended");
    assert!(
        first < 200.0,
        "the untrained policy already balances: {first:.1}"
    );
    let returns = final_evaluation(&metrics);
    for r in &returns {
        assert!(*r >= 500.0, "an evaluation episode scored {r}: {returns:?}");
    }
    assert_no_leftovers(&run_id);
}

/// `learner --actors 2 --env inverted-double-pendulum` learns to hold both poles up: its first
/// iterations' episodes end within about 35 steps (a random policy's 291 return, as in
/// PyBullet), and after 30 iterations (61k env steps) every one of the deterministic policy's 10
/// final evaluation episodes scores at least 900, three times a random policy's.
#[test]
fn inverted_double_pendulum_learns_to_balance() {
    let (run_id, metrics) = train_two_actors(
        "double",
        "inverted-double-pendulum",
        61_440,
        &["--eval-every", "61440"],
    );
    assert_eq!(metrics.len(), 30);
    let first = mean_recent_return(&metrics[..2], 2).expect("early episodes ended");
    assert!(
        first < 500.0,
        "the untrained policy already balances: {first:.1}"
    );
    let returns = final_evaluation(&metrics);
    for r in &returns {
        assert!(*r >= 900.0, "an evaluation episode scored {r}: {returns:?}");
    }
    assert_no_leftovers(&run_id);
}

/// `learner --actors 2 --env reacher` learns to reach: its first iterations' 150-step episodes
/// score about what a random policy does (−9.6, as in PyBullet), and after 60 iterations (123k
/// env steps, about 2 s) the deterministic policy's 10 final evaluation episodes average at
/// least 5, 15 above a random policy.
#[test]
fn reacher_learns_to_reach() {
    const STEPS: u64 = 60 * 2048;
    let (run_id, metrics) = train_two_actors(
        "reacher",
        "reacher",
        STEPS,
        &["--eval-every", &STEPS.to_string()],
    );
    assert_eq!(metrics.len(), 60);
    let first = mean_recent_return(&metrics[..2], 2).expect("early episodes ended");
    assert!(
        first < -5.0,
        "the untrained policy already reaches: {first:.1}"
    );
    let returns = final_evaluation(&metrics);
    let mean = returns.iter().sum::<f64>() / returns.len() as f64;
    assert!(
        mean >= 5.0,
        "the evaluation episodes average {mean:.1}: {returns:?}"
    );
    assert_no_leftovers(&run_id);
}

/// The returns of the 10 episodes the last iteration's evaluation ran.
fn final_evaluation(metrics: &[serde_json::Value]) -> Vec<f64> {
    let last = metrics.last().expect("the run logged iterations");
    let returns: Vec<f64> = last["eval/episodic_returns"]
        .as_array()
        .unwrap_or_else(|| panic!("no final evaluation: {last}"))
        .iter()
        .map(|r| r.as_f64().expect("a return is a number"))
        .collect();
    assert_eq!(returns.len(), 10, "{last}");
    returns
}

/// Trains `env` with 2 actors, seed 1, for `steps` env steps with `extra` flags, in a run
/// directory of its own under a run id named after `test`; the run must succeed. Returns its
/// run id and metrics.
fn train_two_actors(
    test: &str,
    env: &str,
    steps: u64,
    extra: &[&str],
) -> (String, Vec<serde_json::Value>) {
    let run_id = run_id(test);
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let steps = steps.to_string();
    let mut args = vec![
        "--actors",
        "2",
        "--env",
        env,
        "--seed",
        "1",
        "--total-steps",
        &steps,
        "--run-id",
        &run_id,
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--progress",
        "never",
    ];
    args.extend_from_slice(extra);
    let output = run_learner(&args, Duration::from_secs(900));
    assert!(
        output.status.success(),
        "learner failed:\n{}",
        output.stderr
    );
    let metrics = read_metrics(&run_dir);
    (run_id, metrics)
}
