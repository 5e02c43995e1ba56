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
