//! Spawned actors that crash, hang or keep dying: replaced, or the run ends with a clear error.

use super::*;
use e2e::*;
use std::time::{Duration, Instant};

/// SIGKILL on an actor while it is collecting: the run still completes its step budget, the
/// replacement is a new process, and every iteration trained on exactly one complete batch per
/// actor, none of them from the killed process after its death.
#[test]
fn actor_killed_mid_rollout_is_replaced() {
    let metrics = actor_killed_mid_rollout(&[]);
    assert!(metrics.iter().all(|m| m["system/policy_lag"] == 0.0));
}
/// The same with pipelined collection and four environments per actor: the replacement is
/// handed the batch in flight, and no iteration trains on a partial or stale set.
#[test]
fn actor_killed_mid_rollout_is_replaced_when_pipelined() {
    let metrics = actor_killed_mid_rollout(&["--policy-lag", "1", "--envs-per-actor", "4"]);
    let lags: Vec<f64> = metrics
        .iter()
        .map(|m| m["system/policy_lag"].as_f64().unwrap())
        .collect();
    assert_eq!(lags[0], 0.0, "the first batch is collected with θ_0 itself");
    assert!(lags[1..].iter().all(|&lag| lag == 1.0), "{lags:?}");
}
/// Kill actor 1 while it collects; returns the run's metrics after checking the replacement.
fn actor_killed_mid_rollout(extra: &[&str]) -> Vec<serde_json::Value> {
    let run_id = run_id("kill");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "204800");
    args.extend(extra);
    let (child, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "iteration=3 ", Duration::from_secs(60));
    let victim = actor_pid(&run_id, 1).expect("actor 1 runs");
    // Mid-rollout: the actor only uses the CPU while it collects; it sleeps while it waits.
    let start = Instant::now();
    while process_state(victim) != Some('R') {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "actor 1 never seen collecting"
        );
        std::hint::spin_loop();
    }
    signal(victim, Signal::SIGKILL);
    let finished = wait_with_timeout(child, Duration::from_secs(180), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished
            .stderr
            .contains("replacement actor spawned actor=1"),
        "{}",
        finished.stderr
    );

    let metrics = read_metrics(&run_dir);
    let last = metrics.last().unwrap();
    assert_eq!(last["global_step"], 204800, "the budget was not completed");
    assert!(last["system/actor_restarts"].as_u64().unwrap() >= 1);
    assert_eq!(
        last["system/batches_consumed"].as_u64().unwrap(),
        2 * metrics.len() as u64
    );
    let pids: Vec<Vec<u64>> = metrics
        .iter()
        .map(|m| {
            m["system/actor_pids"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p.as_u64().unwrap())
                .collect()
        })
        .collect();
    assert!(
        pids.iter().all(|p| p.len() == 2),
        "an iteration trained on a partial set of batches"
    );
    let first_after_kill = pids
        .iter()
        .position(|p| p[1] != u64::from(victim))
        .expect("a replacement delivered");
    assert!(
        pids[first_after_kill..]
            .iter()
            .all(|p| p[1] != u64::from(victim)),
        "a batch of the killed process came after its replacement"
    );
    assert!(
        pids.last().unwrap()[1] != u64::from(victim),
        "the replacement is a new process"
    );
    assert_no_leftovers(&run_id);
    metrics
}
/// A stopped (SIGSTOP) actor is detected by the batch deadline, killed and replaced.
#[test]
fn hung_actor_is_replaced() {
    let run_id = run_id("hung");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "204800");
    args.extend(["--batch-timeout-s", "2"]);
    let (child, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "iteration=2 ", Duration::from_secs(60));
    let victim = actor_pid(&run_id, 0).expect("actor 0 runs");
    signal(victim, Signal::SIGSTOP);
    let finished = wait_with_timeout(child, Duration::from_secs(180), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished.stderr.contains("killing the actor as hung"),
        "{}",
        finished.stderr
    );
    assert_eq!(last_metrics(&run_dir)["global_step"], 204800);
    assert_no_leftovers(&run_id);
}
/// An actor that keeps dying ends the run with a clear error once it has restarted
/// `--max-actor-restarts` times within the window: exactly that many replacements are started,
/// each after its backoff, and the metrics count them.
#[test]
fn restart_budget_ends_the_run() {
    let run_id = run_id("budget");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "10000000");
    args.extend([
        "--max-actor-restarts",
        "2",
        "--actor-restart-backoff-s",
        "0.2",
    ]);
    let (child, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "iteration=1 ", Duration::from_secs(60));
    let start = Instant::now();
    let status = loop {
        if let Some(pid) = actor_pid(&run_id, 1) {
            // Already gone if it just exited: fine, the loop looks again.
            try_signal(pid, Signal::SIGKILL);
        }
        let text = std::fs::read_to_string(&err).unwrap_or_default();
        if text.contains("cannot be replaced") {
            break wait_with_timeout(child, Duration::from_secs(60), &out, &err);
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "restart budget never ran out:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(!status.status.success());
    assert!(
        status
            .stderr
            .contains("already restarted 2 times within the last 3600 s"),
        "{}",
        status.stderr
    );
    let spawned = status.stderr.matches("replacement actor spawned").count();
    assert_eq!(spawned, 2, "{}", status.stderr);
    // The waits double: 0.2 s before the first replacement, 0.4 s before the second.
    assert!(
        status
            .stderr
            .contains("replacing actor 1 in 0.2 s (restart 1 of at most 2 within 3600 s)"),
        "{}",
        status.stderr
    );
    assert!(
        status
            .stderr
            .contains("replacing actor 1 in 0.4 s (restart 2 of at most 2 within 3600 s)"),
        "{}",
        status.stderr
    );
    let restarts = last_metrics(&run_dir)["system/actor_restarts"]
        .as_u64()
        .unwrap();
    assert!(restarts <= 2, "the metrics count {restarts} restarts");
    assert!(!status.stderr.contains("panicked"));
    assert_no_leftovers(&run_id);
}

/// Restarts older than the window no longer count: with one restart allowed per 2 s, an actor
/// killed three times 3 s apart is replaced each time and the run finishes, its metrics counting
/// the three restarts.
#[test]
fn restarts_spread_over_windows_do_not_end_the_run() {
    let run_id = run_id("rate");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "1000000");
    args.extend([
        "--max-actor-restarts",
        "1",
        "--actor-restart-window-s",
        "2",
        "--actor-restart-backoff-s",
        "0",
    ]);
    let (child, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "iteration=1 ", Duration::from_secs(60));
    for kill in 1..=3 {
        let pid = loop {
            if let Some(pid) = actor_pid(&run_id, 1) {
                break pid;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        try_signal(pid, Signal::SIGKILL);
        let start = Instant::now();
        loop {
            let text = std::fs::read_to_string(&err).unwrap_or_default();
            if text.matches("replacement actor spawned").count() >= kill {
                assert!(
                    text.contains("replacing actor 1 in 0.0 s (restart 1 of at most 1 within 2 s)"),
                    "{text}"
                );
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "kill {kill} was not replaced:\n{text}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_secs(3));
    }
    // A hang guard, not a timing: 1M steps take 20 s on an idle 2-core machine, minutes on a
    // loaded one.
    let finished = wait_with_timeout(child, Duration::from_secs(600), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert_eq!(
        finished.stderr.matches("replacement actor spawned").count(),
        3,
        "{}",
        finished.stderr
    );
    assert_eq!(last_metrics(&run_dir)["system/actor_restarts"], 3);
    assert_no_leftovers(&run_id);
}
