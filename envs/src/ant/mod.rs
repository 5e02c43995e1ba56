//! `ant`: PyBullet's `AntBulletEnv-v0` re-created in rapier3d (`shared/specs/ENVS.md`, "Common
//! engine facts" and "ant").
//!
//! A free-floating torso sphere with four legs of three capsules each: the upper segment fixed to
//! the torso, a hip (revolute about z, ±40°) and an ankle (revolute, one-sided limits, see
//! [`LEGS`]). The action is 8 joint torques `250·a` N·m held over 4 physics substeps of 4.125 ms.
//! Observation (28) and reward (5 terms) as PyBullet's `WalkerBase`; 1000 steps, terminated when
//! the torso is at or below z = 0.26. Only ant–floor contact pairs exist (collision groups):
//! PyBullet's self-collision never happens in practice (ENVS.md).
//!
//! Design choices, each made by measurement against PyBullet (the measurements:
//! `docs/fidelity.md`, "Why the Ant is built as it is"):
//! - multibody joints (reduced coordinates, like Bullet's `btMultiBody`), not impulse joints:
//!   they cannot drift, and only they reproduce a limit row that only stops and the ankle-axis
//!   quirk;
//! - Bullet's multibody solver settings: 5 PGS iterations per substep, no stabilization pass, no
//!   contact warm start ([`AntConfig::default`]);
//! - Bullet's explicit velocity terms ([`crate::velocity_terms`], [`AntConfig`]'s
//!   `explicit_velocity_terms`) and its contact threshold of 9.37 mm instead of rapier's 20 mm
//!   prediction distance ([`AntConfig`]'s `contact_threshold`);
//! - for speed, the four upper segments welded into the torso body (9 links instead of 13) and an
//!   ankle correction that moves only the feet; the step path allocates nothing of its own; no
//!   CCD, no contact recycling (Bullet recomputes the contacts every substep).
//!
//! PyBullet quirks reproduced, and where:
//! - the ankle axes are unnormalized in Bullet: [`ANKLE_AXIS_LENGTH`] (torque in
//!   `Sim::substep_hook`, position integration in `Sim::scale_ankle_increments`, reported speed in
//!   `Sim::state`, limit ERP in `Sim::substep_hook`);
//! - joint limits only stop motion past the split-impulse threshold and are never pushed back
//!   from deeper: `physics::bullet_limit_softness`, chosen per substep in `Sim::substep_hook`;
//! - multibody contacts are not warm-started: [`AntConfig::default`];
//! - x̄, ȳ average 22 positions including the floor's origin and the 8 massless joint links, read
//!   at the COM: [`NUM_PARTS`], `Sim::state`;
//! - `obs[0]` is z − `initial_z`, the z at reset (0.75): [`INITIAL_Z`];
//! - the foot contact flags lag one step (PyBullet updates them after `calc_state`): `Ant::step`.
//!
//! Not reproduced: PyBullet's very first episode after loading computes its initial potential
//! before the floor joins `parts` (21 positions instead of 22), which gives its first step a
//! progress of about −x̄₀/(22·dt) (the −0.009 of ENVS.md; every later episode's first step
//! gives 0, as ours always does). And PyBullet's electricity cost multiplies the unclipped
//! action; ours the clipped one, which is what PyBullet sees from an agent that clips its actions
//! to the action space before `env.step` (as stable-baselines does); the torque is clipped in
//! both.
//!
//! Files, each using only those listed after it: this one (the [`Ant`] and its episode
//! bookkeeping), `step` (substeps, torques, limit softness, reward terms), `state` (reading and
//! setting the state, the observation), `build` (the rapier world and its handles, `Sim`),
//! `spec` (the model's numbers and [`AntConfig`]); `tests/` by topic.

mod build;
mod spec;
mod state;
mod step;
#[cfg(test)]
mod tests;

pub use spec::{
    joint_range, scaled_position, AntConfig, LegSpec, ACT_DIM, ALIVE_Z, ANKLE_AXIS_LENGTH,
    AT_LIMIT, DT, ELECTRICITY_COST, INITIAL_Z, JOINTS_AT_LIMIT_COST, LEGS, MAX_STEPS, NUM_PARTS,
    OBS_CLIP, OBS_DIM, STALL_TORQUE_COST, SUBSTEPS, SUBSTEP_DT, TARGET, TORQUE_GAIN,
};
pub use state::euler_from_quaternion;

use super::{Env, StepResult};
use build::{build_sim, Sim};
use protocol::EnvId;
use rapier3d::prelude::*;
use rng::Rng;
use spec::{LEG_RADIUS, TORSO_RADIUS};
use state::write_obs;
use step::reward_terms;

/// The Ant's full state: the torso's pose and world-frame COM velocity, the joint angles and
/// velocities (action order, Bullet's coordinates and q̇, see [`ANKLE_AXIS_LENGTH`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FullState {
    pub torso_pos: [Real; 3],
    pub torso_quat_xyzw: [Real; 4],
    pub torso_vel: [Real; 3],
    pub torso_angvel: [Real; 3],
    pub q: [Real; ACT_DIM],
    pub qd: [Real; ACT_DIM],
}

impl FullState {
    /// The torso's Euler angles, Bullet's `getEulerFromQuaternion` (roll, pitch, yaw).
    pub fn torso_rpy(&self) -> [Real; 3] {
        let [x, y, z, w] = self.torso_quat_xyzw;
        euler_from_quaternion(Rotation::from_xyzw(x, y, z, w))
    }
}

/// The Ant. Owns its rapier world.
pub struct Ant {
    /// The world and the handles of the ant's parts.
    sim: Sim,
    config: AntConfig,
    steps: u32,
    /// Φ of the last state (f64, see [`state::State::potential`]).
    potential: f64,
    /// Foot contacts after the last step: the next observation's entries 24–27.
    feet_contact: [f32; 4],
    /// Reward terms of the last step: alive, progress, electricity, joints at limit, feet.
    terms: [f32; 5],
    /// The last finite observation (returned when the state goes non-finite).
    last_obs: [f32; OBS_DIM],
    /// The state went non-finite: no further step until the next reset.
    poisoned: bool,
}

impl Default for Ant {
    fn default() -> Self {
        Self::new()
    }
}

impl Ant {
    pub fn new() -> Self {
        Self::with_config(AntConfig::default())
    }

    pub fn with_config(config: AntConfig) -> Self {
        let mut env = Self {
            sim: build_sim(&config),
            config,
            steps: 0,
            potential: 0.0,
            feet_contact: [0.0; 4],
            terms: [0.0; 5],
            last_obs: [0.0; OBS_DIM],
            poisoned: false,
        };
        env.sim.set_state(
            Pose::from_translation(Vector::new(0.0, 0.0, INITIAL_Z)),
            &[0.0; ACT_DIM],
        );
        env
    }

    /// feet_collision]` (their sum is the reward).
    pub fn reward_terms(&self) -> [f32; 5] {
        self.terms
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Joint angles in action order (PyBullet's `getJointState`).
    pub fn joint_positions(&self) -> [Real; ACT_DIM] {
        self.sim.joint_positions()
    }

    /// The torso pose.
    pub fn torso_pose(&self) -> Pose {
        self.sim.torso_pose()
    }

    /// Starts a new episode exactly as [`Env::reset`] does, with the joint angles `q` (action
    /// order, Bullet's coordinates, zero velocities) in place of the random draw: the way to
    /// start both engines from the same state (`learner trajectory`). Writes the first
    /// observation.
    pub fn reset_with_joints(&mut self, q: &[Real; ACT_DIM], obs: &mut [f32]) {
        // NOTE: every episode starts in a freshly built world, so it depends only on the reset's
        // random draws and the actions: nothing of the last episode carries over (contact
        // warm-start impulses, a non-finite state), and replaying an episode's actions in a new
        // env reproduces it bit for bit, which exact resume relies on (`rollout::Collector`).
        // Building costs ~0.1 ms, once per episode.
        *self = Self::with_config(self.config);
        self.sim
            .set_state(Pose::from_translation(Vector::new(0.0, 0.0, INITIAL_Z)), q);
        self.steps = 0;
        self.feet_contact = [0.0; 4];
        self.terms = [0.0; 5];
        self.observe_start(obs);
    }

    /// Starts a new episode in the full state `state` (the quaternion is normalized). Writes
    /// its observation (foot contacts 0, as after a reset). With [`Ant::full_state`] the way to
    /// step from another engine's state (`learner trajectory --from-states`): one step from each
    /// state of a recorded episode measures the engines' difference where a policy goes, without
    /// the chaos of a long open-loop run.
    pub fn reset_to_state(&mut self, state: &FullState, obs: &mut [f32]) {
        self.reset_with_joints(&state.q, obs);
        let [x, y, z, w] = state.torso_quat_xyzw;
        let torso = Pose::from_parts(
            Vector::from_array(state.torso_pos),
            Rotation::from_xyzw(x, y, z, w).normalize(),
        );
        let velocity = [state.torso_vel, state.torso_angvel].map(Vector::from_array);
        self.sim
            .set_full_state(torso, velocity, &state.q, &state.qd);
        self.observe_start(obs);
    }

    /// The full state (what [`Ant::reset_to_state`] sets).
    pub fn full_state(&self) -> FullState {
        let pose = self.sim.torso_pose();
        let r = pose.rotation;
        let (v, w) = self.sim.world.body_velocity(self.sim.torso);
        let s = self.sim.state();
        FullState {
            torso_pos: pose.translation.to_array(),
            torso_quat_xyzw: [r.x, r.y, r.z, r.w],
            torso_vel: v.to_array(),
            torso_angvel: w.to_array(),
            q: s.q,
            qd: s.qd,
        }
    }

    /// Takes the current state as an episode's first: its potential, and its observation
    /// (written to `obs` and kept as the last finite one).
    fn observe_start(&mut self, obs: &mut [f32]) {
        let s = self.sim.state();
        self.potential = s.potential();
        let mut first = [0.0f32; OBS_DIM];
        write_obs(&s, &self.feet_contact, &mut first);
        self.last_obs = first;
        obs[..OBS_DIM].copy_from_slice(&first);
    }

    fn non_finite_result(&mut self, obs: &mut [f32]) -> StepResult {
        obs[..OBS_DIM].copy_from_slice(&self.last_obs);
        self.terms = [0.0; 5];
        StepResult::NON_FINITE
    }
}

impl Env for Ant {
    fn id(&self) -> EnvId {
        EnvId::Ant
    }

    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        let mut q = [0.0; ACT_DIM];
        for qj in &mut q {
            *qj = rng.uniform_range(-0.1, 0.1) as Real;
        }
        self.reset_with_joints(&q, obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepResult {
        if self.poisoned || !action[..ACT_DIM].iter().all(|a| a.is_finite()) {
            // A NaN torque would poison the state: end the episode without stepping (the state
            // stays intact for a non-finite action).
            return self.non_finite_result(obs);
        }
        let mut a = [0.0f32; ACT_DIM];
        let mut torques = [0.0; ACT_DIM];
        for j in 0..ACT_DIM {
            a[j] = action[j].clamp(-1.0, 1.0);
            torques[j] = TORQUE_GAIN * a[j];
        }
        let finite = self.sim.advance(&torques);
        let s = self.sim.state();
        if !(finite && s.is_finite()) {
            self.poisoned = true;
            return self.non_finite_result(obs);
        }
        self.steps += 1;
        // The observation uses the contacts of the previous step (PyBullet updates
        // `feet_contact` after `calc_state`).
        let mut o = [0.0f32; OBS_DIM];
        write_obs(&s, &self.feet_contact, &mut o);
        self.feet_contact = self.sim.foot_contacts();

        let potential = s.potential();
        let progress = (potential - self.potential) as f32;
        self.potential = potential;
        self.terms = reward_terms(&s, &a, progress);
        self.last_obs = o;
        obs[..OBS_DIM].copy_from_slice(&o);
        StepResult {
            reward: self.terms.iter().sum(),
            terminated: self.terms[0] < 0.0,
            truncated: self.steps >= MAX_STEPS,
            non_finite: false,
        }
    }

    /// The torso sphere first, then per leg in action order its upper segment, thigh and foot.
    fn segments(&self) -> Vec<super::Segment> {
        let pose = |h: RigidBodyHandle| *self.sim.world.bodies[h].position();
        let capsule = |pose: Pose, a: Vector, b: Vector, radius: Real| super::Segment {
            a: (pose * a).to_array(),
            b: (pose * b).to_array(),
            radius,
        };
        let torso = pose(self.sim.torso);
        let mut out = vec![capsule(torso, Vector::ZERO, Vector::ZERO, TORSO_RADIUS)];
        for (leg, spec) in self.sim.legs.iter().zip(&LEGS) {
            // Each body's frame is at its joint, so the capsules start at the frame's origin.
            let d = Vector::new(spec.d[0], spec.d[1], 0.0);
            out.push(capsule(torso, Vector::ZERO, 0.2 * d, LEG_RADIUS));
            out.push(capsule(pose(leg.thigh), Vector::ZERO, 0.2 * d, LEG_RADIUS));
            out.push(capsule(pose(leg.foot), Vector::ZERO, 0.4 * d, LEG_RADIUS));
        }
        out
    }
}
