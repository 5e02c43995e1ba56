//! Actors on other hosts: a remote actor in its own iceoryx2 domain joins over zenoh (TCP on
//! loopback here), authenticated with the run's key file.

use e2e::*;

use std::path::{Path, PathBuf};
use std::time::Duration;

fn learner_args<'a>(
    run_id: &'a str,
    run_dir: &'a str,
    endpoint: &'a str,
    key: &'a str,
    steps: &'a str,
) -> Vec<&'a str> {
    vec![
        "--actors",
        "2",
        "--remote-actors",
        "1",
        "--listen",
        endpoint,
        "--key-file",
        key,
        "--env",
        "pendulum-swingup",
        "--seed",
        "1",
        "--total-steps",
        steps,
        "--run-id",
        run_id,
        "--run-dir",
        run_dir,
    ]
}

fn remote_actor_args<'a>(run_id: &'a str, endpoint: &'a str, key: &'a str) -> Vec<&'a str> {
    vec![
        "--run-id",
        run_id,
        "--actor-id",
        "1",
        "--env",
        "pendulum-swingup",
        "--connect",
        endpoint,
        "--key-file",
        key,
    ]
}

/// A learner of `run_id` with actor 1 remote, listening on a free port of loopback: its child,
/// the paths of its logs, and the endpoint and key file a remote actor needs. Returns once it
/// listens.
struct ListeningLearner {
    learner: Spawned,
    out: PathBuf,
    err: PathBuf,
    run_dir: PathBuf,
    endpoint: String,
    key: String,
}

fn start_listening_learner(run_id: &str, dir: &Path, steps: &str) -> ListeningLearner {
    let run_dir = dir.join("run");
    let key = dir.join("run.key").to_str().unwrap().to_owned();
    let endpoint = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let args = learner_args(run_id, run_dir.to_str().unwrap(), &endpoint, &key, steps);
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, dir, "learner");
    wait_for_line(&err, "listening for remote actors", Duration::from_secs(60));
    ListeningLearner {
        learner,
        out,
        err,
        run_dir,
        endpoint,
        key,
    }
}

/// Shared-memory files of the remote actors' private domains of this run.
fn domain_files(run_id: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|entries| {
            entries
                .flatten()
                .filter_map(|e| e.file_name().to_str().map(str::to_owned))
                .filter(|name| {
                    protocol::RunNames::of_file(name)
                        .is_some_and(|names| names.run_id() == run_id && names.key() != run_id)
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The number in the learner's closing line "remote actors: N batches received over the network".
fn remote_batches(stderr: &str) -> u64 {
    let line = stderr
        .lines()
        .find(|l| l.contains("batches received over the network"))
        .unwrap_or_else(|| panic!("no closing bridge line:\n{stderr}"));
    let after = &line[line.find("remote actors: ").expect("the line") + "remote actors: ".len()..];
    after.split_whitespace().next().unwrap().parse().unwrap()
}

/// One local and one remote actor train the swing-up as far as the local-only test
/// (`pendulum_learns_over_shared_memory`) asks: the remote actor maps none of the learner's
/// shared memory (only its own domain's), its batches arrive over TCP (the learner counts them),
/// and nothing of the run remains afterwards, in either domain.
#[test]
fn pendulum_learns_with_a_remote_actor() {
    let run_id = run_id("remote");
    let dir = scratch_dir();
    let ListeningLearner {
        learner,
        out,
        err,
        run_dir,
        endpoint,
        key,
    } = start_listening_learner(&run_id, &dir, "200000");
    let key_s = key.as_str();
    let (actor, actor_out, actor_err) = spawn_logged(
        &actor_bin(),
        &remote_actor_args(&run_id, &endpoint, key_s),
        &dir,
        "remote",
    );
    wait_for_line(&actor_err, "actor connected", Duration::from_secs(60));
    let maps = std::fs::read_to_string(format!("/proc/{}/maps", actor.id())).unwrap();
    let learners_files = protocol::RunNames::new(&run_id).unwrap().file_prefix();
    assert!(
        !maps.contains(&learners_files),
        "the remote actor mapped the learner's shared memory:\n{maps}"
    );
    assert!(
        !domain_files(&run_id).is_empty() && maps.contains(&format!("iox2_ppo_{run_id}.r")),
        "{maps}"
    );

    let learner = wait_with_timeout(learner, Duration::from_secs(600), &out, &err);
    let stderr = &learner.stderr;
    assert!(learner.status.success(), "learner failed:\n{stderr}");
    let actor = wait_with_timeout(actor, Duration::from_secs(60), &actor_out, &actor_err);
    assert!(
        actor.status.success(),
        "remote actor failed:\n{}",
        actor.stderr
    );

    let metrics = read_metrics(&run_dir);
    assert!(
        metrics.len() >= 90,
        "expected ~97 iterations, got {}",
        metrics.len()
    );
    assert_swingup_learned(&metrics, -500.0, 200.0);
    assert_eq!(stderr.matches("actor admitted").count(), 2, "{stderr}");
    assert!(stderr.contains("remote actor says hello"), "{stderr}");
    // Its goodbye came through before its link went: a clean end, nothing discarded.
    assert!(stderr.contains("actor said goodbye actor=1"), "{stderr}");
    assert!(stderr.contains(", 0 messages discarded"), "{stderr}");
    let batches = remote_batches(stderr);
    assert!(
        batches as usize >= metrics.len(),
        "{batches} remote batches for {} iterations",
        metrics.len()
    );
    // metrics.jsonl counts them too (one per iteration, so the last line has all but none).
    let counted = metrics.last().unwrap()["system/remote_batches"]
        .as_u64()
        .unwrap();
    assert_eq!(counted as usize, metrics.len());
    assert_eq!(metrics[0]["system/remote_discarded"], 0);
    assert_no_leftovers(&run_id);
    assert_eq!(domain_files(&run_id), Vec::<String>::new());
}

/// What reaches the learner's endpoint without the run's key, from another run, or malformed
/// never trains anything: each is discarded and logged with its reason, the run trains on with
/// its admitted actors only, and the closing line counts the discards.
///
/// In order: a remote actor holding another key (its hellos fail authentication, as do, on its
/// side, the learner's weights); a remote actor of another run (refused by name); raw messages
/// from a zenoh session of the test (garbage, an oversized message, a correctly keyed frame with
/// a malformed body); then the run's own remote actor, which is admitted and finishes the run.
#[test]
fn remote_actors_without_the_key_or_of_another_run_are_refused() {
    use zenoh::Wait;
    let run_id = run_id("refuse");
    let dir = scratch_dir();
    let wrong_key = dir.join("wrong.key");
    std::fs::write(&wrong_key, "another secret of sixteen bytes or more\n").unwrap();
    std::fs::set_permissions(
        &wrong_key,
        std::os::unix::fs::PermissionsExt::from_mode(0o600),
    )
    .unwrap();
    let ListeningLearner {
        learner,
        out,
        err,
        run_dir,
        endpoint,
        key,
    } = start_listening_learner(&run_id, &dir, "20480");
    let key_s = key.as_str();

    let (_intruder, _, _) = spawn_logged(
        &actor_bin(),
        &remote_actor_args(&run_id, &endpoint, wrong_key.to_str().unwrap()),
        &dir,
        "intruder",
    );
    wait_for_line(&err, "authentication failed", Duration::from_secs(60));

    let other_run = format!("{run_id}-other");
    let mut other_args = remote_actor_args(&other_run, &endpoint, key_s);
    other_args.extend(["--connect-timeout-s", "2"]);
    let (other, other_out, other_err) = spawn_logged(&actor_bin(), &other_args, &dir, "other-run");
    wait_for_line(
        &err,
        "refused a remote actor of another run",
        Duration::from_secs(60),
    );
    let other = wait_with_timeout(other, Duration::from_secs(60), &other_out, &other_err);
    assert!(
        !other.status.success(),
        "the other run's actor found no learner, and says so"
    );
    assert!(
        other.stderr.contains("no learner of this run answered"),
        "{}",
        other.stderr
    );

    let session =
        zenoh::open(remote::keys::session_config(&[], std::slice::from_ref(&endpoint)).unwrap())
            .wait()
            .unwrap();
    let up = format!("ppo/{run_id}/up/1");
    let secret = std::fs::read(&key).unwrap();
    let run_key = remote::frame::RunKey::derive(secret.trim_ascii_end(), &run_id);
    let put = |message: Vec<u8>| {
        session
            .put(&up, message)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .unwrap();
    };
    // A keyed body the learner cannot read, sent as a keyholder would: a first control frame
    // addressed to nobody earns a welcome naming the learner's session, then one addressed to it.
    let names = protocol::RunNames::new(&run_id).unwrap();
    let own = 0x5e55_1011;
    let (welcomes_tx, welcomes) = std::sync::mpsc::channel();
    let _welcomes = session
        .declare_subscriber(remote::keys::welcome(&names, 1, own))
        .callback(move |sample| {
            let _ = welcomes_tx.send(sample.payload().to_bytes().into_owned());
        })
        .wait()
        .unwrap();
    let address = |to, seq| remote::frame::Address { from: own, to, seq };
    let control = |to, seq| {
        run_key.encode(
            remote::frame::Kind::Control,
            1,
            address(to, seq),
            &[b"not bincode"],
        )
    };
    let mut seq = 0;
    let learner_session = loop {
        seq += 1;
        put(control(remote::frame::Address::ANYONE, seq));
        if let Ok(welcome) = welcomes.recv_timeout(Duration::from_millis(500)) {
            break run_key.decode(&welcome).unwrap().address.from;
        }
        assert!(seq < 60, "no welcome came");
    };
    let oversized = vec![7u8; remote::frame::MAX_FRAME_BYTES + 1];
    for message in [
        vec![b'x'; 120],
        oversized,
        control(learner_session, seq + 1),
    ] {
        put(message);
    }
    wait_for_line(&err, "malformed control message", Duration::from_secs(60));
    let text = std::fs::read_to_string(&err).unwrap();
    assert!(
        text.contains("larger than the"),
        "the oversized message is named:\n{text}"
    );
    assert!(
        text.contains("no PPOZ magic"),
        "the garbage is named:\n{text}"
    );
    session.close().wait().unwrap();

    let (actor, actor_out, actor_err) = spawn_logged(
        &actor_bin(),
        &remote_actor_args(&run_id, &endpoint, key_s),
        &dir,
        "remote",
    );
    let learner = wait_with_timeout(learner, Duration::from_secs(300), &out, &err);
    let stderr = &learner.stderr;
    assert!(learner.status.success(), "learner failed:\n{stderr}");
    let actor = wait_with_timeout(actor, Duration::from_secs(60), &actor_out, &actor_err);
    assert!(
        actor.status.success(),
        "remote actor failed:\n{}",
        actor.stderr
    );
    // The intruder said hello many times; only the two actors of the run were ever admitted.
    assert_eq!(stderr.matches("actor admitted").count(), 2, "{stderr}");
    let metrics = read_metrics(&run_dir);
    assert_eq!(metrics.len(), 10);
    assert!(metrics[0]["system/remote_discarded"].as_u64().unwrap() >= 5);
    let discarded: u64 = stderr
        .lines()
        .find_map(|l| l.split(" batches received over the network, ").nth(1))
        .and_then(|rest| rest.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no closing bridge line:\n{stderr}"));
    assert!(discarded >= 5, "{discarded} discards counted:\n{stderr}");
    assert!(
        !stderr.contains(
            secret
                .trim_ascii_end()
                .iter()
                .map(|&b| b as char)
                .collect::<String>()
                .as_str()
        ),
        "the key was logged"
    );
    drop(_intruder);
    assert_no_leftovers(&run_id);
}
