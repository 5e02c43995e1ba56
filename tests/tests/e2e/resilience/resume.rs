//! The learner stopped (a signal, `--stop-after-iterations`) or killed, and resumed: the run
//! ends with the bits of an uninterrupted one.

use super::*;
use e2e::*;
use std::path::PathBuf;
use std::time::Duration;

/// With a fixed seed, N iterations straight and N/2, a checkpoint, `--resume` and N/2 more give
/// identical weights: the learner restores its whole state and each actor continues its episode
/// in progress (replayed from the checkpoint's snapshot) instead of starting a new one.
#[test]
fn stopped_halfway_and_resumed_matches_a_straight_run() {
    let straight = straight_run();
    let run_id = run_id("half");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let run_dir_s = run_dir.to_str().unwrap().to_owned();
    let mut args = learner_args(&run_id, &run_dir_s, RESUME_STEPS);
    args.extend(["--stop-after-iterations", "10"]);
    let first = run_learner(&args, Duration::from_secs(120));
    assert!(
        first.status.success(),
        "first half failed:\n{}",
        first.stderr
    );
    assert!(
        first.stderr.contains("stopping as asked"),
        "{}",
        first.stderr
    );
    assert_eq!(read_metrics(&run_dir).len(), 10);
    assert_no_leftovers(&run_id);

    let second = run_learner(
        &["--resume", &run_dir_s, "--progress", "never"],
        Duration::from_secs(120),
    );
    assert!(
        second.status.success(),
        "second half failed:\n{}",
        second.stderr
    );
    assert_eq!(
        second
            .stderr
            .matches("continuing the episode in progress")
            .count(),
        2,
        "{}",
        second.stderr
    );
    assert_eq!(read_metrics(&run_dir).len(), RESUME_ITERATIONS);
    assert_session_continued(&second.stderr, 10, RESUME_ITERATIONS as u64);
    assert_same_checkpoint(straight, &run_dir);
    assert_no_leftovers(&run_id);
}
/// A straight run and its twin stopped after `stop_after` iterations and resumed, both with the
/// extra flags `extra`; every step asserted to succeed.
struct ResumedPair {
    /// Holds both runs' directories; bound for as long as they are read.
    scratch: ScratchDir,
    straight_dir: PathBuf,
    run_dir: PathBuf,
    run_id: String,
    second: Finished,
}
fn straight_and_resumed(
    label: &str,
    extra: &[&str],
    stop_after: &str,
    straight_limit_s: u64,
) -> ResumedPair {
    let dir = scratch_dir();
    let straight_dir = dir.join("straight");
    let straight_id = run_id(&format!("{label}-straight"));
    let mut args = learner_args(&straight_id, straight_dir.to_str().unwrap(), RESUME_STEPS);
    args.extend(extra);
    let straight = run_learner(&args, Duration::from_secs(straight_limit_s));
    assert!(straight.status.success(), "{}", straight.stderr);

    let run_dir = dir.join("run");
    let run_dir_s = run_dir.to_str().unwrap().to_owned();
    let run_id = run_id(&format!("{label}-half"));
    let mut args = learner_args(&run_id, &run_dir_s, RESUME_STEPS);
    args.extend(extra);
    args.extend(["--stop-after-iterations", stop_after]);
    let first = run_learner(&args, Duration::from_secs(120));
    assert!(first.status.success(), "{}", first.stderr);
    let second = run_learner(
        &["--resume", &run_dir_s, "--progress", "never"],
        Duration::from_secs(120),
    );
    assert!(second.status.success(), "{}", second.stderr);
    let stopped_at = stop_after.parse().unwrap();
    assert_session_continued(&second.stderr, stopped_at, RESUME_ITERATIONS as u64);
    ResumedPair {
        scratch: dir,
        straight_dir,
        run_dir,
        run_id,
        second,
    }
}
/// A TRPO run resumes exactly too: N iterations straight and N/2, `--resume` and N/2 more give
/// identical weights (the policy has no Adam moments to carry, the value network's are restored).
#[test]
fn trpo_stopped_halfway_and_resumed_matches_a_straight_run() {
    let ResumedPair {
        scratch: _scratch,
        straight_dir,
        run_dir,
        run_id,
        ..
    } = straight_and_resumed("trpo", &["--objective", "trpo"], "10", 180);
    let metrics = read_metrics(&run_dir);
    assert_eq!(metrics.len(), RESUME_ITERATIONS);
    // Every policy step and value fit of the resumed run is the straight run's.
    let steps = |metrics: &[serde_json::Value]| -> Vec<[serde_json::Value; 3]> {
        metrics
            .iter()
            .map(|m| {
                [
                    "losses/surrogate_improvement",
                    "losses/trpo_backtracks",
                    "losses/value_loss",
                ]
                .map(|name| m[name].clone())
            })
            .collect()
    };
    assert!(metrics.iter().all(|m| m["losses/trpo_rejected"].is_u64()));
    assert_eq!(steps(&metrics), steps(&read_metrics(&straight_dir)));
    assert_same_checkpoint(&straight_dir, &run_dir);
    assert_no_leftovers(&run_id);
}
/// A run with the adaptive KL penalty resumes exactly: its β, adapted every iteration, is part
/// of what the checkpoint carries, so the resumed run's penalties and final state are the
/// straight run's.
#[test]
fn kl_penalty_stopped_halfway_and_resumed_matches_a_straight_run() {
    let ResumedPair {
        scratch: _scratch,
        straight_dir,
        run_dir,
        run_id,
        ..
    } = straight_and_resumed("klpen", &["--objective", "kl-penalty"], "10", 180);
    let betas = |metrics: Vec<serde_json::Value>| -> Vec<serde_json::Value> {
        metrics
            .iter()
            .map(|m| m["losses/kl_beta"].clone())
            .collect()
    };
    let straight_betas = betas(read_metrics(&straight_dir));
    assert!(
        straight_betas.windows(2).any(|pair| pair[0] != pair[1]),
        "β never adapted, so the test would not tell: {straight_betas:?}"
    );
    assert_eq!(betas(read_metrics(&run_dir)), straight_betas);
    assert_same_checkpoint(&straight_dir, &run_dir);
    assert_no_leftovers(&run_id);
}
/// SIGTERM on the learner: it writes a checkpoint, stops every actor, removes the run's
/// shared memory and exits 0 before the budget is spent.
#[test]
fn sigterm_checkpoints_and_cleans_up() {
    stop_by_signal_checkpoints_and_cleans_up(Signal::SIGTERM);
}
/// SIGINT (Ctrl-C) does the same as SIGTERM.
#[test]
fn sigint_checkpoints_and_cleans_up() {
    stop_by_signal_checkpoints_and_cleans_up(Signal::SIGINT);
}
fn stop_by_signal_checkpoints_and_cleans_up(signal_number: Signal) {
    let run_id = run_id(&format!("signal{}", signal_number as i32));
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let args = learner_args(&run_id, run_dir.to_str().unwrap(), "10000000");
    let (child, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "iteration=1 ", Duration::from_secs(60));
    signal(child.id(), signal_number);
    let finished = wait_with_timeout(child, Duration::from_secs(60), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished.stderr.contains("interrupted=true"),
        "{}",
        finished.stderr
    );
    assert!(run_dir.join("checkpoint.safetensors").exists());
    assert!(last_metrics(&run_dir)["global_step"].as_u64().unwrap() < 10_000_000);
    assert_no_leftovers(&run_id);
}
/// With E environments per actor, every environment's episode survives a stop and resume: the
/// resumed run ends bit-identical to a straight one (each actor hands back E episodes, more
/// than one control message of the initial size holds for a long Ant episode).
#[test]
fn environments_per_actor_resume_exactly() {
    let ResumedPair {
        scratch: _scratch,
        straight_dir,
        run_dir,
        run_id,
        second,
    } = straight_and_resumed("lanes", &["--envs-per-actor", "4"], "7", 120);
    let continued = second
        .stderr
        .lines()
        .filter(|l| l.contains("continuing the episode in progress"))
        .collect::<Vec<_>>();
    assert_eq!(continued.len(), 2, "{}", second.stderr);
    assert!(
        continued.iter().all(|l| l.matches(',').count() == 3),
        "four environments per actor: {continued:?}"
    );
    assert_same_checkpoint(&straight_dir, &run_dir);
    assert_no_leftovers(&run_id);
}
/// `--auto-resume`, as the service units start the learner: the same command starts the run
/// when its directory holds no checkpoint and continues it when it does, with the result of an
/// uninterrupted run.
#[test]
fn auto_resume_starts_then_continues_the_run() {
    let straight = straight_run();
    let run_id = run_id("auto");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let run_dir_s = run_dir.to_str().unwrap().to_owned();
    let mut args = learner_args(&run_id, &run_dir_s, RESUME_STEPS);
    args.push("--auto-resume");
    let mut first_args = args.clone();
    first_args.extend(["--stop-after-iterations", "7"]);
    let first = run_learner(&first_args, Duration::from_secs(120));
    assert!(
        first.status.success(),
        "first session failed:\n{}",
        first.stderr
    );
    assert!(!first.stderr.contains("resuming"), "{}", first.stderr);
    assert_eq!(read_metrics(&run_dir).len(), 7);

    let second = run_learner(&args, Duration::from_secs(120));
    assert!(
        second.status.success(),
        "second session failed:\n{}",
        second.stderr
    );
    assert!(
        second.stderr.contains("resuming from the checkpoint"),
        "{}",
        second.stderr
    );
    assert_eq!(read_metrics(&run_dir).len(), RESUME_ITERATIONS);
    assert_session_continued(&second.stderr, 7, RESUME_ITERATIONS as u64);
    assert_same_checkpoint(straight, &run_dir);
    assert_no_leftovers(&run_id);
}
/// SIGKILL on the learner, then `learner --resume RUN_DIR`: the run continues from its last
/// checkpoint (iteration, step count, version) and finishes its budget with the weights of an
/// uninterrupted run; the killed run's actors exit by themselves and nothing of the run is left.
#[test]
fn learner_killed_then_resumed_finishes() {
    let run_id = run_id("resume");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let run_dir_s = run_dir.to_str().unwrap().to_owned();
    let straight = straight_run();
    let mut args = learner_args(&run_id, &run_dir_s, RESUME_STEPS);
    args.extend(["--checkpoint-every", "2"]);
    let (child, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "iteration=5 ", Duration::from_secs(90));
    signal(child.id(), Signal::SIGKILL);
    let killed = wait_with_timeout(child, Duration::from_secs(30), &out, &err);
    assert!(!killed.status.success());
    let before = read_metrics(&run_dir).len();
    assert!(
        (6..RESUME_ITERATIONS).contains(&before),
        "{before} iterations before the kill"
    );

    let (child, out, err) = spawn_logged(
        &learner_bin(),
        &["--resume", &run_dir_s, "--progress", "never"],
        &dir,
        "resumed",
    );
    let resumed = wait_with_timeout(child, Duration::from_secs(180), &out, &err);
    assert!(
        resumed.status.success(),
        "resume failed:\n{}",
        resumed.stderr
    );
    assert!(
        resumed.stderr.contains("resuming from the checkpoint"),
        "{}",
        resumed.stderr
    );
    let metrics = read_metrics(&run_dir);
    let last = metrics.last().unwrap();
    assert_eq!(last["global_step"], RESUME_STEPS.parse::<u64>().unwrap());
    assert_eq!(last["iteration"], RESUME_ITERATIONS as u64 - 1);
    // Every iteration index up to the end appears, the ones after the checkpoint twice at most.
    for i in 0..RESUME_ITERATIONS as u64 {
        assert!(
            metrics.iter().any(|m| m["iteration"] == i),
            "iteration {i} missing"
        );
    }
    // Resumed from the last complete checkpoint, wherever the kill fell: the same result.
    let from = resumed_at(&resumed.stderr);
    assert!(from > 0, "{}", resumed.stderr);
    assert_session_continued(&resumed.stderr, from, RESUME_ITERATIONS as u64);
    assert_same_checkpoint(straight, &run_dir);
    assert_no_leftovers(&run_id);
}
