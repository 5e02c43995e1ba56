//! Remote actors over zenoh through a killed process, a cut link and a learner crash.

use super::*;
use e2e::*;
use std::path::Path;
use std::time::Duration;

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

/// Every shared-memory and lock file of a live run is private to its user (mode 0600 or
/// stricter): the learner's, its local actor's, and those of the remote actor's private domain.
#[test]
fn every_file_of_a_live_run_is_private() {
    use std::os::unix::fs::PermissionsExt;
    let run_id = run_id("modes");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let remote = RemoteRun::new(&dir);
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "10000000");
    args.extend(remote.learner_flags());
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "listening for remote actors", Duration::from_secs(60));
    let (actor, _, _) = spawn_logged(&actor_bin(), &remote.actor_args(&run_id), &dir, "remote");
    wait_for_line(&err, "iteration=3 ", Duration::from_secs(60));
    let files = every_file_of_run(&run_id);
    let learners_prefix = protocol::RunNames::new(&run_id).unwrap().file_prefix();
    let in_domains = files
        .iter()
        .filter(|f| {
            !f.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .starts_with(&learners_prefix)
        })
        .count();
    assert!(in_domains > 0 && in_domains < files.len(), "{files:?}");
    let open: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let mode = std::fs::metadata(f).ok()?.permissions().mode() & 0o777;
            (mode & 0o077 != 0).then(|| format!("{} {mode:o}", f.display()))
        })
        .collect();
    assert!(
        open.is_empty(),
        "of {} files, these others can reach: {open:?}",
        files.len()
    );
    signal(learner.id(), Signal::SIGTERM);
    let finished = wait_with_timeout(learner, Duration::from_secs(60), &out, &err);
    assert!(finished.status.success(), "{}", finished.stderr);
    drop(actor);
}
