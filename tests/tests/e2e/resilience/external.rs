//! Actors started separately, as the systemd units start them, through crashes and hangs of
//! either side.

use super::*;
use e2e::*;
use std::time::Duration;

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
