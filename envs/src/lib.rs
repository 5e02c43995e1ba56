//! The environments, rapier3d re-creations of the study's PyBullet environments
//! (`shared/specs/ENVS.md`). Gymnasium conventions: `reset` writes the first observation,
//! `step` writes the next one and returns the reward and the two end flags.
//!
//! - [`pendulum`]: the cart-poles: the swing-up (`InvertedPendulumSwingupBulletEnv-v0`), the
//!   balance (`InvertedPendulumBulletEnv-v0`) and the double pendulum
//!   (`InvertedDoublePendulumBulletEnv-v0`, [`pendulum::double`]).
//! - [`ant`]: the quadruped (`AntBulletEnv-v0`).
//! - [`walker`]: the planar walkers (`HopperBulletEnv-v0`, `Walker2DBulletEnv-v0`,
//!   `HalfCheetahBulletEnv-v0`), one family with the Ant.
//! - [`reacher`]: the two-link arm (`ReacherBulletEnv-v0`).
//! - [`physics`]: the rapier world they are built on, and Bullet's joint-limit behaviour.
//!
//! The actor steps them; the learner's tools (eval, render, bench) run them in-process.
//! May depend on: `protocol` (the environment ids and dimensions), `rng`, rapier3d. Never on
//! `model`, `actor` or `learner`: an environment knows nothing of the agent.

pub mod ant;
pub mod bullet_manifold;
pub mod pendulum;
pub mod physics;
pub mod reacher;
pub mod velocity_terms;
pub mod walker;

use protocol::EnvId;
use rng::Rng;

/// What one `step` returns besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// Raw (unnormalized) reward of this step.
    pub reward: f32,
    /// The episode ended inside the MDP (a fall): its value is zero, no bootstrap.
    pub terminated: bool,
    /// The episode was cut by the time limit: bootstrap from V(final observation).
    pub truncated: bool,
    /// The simulator produced a non-finite state; the episode was ended as terminated.
    pub non_finite: bool,
}

impl StepResult {
    /// A step that went (or would have gone) non-finite: no reward, the episode ended as
    /// terminated.
    pub const NON_FINITE: StepResult = StepResult {
        reward: 0.0,
        terminated: true,
        truncated: false,
        non_finite: true,
    };
}

/// One simulated environment. Each actor owns one.
pub trait Env: Send {
    fn id(&self) -> EnvId;
    /// Start a new episode; writes the first observation into `obs` (length `obs_dim`).
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]);
    /// Apply `action` (length `act_dim`, the policy's raw sample) and advance one env step. The
    /// torque or force is the action clipped to [-1, 1]; so is the action in the Ant's and the
    /// walkers' electricity cost, while Reacher's cost reads the raw action, as PyBullet's env
    /// does (SB3 clips before its env steps; PyBullet's walkers would read the raw one too).
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepResult;
    /// The bodies' shapes at their current poses, in world coordinates, for rendering; an env
    /// without a picture returns none.
    fn segments(&self) -> Vec<Segment> {
        Vec::new()
    }
}

/// A capsule of an env's body in world coordinates (a sphere when `a == b`): all a renderer needs
/// to draw these robots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub a: [f32; 3],
    pub b: [f32; 3],
    pub radius: f32,
}

/// Build the environment named by `id`.
pub fn make(id: EnvId) -> Box<dyn Env> {
    match id {
        EnvId::PendulumSwingup | EnvId::InvertedPendulum => {
            let task = pendulum::PendulumTask::of(id).expect("a cart-pole env");
            Box::new(pendulum::PendulumSwingup::with_task(task))
        }
        EnvId::InvertedDoublePendulum => Box::new(pendulum::double::DoublePendulum::new()),
        EnvId::Reacher => Box::new(reacher::Reacher::new()),
        EnvId::Ant => Box::new(ant::Ant::new()),
        EnvId::Hopper => Box::new(walker::Walker::new(&walker::HOPPER)),
        EnvId::Walker2d => Box::new(walker::Walker::new(&walker::WALKER2D)),
        EnvId::HalfCheetah => Box::new(walker::Walker::new(&walker::HALF_CHEETAH)),
    }
}
