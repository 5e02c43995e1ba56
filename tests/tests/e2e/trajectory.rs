//! `learner trajectory --actions -`: a policy outside the program closes the loop through pipes.

use e2e::*;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// How long one step's line may take to come back; a line held in a buffer never comes.
const LINE_LIMIT: Duration = Duration::from_secs(60);

/// Invariant: each step's line arrives before the next action is sent (the output is flushed
/// per step, or this driver would wait forever), the loop closed through the pipe gives the
/// lines an actions file of the same actions gives, and closing stdin ends the run cleanly.
#[test]
fn a_driver_closes_the_loop_through_stdin() {
    let start = "0.2,0,3.0,0";
    let mut child = Spawned::from(
        Command::new(learner_bin())
            .args(["trajectory", "--env", "pendulum-swingup", "--state", start])
            .args(["--actions", "-"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("learner starts"),
    );
    let mut stdin = child.child().stdin.take().expect("piped stdin");
    let stdout = child.child().stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if tx.send(line.expect("utf-8 line")).is_err() {
                break;
            }
        }
    });
    let next_line = || -> serde_json::Value {
        let line = rx
            .recv_timeout(LINE_LIMIT)
            .expect("the step's line arrives");
        serde_json::from_str(&line).expect("a JSON line")
    };

    let mut lines = vec![next_line()];
    let mut actions = Vec::new();
    for _ in 0..20 {
        // A feedback policy: push against the cart's velocity, so each action depends on the
        // observation just read.
        let xdot = lines.last().unwrap()["obs"][1].as_f64().unwrap();
        let action = format!("{}", (-2.0 * xdot).clamp(-1.0, 1.0) as f32);
        writeln!(stdin, "{action}").unwrap();
        stdin.flush().unwrap();
        actions.push(action);
        lines.push(next_line());
    }
    drop(stdin);
    assert!(child.child().wait().expect("the learner ends").success());

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("actions.txt");
    std::fs::write(&path, actions.join("\n")).unwrap();
    let from_file = run_learner(
        &[
            "trajectory",
            "--env",
            "pendulum-swingup",
            "--state",
            start,
            "--actions",
            path.to_str().unwrap(),
        ],
        LINE_LIMIT,
    );
    assert!(from_file.status.success(), "{}", from_file.stderr);
    let expected: Vec<serde_json::Value> = from_file
        .stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines, expected);
}
