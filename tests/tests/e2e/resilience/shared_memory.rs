//! A host's shared memory across runs: a crashed run's leftovers, and runs side by side.

use super::*;
use e2e::*;
use std::time::{Duration, Instant};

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

/// Runs whose ids extend each other keep their own files: while run `X_y` trains, run `X`
/// starts (cleaning stale runs), trains and ends (removing its files); every file of `X_y` is
/// still there, `X_y` survives an actor killed afterwards (its replacement joins the run's
/// shared memory) and finishes, and both runs leave nothing behind.
#[test]
fn a_run_whose_id_extends_another_keeps_its_files() {
    let dir = scratch_dir();
    let short = run_id("iso");
    let long = format!("{short}_y");
    let long_dir = dir.join("long");
    let long_args = learner_args(&long, long_dir.to_str().unwrap(), "10000000");
    let (learner, out, err) = spawn_logged(&learner_bin(), &long_args, &dir, "long");
    wait_for_line(&err, "iteration=1 ", Duration::from_secs(60));
    let long_files = shared_memory_files(&long);
    assert!(!long_files.is_empty());

    let short_dir = dir.join("short");
    let finished_short = run_learner(
        &learner_args(&short, short_dir.to_str().unwrap(), "20480"),
        Duration::from_secs(120),
    );
    assert!(finished_short.status.success(), "{}", finished_short.stderr);
    assert!(shared_memory_files(&short).is_empty());
    let gone: Vec<_> = long_files.iter().filter(|f| !f.exists()).collect();
    assert!(
        gone.is_empty(),
        "run {short} removed files of run {long}: {gone:?}"
    );

    let victim = actor_pid(&long, 1).expect("actor 1 of the long run runs");
    signal(victim, Signal::SIGKILL);
    let replaced = wait_for_line(
        &err,
        "replacement actor spawned actor=1",
        Duration::from_secs(60),
    );
    let iterations_then = replaced.matches("iteration=").count();
    let start = Instant::now();
    while std::fs::read_to_string(&err)
        .unwrap()
        .matches("iteration=")
        .count()
        < iterations_then + 3
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the long run did not train after its actor was replaced"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    signal(learner.id(), Signal::SIGTERM);
    let finished_long = wait_with_timeout(learner, Duration::from_secs(60), &out, &err);
    assert!(finished_long.status.success(), "{}", finished_long.stderr);
    let last = read_metrics(&long_dir).pop().unwrap();
    assert!(last["system/actor_restarts"].as_u64().unwrap() >= 1);
    assert_no_leftovers(&long);
    assert_no_leftovers(&short);
}

/// A file under a run's name that another user owns (squatted before the run started, where
/// every node of the run would read it) makes the learner refuse the run id with a message that
/// names the file and its owner, and leaves that file alone. Needs root, to give the file away.
#[test]
fn a_file_of_the_run_owned_by_another_user_is_refused() {
    if !nix::unistd::geteuid().is_root() {
        eprintln!("skipped: giving a file to another user needs root");
        return;
    }
    // The node counter's name under a run's prefix, read off a live run.
    let dir = scratch_dir();
    let probe = run_id("probe");
    let probe_dir = dir.join("probe");
    let (learner, out, err) = spawn_logged(
        &learner_bin(),
        &learner_args(&probe, probe_dir.to_str().unwrap(), "10000000"),
        &dir,
        "probe",
    );
    wait_for_line(&err, "iteration=1 ", Duration::from_secs(60));
    let probe_prefix = protocol::RunNames::new(&probe).unwrap().file_prefix();
    let counter = shared_memory_files(&probe)
        .into_iter()
        .find(|f| f.to_str().is_some_and(|f| f.ends_with(".global_mgmt")))
        .expect("a live run has a node counter");
    let counter_name = counter.file_name().unwrap().to_str().unwrap();
    let counter_name = counter_name.strip_prefix(&probe_prefix).unwrap().to_owned();
    // A segment as iceoryx2 makes it, as another user's process would have left it.
    let counter_bytes = std::fs::read(&counter).unwrap();
    signal(learner.id(), Signal::SIGTERM);
    let finished = wait_with_timeout(learner, Duration::from_secs(60), &out, &err);
    assert!(finished.status.success(), "{}", finished.stderr);

    let squatted = run_id("squat");
    let file = PathBuf::from("/dev/shm").join(format!(
        "{}{counter_name}",
        protocol::RunNames::new(&squatted).unwrap().file_prefix()
    ));
    std::fs::write(&file, counter_bytes).unwrap();
    let nobody = nix::unistd::Uid::from_raw(65534);
    std::os::unix::fs::chown(&file, Some(nobody.as_raw()), None).unwrap();
    let squat_dir = dir.join("squat");
    let refused = run_learner(
        &learner_args(&squatted, squat_dir.to_str().unwrap(), "20480"),
        Duration::from_secs(60),
    );
    let kept = std::fs::metadata(&file).map(|m| std::os::unix::fs::MetadataExt::uid(&m));
    std::fs::remove_file(&file).unwrap();
    assert!(!refused.status.success(), "{}", refused.stderr);
    assert!(
        refused.stderr.contains("owned by uid 65534, not this user")
            && refused.stderr.contains(file.to_str().unwrap()),
        "{}",
        refused.stderr
    );
    assert_eq!(
        kept.ok(),
        Some(65534),
        "the other user's file was left as it was"
    );
    assert!(!refused.stderr.contains("panicked"), "{}", refused.stderr);
    assert_no_leftovers(&squatted);
}
