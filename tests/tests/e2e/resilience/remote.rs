//! Remote actors over zenoh through a killed process, a cut link and a learner crash.

use super::*;
use crate::relay::Relay;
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
        self.actor_args_via(run_id, &self.endpoint)
    }
    /// Those of an actor that reaches the learner through `endpoint` (a relay's).
    fn actor_args_via<'a>(&'a self, run_id: &'a str, endpoint: &'a str) -> Vec<&'a str> {
        let mut args = unit_actor_args(run_id, "1");
        args.extend(["--connect", endpoint, "--key-file", &self.key]);
        args
    }
}

/// The numbers in the closing line of a bridge, "… N messages discarded (M of them replayed or
/// stale)": (N, M).
fn discarded_and_stale(stderr: &str) -> (u64, u64) {
    let line = stderr
        .lines()
        .rev()
        .find(|l| l.contains(" of them replayed or stale)"))
        .unwrap_or_else(|| panic!("no closing bridge line:\n{stderr}"));
    let number_before = |marker: &str| -> u64 {
        let before = &line[..line.find(marker).expect("the line")];
        let word = before.split_whitespace().last().expect("a number");
        word.trim_start_matches('(').parse().expect("a number")
    };
    (
        number_before(" messages discarded"),
        number_before(" of them replayed or stale"),
    )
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
///
/// The actor reaches the learner through a relay that sends again everything it saw, the
/// crashed learner's frames and the actor's to it included, while the restarted learner trains:
/// each side refuses them (addressed to, or from, a learner process that has ended; or numbered
/// below what it already took), and the checkpoint is still the straight run's.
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
    let relay = Relay::start(&remote.endpoint);
    let (actor, actor_out, actor_err) = spawn_logged(
        &actor_bin(),
        &remote.actor_args_via(&run_id, &relay.endpoint),
        &dir,
        "remote",
    );
    wait_for_line(&err, "iteration=5 ", Duration::from_secs(90));
    signal(learner.id(), Signal::SIGKILL);
    drop(learner);
    wait_for_line(&actor_err, "waiting", Duration::from_secs(60));
    let before_the_crash = relay.frames("ppo/");

    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner-2");
    wait_for_line(&err, "remote actor says hello", Duration::from_secs(60));
    relay.replay(&before_the_crash);
    // Once the actor took its episode, the restarted learner's restore frame is among them.
    wait_for_line(
        &actor_err,
        "continuing the episode in progress",
        Duration::from_secs(60),
    );
    let since_the_restart = relay.frames("ppo/");
    assert!(
        since_the_restart
            .iter()
            .any(|(key, _)| key.contains("/down/restore/")),
        "no restore frame was recorded"
    );
    relay.replay(&since_the_restart);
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
    let (_, stale) = discarded_and_stale(&finished.stderr);
    let replayed_up = before_the_crash
        .iter()
        .filter(|(key, _)| key.contains("/up/"))
        .count() as u64;
    assert!(
        stale >= replayed_up,
        "{stale} stale frames counted, {replayed_up} of the crashed learner's replayed:\n{}",
        finished.stderr
    );
    let actor = wait_with_timeout(actor, Duration::from_secs(30), &actor_out, &actor_err);
    assert!(actor.status.success(), "{}", actor.stderr);
    for line in [
        "continuing the episode in progress",
        "stopped by the learner",
        "from a learner process this actor has left",
    ] {
        assert!(actor.stderr.contains(line), "{line}:\n{}", actor.stderr);
    }
    assert_eq!(
        last_metrics(&run_dir)["global_step"],
        RESUME_STEPS.parse::<u64>().unwrap()
    );
    assert_same_checkpoint(straight, &run_dir);
    assert_no_leftovers(&run_id);
}

/// What an on-path relay saw, sent again while the run trains, admits nobody, evicts nobody and
/// trains nothing. The run's remote actor leaves (SIGTERM: it says goodbye); everything it sent
/// (hellos, snapshots, batches, goodbye) is replayed, with its liveliness token forged back and
/// a token of a made-up session: no admission. A second process joins; everything recorded is
/// replayed twice more, the first process's goodbye and the learner's earlier weights
/// included, and a copy of the second process's token is declared and withdrawn: it trains to
/// the end, admitted once, every batch of actor 1 from it, no batch refused for its contents,
/// and both sides count the replays as stale.
#[test]
fn replayed_frames_and_forged_tokens_admit_evict_and_train_nothing() {
    let run_id = run_id("rem-replay");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let remote = RemoteRun::new(&dir);
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), "81920");
    args.extend(remote.learner_flags());
    args.extend(["--batch-timeout-s", "30"]);
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "listening for remote actors", Duration::from_secs(60));
    let relay = Relay::start(&remote.endpoint);
    let actor_args = remote.actor_args_via(&run_id, &relay.endpoint);
    let departed = spawn_logged(&actor_bin(), &actor_args, &dir, "remote-1");
    wait_for_line(&err, "iteration=3 ", Duration::from_secs(60));
    signal(departed.0.id(), Signal::SIGTERM);
    assert_actor_exits_cleanly(departed, &["stopped by a signal"]);
    wait_for_line(&err, "remote actor unreachable", Duration::from_secs(30));

    let names = protocol::RunNames::new(&run_id).unwrap();
    let departed_frames = relay.frames("/up/");
    let departed_token = relay.tokens(&format!("ppo/{run_id}/actor/")).remove(0);
    let _forged = relay.forge_token(&departed_token);
    let _made_up = relay.forge_token(&::remote::keys::actor_session(&names, 1, 0xf0f0));
    relay.replay(&departed_frames);
    wait_for_line(&err, "replayed or out of order", Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(1));
    let log = std::fs::read_to_string(&err).unwrap();
    assert_eq!(
        log.matches("remote actor says hello").count(),
        1,
        "a replayed hello was admitted:\n{log}"
    );

    let (second, second_out, second_err) =
        spawn_logged(&actor_bin(), &actor_args, &dir, "remote-2");
    wait_for_line(&err, "iteration=10 ", Duration::from_secs(60));
    let second_token = relay
        .tokens(&format!("ppo/{run_id}/actor/"))
        .into_iter()
        .find(|t| *t != departed_token && !t.ends_with("f0f0"))
        .expect("the second process's token");
    drop(relay.forge_token(&second_token));
    let everything = relay.frames("ppo/");
    relay.replay(&everything);
    relay.replay(&everything);
    let finished = wait_with_timeout(learner, Duration::from_secs(180), &out, &err);
    let stderr = &finished.stderr;
    assert!(finished.status.success(), "learner failed:\n{stderr}");
    assert_eq!(
        stderr.matches("remote actor says hello").count(),
        2,
        "{stderr}"
    );
    assert_eq!(stderr.matches("actor admitted").count(), 3, "{stderr}");
    let replayed_up = (departed_frames.len()
        + 2 * everything
            .iter()
            .filter(|(k, _)| k.contains("/up/"))
            .count()) as u64;
    let (discarded, stale) = discarded_and_stale(stderr);
    assert!(
        stale >= replayed_up && discarded >= stale,
        "{stale} stale of {discarded} discarded, {replayed_up} replayed:\n{stderr}"
    );

    let second_pid = u64::from(second.id());
    let second = wait_with_timeout(second, Duration::from_secs(60), &second_out, &second_err);
    assert!(second.status.success(), "{}", second.stderr);
    let replayed_down = 2 * everything
        .iter()
        .filter(|(k, _)| k.contains("/down/weights"))
        .count() as u64;
    let (_, actor_stale) = discarded_and_stale(&second.stderr);
    assert!(
        actor_stale >= replayed_down,
        "the actor counted {actor_stale} stale, {replayed_down} weights frames replayed:\n{}",
        second.stderr
    );
    let metrics = read_metrics(&run_dir);
    assert_eq!(metrics.last().unwrap()["global_step"], 81920);
    let joined = metrics
        .iter()
        .position(|m| m["system/actor_pids"][1].as_u64() == Some(second_pid))
        .expect("batches of the second process");
    for m in &metrics[joined..] {
        assert_eq!(m["system/actor_pids"][1].as_u64(), Some(second_pid), "{m}");
    }
    // The one batch that may be refused is the departing process's last, in flight when its
    // goodbye overtook it; a replayed batch reaching the learner would be refused after the
    // replays began, and be one of many.
    let refused: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("batch discarded"))
        .collect();
    let first_replay = stderr
        .lines()
        .position(|l| l.contains("replayed or out of order"))
        .expect("replays logged");
    assert!(
        refused.len() <= 1
            && refused
                .iter()
                .all(|l| stderr.lines().position(|x| x == *l).unwrap() < first_replay),
        "batches refused: {refused:#?}"
    );
    assert!(
        metrics.last().unwrap()["system/batches_discarded"]
            .as_u64()
            .unwrap()
            <= 1
    );
    drop(relay);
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
