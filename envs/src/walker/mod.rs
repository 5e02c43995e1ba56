//! The walker family: PyBullet's `WalkerBase` robots re-created in rapier3d. The planar ones,
//! `HopperBulletEnv-v0`, `Walker2DBulletEnv-v0` and `HalfCheetahBulletEnv-v0`, are one
//! [`Walker`] built from a [`RobotSpec`] each ([`robots`]); the Ant ([`crate::ant`]) shares the
//! family's numbers ([`spec`]) and keeps its own build (its free root and unnormalized ankle
//! axes).
//!
//! What every walker does, as `WalkerBase` and `WalkerBaseBulletEnv` do: the action is one
//! torque per hinge, `torque_gain · clip(a, −1, 1)`, held over 4 substeps of 4.125 ms; the
//! observation is 8 torso terms (height above the reset height, the sine and cosine of the angle
//! to a target 1 km along +x, the torso COM velocity ×0.3 in the yaw frame, roll, pitch), then
//! per hinge its scaled position and 0.1 × its speed, then the foot contacts of the step before,
//! clipped to ±5; the reward is alive (±1) + progress (the change of −distance/dt of the parts'
//! mean position to the target) + electricity (−2 · mean |a · 0.1 q̇| − 0.1 · mean a²) + joints at
//! limit (−0.1 each) + foot collisions (0: PyBullet's is commented out). An episode ends after
//! 1000 steps, or when alive is −1 where the robot's `_isDone` says so (not HalfCheetah's).
//!
//! The planar root is Bullet's: slide x, slide z and a hinge about y, all at the torso's frame
//! origin (`RobotSpec::root_anchor`), one generic rapier multibody joint on a fixed anchor. The
//! solver settings, contact ERP, drag, joint-limit behaviour and Bullet's explicit velocity-product
//! terms (`crate::velocity_terms`) are the Ant's (`docs/fidelity.md` says why for the Ant); the
//! contact threshold is Bullet's per link, and a capsule's floor contacts are Bullet's persistent
//! manifold's (`crate::bullet_manifold`).

pub mod robots;
mod sim;
pub mod spec;
#[cfg(test)]
mod tests;

pub use robots::{spec_of, HALF_CHEETAH, HOPPER, WALKER2D};
pub use spec::{AliveRule, BodySpec, Capsule, LimbSpec, RobotSpec, SOLVER_ITERATIONS};

use super::{Env, StepResult};
use protocol::EnvId;
use rapier3d::prelude::*;
use rng::Rng;
use sim::{build_sim, scaled_positions, Sim, State, MAX_LIMBS};
use spec::{
    AT_LIMIT, ELECTRICITY_COST, JOINTS_AT_LIMIT_COST, MAX_STEPS, OBS_CLIP, STALL_TORQUE_COST,
};

/// Longest observation of the family's planar robots.
const MAX_OBS: usize = 8 + 2 * MAX_LIMBS + MAX_LIMBS;

/// A planar walker's full state: the root's coordinates `[x, z, pitch]` (Bullet's `ignorex`,
/// `ignorez`, `ignorey` joint positions) and velocities, and the hinge angles and velocities in
/// action order.
#[derive(Debug, Clone, PartialEq)]
pub struct FullState {
    pub root: [Real; 3],
    pub root_vel: [Real; 3],
    pub q: Vec<Real>,
    pub qd: Vec<Real>,
}

/// One planar walker. Owns its rapier world.
pub struct Walker {
    spec: &'static RobotSpec,
    /// PGS iterations per substep; every reset's fresh world keeps them.
    solver_iterations: usize,
    sim: Sim,
    steps: u32,
    /// Φ of the last state.
    potential: f64,
    /// Foot contacts after the last step: the next observation's last entries, and what
    /// HalfCheetah's alive rule reads.
    feet_contact: [f32; MAX_LIMBS],
    /// Reward terms of the last step: alive, progress, electricity, joints at limit, feet.
    terms: [f32; 5],
    last_obs: [f32; MAX_OBS],
    /// The state went non-finite: no further step until the next reset.
    poisoned: bool,
}

impl Walker {
    /// The walker of `spec`, at its zero pose.
    pub fn new(spec: &'static RobotSpec) -> Self {
        Self::with_solver_iterations(spec, SOLVER_ITERATIONS)
    }

    /// The walker of `spec` with `iterations` PGS iterations per physics substep instead of
    /// Bullet's 5: how the engines' unconverged solver residue is told from the model.
    pub fn with_solver_iterations(spec: &'static RobotSpec, iterations: usize) -> Self {
        assert!(iterations >= 1, "a solver needs at least one iteration");
        Self {
            spec,
            solver_iterations: iterations,
            sim: build_sim(spec, iterations),
            steps: 0,
            potential: 0.0,
            feet_contact: [0.0; MAX_LIMBS],
            terms: [0.0; 5],
            last_obs: [0.0; MAX_OBS],
            poisoned: false,
        }
    }

    /// The walker of a planar walker's env id.
    pub fn of(env: EnvId) -> Option<Self> {
        spec_of(env).map(Self::new)
    }

    pub fn spec(&self) -> &'static RobotSpec {
        self.spec
    }

    /// Reward terms of the last step: `[alive, progress, electricity, joints_at_limit,
    /// feet_collision]` (their sum is the reward).
    pub fn reward_terms(&self) -> [f32; 5] {
        self.terms
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Starts a new episode exactly as [`Env::reset`] does, with the hinge angles `q` (action
    /// order, zero velocities) in place of the random draw: the way to start both engines from
    /// the same state. Writes the first observation.
    pub fn reset_with_joints(&mut self, q: &[Real], obs: &mut [f32]) {
        let zeros = [0.0; MAX_LIMBS];
        self.reset_to_state(
            &FullState {
                root: [0.0; 3],
                root_vel: [0.0; 3],
                q: q.to_vec(),
                qd: zeros[..q.len()].to_vec(),
            },
            obs,
        );
    }

    /// Starts a new episode in `state` (foot contacts 0, as after a reset). Every episode starts
    /// in a freshly built world, so it depends only on its start and its actions (exact resume
    /// replays episodes, `rollout::Collector`).
    pub fn reset_to_state(&mut self, state: &FullState, obs: &mut [f32]) {
        let n = self.spec.act_dim();
        assert!(
            state.q.len() == n && state.qd.len() == n,
            "{} has {n} joints",
            self.spec.env
        );
        *self = Self::with_solver_iterations(self.spec, self.solver_iterations);
        self.sim
            .set_state(state.root, state.root_vel, &state.q, &state.qd);
        let s = self.sim.state(self.spec);
        self.potential = s.potential();
        let mut first = [0.0f32; MAX_OBS];
        self.write_obs(&s, &mut first);
        self.last_obs = first;
        let dim = self.spec.obs_dim();
        obs[..dim].copy_from_slice(&first[..dim]);
    }

    /// The full state (what [`Walker::reset_to_state`] sets).
    pub fn full_state(&self) -> FullState {
        let n = self.spec.act_dim();
        let mut q = vec![0.0; n];
        let root = self.sim.coordinates(&mut q);
        let s = self.sim.state(self.spec);
        FullState {
            root,
            root_vel: self.sim.root_velocity(),
            q,
            qd: s.qd[..n].to_vec(),
        }
    }

    /// PyBullet's `calc_state` of `s` with the foot contacts of the step before; every entry
    /// clipped to ±5, a non-finite one written as 0.
    fn write_obs(&self, s: &State, obs: &mut [f32; MAX_OBS]) {
        let n = self.spec.act_dim();
        let [roll, pitch, yaw] = crate::ant::euler_from_quaternion(s.torso.rotation);
        let target_theta = (spec::TARGET[1] - s.mean_xy[1]).atan2(spec::TARGET[0] - s.mean_xy[0]);
        let angle_to_target = target_theta - yaw as f64;
        let (sin_y, cos_y) = (-yaw).sin_cos();
        let v = s.torso_linvel;
        let mut out = [0.0f32; MAX_OBS];
        out[0] = s.torso_com.z - self.spec.initial_z;
        out[1] = angle_to_target.sin() as f32;
        out[2] = angle_to_target.cos() as f32;
        out[3] = 0.3 * (cos_y * v.x - sin_y * v.y);
        out[4] = 0.3 * (sin_y * v.x + cos_y * v.y);
        out[5] = 0.3 * v.z;
        out[6] = roll;
        out[7] = pitch;
        let mut scaled = [0.0f32; MAX_LIMBS];
        scaled_positions(self.spec, &s.q[..n], &mut scaled);
        for j in 0..n {
            out[8 + 2 * j] = scaled[j];
            out[9 + 2 * j] = 0.1 * s.qd[j];
        }
        let feet = self.spec.feet.len();
        out[8 + 2 * n..8 + 2 * n + feet].copy_from_slice(&self.feet_contact[..feet]);
        for (o, v) in obs.iter_mut().zip(out).take(self.spec.obs_dim()) {
            *o = if v.is_finite() {
                v.clamp(-OBS_CLIP, OBS_CLIP)
            } else {
                0.0
            };
        }
    }

    /// PyBullet's `alive_bonus`, read as PyBullet reads it off the observation `obs`: the height
    /// `obs[0] + initial_z` and the pitch `obs[7]`.
    fn alive(&self, obs: &[f32]) -> f32 {
        let pitch = obs[7];
        let alive = match self.spec.alive {
            AliveRule::Upright {
                min_z,
                max_abs_pitch,
            } => obs[0] + self.spec.initial_z > min_z && pitch.abs() < max_abs_pitch,
            AliveRule::NoKneeContact {
                max_abs_pitch,
                forbidden_feet,
            } => {
                pitch.abs() < max_abs_pitch
                    && forbidden_feet.iter().all(|&f| self.feet_contact[f] == 0.0)
            }
        };
        if alive {
            1.0
        } else {
            -1.0
        }
    }

    fn non_finite_result(&mut self, obs: &mut [f32]) -> StepResult {
        let dim = self.spec.obs_dim();
        obs[..dim].copy_from_slice(&self.last_obs[..dim]);
        self.terms = [0.0; 5];
        StepResult::NON_FINITE
    }
}

impl Env for Walker {
    fn id(&self) -> EnvId {
        self.spec.env
    }

    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        let n = self.spec.act_dim();
        let mut q = [0.0; MAX_LIMBS];
        for qj in &mut q[..n] {
            *qj = rng.uniform_range(-0.1, 0.1) as Real;
        }
        self.reset_with_joints(&q[..n], obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepResult {
        let n = self.spec.act_dim();
        if self.poisoned || !action[..n].iter().all(|a| a.is_finite()) {
            // A NaN torque would poison the state: end the episode without stepping.
            return self.non_finite_result(obs);
        }
        let mut a = [0.0f32; MAX_LIMBS];
        let mut torques = [0.0; MAX_LIMBS];
        for j in 0..n {
            a[j] = action[j].clamp(-1.0, 1.0);
            torques[j] = self.spec.limbs[j].torque_gain * a[j];
        }
        let finite = self.sim.advance(self.spec, &torques[..n]);
        let s = self.sim.state(self.spec);
        if !(finite && s.is_finite()) {
            self.poisoned = true;
            return self.non_finite_result(obs);
        }
        self.steps += 1;
        let mut o = [0.0f32; MAX_OBS];
        self.write_obs(&s, &mut o);
        // PyBullet: alive from the contacts of the step before, then the contacts updated.
        let alive = self.alive(&o);
        for (flag, &body) in self.feet_contact.iter_mut().zip(self.spec.feet) {
            *flag = self.sim.touches_floor(body) as u8 as f32;
        }
        let potential = s.potential();
        let progress = (potential - self.potential) as f32;
        self.potential = potential;

        let mut power = 0.0f32;
        let mut stall = 0.0f32;
        let mut at_limit = 0u32;
        for j in 0..n {
            // PyBullet multiplies the action by the observation's joint speeds, 0.1·q̇.
            power += (a[j] * 0.1 * s.qd[j]).abs();
            stall += a[j] * a[j];
            // The observation's scaled position (a clip at ±5 leaves the count as it is).
            at_limit += (o[8 + 2 * j].abs() > AT_LIMIT) as u32;
        }
        let electricity =
            ELECTRICITY_COST * power / n as f32 + STALL_TORQUE_COST * stall / n as f32;
        self.terms = [
            alive,
            progress,
            electricity,
            JOINTS_AT_LIMIT_COST * at_limit as f32,
            0.0,
        ];
        self.last_obs = o;
        let dim = self.spec.obs_dim();
        obs[..dim].copy_from_slice(&o[..dim]);
        StepResult {
            reward: self.terms.iter().sum(),
            terminated: self.spec.terminates && alive < 0.0,
            truncated: self.steps >= MAX_STEPS,
            non_finite: false,
        }
    }

    /// Every capsule of every body, torso first, then the limbs in action order.
    fn segments(&self) -> Vec<super::Segment> {
        let mut out = Vec::new();
        for i in 0..=self.spec.limbs.len() {
            let pose = self.sim.pose(i);
            let origin = if i == 0 {
                Vector::from_array(self.spec.root_anchor)
            } else {
                Vector::from_array(self.spec.limbs[i - 1].anchor)
            };
            for capsule in self.spec.body(i).capsules {
                let (a, b, radius) = capsule.segment();
                out.push(super::Segment {
                    a: (pose * (Vector::from_array(a) - origin)).to_array(),
                    b: (pose * (Vector::from_array(b) - origin)).to_array(),
                    radius,
                });
            }
        }
        out
    }
}
