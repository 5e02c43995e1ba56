//! `learner trajectory`: runs one of our environments open-loop from a forced state under a
//! given action sequence and prints one JSON line per step, so another engine (PyBullet, in
//! `tools/pybullet-check/`) can be compared with it step by step.
//!
//! The first line (`"step": 0`) is the forced state read back, with its observation; every later
//! line is the state, observation, reward and end flags after that step. The run stops at the
//! end of the actions or of the episode (terminated or truncated), whichever comes first
//! (`--through-ends`: the end of the actions).
//!
//! Forced states: `pendulum-swingup` and `inverted-pendulum` take `x,xdot,theta,thetadot`
//! (`PendulumSwingup::set_state`), `inverted-double-pendulum`
//! `x,xdot,theta,thetadot,gamma,gammadot` (`DoublePendulum::set_state`), `reacher`
//! `theta,thetadot,gamma,gammadot,target_x,target_y` (`Reacher::set_state`);
//! `ant` and the planar walkers (`hopper`, `walker2d`, `half-cheetah`) take their joint angles
//! in action order, the torso at its reset pose, everything at rest (`Ant::reset_with_joints`,
//! `Walker::reset_with_joints`).
//!
//! `--actions -` reads the actions from stdin instead, one line at a time, and writes (and
//! flushes) each step's line before it reads the next action: a policy outside this program
//! (`tools/pybullet-check/sb3_transfer.py`) drives the env closed loop through a pipe, reading
//! each observation before it chooses the next action.
//!
//! `--from-states FILE` (the Ant and the planar walkers) instead steps a fresh env once from each
//! line's full state under that line's action (`Ant::reset_to_state`, `Walker::reset_to_state`)
//! and prints one line per input line: how `check.py onestep` measures the engines' one-step
//! difference on the states a policy visits in PyBullet.
//!
//! `--solver-iterations K` (the Ant and the planar walkers) runs the env with K PGS iterations
//! per substep instead of its 5, as `check.py statistics --solver-iterations K` sets PyBullet's
//! `numSolverIterations`: to tell what the solvers' unconverged residue does from what the model
//! does.

use envs::ant::{Ant, AntConfig, FullState};
use envs::pendulum::double::DoublePendulum;
use envs::pendulum::{PendulumSwingup, PendulumTask};
use envs::reacher::Reacher;
use envs::walker::{spec_of, FullState as WalkerState, Walker, SOLVER_ITERATIONS};
use envs::{Env, StepResult};
use protocol::EnvId;
use serde_json::{json, Value};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Arguments of `learner trajectory` (checked by this module, so a bad value
/// gets a message naming it).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct TrajectoryArgs {
    /// The environment (one of `learner names`' envs).
    #[arg(long)]
    pub env: String,
    /// The forced start, comma-separated: pendulum-swingup and inverted-pendulum
    /// x,xdot,theta,thetadot; inverted-double-pendulum x,xdot,theta,thetadot,gamma,gammadot;
    /// reacher theta,thetadot,gamma,gammadot,target_x,target_y; the walkers
    /// (ant, half-cheetah, hopper, walker2d) their joint angles in action order (torso at its
    /// reset pose, at rest).
    #[arg(
        long,
        allow_hyphen_values = true,
        required_unless_present = "from_states"
    )]
    pub state: Option<String>,
    /// One action per line, comma-separated for several dimensions; `-` reads them from stdin
    /// as they come, writing each step's line before reading the next (closed loop).
    #[arg(long, value_name = "FILE", required_unless_present = "from_states")]
    pub actions: Option<PathBuf>,
    /// Instead of one open-loop run: one step from each full state of this JSON-lines file,
    /// printing the state after it. Each line holds the `action` taken there and the state's
    /// fields as a line's `state` prints them: the Ant's `torso_pos`, `torso_quat_xyzw`,
    /// `torso_vel`, `torso_angvel`, `q`, `qd`; a planar walker's `root`, `root_vel`, `q`, `qd`.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["state", "actions"])]
    pub from_states: Option<PathBuf>,
    /// The Ant and the planar walkers: K PGS iterations per physics substep instead of the
    /// environment's 5 (PyBullet's `numSolverIterations`), to compare the engines' solvers at
    /// another count.
    #[arg(long, value_name = "K")]
    pub solver_iterations: Option<usize>,
    /// Keep stepping past the episode's end (a fall, the time limit) until the actions run
    /// out: the physics beyond the task's end, for comparing engines over long forcings.
    #[arg(long, conflicts_with = "from_states")]
    pub through_ends: bool,
}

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
    /// The actions file (or stdin, for `--actions -`) cannot be read.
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
    /// The states file cannot be read.
    #[error("cannot read the states file {path}: {source}")]
    StatesFile {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A line of the states file is not a full state of the env with its action.
    #[error("{path} line {line}: {problem}")]
    StateLine {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    /// `--from-states` is given for an env that has no full-state forcing.
    #[error("--from-states needs the ant or a planar walker (hopper, walker2d, half-cheetah), not {env}")]
    FromStatesEnv { env: EnvId },
    /// `--solver-iterations` is given for an env without a PGS solver of its own to set.
    #[error(
        "--solver-iterations needs an env with a contact solver (ant, hopper, walker2d, \
         half-cheetah), not {env}"
    )]
    SolverIterationsEnv { env: EnvId },
    /// `--solver-iterations` is outside the range a run can use.
    #[error("--solver-iterations must be between 1 and {MAX_SOLVER_ITERATIONS}, got {got}")]
    SolverIterationsRange { got: usize },
    /// `--state` and `--actions` are both needed without `--from-states`.
    #[error("--state and --actions are needed unless --from-states is given")]
    MissingStart,
    /// The output could not be written (e.g. a closed pipe).
    #[error("cannot write the trajectory: {0}")]
    Output(#[from] std::io::Error),
}

/// Beyond this a run only gets slower: both engines' statistics stop moving by 50.
const MAX_SOLVER_ITERATIONS: usize = 1000;

/// `--solver-iterations` checked against `env` and the range (`None`: the environment's own).
fn checked_solver_iterations(
    env: EnvId,
    solver_iterations: Option<usize>,
) -> Result<Option<usize>, TrajectoryError> {
    let Some(iterations) = solver_iterations else {
        return Ok(None);
    };
    if matches!(
        env,
        EnvId::PendulumSwingup
            | EnvId::InvertedPendulum
            | EnvId::InvertedDoublePendulum
            | EnvId::Reacher
    ) {
        return Err(TrajectoryError::SolverIterationsEnv { env });
    }
    if !(1..=MAX_SOLVER_ITERATIONS).contains(&iterations) {
        return Err(TrajectoryError::SolverIterationsRange { got: iterations });
    }
    Ok(Some(iterations))
}

/// The Ant's simulator settings with `solver_iterations` (`None`: the environment's own).
fn ant_config(solver_iterations: Option<usize>) -> AntConfig {
    let mut config = AntConfig::default();
    if let Some(iterations) = solver_iterations {
        config.pgs_iterations = iterations;
    }
    config
}

fn known_envs() -> String {
    EnvId::ALL.map(EnvId::name).join(", ")
}

/// What `--state` holds for each env.
fn state_layout(env: EnvId) -> (usize, &'static str) {
    match env {
        EnvId::PendulumSwingup | EnvId::InvertedPendulum => (4, "x, xdot, theta, thetadot"),
        EnvId::InvertedDoublePendulum => (6, "x, xdot, theta, thetadot, gamma, gammadot"),
        EnvId::Reacher => (6, "theta, thetadot, gamma, gammadot, target_x, target_y"),
        EnvId::Ant => (
            envs::ant::ACT_DIM,
            "the 8 joint angles in action order, rad",
        ),
        EnvId::Hopper => (3, "the 3 joint angles in action order, rad"),
        EnvId::Walker2d | EnvId::HalfCheetah => (6, "the 6 joint angles in action order, rad"),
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

/// Parses one action line (`line_number` from 1, for the error): `act_dim` comma-separated
/// finite numbers.
fn parse_action(
    env: EnvId,
    line: &str,
    path: &Path,
    line_number: usize,
) -> Result<Vec<f32>, TrajectoryError> {
    let place = format!("{} line {line_number}", path.display());
    let a = parse_numbers(line, &place)?;
    if a.len() != env.act_dim() {
        return Err(TrajectoryError::ActionLength {
            path: path.to_owned(),
            line: line_number,
            env,
            expected: env.act_dim(),
            got: a.len(),
        });
    }
    Ok(a)
}

/// Parses an actions file's text: one action per line; blank lines are skipped.
pub fn parse_actions(
    env: EnvId,
    text: &str,
    path: &Path,
) -> Result<Vec<Vec<f32>>, TrajectoryError> {
    text.lines()
        .enumerate()
        .filter(|(_, line)| !line.trim().is_empty())
        .map(|(i, line)| parse_action(env, line, path, i + 1))
        .collect()
}

/// Where `--actions -` names its input in errors.
const STDIN_NAME: &str = "stdin";

/// The actions of an open-loop run: a file, read and checked whole before the first step, or
/// stdin, read one line per step (blank lines skipped) so a driver can close the loop.
enum ActionSource<'a, R: BufRead> {
    File(std::vec::IntoIter<Vec<f32>>),
    Stream {
        input: &'a mut R,
        lines_read: usize,
        line: String,
    },
}

impl<R: BufRead> ActionSource<'_, R> {
    /// The next action, or `None` at the end of the input.
    fn next(&mut self, env: EnvId) -> Result<Option<Vec<f32>>, TrajectoryError> {
        match self {
            ActionSource::File(actions) => Ok(actions.next()),
            ActionSource::Stream {
                input,
                lines_read,
                line,
            } => loop {
                line.clear();
                let read =
                    input
                        .read_line(line)
                        .map_err(|source| TrajectoryError::ActionsFile {
                            path: STDIN_NAME.into(),
                            source,
                        })?;
                if read == 0 {
                    return Ok(None);
                }
                *lines_read += 1;
                if !line.trim().is_empty() {
                    return parse_action(env, line.trim_end(), Path::new(STDIN_NAME), *lines_read)
                        .map(Some);
                }
            },
        }
    }

    fn is_stream(&self) -> bool {
        matches!(self, ActionSource::Stream { .. })
    }
}

/// The Ant's full state as JSON fields (the torso's Euler angles added, Bullet's convention).
fn ant_state(a: &Ant) -> Value {
    let full = a.full_state();
    json!({
        "torso_pos": full.torso_pos,
        "torso_quat_xyzw": full.torso_quat_xyzw,
        "torso_rpy": full.torso_rpy(),
        "q": full.q,
        "torso_vel": full.torso_vel,
        "torso_angvel": full.torso_angvel,
        "qd": full.qd,
    })
}

/// A planar walker's full state as JSON fields.
fn walker_state(w: &Walker) -> Value {
    let full = w.full_state();
    json!({ "root": full.root, "root_vel": full.root_vel, "q": full.q, "qd": full.qd })
}

/// One of our envs, forced to a state, with what a line reports of it.
enum Forced {
    Pendulum(Box<PendulumSwingup>),
    DoublePendulum(Box<DoublePendulum>),
    Reacher(Box<Reacher>),
    Ant(Box<Ant>),
    Walker(Box<Walker>),
}

impl Forced {
    /// Builds `env` (with `solver_iterations` PGS iterations where it has a contact solver,
    /// `None`: its own) and forces `state` (already checked by [`parse_state`]); writes the
    /// observation of the forced state.
    fn new(env: EnvId, state: &[f32], solver_iterations: Option<usize>, obs: &mut [f32]) -> Self {
        match env {
            EnvId::PendulumSwingup | EnvId::InvertedPendulum => {
                let task = PendulumTask::of(env).expect("a cart-pole env");
                let mut p = Box::new(PendulumSwingup::with_task(task));
                p.set_state(state[0], state[1], state[2], state[3]);
                let (x, xd, theta, thetad) = p.joint_state();
                let values = [x, xd, theta.cos(), theta.sin(), thetad];
                obs.copy_from_slice(&values);
                Forced::Pendulum(p)
            }
            EnvId::InvertedDoublePendulum => {
                let mut p = Box::new(DoublePendulum::new());
                let mut joints = [0.0; 6];
                joints.copy_from_slice(state);
                p.set_state(joints);
                p.write_obs(obs);
                Forced::DoublePendulum(p)
            }
            EnvId::Reacher => {
                let mut r = Box::new(Reacher::new());
                let mut full = [0.0; 6];
                full.copy_from_slice(state);
                r.set_state(full);
                r.write_obs(obs);
                Forced::Reacher(r)
            }
            EnvId::Ant => {
                let mut a = Box::new(Ant::with_config(ant_config(solver_iterations)));
                let mut q = [0.0; envs::ant::ACT_DIM];
                q.copy_from_slice(state);
                a.reset_with_joints(&q, obs);
                Forced::Ant(a)
            }
            EnvId::Hopper | EnvId::Walker2d | EnvId::HalfCheetah => {
                let spec = spec_of(env).expect("a planar walker");
                let iterations = solver_iterations.unwrap_or(SOLVER_ITERATIONS);
                let mut w = Box::new(Walker::with_solver_iterations(spec, iterations));
                w.reset_with_joints(state, obs);
                Forced::Walker(w)
            }
        }
    }

    fn env(&mut self) -> &mut dyn Env {
        match self {
            Forced::Pendulum(p) => p.as_mut(),
            Forced::DoublePendulum(p) => p.as_mut(),
            Forced::Reacher(r) => r.as_mut(),
            Forced::Ant(a) => a.as_mut(),
            Forced::Walker(w) => w.as_mut(),
        }
    }

    /// The full state as JSON fields.
    fn state(&self) -> Value {
        match self {
            Forced::Pendulum(p) => {
                let (x, xdot, theta, thetadot) = p.joint_state();
                json!({ "x": x, "xdot": xdot, "theta": theta, "thetadot": thetadot })
            }
            Forced::DoublePendulum(p) => {
                let [x, xdot, theta, thetadot, gamma, gammadot] = p.joint_state();
                json!({
                    "x": x, "xdot": xdot, "theta": theta, "thetadot": thetadot,
                    "gamma": gamma, "gammadot": gammadot,
                    "pole2_com_reported": p.reported_pole2_com(),
                })
            }
            Forced::Reacher(r) => {
                let [theta, thetadot, gamma, gammadot] = r.joint_state();
                json!({
                    "theta": theta, "thetadot": thetadot, "gamma": gamma, "gammadot": gammadot,
                    "target": r.target(), "fingertip": r.fingertip(),
                    "fingertip_reported": r.reported_fingertip(),
                })
            }
            Forced::Ant(a) => ant_state(a),
            Forced::Walker(w) => walker_state(w),
        }
    }

    /// The reward terms where the env has several (the walkers' five, Reacher's progress,
    /// electricity and stuck joint), else none.
    fn terms(&self) -> Option<Value> {
        match self {
            Forced::Pendulum(_) | Forced::DoublePendulum(_) => None,
            Forced::Reacher(r) => Some(json!(r.reward_terms())),
            Forced::Ant(a) => Some(json!(a.reward_terms())),
            Forced::Walker(w) => Some(json!(w.reward_terms())),
        }
    }
}

/// One full ant state and the action taken in it: a line of a `--from-states` file.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntStateAction {
    pub torso_pos: [f32; 3],
    pub torso_quat_xyzw: [f32; 4],
    pub torso_vel: [f32; 3],
    pub torso_angvel: [f32; 3],
    pub q: [f32; envs::ant::ACT_DIM],
    pub qd: [f32; envs::ant::ACT_DIM],
    pub action: [f32; envs::ant::ACT_DIM],
}

impl AntStateAction {
    fn full_state(&self) -> FullState {
        FullState {
            torso_pos: self.torso_pos,
            torso_quat_xyzw: self.torso_quat_xyzw,
            torso_vel: self.torso_vel,
            torso_angvel: self.torso_angvel,
            q: self.q,
            qd: self.qd,
        }
    }

    /// Every value finite and the quaternion of unit length (to 1e-3), or what is wrong.
    fn check(&self) -> Result<(), String> {
        let arrays: [&[f32]; 7] = [
            &self.torso_pos,
            &self.torso_quat_xyzw,
            &self.torso_vel,
            &self.torso_angvel,
            &self.q,
            &self.qd,
            &self.action,
        ];
        if !arrays.iter().all(|a| a.iter().all(|v| v.is_finite())) {
            return Err("a value is not a finite number".into());
        }
        let norm = self
            .torso_quat_xyzw
            .iter()
            .map(|v| v * v)
            .sum::<f32>()
            .sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(format!("torso_quat_xyzw has length {norm}, not 1"));
        }
        Ok(())
    }
}

/// One full planar-walker state and the action taken in it: a line of a walker's
/// `--from-states` file.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkerStateAction {
    pub root: [f32; 3],
    pub root_vel: [f32; 3],
    pub q: Vec<f32>,
    pub qd: Vec<f32>,
    pub action: Vec<f32>,
}

impl WalkerStateAction {
    fn full_state(&self) -> WalkerState {
        WalkerState {
            root: self.root,
            root_vel: self.root_vel,
            q: self.q.clone(),
            qd: self.qd.clone(),
        }
    }

    /// Every value finite and `joints` values in each of `q`, `qd` and `action`, or what is
    /// wrong.
    fn check(&self, joints: usize) -> Result<(), String> {
        for (name, values) in [("q", &self.q), ("qd", &self.qd), ("action", &self.action)] {
            if values.len() != joints {
                return Err(format!(
                    "{name} needs {joints} values, got {}",
                    values.len()
                ));
            }
        }
        let arrays: [&[f32]; 5] = [&self.root, &self.root_vel, &self.q, &self.qd, &self.action];
        if !arrays.iter().all(|a| a.iter().all(|v| v.is_finite())) {
            return Err("a value is not a finite number".into());
        }
        Ok(())
    }
}

/// Parses a `--from-states` file's text (blank lines skipped), each line checked by `check`.
fn parse_lines<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
    check: impl Fn(&T) -> Result<(), String>,
) -> Result<Vec<T>, TrajectoryError> {
    let mut lines = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let problem = |problem: String| TrajectoryError::StateLine {
            path: path.to_owned(),
            line: i + 1,
            problem,
        };
        let parsed: T = serde_json::from_str(line).map_err(|e| problem(e.to_string()))?;
        check(&parsed).map_err(problem)?;
        lines.push(parsed);
    }
    Ok(lines)
}

/// Parses an Ant's `--from-states` file's text (blank lines skipped).
pub fn parse_state_lines(text: &str, path: &Path) -> Result<Vec<AntStateAction>, TrajectoryError> {
    parse_lines(text, path, AntStateAction::check)
}

/// `--from-states`: one step of a fresh env from each line's state under its action; one JSON
/// line per input line, its `state` the state after the step.
fn run_from_states(
    env: EnvId,
    path: &Path,
    solver_iterations: Option<usize>,
    out: &mut impl Write,
) -> Result<(), TrajectoryError> {
    let walker_spec = spec_of(env);
    if env != EnvId::Ant && walker_spec.is_none() {
        return Err(TrajectoryError::FromStatesEnv { env });
    }
    let text = std::fs::read_to_string(path).map_err(|source| TrajectoryError::StatesFile {
        path: path.to_owned(),
        source,
    })?;
    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut write = |i: usize, state: Value, obs: &[f32], r: StepResult, terms: [f32; 5]| {
        let record = json!({
            "line": i + 1,
            "state": state,
            "obs": obs,
            "reward": r.reward,
            "terms": terms,
            "terminated": r.terminated,
        });
        writeln!(out, "{record}")
    };
    if let Some(spec) = walker_spec {
        let lines = parse_lines(&text, path, |line: &WalkerStateAction| {
            line.check(spec.act_dim())
        })?;
        let iterations = solver_iterations.unwrap_or(SOLVER_ITERATIONS);
        let mut walker = Box::new(Walker::with_solver_iterations(spec, iterations));
        for (i, line) in lines.iter().enumerate() {
            walker.reset_to_state(&line.full_state(), &mut obs);
            let r = walker.step(&line.action, &mut obs);
            write(i, walker_state(&walker), &obs, r, walker.reward_terms())?;
        }
    } else {
        let lines = parse_state_lines(&text, path)?;
        let mut ant = Box::new(Ant::with_config(ant_config(solver_iterations)));
        for (i, line) in lines.iter().enumerate() {
            ant.reset_to_state(&line.full_state(), &mut obs);
            let r = ant.step(&line.action, &mut obs);
            write(i, ant_state(&ant), &obs, r, ant.reward_terms())?;
        }
    }
    out.flush()?;
    Ok(())
}

/// Runs `args` and writes the JSON lines to `out`; `input` is what `--actions -` reads (stdin).
pub fn run(
    args: &TrajectoryArgs,
    input: &mut impl BufRead,
    out: &mut impl Write,
) -> Result<(), TrajectoryError> {
    let env = EnvId::from_name(&args.env).ok_or_else(|| TrajectoryError::UnknownEnv {
        name: args.env.clone(),
    })?;
    let solver_iterations = checked_solver_iterations(env, args.solver_iterations)?;
    if let Some(path) = &args.from_states {
        return run_from_states(env, path, solver_iterations, out);
    }
    let (Some(state_text), Some(actions_path)) = (&args.state, &args.actions) else {
        return Err(TrajectoryError::MissingStart);
    };
    let state = parse_state(env, state_text)?;
    let mut actions = if actions_path.as_os_str() == "-" {
        ActionSource::Stream {
            input,
            lines_read: 0,
            line: String::new(),
        }
    } else {
        let text = std::fs::read_to_string(actions_path).map_err(|source| {
            TrajectoryError::ActionsFile {
                path: actions_path.clone(),
                source,
            }
        })?;
        ActionSource::File(parse_actions(env, &text, actions_path)?.into_iter())
    };

    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut forced = Forced::new(env, &state, solver_iterations, &mut obs);
    let first = json!({ "step": 0, "state": forced.state(), "obs": obs });
    writeln!(out, "{first}")?;
    let mut step = 0;
    loop {
        if actions.is_stream() {
            // The driver waits for this line before it sends the next action.
            out.flush()?;
        }
        let Some(action) = actions.next(env)? else {
            break;
        };
        step += 1;
        let r: StepResult = forced.env().step(&action, &mut obs);
        let mut line = json!({
            "step": step,
            "state": forced.state(),
            "obs": obs,
            "reward": r.reward,
            "terminated": r.terminated,
            "truncated": r.truncated,
        });
        if let Some(terms) = forced.terms() {
            line["terms"] = terms;
        }
        writeln!(out, "{line}")?;
        if r.non_finite || ((r.terminated || r.truncated) && !args.through_ends) {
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
            state: Some(state.into()),
            actions: Some(actions.to_owned()),
            from_states: None,
            solver_iterations: None,
            through_ends: false,
        }
    }

    fn lines(args: &TrajectoryArgs) -> Vec<Value> {
        lines_with_input(args, &mut std::io::empty())
    }

    /// The JSON lines of `args` run with `input` as its stdin.
    fn lines_with_input(args: &TrajectoryArgs, input: &mut impl BufRead) -> Vec<Value> {
        let mut out = Vec::new();
        run(args, input, &mut out).unwrap();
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

    /// Invariant: `--actions -` gives the lines the same actions from a file give, reads no
    /// further than the episode's end, and names a bad line of stdin by its number.
    #[test]
    fn stdin_actions_step_like_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("actions.txt");
        let text = "0.5\n-1\n\n2\n";
        std::fs::write(&path, text).unwrap();
        let from_file = lines(&args("pendulum-swingup", "0.1, -0.2, 3.0, 0.5", &path));
        let streamed = args("pendulum-swingup", "0.1, -0.2, 3.0, 0.5", Path::new("-"));
        assert_eq!(lines_with_input(&streamed, &mut text.as_bytes()), from_file);

        // The zero-action ant falls within 300 steps; what follows its end stays unread.
        let zero = "0,0,0,0,0,0,0,0\n";
        let input = zero.repeat(300) + "not an action\n";
        let mut input = std::io::Cursor::new(input);
        let ant = args("ant", "0,0,0,0,0,0,0,0", Path::new("-"));
        let steps = lines_with_input(&ant, &mut input).len() - 1;
        assert!(steps < 300);
        assert_eq!(input.position() as usize, steps * zero.len());

        let message = run(
            &streamed,
            &mut "0.5\n\n0.1,0.2\n".as_bytes(),
            &mut Vec::new(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            message.contains("stdin line 3: pendulum-swingup needs 1"),
            "{message}"
        );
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

    /// Invariant: `--solver-iterations` sets the Ant's PGS iterations: the environment's own
    /// count (5) gives its trajectory exactly, other counts other trajectories once the feet meet
    /// the floor and the joints their stops (a constant half push from a standing start).
    #[test]
    fn solver_iterations_set_the_ants_solver() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("actions.txt");
        std::fs::write(&path, "0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5\n".repeat(60)).unwrap();
        let with = |iterations| {
            lines(&TrajectoryArgs {
                solver_iterations: iterations,
                ..args("ant", "0,0,0,0,0,0,0,0", &path)
            })
        };
        let own = with(None);
        assert_eq!(own.len(), 61);
        assert_eq!(with(Some(5)), own);
        for other in [1, 50] {
            let q = |out: &[Value]| out.last().unwrap()["state"]["q"].clone();
            assert_ne!(q(&with(Some(other))), q(&own), "{other} iterations");
        }
    }

    /// Invariant: `--solver-iterations` sets a planar walker's PGS iterations too (the Hopper
    /// pushing from its reset pose until it falls onto the floor and its joints into their stops).
    #[test]
    fn solver_iterations_set_a_walkers_solver() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("actions.txt");
        std::fs::write(&path, "0.5,0.5,0.5\n".repeat(30)).unwrap();
        let with = |iterations| {
            lines(&TrajectoryArgs {
                solver_iterations: iterations,
                ..args("hopper", "0,0,0", &path)
            })
        };
        let own = with(None);
        assert_eq!(with(Some(5)), own);
        for other in [1, 50] {
            let q = |out: &[Value]| out.last().unwrap()["state"]["q"].clone();
            assert_ne!(q(&with(Some(other))), q(&own), "{other} iterations");
        }
    }

    fn floats(v: &Value) -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    }

    /// A `--from-states` line: `state`'s fields (as `learner trajectory` prints them) and `action`.
    fn state_line(state: &Value, action: &[f32]) -> String {
        let mut line = state.as_object().expect("a state is an object").clone();
        // Printed for reading, not a field of the state: the quaternion holds it.
        line.remove("torso_rpy");
        line.insert("action".into(), json!(action));
        Value::Object(line).to_string()
    }

    fn from_states(path: &Path) -> TrajectoryArgs {
        walker_from_states("ant", path)
    }

    fn walker_from_states(env: &str, path: &Path) -> TrajectoryArgs {
        TrajectoryArgs {
            env: env.into(),
            state: None,
            actions: None,
            from_states: Some(path.to_owned()),
            solver_iterations: None,
            through_ends: false,
        }
    }

    /// Per `--from-states` line, the largest difference over `keys` between the state it
    /// stepped to and the open-loop run's next state, relative to 1 + |value|.
    fn step_differences(stepped: &[Value], run: &[Value], keys: &[&str]) -> Vec<f64> {
        stepped
            .iter()
            .enumerate()
            .map(|(t, line)| {
                assert_eq!(line["line"], t + 1);
                keys.iter()
                    .flat_map(|key| {
                        let got = floats(&line["state"][*key]);
                        let want = floats(&run[t + 1]["state"][*key]);
                        got.into_iter()
                            .zip(want)
                            .map(|(g, w)| (g - w).abs() / (1.0 + w.abs()))
                            .collect::<Vec<_>>()
                    })
                    .fold(0.0, f64::max)
            })
            .collect()
    }

    /// Invariant: `--from-states` steps each line's full state once under its action: fed the
    /// states of an open-loop run (landing and walking on random actions, so contacts, limits and
    /// velocities all matter), it reproduces that run's next states, and another action gives
    /// another state.
    #[test]
    fn from_states_steps_each_state_once() {
        let dir = tempfile::tempdir().unwrap();
        let actions_path = dir.path().join("actions.txt");
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let actions: Vec<Vec<f32>> = (0..60)
            .map(|_| (0..8).map(|_| uniform()).collect())
            .collect();
        let text: String = actions
            .iter()
            .map(|a| a.iter().map(f32::to_string).collect::<Vec<_>>().join(",") + "\n")
            .collect();
        std::fs::write(&actions_path, text).unwrap();
        let q = "0.05,0.6,0.02,-0.6,-0.03,-0.6,0.04,0.6";
        let run = lines(&args("ant", q, &actions_path));
        assert_eq!(run.len(), 61, "the ant stands through 60 random steps");

        let states_path = dir.path().join("states.jsonl");
        let states: String = (0..60)
            .map(|t| state_line(&run[t]["state"], &actions[t]) + "\n")
            .collect();
        std::fs::write(&states_path, states).unwrap();
        let stepped = lines(&from_states(&states_path));
        assert_eq!(stepped.len(), 60);
        let mut per_step = step_differences(
            &stepped,
            &run,
            &["torso_pos", "torso_vel", "torso_angvel", "q", "qd"],
        );
        // In the air (the first steps) a fresh world reproduces the run to f32 rounding; once
        // the feet touch, to ~1e-4 (rapier's contact manifolds keep their points' order from
        // step to step, a fresh world starts it anew), rarely more where a contact or a joint
        // limit row comes and goes on a hair's breadth.
        per_step.sort_by(f64::total_cmp);
        assert!(per_step[30] < 1e-3 && per_step[59] < 0.1, "{per_step:?}");

        let other = dir.path().join("other.jsonl");
        std::fs::write(&other, state_line(&run[10]["state"], &[-1.0; 8])).unwrap();
        let moved = lines(&from_states(&other));
        let (got, want) = (
            floats(&moved[0]["state"]["qd"]),
            floats(&run[11]["state"]["qd"]),
        );
        assert!(got.iter().zip(&want).any(|(g, w)| (g - w).abs() > 0.1));
    }

    /// Invariant: a bad `--from-states` file is refused with an error naming the line and the
    /// problem, and only the ant can be forced to a full state.
    #[test]
    fn bad_state_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let good = r#"{"torso_pos":[0,0,0.5],"torso_quat_xyzw":[0,0,0,1],"torso_vel":[0,0,0],"torso_angvel":[0,0,0],"q":[0,0,0,0,0,0,0,0],"qd":[0,0,0,0,0,0,0,0],"action":[0,0,0,0,0,0,0,0]}"#;
        let cases = [
            (
                good.replace("[0,0,0,1]", "[0,0,0,2]"),
                "line 2: torso_quat_xyzw has length 2",
            ),
            (
                good.replace(r#""q":[0,0,0,0,0,0,0,0]"#, r#""q":[0,0,0]"#),
                "line 2:",
            ),
            (
                good.replace(r#""action""#, r#""actions""#),
                "line 2: unknown field `actions`",
            ),
            (good.replace("0.5", "1e39"), "line 2:"),
            ("not json".to_owned(), "line 2:"),
        ];
        for (i, (bad, expected)) in cases.iter().enumerate() {
            let path = dir.path().join(format!("bad{i}.jsonl"));
            std::fs::write(&path, format!("{good}\n{bad}\n")).unwrap();
            let message = run(&from_states(&path), &mut std::io::empty(), &mut Vec::new())
                .unwrap_err()
                .to_string();
            assert!(message.contains(expected), "{bad}: {message}");
        }
        let path = dir.path().join("good.jsonl");
        std::fs::write(&path, good).unwrap();
        let mut pendulum = from_states(&path);
        pendulum.env = "pendulum-swingup".into();
        let message = run(&pendulum, &mut std::io::empty(), &mut Vec::new())
            .unwrap_err()
            .to_string();
        assert!(message.contains("the ant or a planar walker"), "{message}");
        let missing = TrajectoryArgs {
            from_states: None,
            ..from_states(&path)
        };
        let message = run(&missing, &mut std::io::empty(), &mut Vec::new())
            .unwrap_err()
            .to_string();
        assert!(message.contains("--state and --actions"), "{message}");
        let message = run(
            &from_states(&dir.path().join("none")),
            &mut std::io::empty(),
            &mut Vec::new(),
        )
        .unwrap_err()
        .to_string();
        assert!(message.contains("cannot read the states file"), "{message}");
    }

    /// Invariant: a planar walker's `--from-states` steps each line's full state once: fed the
    /// states of a Hopper's open-loop run (a stance and a fall under small torques), it
    /// reproduces the run's next states; a wrong joint count is refused.
    #[test]
    fn walker_from_states_steps_each_state_once() {
        let dir = tempfile::tempdir().unwrap();
        let actions_path = dir.path().join("actions.txt");
        let actions: Vec<[f32; 3]> = (0..80)
            .map(|t| {
                let t = t as f32;
                [
                    0.1 * (0.7 * t).sin(),
                    0.1 * (1.3 * t + 1.0).cos(),
                    0.1 * (0.4 * t).sin(),
                ]
            })
            .collect();
        let text: String = actions
            .iter()
            .map(|a| format!("{},{},{}\n", a[0], a[1], a[2]))
            .collect();
        std::fs::write(&actions_path, text).unwrap();
        let run = lines(&args("hopper", "0.05,-0.03,0.02", &actions_path));
        let steps = run.len() - 1;
        assert!(steps > 10, "the hopper falls after {steps} steps");

        let states_path = dir.path().join("states.jsonl");
        let states: String = (0..steps)
            .map(|t| state_line(&run[t]["state"], &actions[t]) + "\n")
            .collect();
        std::fs::write(&states_path, states).unwrap();
        let stepped = lines(&walker_from_states("hopper", &states_path));
        assert_eq!(stepped.len(), steps);
        let per_step = step_differences(&stepped, &run, &["root", "root_vel", "q", "qd"]);
        // Until the foot lands a fresh world reproduces the run to the last bit (nothing is
        // warm-started, and the pose a step reports is taken within that step); after, the run's
        // contact manifolds keep points from earlier substeps that a fresh world has not found
        // yet (Bullet's, `envs::bullet_manifold`), which moves some steps, rarely by much.
        assert!(per_step[..5].iter().all(|&d| d == 0.0), "{per_step:?}");
        let mut sorted = per_step.clone();
        sorted.sort_by(f64::total_cmp);
        assert!(
            sorted[steps / 2] < 1e-3 && sorted[steps - 1] < 0.5,
            "{per_step:?}"
        );
        assert_eq!(
            stepped[steps - 1]["terminated"],
            run[steps]["terminated"],
            "the fall is the same step's"
        );

        let short = state_line(&run[3]["state"], &actions[3]).replace(
            &format!("\"action\":{}", json!(actions[3])),
            "\"action\":[0.0,0.0]",
        );
        let bad_path = dir.path().join("bad.jsonl");
        std::fs::write(&bad_path, short).unwrap();
        let message = run_error(&walker_from_states("hopper", &bad_path));
        assert!(
            message.contains("line 1: action needs 3 values, got 2"),
            "{message}"
        );
    }

    fn run_error(args: &TrajectoryArgs) -> String {
        run(args, &mut std::io::empty(), &mut Vec::new())
            .unwrap_err()
            .to_string()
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
            (
                args("cartpole", "0,0,0,0", &good),
                "pendulum-swingup, inverted-pendulum, inverted-double-pendulum, ant",
            ),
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
            (
                TrajectoryArgs {
                    solver_iterations: Some(5),
                    ..args("pendulum-swingup", "0,0,0,0", &good)
                },
                "--solver-iterations needs an env with a contact solver (ant, hopper, walker2d, \
                 half-cheetah), not pendulum-swingup",
            ),
            (
                TrajectoryArgs {
                    solver_iterations: Some(0),
                    ..args("ant", "0,0,0,0,0,0,0,0", &good)
                },
                "--solver-iterations must be between 1 and 1000, got 0",
            ),
        ];
        for (a, expected) in cases {
            let message = run(&a, &mut std::io::empty(), &mut Vec::new())
                .unwrap_err()
                .to_string();
            assert!(message.contains(expected), "{a:?}: {message}");
        }
    }
}
