//! Crashes, hangs, signals and separately started actors.

use e2e::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn learner_args<'a>(run_id: &'a str, run_dir: &'a str, steps: &'a str) -> Vec<&'a str> {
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
fn unit_actor_args<'a>(run_id: &'a str, actor_id: &'a str) -> Vec<&'a str> {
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
fn assert_actor_exits_cleanly(actor: (Spawned, PathBuf, PathBuf), lines: &[&str]) {
    assert_actor_exits_with(actor, 0, lines);
}

/// The actor's exit status when its learner went away before the run's end: a supervisor
/// that restarts on failure starts it again.
const EXIT_REJOIN: i32 = 75;

fn assert_actor_exits_with(actor: (Spawned, PathBuf, PathBuf), code: i32, lines: &[&str]) {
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

fn last_metrics(run_dir: &Path) -> serde_json::Value {
    read_metrics(run_dir).pop().expect("at least one iteration")
}

/// Steps of the runs a resumed run is compared with: 50 iterations of 2 × 1024 steps.
const RESUME_STEPS: &str = "102400";
/// Iterations of a run of `RESUME_STEPS` (N·T = 2048): enough that a signal sent a few
/// iterations in lands long before the (fast) learner finishes.
const RESUME_ITERATIONS: usize = 50;

/// The run directory of `learner_args(.., RESUME_STEPS)` trained straight through, once per
/// test binary: what an interrupted and resumed run with the same seed must reproduce.
fn straight_run() -> &'static Path {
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
fn assert_same_checkpoint(expected_run: &Path, actual_run: &Path) {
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

/// An actor that keeps dying ends the run with a clear error once the restart budget is spent.
#[test]
fn restart_budget_ends_the_run() {
    let run_id = run_id("budget");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "10000000");
    args.extend(["--max-actor-restarts", "2"]);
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
        status.stderr.contains("already restarted 2 times"),
        "{}",
        status.stderr
    );
    assert!(!status.stderr.contains("panicked"));
    assert_no_leftovers(&run_id);
}

/// `learner --external` waits for actors started separately, exactly as the systemd units
/// start them; a second actor with a taken id is refused and exits non-zero.
#[test]
fn external_actors_as_systemd_starts_them() {
    let run_id = run_id("external");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "20480");
    args.push("--external");
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    let actor_args = |id: &'static str| unit_actor_args(&run_id, id);
    let (a0, a0_out, a0_err) = spawn_logged(&actor_bin(), &actor_args("0"), &dir, "actor0");
    wait_for_line(&err, "actor admitted actor=0", Duration::from_secs(60));
    let (dup, dup_out, dup_err) =
        spawn_logged(&actor_bin(), &actor_args("0"), &dir, "actor0-duplicate");
    // Actor 1 only after the duplicate is judged: until then the run waits for its second actor,
    // so it cannot end before the duplicate says hello, however fast it trains.
    let dup = wait_with_timeout(dup, Duration::from_secs(60), &dup_out, &dup_err);
    let (a1, a1_out, a1_err) = spawn_logged(&actor_bin(), &actor_args("1"), &dir, "actor1");
    assert!(
        !dup.status.success(),
        "the duplicate actor was not refused:\n{}",
        dup.stderr
    );
    assert!(dup.stderr.contains("already taken"), "{}", dup.stderr);
    let finished = wait_with_timeout(learner, Duration::from_secs(120), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished.stderr.contains("is already connected"),
        "{}",
        finished.stderr
    );
    for actor in [(a0, a0_out, a0_err), (a1, a1_out, a1_err)] {
        assert_actor_exits_cleanly(actor, &["stopped by the learner"]);
    }
    assert_eq!(last_metrics(&run_dir)["global_step"], 20480);
    assert_no_leftovers(&run_id);
}

/// The systemd deployment through a learner crash: the learner (`--external --auto-resume`, as
/// learner.service starts it) is killed with SIGKILL; its actors notice, exit 75 and are started
/// again (Restart=on-failure), as is the learner; the run resumes from its checkpoint, hands the
/// new actors their episodes, and ends with the weights of an uninterrupted run (spawned actors
/// with the same seed collect the same data); then the actors exit 0, to stay down.
#[test]
fn external_run_survives_a_learner_crash() {
    let straight = straight_run();
    let run_id = run_id("ext-crash");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), RESUME_STEPS);
    args.extend(["--external", "--auto-resume", "--checkpoint-every", "2"]);
    let actor_args = |id: &'static str| unit_actor_args(&run_id, id);
    let start_actors = |session: &str| {
        ["0", "1"].map(|id| {
            spawn_logged(
                &actor_bin(),
                &actor_args(id),
                &dir,
                &format!("{session}-actor{id}"),
            )
        })
    };
    let (learner, _, err) = spawn_logged(&learner_bin(), &args, &dir, "learner-1");
    let actors = start_actors("first");
    wait_for_line(&err, "iteration=5 ", Duration::from_secs(90));
    signal(learner.id(), Signal::SIGKILL);
    drop(learner);
    for actor in actors {
        assert_actor_exits_with(actor, EXIT_REJOIN, &["the learner vanished"]);
    }

    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner-2");
    let actors = start_actors("second");
    let finished = wait_with_timeout(learner, Duration::from_secs(180), &out, &err);
    assert!(
        finished.status.success(),
        "restarted learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished.stderr.contains("resuming from the checkpoint"),
        "{}",
        finished.stderr
    );
    for actor in actors {
        assert_actor_exits_cleanly(
            actor,
            &[
                "stopped by the learner: the run is over",
                "continuing the episode in progress",
            ],
        );
    }
    assert_eq!(
        last_metrics(&run_dir)["global_step"],
        RESUME_STEPS.parse::<u64>().unwrap()
    );
    assert_same_checkpoint(straight, &run_dir);
    assert_no_leftovers(&run_id);
}

/// A learner that stops before the run's end (here `--stop-after-iterations`; a signal alike)
/// suspends its external actors: they exit 75, so a supervisor that restarts on failure starts
/// them for the resumed run; once the run is over they exit 0 and stay down, rather than
/// waiting for a learner that will not come.
#[test]
fn external_actors_exit_to_rejoin_until_the_run_is_over() {
    let run_id = run_id("ext-suspend");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "12288");
    args.extend(["--external", "--auto-resume"]);
    let mut first_args = args.clone();
    first_args.extend(["--stop-after-iterations", "2"]);
    let start_actors = |session: &str| {
        ["0", "1"].map(|id| {
            spawn_logged(
                &actor_bin(),
                &unit_actor_args(&run_id, id),
                &dir,
                &format!("{session}-actor{id}"),
            )
        })
    };
    for (session, learner_args, code, line) in [
        ("first", &first_args, EXIT_REJOIN, "before the run's end"),
        ("second", &args, 0, "the run is over"),
    ] {
        let (learner, out, err) = spawn_logged(
            &learner_bin(),
            learner_args,
            &dir,
            &format!("{session}-learner"),
        );
        let actors = start_actors(session);
        let finished = wait_with_timeout(learner, Duration::from_secs(120), &out, &err);
        assert!(
            finished.status.success(),
            "{session} learner failed:\n{}",
            finished.stderr
        );
        for actor in actors {
            assert_actor_exits_with(actor, code, &[line]);
        }
    }
    assert_eq!(last_metrics(&run_dir)["global_step"], 12288);
    assert_no_leftovers(&run_id);
}

/// The systemd deployment through an actor crash: an external actor killed with SIGKILL is
/// restarted under the same id (Restart=always); the learner sees the old one is dead, admits
/// the new process as the id's next incarnation (a fresh seed) and finishes the run without a
/// timeout.
#[test]
fn external_actor_crash_and_restart() {
    let run_id = run_id("ext-actor");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "204800");
    args.extend(["--external", "--batch-timeout-s", "20"]);
    let actor_args = |id: &'static str| unit_actor_args(&run_id, id);
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    let (a0, _, _) = spawn_logged(&actor_bin(), &actor_args("0"), &dir, "actor0");
    let a1 = spawn_logged(&actor_bin(), &actor_args("1"), &dir, "actor1");
    wait_for_line(&err, "iteration=3 ", Duration::from_secs(60));
    let killed = a0.id();
    signal(killed, Signal::SIGKILL);
    drop(a0);
    let a0 = spawn_logged(&actor_bin(), &actor_args("0"), &dir, "actor0-restarted");
    let finished = wait_with_timeout(learner, Duration::from_secs(120), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished
            .stderr
            .contains(&format!("actor 0 (pid {killed}) is gone")),
        "{}",
        finished.stderr
    );
    // Incarnation 1: a random stream of its own, not a replay of its predecessor's.
    assert_actor_exits_cleanly(
        a0,
        &["counts this process as a replacement: a fresh random stream"],
    );
    assert_actor_exits_cleanly(a1, &[]);
    let metrics = read_metrics(&run_dir);
    assert_eq!(metrics.last().unwrap()["global_step"], 204800);
    let pids: std::collections::BTreeSet<u64> = metrics
        .iter()
        .map(|m| m["system/actor_pids"][0].as_u64().unwrap())
        .collect();
    assert_eq!(pids.len(), 2, "actor 0's batches came from {pids:?}");
    assert!(pids.contains(&u64::from(killed)));
    assert_no_leftovers(&run_id);
}

/// The systemd deployment with a hung actor: an external actor stopped with SIGSTOP misses the
/// batch deadline; the learner (same PID namespace, as under systemd) kills it, the test restarts
/// it as Restart=always would, and the run finishes.
#[test]
fn external_hung_actor_is_killed_and_replaced() {
    let run_id = run_id("ext-hung");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "102400");
    args.extend(["--external", "--batch-timeout-s", "3"]);
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    let (hung, hung_out, hung_err) =
        spawn_logged(&actor_bin(), &unit_actor_args(&run_id, "0"), &dir, "actor0");
    let a1 = spawn_logged(&actor_bin(), &unit_actor_args(&run_id, "1"), &dir, "actor1");
    wait_for_line(&err, "iteration=2 ", Duration::from_secs(60));
    let hung_pid = hung.id();
    signal(hung_pid, Signal::SIGSTOP);
    let hung = wait_with_timeout(hung, Duration::from_secs(30), &hung_out, &hung_err);
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(
        hung.status.signal(),
        Some(Signal::SIGKILL as i32),
        "{:?}",
        hung.status
    );
    let a0 = spawn_logged(
        &actor_bin(),
        &unit_actor_args(&run_id, "0"),
        &dir,
        "actor0-restarted",
    );
    let finished = wait_with_timeout(learner, Duration::from_secs(120), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished
            .stderr
            .contains(&format!("killing the actor (pid {hung_pid}) as hung")),
        "{}",
        finished.stderr
    );
    for actor in [a0, a1] {
        assert_actor_exits_cleanly(actor, &[]);
    }
    assert_eq!(last_metrics(&run_dir)["global_step"], 102400);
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
    assert_same_checkpoint(straight, &run_dir);
    assert_no_leftovers(&run_id);
}

/// What a crashed run leaves in shared memory (learner and actors killed with SIGKILL) is
/// cleaned up by the next run that starts on the host, and only once nothing of it is alive.
#[test]
fn leftovers_of_a_crashed_run_are_cleaned_at_start() {
    let crashed = run_id("crashed");
    let dir = scratch_dir();
    let crashed_dir = dir.join("crashed");
    let args = learner_args(&crashed, crashed_dir.to_str().unwrap(), "10000000");
    let (child, out, err) = spawn_logged(&learner_bin(), &args, &dir, "crashed");
    wait_for_line(&err, "iteration=1 ", Duration::from_secs(60));
    let actors: Vec<u32> = [0, 1]
        .iter()
        .filter_map(|id| actor_pid(&crashed, *id))
        .collect();
    signal(child.id(), Signal::SIGKILL);
    for pid in actors {
        signal(pid, Signal::SIGKILL);
    }
    let _ = wait_with_timeout(child, Duration::from_secs(30), &out, &err);
    let start = Instant::now();
    while !processes_mentioning(&crashed).is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "killed actors linger"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let leftovers = shared_memory_files(&crashed);
    assert!(
        !leftovers.is_empty(),
        "a SIGKILLed run should leave files for this test to be meaningful"
    );
    // Age them past the guard that protects runs which are just starting.
    let old = std::time::SystemTime::now() - Duration::from_secs(120);
    for path in &leftovers {
        if let Ok(file) = std::fs::File::options().write(true).open(path) {
            let _ = file.set_modified(old);
        }
    }

    let next = run_id("next");
    let next_dir = dir.join("next");
    let finished = run_learner(
        &learner_args(&next, next_dir.to_str().unwrap(), "4096"),
        Duration::from_secs(120),
    );
    assert!(finished.status.success(), "{}", finished.stderr);
    assert!(
        finished.stderr.contains(&format!("run_id={crashed}")),
        "{}",
        finished.stderr
    );
    assert_no_leftovers(&crashed);
    assert_no_leftovers(&next);
}

/// Two runs on one host at once never mix: each trains on exactly one batch per actor and
/// iteration, all from its own actor processes, and discards none; a third learner asking for a
/// run id in use is refused at once, naming the learner that holds it.
#[test]
fn concurrent_runs_never_mix() {
    let dir = scratch_dir();
    let runs = [run_id("mix-a"), run_id("mix-b")];
    let run_dirs = [dir.join("a"), dir.join("b")];
    // Run a goes on until it is stopped, so it is alive for the clash and all of run b.
    let budgets = ["10000000", "20480"];
    let mut learners = Vec::new();
    for ((run, run_dir), steps) in runs.iter().zip(&run_dirs).zip(budgets) {
        let args = learner_args(run, run_dir.to_str().unwrap(), steps);
        learners.push(spawn_logged(&learner_bin(), &args, &dir, run));
    }
    wait_for_line(&learners[0].2, "iteration=1 ", Duration::from_secs(60));
    let clash_dir = dir.join("clash");
    let clash = run_learner(
        &learner_args(&runs[0], clash_dir.to_str().unwrap(), "20480"),
        Duration::from_secs(30),
    );
    assert!(!clash.status.success(), "{}", clash.stderr);
    let holder = format!("in use by a running learner (pid {})", learners[0].0.id());
    assert!(clash.stderr.contains(&holder), "{}", clash.stderr);

    let (b, b_out, b_err) = learners.pop().unwrap();
    let finished_b = wait_with_timeout(b, Duration::from_secs(120), &b_out, &b_err);
    assert!(finished_b.status.success(), "{}", finished_b.stderr);
    let (a, a_out, a_err) = learners.pop().unwrap();
    signal(a.id(), Signal::SIGTERM);
    let finished_a = wait_with_timeout(a, Duration::from_secs(60), &a_out, &a_err);
    assert!(finished_a.status.success(), "{}", finished_a.stderr);

    let mut actor_pids = Vec::new();
    for run_dir in &run_dirs {
        let metrics = read_metrics(run_dir);
        let last = metrics.last().unwrap();
        assert_eq!(last["global_step"], 2048 * metrics.len() as u64);
        assert_eq!(last["system/batches_consumed"], 2 * metrics.len() as u64);
        assert_eq!(last["system/batches_discarded"], 0);
        let pids: std::collections::BTreeSet<u64> = metrics
            .iter()
            .flat_map(|m| m["system/actor_pids"].as_array().unwrap().clone())
            .map(|p| p.as_u64().unwrap())
            .collect();
        assert_eq!(pids.len(), 2, "{run_dir:?}: batches from {pids:?}");
        actor_pids.push(pids);
    }
    assert_eq!(read_metrics(&run_dirs[1]).len(), 10);
    assert!(actor_pids[0].is_disjoint(&actor_pids[1]));
    for run in &runs {
        assert_no_leftovers(run);
    }
}

/// A run of `learner_args` whose actor 1 is remote: where it listens, the key file, and the
/// flags to add to the learner's and to the remote actor's (`unit_actor_args`) arguments.
struct RemoteRun {
    endpoint: String,
    key: String,
}

impl RemoteRun {
    fn new(dir: &Path) -> Self {
        Self {
            endpoint: format!("tcp/127.0.0.1:{}", free_tcp_port()),
            key: dir.join("run.key").to_str().unwrap().to_owned(),
        }
    }
    fn learner_flags(&self) -> [&str; 6] {
        [
            "--remote-actors",
            "1",
            "--listen",
            &self.endpoint,
            "--key-file",
            &self.key,
        ]
    }
    fn actor_args<'a>(&'a self, run_id: &'a str) -> Vec<&'a str> {
        let mut args = unit_actor_args(run_id, "1");
        args.extend(["--connect", &self.endpoint, "--key-file", &self.key]);
        args
    }
}

/// A remote actor killed with SIGKILL (its host died) is, to the learner, a dead actor: its
/// zenoh liveliness goes with its TCP connection, the learner frees its id, and a new remote
/// process is admitted as the id's next incarnation; the run finishes without a timeout.
#[test]
fn remote_actor_killed_and_restarted() {
    let run_id = run_id("rem-kill");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let remote = RemoteRun::new(&dir);
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "204800");
    args.extend(remote.learner_flags());
    args.extend(["--batch-timeout-s", "20"]);
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "listening for remote actors", Duration::from_secs(60));
    let (victim, _, _) = spawn_logged(&actor_bin(), &remote.actor_args(&run_id), &dir, "remote");
    wait_for_line(&err, "iteration=3 ", Duration::from_secs(60));
    let killed = victim.id();
    signal(killed, Signal::SIGKILL);
    drop(victim);
    let replacement = spawn_logged(
        &actor_bin(),
        &remote.actor_args(&run_id),
        &dir,
        "remote-restarted",
    );
    let finished = wait_with_timeout(learner, Duration::from_secs(120), &out, &err);
    let stderr = &finished.stderr;
    assert!(finished.status.success(), "learner failed:\n{stderr}");
    assert!(stderr.contains("remote actor unreachable"), "{stderr}");
    assert!(stderr.contains("actor 1 (pid "), "{stderr}");
    assert_actor_exits_cleanly(
        replacement,
        &["counts this process as a replacement: a fresh random stream"],
    );
    let metrics = read_metrics(&run_dir);
    assert_eq!(metrics.last().unwrap()["global_step"], 204800);
    let pids: std::collections::BTreeSet<u64> = metrics
        .iter()
        .map(|m| m["system/actor_pids"][1].as_u64().unwrap())
        .collect();
    assert_eq!(pids.len(), 2, "actor 1's batches came from {pids:?}");
    assert!(pids.contains(&u64::from(killed)));
    assert_no_leftovers(&run_id);
}

/// The link of a remote actor cut past the batch deadline (the process stopped with SIGSTOP, so
/// it sends nothing, keep-alives included) and restored (SIGCONT): the learner loses its
/// liveliness after the lease, frees its id and keeps waiting at the deadline; the same process,
/// once running again, finds the link gone, waits for the learner, joins again as the id's next
/// incarnation, and the run finishes.
#[test]
fn remote_actor_link_cut_past_the_deadline_and_restored() {
    let run_id = run_id("rem-stop");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let remote = RemoteRun::new(&dir);
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "102400");
    args.extend(remote.learner_flags());
    args.extend(["--batch-timeout-s", "4"]);
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "listening for remote actors", Duration::from_secs(60));
    let actor = spawn_logged(&actor_bin(), &remote.actor_args(&run_id), &dir, "remote");
    wait_for_line(&err, "iteration=2 ", Duration::from_secs(60));
    signal(actor.0.id(), Signal::SIGSTOP);
    wait_for_line(&err, "remote actor unreachable", Duration::from_secs(60));
    wait_for_line(
        &err,
        "no process has taken its place",
        Duration::from_secs(60),
    );
    signal(actor.0.id(), Signal::SIGCONT);
    let finished = wait_with_timeout(learner, Duration::from_secs(120), &out, &err);
    assert!(
        finished.status.success(),
        "learner failed:\n{}",
        finished.stderr
    );
    assert_actor_exits_cleanly(actor, &["waiting", "stopped by the learner"]);
    assert_eq!(last_metrics(&run_dir)["global_step"], 102400);
    assert_no_leftovers(&run_id);
}

/// A learner crash (SIGKILL) with a remote actor: the remote process stays, waits for the
/// learner, and joins the restarted one (`--auto-resume`) by itself; the resumed learner hands
/// it its episode over the network, and the run ends bit-identical to a straight run of two local
/// actors: how a batch came does not change what the learner learns from it.
#[test]
fn remote_actor_rejoins_a_restarted_learner_and_resumes_exactly() {
    let straight = straight_run();
    let run_id = run_id("rem-crash");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let remote = RemoteRun::new(&dir);
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), RESUME_STEPS);
    args.extend(remote.learner_flags());
    args.extend(["--auto-resume", "--checkpoint-every", "2"]);
    let (learner, _, err) = spawn_logged(&learner_bin(), &args, &dir, "learner-1");
    wait_for_line(&err, "listening for remote actors", Duration::from_secs(60));
    let (actor, actor_out, actor_err) =
        spawn_logged(&actor_bin(), &remote.actor_args(&run_id), &dir, "remote");
    wait_for_line(&err, "iteration=5 ", Duration::from_secs(90));
    signal(learner.id(), Signal::SIGKILL);
    drop(learner);
    wait_for_line(&actor_err, "waiting", Duration::from_secs(60));

    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner-2");
    let finished = wait_with_timeout(learner, Duration::from_secs(180), &out, &err);
    assert!(
        finished.status.success(),
        "restarted learner failed:\n{}",
        finished.stderr
    );
    assert!(
        finished.stderr.contains("resuming from the checkpoint"),
        "{}",
        finished.stderr
    );
    let actor = wait_with_timeout(actor, Duration::from_secs(30), &actor_out, &actor_err);
    assert!(actor.status.success(), "{}", actor.stderr);
    for line in [
        "continuing the episode in progress",
        "stopped by the learner",
    ] {
        assert!(actor.stderr.contains(line), "{}", actor.stderr);
    }
    assert_eq!(
        last_metrics(&run_dir)["global_step"],
        RESUME_STEPS.parse::<u64>().unwrap()
    );
    assert_same_checkpoint(straight, &run_dir);
    assert_no_leftovers(&run_id);
}
