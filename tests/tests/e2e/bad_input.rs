//! Bad input ends with a message naming the problem and a non-zero exit, never a panic.

use e2e::*;
use std::time::Duration;

fn assert_rejected(args: &[&str], expected: &str) {
    let output = run_learner(args, Duration::from_secs(30));
    let stderr = &output.stderr;
    assert!(!output.status.success(), "{args:?} was accepted:\n{stderr}");
    assert!(
        stderr.contains(expected),
        "{args:?}: expected {expected:?} in:\n{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{args:?} panicked:\n{stderr}");
}

/// An unknown environment is refused, listing the allowed ones.
#[test]
fn unknown_env() {
    assert_rejected(&["--env", "cartpole"], "pendulum-swingup");
}

/// Zero actors is refused, naming the field.
#[test]
fn zero_actors() {
    assert_rejected(&["--actors", "0"], "actors");
}

/// A negative learning rate is refused, naming the field.
#[test]
fn negative_learning_rate() {
    assert_rejected(&["--learning-rate", "-0.1"], "learning_rate");
}

/// A minibatch larger than N·T is refused.
#[test]
fn minibatch_larger_than_batch() {
    assert_rejected(&["--minibatch-size", "4096"], "minibatch_size");
}

/// A config file with an unknown key is refused, naming the key.
#[test]
fn unknown_config_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[ppo]\nlearning_rat = 0.1\n").unwrap();
    assert_rejected(&["--config", path.to_str().unwrap()], "learning_rat");
}

/// A run directory that cannot be created is refused before any actor starts.
#[test]
fn unwritable_run_dir() {
    let run_id = run_id("unwritable");
    assert_rejected(
        &[
            "--run-dir",
            "/proc/forbidden/run",
            "--run-id",
            &run_id,
            "--total-steps",
            "2048",
        ],
        "/proc/forbidden/run",
    );
    assert_no_leftovers(&run_id);
}

/// T = 0 is refused, naming the field.
#[test]
fn zero_steps_per_actor() {
    assert_rejected(&["--steps-per-actor", "0"], "steps_per_actor");
}

/// Malformed TOML is refused with the file and the line.
#[test]
fn malformed_toml() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[ppo]\nlearning_rate = = 3\n").unwrap();
    assert_rejected(&["--config", path.to_str().unwrap()], "line 2");
}

/// γ outside (0, 1] is refused.
#[test]
fn gamma_out_of_range() {
    assert_rejected(&["--gamma", "1.5"], "gamma");
}

/// λ outside [0, 1] is refused.
#[test]
fn gae_lambda_out_of_range() {
    assert_rejected(&["--gae-lambda", "2"], "gae_lambda");
}

/// A clip range of 0 is refused.
#[test]
fn zero_clip() {
    assert_rejected(&["--clip", "0"], "clip");
}

/// Zero epochs is refused.
#[test]
fn zero_epochs() {
    assert_rejected(&["--epochs", "0"], "epochs");
}

/// A hidden layer of size 0 is refused.
#[test]
fn zero_hidden_size() {
    assert_rejected(&["--hidden-sizes", "0,64"], "hidden_sizes");
}

/// More actors than the protocol can address is refused.
#[test]
fn too_many_actors() {
    assert_rejected(&["--actors", "65"], "system.actors");
}

/// Both an initial action variance and an initial log-std is a conflict.
#[test]
fn conflicting_initial_std() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("both.toml");
    std::fs::write(
        &path,
        "[ppo]\ninit_action_variance = 0.5\ninit_log_std = 0.0\n",
    )
    .unwrap();
    assert_rejected(&["--config", path.to_str().unwrap()], "init_log_std");
}

/// A value that is not a number is refused by the parser, naming the flag.
#[test]
fn non_numeric_seed() {
    assert_rejected(&["--seed", "abc"], "--seed");
}

/// A run id that is unsafe in file names is refused before anything starts.
#[test]
fn bad_run_id() {
    assert_rejected(&["--run-id", "a/b", "--total-steps", "2048"], "run_id");
}

/// Resuming from a directory without a checkpoint names the missing file.
#[test]
fn resume_without_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    std::fs::write(
        run_dir.join("config.toml"),
        format!(
            "[run]\nrun_id = \"{}\"\ntotal_steps = 4096\n",
            run_id("nockpt")
        ),
    )
    .unwrap();
    assert_rejected(
        &["--resume", run_dir.to_str().unwrap()],
        "checkpoint.safetensors",
    );
}

/// Resuming from a directory that does not exist names its config file.
#[test]
fn resume_missing_run_dir() {
    assert_rejected(
        &["--resume", "/nonexistent/run"],
        "/nonexistent/run/config.toml",
    );
}

/// A truncated checkpoint is refused as invalid, and left as it was (nothing overwritten).
#[test]
fn resume_from_truncated_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let run = run_id("trunc");
    let output = run_learner(
        &[
            "--total-steps",
            "4096",
            "--run-id",
            &run,
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--progress",
            "never",
        ],
        Duration::from_secs(120),
    );
    assert!(output.status.success(), "{}", output.stderr);
    let checkpoint = run_dir.join("checkpoint.safetensors");
    let bytes = std::fs::read(&checkpoint).unwrap();
    std::fs::write(&checkpoint, &bytes[..bytes.len() / 2]).unwrap();
    assert_rejected(&["--resume", run_dir.to_str().unwrap()], "checkpoint");
    assert_eq!(
        std::fs::read(&checkpoint).unwrap().len(),
        bytes.len() / 2,
        "the checkpoint was touched"
    );
    assert_no_leftovers(&run);
}

fn assert_actor_rejected(args: &[&str], expected: &str) {
    let dir = scratch_dir();
    let (child, out, err) = spawn_logged(&actor_bin(), args, &dir, "actor");
    let output = wait_with_timeout(child, Duration::from_secs(30), &out, &err);
    assert!(
        !output.status.success(),
        "{args:?} was accepted:\n{}",
        output.stderr
    );
    assert!(
        output.stderr.contains(expected),
        "{args:?}: expected {expected:?} in:\n{}",
        output.stderr
    );
    assert!(
        !output.stderr.contains("panicked"),
        "{args:?} panicked:\n{}",
        output.stderr
    );
}

/// Starting a new run in a directory that holds another run's checkpoint is refused, naming
/// both ways on, and the checkpoint is left as it was.
#[test]
fn fresh_run_over_an_existing_checkpoint() {
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let run_id = run_id("exists");
    let args = [
        "--actors",
        "1",
        "--env",
        "pendulum-swingup",
        "--total-steps",
        "2048",
        "--run-id",
        &run_id,
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--progress",
        "never",
    ];
    let first = run_learner(&args, Duration::from_secs(60));
    assert!(first.status.success(), "{}", first.stderr);
    let checkpoint = run_dir.join("checkpoint.safetensors");
    let before = std::fs::read(&checkpoint).unwrap();
    assert_rejected(
        &args,
        "already holds a checkpoint: continue that run with `--resume",
    );
    assert_eq!(std::fs::read(&checkpoint).unwrap(), before);
    assert_no_leftovers(&run_id);
}

/// `--auto-resume` with a fresh, generated run id has no run to look for: refused.
#[test]
fn auto_resume_without_run_dir() {
    assert_rejected(
        &["--auto-resume"],
        "--auto-resume needs a fixed run directory: give --run-dir or --run-id",
    );
}

/// A session length of zero iterations is refused, naming the flag.
#[test]
fn stop_after_zero_iterations() {
    assert_rejected(&["--stop-after-iterations", "0"], "--stop-after-iterations");
}

/// An actor with an unknown environment is refused, listing the allowed ones.
#[test]
fn actor_unknown_env() {
    assert_actor_rejected(
        &["--run-id", "x", "--actor-id", "0", "--env", "humanoid"],
        "pendulum-swingup",
    );
}

/// `actor bench` with a malformed spec is refused with the reason, exit 2, and measures nothing.
#[test]
fn actor_bench_malformed_spec() {
    assert_actor_rejected(
        &["bench", "--spec", "{\"seed\": 1}"],
        "not a valid bench spec",
    );
    assert_actor_rejected(&["bench"], "--spec");
}

/// An actor whose learner never appears gives up after its connect timeout, naming the service.
#[test]
fn actor_without_learner_times_out() {
    let run = run_id("nolearner");
    assert_actor_rejected(
        &[
            "--run-id",
            &run,
            "--actor-id",
            "0",
            "--env",
            "pendulum-swingup",
            "--connect-timeout-s",
            "0.5",
        ],
        "rollouts",
    );
    assert_no_leftovers(&run);
}

/// An actor built for another environment (another observation dimension) than the run's is
/// refused by the learner and exits with an error naming the mismatch; the run goes on with
/// the right actors.
#[test]
fn actor_for_another_observation_dimension() {
    let run = run_id("wrongdim");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let args = [
        "--actors",
        "1",
        "--external",
        "--total-steps",
        "4096",
        "--run-id",
        &run,
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--progress",
        "never",
    ];
    let (learner, l_out, l_err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    let (wrong, w_out, w_err) = spawn_logged(
        &actor_bin(),
        &[
            "--run-id",
            &run,
            "--actor-id",
            "0",
            "--env",
            "ant",
            "--connect-timeout-s",
            "60",
        ],
        &dir,
        "wrong",
    );
    let wrong = wait_with_timeout(wrong, Duration::from_secs(60), &w_out, &w_err);
    assert!(
        !wrong.status.success(),
        "the ant actor was accepted:\n{}",
        wrong.stderr
    );
    assert!(
        wrong.stderr.contains("environment mismatch"),
        "{}",
        wrong.stderr
    );
    let (beyond, b_out, b_err) = spawn_logged(
        &actor_bin(),
        &[
            "--run-id",
            &run,
            "--actor-id",
            "3",
            "--env",
            "pendulum-swingup",
            "--connect-timeout-s",
            "60",
        ],
        &dir,
        "beyond",
    );
    let beyond = wait_with_timeout(beyond, Duration::from_secs(60), &b_out, &b_err);
    assert!(!beyond.status.success(), "{}", beyond.stderr);
    assert!(
        beyond
            .stderr
            .contains("actor id 3 is out of range: the run has 1 actors"),
        "{}",
        beyond.stderr
    );
    let (right, r_out, r_err) = spawn_logged(
        &actor_bin(),
        &[
            "--run-id",
            &run,
            "--actor-id",
            "0",
            "--env",
            "pendulum-swingup",
            "--connect-timeout-s",
            "60",
        ],
        &dir,
        "right",
    );
    let learner = wait_with_timeout(learner, Duration::from_secs(120), &l_out, &l_err);
    assert!(learner.status.success(), "{}", learner.stderr);
    // Two guards refuse it, whichever comes first: the learner at admission, or the actor
    // itself on reading the weights the learner already published for the run (their header
    // names the environment), in which case it may be gone before its hello is read.
    assert!(
        learner
            .stderr
            .contains("actor refused: environment ant with obs_dim 28")
            || wrong
                .stderr
                .contains("weights from the learner rejected: environment mismatch"),
        "{}\n{}",
        learner.stderr,
        wrong.stderr
    );
    assert!(
        learner
            .stderr
            .contains("actor refused: actor id 3 (the run has 1 actors)"),
        "{}",
        learner.stderr
    );
    let right = wait_with_timeout(right, Duration::from_secs(30), &r_out, &r_err);
    assert!(right.status.success(), "{}", right.stderr);
    assert_no_leftovers(&run);
}
