//! Crashes, hangs, signals and separately started actors, one family a module; the helpers
//! they share are here.

mod actor_faults;
mod external;
mod hosts;
mod remote;
mod resume;
mod shared_memory;

use e2e::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

pub(super) fn learner_args<'a>(run_id: &'a str, run_dir: &'a str, steps: &'a str) -> Vec<&'a str> {
    vec![
        "--actors",
        "2",
        "--env",
        "pendulum-swingup",
        "--seed",
        "3",
        "--total-steps",
        steps,
        "--run-id",
        run_id,
        "--run-dir",
        run_dir,
        "--progress",
        "never",
    ]
}
/// An actor started elsewhere, as `deploy/systemd/actor@.service` starts it (with the seed of
/// `learner_args`, so its data matches a spawned actor's).
pub(super) fn unit_actor_args<'a>(run_id: &'a str, actor_id: &'a str) -> Vec<&'a str> {
    vec![
        "--run-id",
        run_id,
        "--actor-id",
        actor_id,
        "--env",
        "pendulum-swingup",
        "--seed",
        "3",
        "--connect-timeout-s",
        "120",
    ]
}
/// Wait for an actor to exit; it must exit 0 and have logged every one of `lines`.
pub(super) fn assert_actor_exits_cleanly(actor: (Spawned, PathBuf, PathBuf), lines: &[&str]) {
    assert_actor_exits_with(actor, 0, lines);
}
/// The actor's exit status when its learner went away before the run's end: a supervisor
/// that restarts on failure starts it again.
pub(super) const EXIT_REJOIN: i32 = 75;
pub(super) fn assert_actor_exits_with(
    actor: (Spawned, PathBuf, PathBuf),
    code: i32,
    lines: &[&str],
) {
    let (child, out, err) = actor;
    let finished = wait_with_timeout(child, Duration::from_secs(30), &out, &err);
    assert_eq!(
        finished.status.code(),
        Some(code),
        "actor exit status:\n{}",
        finished.stderr
    );
    for line in lines {
        assert!(finished.stderr.contains(line), "{}", finished.stderr);
    }
}
pub(super) fn last_metrics(run_dir: &Path) -> serde_json::Value {
    read_metrics(run_dir).pop().expect("at least one iteration")
}
/// Steps of the runs a resumed run is compared with: 50 iterations of 2 × 1024 steps.
pub(super) const RESUME_STEPS: &str = "102400";
/// Iterations of a run of `RESUME_STEPS` (N·T = 2048): enough that a signal sent a few
/// iterations in lands long before the (fast) learner finishes.
pub(super) const RESUME_ITERATIONS: usize = 50;
/// The run directory of `learner_args(.., RESUME_STEPS)` trained straight through, once per
/// test binary: what an interrupted and resumed run with the same seed must reproduce.
pub(super) fn straight_run() -> &'static Path {
    static RUN_DIR: OnceLock<PathBuf> = OnceLock::new();
    RUN_DIR.get_or_init(|| {
        let run_id = run_id("straight");
        let run_dir = shared_dir(Path::new(env!("CARGO_TARGET_TMPDIR")), "straight-run");
        let finished = run_learner(
            &learner_args(&run_id, run_dir.to_str().unwrap(), RESUME_STEPS),
            Duration::from_secs(180),
        );
        assert!(
            finished.status.success(),
            "straight run failed:\n{}",
            finished.stderr
        );
        assert_no_leftovers(&run_id);
        run_dir
    })
}
/// Both runs' final checkpoints hold bit-identical weights, observation statistics, counters
/// and actor episode snapshots.
pub(super) fn assert_same_checkpoint(expected_run: &Path, actual_run: &Path) {
    let env = protocol::EnvId::PendulumSwingup;
    let layout = protocol::ParamLayout::new(env.obs_dim(), env.act_dim(), &[64, 64]);
    let load = |run: &Path| {
        learner::train::checkpoint::load(&run.join(learner::train::CHECKPOINT_FILE), &layout)
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let (expected_params, expected) = load(expected_run);
    let (actual_params, actual) = load(actual_run);
    for ((spec, e), a) in layout
        .specs()
        .iter()
        .zip(&expected_params)
        .zip(&actual_params)
    {
        let bits = |t: &_| -> Vec<u32> {
            let t: &candle_core::Tensor = t;
            let values: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            values.iter().map(|v| v.to_bits()).collect()
        };
        assert!(
            bits(e) == bits(a),
            "{} differs from the straight run",
            spec.name
        );
    }
    assert_eq!(actual.obs, expected.obs, "observation statistics differ");
    assert_eq!(actual.reward_var.to_bits(), expected.reward_var.to_bits());
    assert_eq!(
        (actual.policy_version, actual.global_step),
        (expected.policy_version, expected.global_step)
    );
    assert_eq!(actual.actor_snapshots.len(), 2);
    assert!(actual.actor_snapshots.iter().all(Option::is_some));
    assert_eq!(
        actual.actor_snapshots, expected.actor_snapshots,
        "the actors' episodes differ"
    );
}

/// Env steps of one iteration of `learner_args` (N·T = 2 × 1024).
pub(super) const STEPS_PER_ITERATION: u64 = 2048;

/// The iteration and step count of each iteration line of a session's log, in order.
pub(super) fn trained_iterations(log: &str) -> Vec<(u64, u64)> {
    log.lines()
        .filter_map(|line| {
            let rest = line.split_once(": iteration iteration=")?.1;
            let (iteration, rest) = rest.split_once(' ')?;
            let step = rest.strip_prefix("global_step=")?.split(' ').next()?;
            Some((iteration.parse().ok()?, step.parse().ok()?))
        })
        .collect()
}

/// The iteration a resumed session's log says its checkpoint was at.
pub(super) fn resumed_at(log: &str) -> u64 {
    let rest = log
        .split_once("resuming from the checkpoint iteration=")
        .unwrap_or_else(|| panic!("the session did not resume:\n{log}"))
        .1;
    rest.split(' ').next().unwrap().parse().unwrap()
}

/// A resumed session continued its checkpoint rather than training afresh: it says it resumed
/// at iteration `from`, and trained exactly the iterations `from..to`, one line each, its first
/// at the checkpoint's step count (a run retrained from scratch would start at 0, and with a
/// fixed seed could still end with the straight run's bits).
pub(super) fn assert_session_continued(log: &str, from: u64, to: u64) {
    assert_eq!(resumed_at(log), from, "{log}");
    let expected: Vec<(u64, u64)> = (from..to)
        .map(|iteration| (iteration, (iteration + 1) * STEPS_PER_ITERATION))
        .collect();
    assert_eq!(trained_iterations(log), expected, "{log}");
}
