//! Actors on other hosts: a remote actor in its own iceoryx2 domain joins over zenoh (TCP on
//! loopback here), authenticated with the run's key file.

use e2e::*;

use std::time::Duration;

/// A free TCP port on loopback for the learner to listen on.
fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    listener.local_addr().expect("address").port()
}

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

/// Shared-memory files of the remote actors' private domains of this run (`iox2_ppo_<run>.`).
fn domain_files(run_id: &str) -> Vec<String> {
    let prefix = format!("iox2_ppo_{run_id}.");
    std::fs::read_dir("/dev/shm")
        .map(|entries| {
            entries
                .flatten()
                .filter_map(|e| e.file_name().to_str().map(str::to_owned))
                .filter(|name| name.starts_with(&prefix))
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
    let run_dir = dir.join("run");
    let key = dir.join("run.key");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (run_dir_s, key_s) = (run_dir.to_str().unwrap(), key.to_str().unwrap());
    let (learner, out, err) = spawn_logged(
        &learner_bin(),
        &learner_args(&run_id, run_dir_s, &endpoint, key_s, "200000"),
        &dir,
        "learner",
    );
    wait_for_line(&err, "listening for remote actors", Duration::from_secs(60));
    let (actor, actor_out, actor_err) = spawn_logged(
        &actor_bin(),
        &remote_actor_args(&run_id, &endpoint, key_s),
        &dir,
        "remote",
    );
    wait_for_line(&actor_err, "actor connected", Duration::from_secs(60));
    let maps = std::fs::read_to_string(format!("/proc/{}/maps", actor.id())).unwrap();
    assert!(
        !maps.contains(&format!("iox2_ppo_{run_id}_")),
        "the remote actor mapped the learner's shared memory:\n{maps}"
    );
    assert!(maps.contains(&format!("iox2_ppo_{run_id}.")), "{maps}");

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
    let last = mean_recent_return(&metrics, 10).expect("episodes finished");
    let first = mean_recent_return(&metrics[..5], 5).expect("early episodes finished");
    assert!(last > -500.0, "mean return of the last iterations is {last:.1} (first {first:.1}); a random policy gets about -900");
    assert!(
        last > first + 200.0,
        "return did not improve: {first:.1} -> {last:.1}"
    );
    assert_eq!(stderr.matches("actor admitted").count(), 2, "{stderr}");
    assert!(stderr.contains("remote actor says hello"), "{stderr}");
    let batches = remote_batches(stderr);
    assert!(
        batches as usize >= metrics.len(),
        "{batches} remote batches for {} iterations",
        metrics.len()
    );
    assert_no_leftovers(&run_id);
    assert_eq!(domain_files(&run_id), Vec::<String>::new());
    let _ = std::fs::remove_dir_all(&dir);
}
