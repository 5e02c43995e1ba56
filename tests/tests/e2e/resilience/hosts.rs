//! Two hosts on one machine: a learner host and an actor host, each with its own network stack
//! (a network namespace; the two joined by a veth pair) and its own `/dev/shm` (a mount
//! namespace that outlives its processes, as a host's does), made with `ip netns`, `unshare`
//! and `nsenter` as root. Where they cannot be made (not root, no namespaces) the test says so
//! and passes without running.

use super::*;
use e2e::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Runs `program args`; its stderr (or why it could not start) when it fails.
fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let output = Command::new(program)
        .args(args)
        .output()
        .map_err(|e| format!("{program}: {e}"))?;
    if output.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&output.stderr).trim()
        ))
    }
}

/// One emulated host: its network namespace, and the file that keeps its mount namespace.
struct Host {
    netns: String,
    mount_ns: PathBuf,
    address: String,
    veth: String,
}

impl Host {
    /// `program args` started on this host, logged like [`spawn_logged`].
    fn spawn(
        &self,
        program: &Path,
        args: &[&str],
        dir: &Path,
        name: &str,
    ) -> (Spawned, PathBuf, PathBuf) {
        let net = format!("--net=/run/netns/{}", self.netns);
        let mount = format!("--mount={}", self.mount_ns.display());
        let mut wrapped = vec![
            net.as_str(),
            mount.as_str(),
            "--",
            program.to_str().unwrap(),
        ];
        wrapped.extend(args);
        spawn_logged(Path::new("nsenter"), &wrapped, dir, name)
    }
}

/// The two hosts; dropping them removes both namespaces (and the veth pair with them).
struct TwoHosts {
    learner: Host,
    actor: Host,
    /// Holds the mount-namespace files (a private bind mount, as `unshare --mount=` needs).
    ns_dir: PathBuf,
}

impl TwoHosts {
    fn create() -> Result<Self, String> {
        let tag = std::process::id() % 100_000;
        let subnet = 1 + tag % 250;
        let ns_dir = PathBuf::from(format!("/run/ppo-hosts-{tag}"));
        let host = |role: &str, octet: u32| Host {
            netns: format!("ppo-{role}-{tag}"),
            mount_ns: ns_dir.join(format!("{role}.mnt")),
            address: format!("10.77.{subnet}.{octet}"),
            veth: format!("ppo{}{tag}", &role[..1]),
        };
        let hosts = Self {
            learner: host("learner", 1),
            actor: host("actor", 2),
            ns_dir: ns_dir.clone(),
        };
        let dir = ns_dir.to_str().unwrap();
        std::fs::create_dir_all(&ns_dir).map_err(|e| format!("{dir}: {e}"))?;
        run("mount", &["--bind", dir, dir])?;
        run("mount", &["--make-private", dir])?;
        for host in [&hosts.learner, &hosts.actor] {
            run("ip", &["netns", "add", &host.netns])?;
            let mount_ns = host.mount_ns.to_str().unwrap();
            std::fs::write(&host.mount_ns, b"").map_err(|e| format!("{mount_ns}: {e}"))?;
            run(
                "unshare",
                &[
                    &format!("--mount={mount_ns}"),
                    "--propagation",
                    "private",
                    "true",
                ],
            )?;
            run(
                "nsenter",
                &[
                    &format!("--mount={mount_ns}"),
                    "mount",
                    "-t",
                    "tmpfs",
                    "-o",
                    "mode=1777",
                    "tmpfs",
                    "/dev/shm",
                ],
            )?;
        }
        let (l, a) = (&hosts.learner, &hosts.actor);
        run(
            "ip",
            &[
                "link", "add", &l.veth, "type", "veth", "peer", "name", &a.veth,
            ],
        )?;
        for host in [l, a] {
            run("ip", &["link", "set", &host.veth, "netns", &host.netns])?;
            let cidr = format!("{}/24", host.address);
            run(
                "ip",
                &["-n", &host.netns, "addr", "add", &cidr, "dev", &host.veth],
            )?;
            run("ip", &["-n", &host.netns, "link", "set", &host.veth, "up"])?;
            run("ip", &["-n", &host.netns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// The actor host's end of the link up or down.
    fn link(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        let a = &self.actor;
        run("ip", &["-n", &a.netns, "link", "set", &a.veth, state]).unwrap();
    }

    /// Makes the actor host's outgoing link lossy and slow: netem's 30% loss and 200 ms delay
    /// where the kernel has netem, else a token bucket at 256 kbit/s holding up to 200 ms of
    /// queue (some kernels, this CI's among them, build no netem). Returns which.
    fn degrade(&self) -> &'static str {
        let a = &self.actor;
        let netem = [
            "-n", &a.netns, "qdisc", "add", "dev", &a.veth, "root", "netem", "loss", "30%",
            "delay", "200ms",
        ];
        if run("tc", &netem).is_ok() {
            return "netem: 30% loss, 200 ms delay";
        }
        let tbf = [
            "-n", &a.netns, "qdisc", "add", "dev", &a.veth, "root", "tbf", "rate", "256kbit",
            "burst", "4kb", "latency", "200ms",
        ];
        run("tc", &tbf).unwrap();
        "token bucket: 256 kbit/s, up to 200 ms queued (no netem in this kernel)"
    }

    fn restore(&self) {
        let a = &self.actor;
        run(
            "tc",
            &["-n", &a.netns, "qdisc", "del", "dev", &a.veth, "root"],
        )
        .unwrap();
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        for host in [&self.learner, &self.actor] {
            let _ = run("ip", &["netns", "del", &host.netns]);
            let _ = run("umount", &[host.mount_ns.to_str().unwrap()]);
        }
        let _ = run("umount", &[self.ns_dir.to_str().unwrap()]);
        let _ = std::fs::remove_dir_all(&self.ns_dir);
    }
}

/// Writes past the test harness's capture: these numbers belong in CI's log.
fn report(line: &str) {
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// The complete metrics lines so far (none before the file exists).
fn lines_so_far(run_dir: &Path) -> usize {
    std::fs::read(run_dir.join("metrics.jsonl"))
        .map(|bytes| bytes.iter().filter(|&&b| b == b'\n').count())
        .unwrap_or(0)
}

/// Files of `run_id` in `host`'s `/dev/shm`.
fn files_on(host: &Host, run_id: &str) -> Vec<String> {
    let output = Command::new("nsenter")
        .args([
            &format!("--mount={}", host.mount_ns.display()),
            "ls",
            "/dev/shm",
        ])
        .output()
        .expect("nsenter runs");
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .filter(|name| name.contains(run_id))
        .map(str::to_owned)
        .collect()
}

/// Waits until the run has `iterations` more metrics lines than `from`; the seconds it took.
fn wait_for_iterations(run_dir: &Path, from: usize, iterations: usize, limit: Duration) -> f64 {
    let start = Instant::now();
    loop {
        if lines_so_far(run_dir) >= from + iterations {
            return start.elapsed().as_secs_f64();
        }
        assert!(
            start.elapsed() < limit,
            "{iterations} iterations after line {from} did not come within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A learner host and an actor host, as two machines would be: the learner listens on its own
/// address and spawns actor 0 in its own `/dev/shm`; actor 1 runs on the other host and reaches
/// it over the veth link. Faults, one after the other, each after the run has settled: the link
/// down for 10 s; the link lossy and slow for 20 s; the actor host's process killed (a new one
/// started there, as its supervisor would); the learner host's process killed and started
/// again with `--auto-resume`. The run completes; no batch is trained twice (the batch counter
/// rises by N each iteration); what each fault cost is printed.
#[test]
fn two_hosts_survive_a_cut_a_bad_link_and_both_kinds_of_crash() {
    let hosts = match TwoHosts::create() {
        Ok(hosts) => hosts,
        Err(why) => {
            report(&format!(
                "two_hosts_survive…: SKIPPED: cannot make two hosts here (needs root, network and mount namespaces): {why}"
            ));
            return;
        }
    };
    let run_id = run_id("hosts");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let key = dir.join("run.key").to_str().unwrap().to_owned();
    let listen = format!("tcp/{}:7447", hosts.learner.address);
    let total_steps = "163840";
    let iterations = 80;
    let mut args = learner_args(&run_id, run_dir.to_str().unwrap(), total_steps);
    args.extend([
        "--remote-actors",
        "1",
        "--listen",
        &listen,
        "--key-file",
        &key,
        "--auto-resume",
        "--checkpoint-every",
        "2",
        "--batch-timeout-s",
        "120",
    ]);
    let mut actor_args = unit_actor_args(&run_id, "1");
    actor_args.extend(["--connect", &listen, "--key-file", &key]);
    let start_actor = |name: &str| hosts.actor.spawn(&actor_bin(), &actor_args, &dir, name);

    let learner = hosts
        .learner
        .spawn(&learner_bin(), &args, &dir, "learner-1");
    wait_for_line(
        &learner.2,
        "listening for remote actors",
        Duration::from_secs(60),
    );
    let first_actor = start_actor("actor-1");
    wait_for_iterations(&run_dir, 0, 5, Duration::from_secs(120));
    // Three iterations with nothing wrong before each fault: the seconds they took.
    let settled = || {
        let from = lines_so_far(&run_dir);
        wait_for_iterations(&run_dir, from, 3, Duration::from_secs(120))
    };
    let mut costs = Vec::new();
    // What a fault that stops training cost: the wait for the next iteration.
    let cost_of = |fault: &str, started: Instant, from: usize| {
        let back = wait_for_iterations(&run_dir, from, 1, Duration::from_secs(180));
        let total = started.elapsed().as_secs_f64();
        format!(
            "{fault}: next iteration {total:.1} s after the fault began ({back:.1} s after it ended)"
        )
    };

    settled();
    let (from, started) = (lines_so_far(&run_dir), Instant::now());
    hosts.link(false);
    std::thread::sleep(Duration::from_secs(10));
    hosts.link(true);
    costs.push(cost_of("link down 10 s", started, from));

    let healthy = settled() / 3.0;
    let from = lines_so_far(&run_dir);
    let how = hosts.degrade();
    std::thread::sleep(Duration::from_secs(20));
    let during = lines_so_far(&run_dir) - from;
    hosts.restore();
    costs.push(format!(
        "bad link 20 s ({how}): {during} iterations during it, {:.2} s each against {healthy:.2} s on the healthy link",
        20.0 / during.max(1) as f64
    ));

    settled();
    let (from, started) = (lines_so_far(&run_dir), Instant::now());
    signal(first_actor.0.id(), Signal::SIGKILL);
    drop(first_actor);
    let second_actor = start_actor("actor-2");
    cost_of(
        "actor host's process killed, a new one started",
        started,
        from,
    );

    settled();
    let (from, started) = (lines_so_far(&run_dir), Instant::now());
    signal(learner.0.id(), Signal::SIGKILL);
    drop(learner);
    let learner = hosts
        .learner
        .spawn(&learner_bin(), &args, &dir, "learner-2");
    // The resumed run's metrics go back to its checkpoint's iteration.
    wait_for_line(
        &learner.2,
        "resuming from the checkpoint",
        Duration::from_secs(60),
    );
    let resumed_from = lines_so_far(&run_dir).min(from);
    costs.push(cost_of(
        "learner host's process killed, started again with --auto-resume",
        started,
        resumed_from,
    ));

    let finished = wait_with_timeout(learner.0, Duration::from_secs(300), &learner.1, &learner.2);
    assert!(
        finished.status.success(),
        "restarted learner failed:\n{}",
        finished.stderr
    );
    assert!(finished.stderr.contains("resuming from the checkpoint"));
    let metrics = read_metrics(&run_dir);
    assert_eq!(metrics.len(), iterations, "one line per iteration");
    assert_eq!(
        metrics.last().unwrap()["global_step"],
        total_steps.parse::<u64>().unwrap()
    );
    for pair in metrics.windows(2) {
        let counter = |m: &serde_json::Value| m["system/batches_consumed"].as_u64().unwrap();
        assert_eq!(
            counter(&pair[1]) - counter(&pair[0]),
            2,
            "N = 2 batches a step, none twice:\n{}\n{}",
            pair[0],
            pair[1]
        );
    }
    let last = metrics.last().unwrap();
    report("two hosts (network and mount namespaces, veth), swing-up, N = 2 (actor 1 remote):");
    for cost in &costs {
        report(&format!("  {cost}"));
    }
    report(&format!(
        "  at the end: {} batches trained, {} refused (stale or late), {} actor restarts, {} remote batches, {} network messages discarded in the last session",
        last["system/batches_consumed"],
        last["system/batches_discarded"],
        last["system/actor_restarts"],
        last["system/remote_batches"],
        last["system/remote_discarded"],
    ));
    let second = wait_with_timeout(
        second_actor.0,
        Duration::from_secs(60),
        &second_actor.1,
        &second_actor.2,
    );
    assert!(second.status.success(), "{}", second.stderr);
    for host in [&hosts.learner, &hosts.actor] {
        assert_eq!(
            files_on(host, &run_id),
            Vec::<String>::new(),
            "left on {}",
            host.netns
        );
    }
    drop(hosts);
    assert_no_leftovers(&run_id);
}
