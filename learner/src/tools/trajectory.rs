//! `learner trajectory`: runs one of our environments open-loop from a forced state under a
//! given action sequence and prints one JSON line per step, so another engine (PyBullet, in
//! `tools/pybullet-check/`) can be compared with it step by step.
//!
//! The first line (`"step": 0`) is the forced state read back, with its observation; every later
//! line is the state, observation, reward and end flags after that step. The run stops at the
//! end of the actions or of the episode (terminated or truncated), whichever comes first.
//!
//! Forced states: `pendulum-swingup` takes `x,xdot,theta,thetadot` (`PendulumSwingup::set_state`);
//! `ant` takes the 8 joint angles in action order, the torso at its reset pose, everything at
//! rest (`Ant::reset_with_joints`).

use crate::cli::TrajectoryArgs;
use envs::ant::{euler_from_quaternion, Ant};
use envs::pendulum::PendulumSwingup;
use envs::{Env, StepResult};
use protocol::EnvId;
use serde_json::{json, Value};
use std::io::Write;
use std::path::PathBuf;
use thiserror::Error;

/// Why a trajectory could not be run; each message names the input at fault.
#[derive(Debug, Error)]
pub enum TrajectoryError {
    /// `--env` is not one of ours.
    #[error("unknown environment {name:?}: expected one of {}", known_envs())]
    UnknownEnv { name: String },
    /// `--state` has the wrong number of values for the env.
    #[error("--state for {env} needs {expected} comma-separated values ({layout}), got {got}")]
    StateLength {
        env: EnvId,
        expected: usize,
        layout: &'static str,
        got: usize,
    },
    /// A value is not a number, or not a finite one.
    #[error("{place}: {value:?} is not a finite number")]
    NotFinite { place: String, value: String },
    /// The actions file cannot be read.
    #[error("cannot read the actions file {path}: {source}")]
    ActionsFile {
        path: PathBuf,
        source: std::io::Error,
    },
    /// An action line has the wrong number of values for the env.
    #[error(
        "{path} line {line}: {env} needs {expected} comma-separated values per action, got {got}"
    )]
    ActionLength {
        path: PathBuf,
        line: usize,
        env: EnvId,
        expected: usize,
        got: usize,
    },
    /// The output could not be written (e.g. a closed pipe).
    #[error("cannot write the trajectory: {0}")]
    Output(#[from] std::io::Error),
}

fn known_envs() -> String {
    EnvId::ALL.map(EnvId::name).join(", ")
}

/// What `--state` holds for each env.
fn state_layout(env: EnvId) -> (usize, &'static str) {
    match env {
        EnvId::PendulumSwingup => (4, "x, xdot, theta, thetadot"),
        EnvId::Ant => (
            envs::ant::ACT_DIM,
            "the 8 joint angles in action order, rad",
        ),
    }
}

/// Parses comma-separated finite numbers; `place` names the input in an error.
fn parse_numbers(text: &str, place: &str) -> Result<Vec<f32>, TrajectoryError> {
    text.split(',')
        .map(|field| {
            let field = field.trim();
            match field.parse::<f32>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(TrajectoryError::NotFinite {
                    place: place.to_owned(),
                    value: field.to_owned(),
                }),
            }
        })
        .collect()
}

/// Parses `--state` for `env`.
pub fn parse_state(env: EnvId, text: &str) -> Result<Vec<f32>, TrajectoryError> {
    let values = parse_numbers(text, "--state")?;
    let (expected, layout) = state_layout(env);
    if values.len() != expected {
        return Err(TrajectoryError::StateLength {
            env,
            expected,
            layout,
            got: values.len(),
        });
    }
    Ok(values)
}

/// Parses an actions file's text: one action per line, `act_dim` comma-separated finite numbers;
/// blank lines are skipped.
pub fn parse_actions(
    env: EnvId,
    text: &str,
    path: &std::path::Path,
) -> Result<Vec<Vec<f32>>, TrajectoryError> {
    let mut actions = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let place = format!("{} line {}", path.display(), i + 1);
        let a = parse_numbers(line, &place)?;
        if a.len() != env.act_dim() {
            return Err(TrajectoryError::ActionLength {
                path: path.to_owned(),
                line: i + 1,
                env,
                expected: env.act_dim(),
                got: a.len(),
            });
        }
        actions.push(a);
    }
    Ok(actions)
}

/// One of our envs, forced to a state, with what a line reports of it.
enum Forced {
    Pendulum(Box<PendulumSwingup>),
    Ant(Box<Ant>),
}

impl Forced {
    /// Builds `env` and forces `state` (already checked by [`parse_state`]); writes the
    /// observation of the forced state.
    fn new(env: EnvId, state: &[f32], obs: &mut [f32]) -> Self {
        match env {
            EnvId::PendulumSwingup => {
                let mut p = Box::new(PendulumSwingup::new());
                p.set_state(state[0], state[1], state[2], state[3]);
                let (x, xd, theta, thetad) = p.joint_state();
                let values = [x, xd, theta.cos(), theta.sin(), thetad];
                obs.copy_from_slice(&values);
                Forced::Pendulum(p)
            }
            EnvId::Ant => {
                let mut a = Box::new(Ant::new());
                let mut q = [0.0; envs::ant::ACT_DIM];
                q.copy_from_slice(state);
                a.reset_with_joints(&q, obs);
                Forced::Ant(a)
            }
        }
    }

    fn env(&mut self) -> &mut dyn Env {
        match self {
            Forced::Pendulum(p) => p.as_mut(),
            Forced::Ant(a) => a.as_mut(),
        }
    }

    /// The full state as JSON fields.
    fn state(&self) -> Value {
        match self {
            Forced::Pendulum(p) => {
                let (x, xdot, theta, thetadot) = p.joint_state();
                json!({ "x": x, "xdot": xdot, "theta": theta, "thetadot": thetadot })
            }
            Forced::Ant(a) => {
                let pose = a.torso_pose();
                let r = pose.rotation;
                json!({
                    "torso_pos": pose.translation.to_array(),
                    "torso_quat_xyzw": [r.x, r.y, r.z, r.w],
                    "torso_rpy": euler_from_quaternion(r),
                    "q": a.joint_positions(),
                })
            }
        }
    }

    /// The reward terms where the env has several (the Ant's five), else none.
    fn terms(&self) -> Option<[f32; 5]> {
        match self {
            Forced::Pendulum(_) => None,
            Forced::Ant(a) => Some(a.reward_terms()),
        }
    }
}

/// Runs `args` and writes the JSON lines to `out`.
pub fn run(args: &TrajectoryArgs, out: &mut impl Write) -> Result<(), TrajectoryError> {
    let env = EnvId::from_name(&args.env).ok_or_else(|| TrajectoryError::UnknownEnv {
        name: args.env.clone(),
    })?;
    let state = parse_state(env, &args.state)?;
    let text =
        std::fs::read_to_string(&args.actions).map_err(|source| TrajectoryError::ActionsFile {
            path: args.actions.clone(),
            source,
        })?;
    let actions = parse_actions(env, &text, &args.actions)?;

    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut forced = Forced::new(env, &state, &mut obs);
    let first = json!({ "step": 0, "state": forced.state(), "obs": obs });
    writeln!(out, "{first}")?;
    for (i, action) in actions.iter().enumerate() {
        let r: StepResult = forced.env().step(action, &mut obs);
        let mut line = json!({
            "step": i + 1,
            "state": forced.state(),
            "obs": obs,
            "reward": r.reward,
            "terminated": r.terminated,
            "truncated": r.truncated,
        });
        if let Some(terms) = forced.terms() {
            line["terms"] = json!(terms);
        }
        writeln!(out, "{line}")?;
        if r.terminated || r.truncated {
            break;
        }
    }
    out.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn args(env: &str, state: &str, actions: &Path) -> TrajectoryArgs {
        TrajectoryArgs {
            env: env.into(),
            state: state.into(),
            actions: actions.to_owned(),
        }
    }

    fn lines(args: &TrajectoryArgs) -> Vec<Value> {
        let mut out = Vec::new();
        run(args, &mut out).unwrap();
        String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    }

    /// Invariant: the first line is the forced state read back; each action gives one line
    /// whose state, observation and reward are the env's own after that step, and the same
    /// input gives the same output.
    #[test]
    fn pendulum_lines_follow_the_env() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("actions.txt");
        std::fs::write(&path, "0.5\n-1\n\n2\n").unwrap();
        let a = args("pendulum-swingup", "0.1, -0.2, 3.0, 0.5", &path);
        let out = lines(&a);
        assert_eq!(out.len(), 4);
        let s0 = &out[0]["state"];
        assert_eq!(s0["x"].as_f64().unwrap() as f32, 0.1);
        assert_eq!(s0["theta"].as_f64().unwrap() as f32, 3.0);
        assert_eq!(out[0]["obs"][2].as_f64().unwrap() as f32, 3.0f32.cos());

        let mut env = PendulumSwingup::new();
        env.set_state(0.1, -0.2, 3.0, 0.5);
        let mut obs = [0.0f32; 5];
        for (line, a) in out[1..].iter().zip([0.5, -1.0, 2.0]) {
            let r = env.step(&[a], &mut obs);
            let got: Vec<f32> = line["obs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap() as f32)
                .collect();
            assert_eq!(got, obs);
            assert_eq!(line["reward"].as_f64().unwrap() as f32, r.reward);
            assert_eq!(
                line["state"]["theta"].as_f64().unwrap() as f32,
                env.joint_state().2
            );
        }
        assert_eq!(lines(&a), out);
    }

    /// Invariant: the Ant starts from the given joint angles at the reset pose and stops at
    /// termination (zero action: it collapses well before 1000 steps), reporting its five terms.
    #[test]
    fn ant_starts_from_the_joints_and_stops_at_termination() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("actions.txt");
        std::fs::write(&path, "0,0,0,0,0,0,0,0\n".repeat(300)).unwrap();
        let q = "0.05,-0.05,0.02,0.0,-0.03,0.01,0.04,-0.02";
        let out = lines(&args("ant", q, &path));
        let q0: Vec<f32> = out[0]["state"]["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(q0, parse_state(EnvId::Ant, q).unwrap());
        assert_eq!(
            out[0]["state"]["torso_pos"][2].as_f64().unwrap() as f32,
            0.75
        );
        let last = out.last().unwrap();
        assert!(
            out.len() < 301 && last["terminated"] == true,
            "{} lines",
            out.len()
        );
        assert_eq!(last["terms"].as_array().unwrap().len(), 5);
    }

    /// Invariant: bad input is refused with an error naming the problem.
    #[test]
    fn bad_input_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.txt");
        std::fs::write(&good, "0\n").unwrap();
        let bad_len = dir.path().join("len.txt");
        std::fs::write(&bad_len, "0\n0,1\n").unwrap();
        let bad_num = dir.path().join("num.txt");
        std::fs::write(&bad_num, "0\nnan\n").unwrap();
        let cases = [
            (args("cartpole", "0,0,0,0", &good), "pendulum-swingup, ant"),
            (args("pendulum-swingup", "0,0,0", &good), "needs 4"),
            (args("pendulum-swingup", "0,0,inf,0", &good), "\"inf\""),
            (args("pendulum-swingup", "0,0,x,0", &good), "\"x\""),
            (
                args("pendulum-swingup", "0,0,0,0", &dir.path().join("none")),
                "cannot read",
            ),
            (
                args("pendulum-swingup", "0,0,0,0", &bad_len),
                "line 2: pendulum-swingup needs 1",
            ),
            (
                args("pendulum-swingup", "0,0,0,0", &bad_num),
                "line 2: \"nan\"",
            ),
            (args("ant", "0,0,0,0", &good), "needs 8"),
        ];
        for (a, expected) in cases {
            let message = run(&a, &mut Vec::new()).unwrap_err().to_string();
            assert!(message.contains(expected), "{a:?}: {message}");
        }
    }
}
