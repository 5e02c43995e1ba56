//! `reacher`: PyBullet's `ReacherBulletEnv-v0` (`reacher.xml`, `robot_manipulators.py`,
//! `gym_manipulator_envs.py`): a two-link arm hinged about the vertical in a plane without
//! gravity, its fingertip brought to a target.
//!
//! PyBullet's model as it loads it (`getDynamicsInfo`, `getJointInfo`): each link a capsule of
//! radius 0.01 along its x axis, 0.035605 kg, its COM 0.05 m out, principal inertia (5.9341e-5,
//! 1.4835e-4, 1.4835e-4); the fingertip a sphere welded 0.11 m out along the second link,
//! 0.0041888 kg, inertia 1.6755e-7; the second hinge 0.1 m out along the first link. No joint
//! damping or armature (the MJCF's 1 and 1 are not imported), the shoulder free, the elbow
//! limited to ±3 rad (Bullet's limit rows, [`bullet_limit_softness`]); no collisions (no contact
//! in 750 random steps). Gravity 0, one 0.0165 s substep per step, Bullet's velocity drag on
//! every link, and its bound of 100 rad/s on every joint speed (which a steady push reaches).
//! The torque is `0.05·clip(a)` N·m on each hinge.
//!
//! The task from the source: a reset draws the target's x and y from U(−0.27, 0.27), then the
//! shoulder and elbow angles from U(−3.14, 3.14) (so an elbow can start up to 0.14 rad past its
//! limit), at rest. Observation `[t_x, t_y, d_x, d_y, cos φ, sin φ, 0.1·θ̇, γ/3, 0.1·γ̇]`: the
//! target, `d` the fingertip less the target, and PyBullet's `current_relative_position` of each
//! hinge, `2·(q − mid)/(upper − lower)` over Bullet's limits: for the unlimited shoulder Bullet
//! reports lower 1 and upper 0, so `φ = 1 − 2θ`, not θ (measured). Reward: the change of the
//! potential `−100·|d|`, less `0.1·(|a₀·0.1θ̇| + |a₁·0.1γ̇|) + 0.01·(|a₀| + |a₁|)` (the raw
//! action), less 0.1 while `||γ/3| − 1| < 0.01`; never terminated, truncated after 150 steps.
//! PyBullet reads the fingertip with `getLinkState`, whose cached transform is taken when the
//! step starts: after a step `d` is the fingertip before that step (as the double pendulum's
//! COM), so `d` and the progress lag the joints by one step, here as there; after a reset it is
//! the current one.
//!
//! The fast swings of the light arm make Bullet's explicit velocity-product terms matter; the
//! walkers' correction ([`ExplicitVelocityTerms`]) applies them, past rapier's energy guard
//! while the elbow is inside its limit (its bypass: the guard would reject a quarter of a random
//! policy's steps).

use crate::physics::{bullet_limit_softness, World, BULLET_LIMIT_ERP};
use crate::velocity_terms::ExplicitVelocityTerms;
use crate::{Env, Segment, StepResult};
use protocol::EnvId;
use rapier3d::prelude::*;
use rng::Rng;

/// Observation length.
pub const OBS_DIM: usize = 9;
/// Action length: the shoulder's and the elbow's torque.
pub const ACT_DIM: usize = 2;
/// One env step, one substep (s).
pub const DT: Real = 0.0165;
/// The registered time limit.
pub const MAX_STEPS: u32 = 150;
/// Hinge torque per unit action (N·m).
pub const TORQUE_GAIN: Real = 0.05;
/// The target's reset range on each axis (PyBullet's `TARG_LIMIT`).
pub const TARGET_RANGE: f64 = 0.27;
/// The hinges' reset range: PyBullet's literal 3.14, not π.
#[allow(clippy::approx_constant)]
pub const JOINT_RESET_RANGE: f64 = 3.14;
/// The elbow's limit (rad).
pub const ELBOW_LIMIT: Real = 3.0;

const LINK_LENGTH: Real = 0.1;
const LINK_MASS: Real = 0.035_604_716;
const LINK_COM: [Real; 3] = [0.05, 0.0, 0.0];
const LINK_INERTIA: [Real; 3] = [5.934_119_2e-5, 1.483_529_8e-4, 1.483_529_8e-4];
const LINK_RADIUS: Real = 0.01;
const FINGERTIP_OFFSET: Real = 0.11;
const FINGERTIP_MASS: Real = 0.004_188_79;
const FINGERTIP_INERTIA: Real = 1.675_516e-7;
const FINGERTIP_RADIUS: Real = 0.01;
const TARGET_RADIUS: Real = 0.009;
/// The arm's and the target's plane (m above the floor).
const HEIGHT: Real = 0.01;
/// Multibody links: 0 the base, 1 the first link, 2 the second (the fingertip welded to it).
const LINK0: usize = 1;
const LINK1: usize = 2;
/// Spatial axis of a hinge angle in a revolute joint's coordinates.
const HINGE_AXIS: usize = 3;
/// Bullet's limits of the unlimited shoulder as PyBullet reads them (lower above upper).
const SHOULDER_LIMITS: [f64; 2] = [1.0, 0.0];
const ELECTRICITY_COST: f64 = 0.10;
const STALL_TORQUE_COST: f64 = 0.01;
const STUCK_JOINT_COST: f64 = 0.1;
const POTENTIAL_SCALE: f64 = 100.0;
/// Bullet's bound on every multibody coordinate velocity (`m_maxCoordinateVelocity`, rad/s):
/// a constant push spins the light arm up to it within 100 steps.
const MAX_JOINT_SPEED: Real = 100.0;

/// The hinges' state: `(θ, θ̇, γ, γ̇)`, θ the shoulder (0 along +x), γ the elbow.
pub type JointState = [Real; 4];

/// The full state `learner trajectory` forces: the hinges and the target `(θ, θ̇, γ, γ̇, t_x, t_y)`.
pub type FullState = [Real; 6];

/// The arm and its target. Owns its rapier world.
pub struct Reacher {
    world: World,
    links: [RigidBodyHandle; 2],
    multibody: MultibodyIndex,
    explicit_terms: ExplicitVelocityTerms,
    target: [Real; 2],
    /// The fingertip (world x, y) as PyBullet reports it: before the last step; after a reset
    /// or a forced state, the current one.
    reported_fingertip: [Real; 2],
    potential: f64,
    /// The last step's reward terms: `[progress, electricity, stuck joint]`.
    terms: [f64; 3],
    steps: u32,
    /// The state went non-finite: no further step until the next reset.
    poisoned: bool,
}

impl Default for Reacher {
    fn default() -> Self {
        Self::new()
    }
}

/// PyBullet's `current_relative_position` of a joint at `q` with Bullet's `[lower, upper]`.
fn relative_position(q: f64, [lower, upper]: [f64; 2]) -> f64 {
    let mid = 0.5 * (lower + upper);
    2.0 * (q - mid) / (upper - lower)
}

impl Reacher {
    pub fn new() -> Self {
        let mut world = World::new(Vector::ZERO, DT);
        world.params.num_internal_stabilization_iterations = 0;
        let base = world
            .bodies
            .insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, HEIGHT)));
        let link_part = MassProperties::new(
            Vector::from_array(LINK_COM),
            LINK_MASS,
            Vector::from_array(LINK_INERTIA),
        );
        let fingertip_part = MassProperties::new(
            Vector::new(FINGERTIP_OFFSET, 0.0, 0.0),
            FINGERTIP_MASS,
            Vector::splat(FINGERTIP_INERTIA),
        );
        let link_body = |mass: MassProperties| {
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .translation(Vector::new(0.0, 0.0, HEIGHT))
                .additional_mass_properties(mass)
        };
        let link0 = world.bodies.insert(link_body(link_part));
        let link1 = world.bodies.insert(link_body(link_part + fingertip_part));
        // Revolute about +z: a positive angle turns a link's x axis towards +y.
        world
            .multibody_joints
            .insert(
                base,
                link0,
                RevoluteJointBuilder::new(Vector::Z).build(),
                true,
            )
            .expect("a new shoulder joint is valid");
        let elbow = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(Vector::new(LINK_LENGTH, 0.0, 0.0))
            .limits([-ELBOW_LIMIT, ELBOW_LIMIT])
            .softness(bullet_limit_softness(0.0, BULLET_LIMIT_ERP, DT))
            .build();
        world
            .multibody_joints
            .insert(link0, link1, elbow, true)
            .expect("a new elbow joint is valid");
        let multibody = world
            .multibody_joints
            .rigid_body_link(link1)
            .expect("the second link is a multibody link")
            .multibody;
        // rapier's default revolute damping is 0.1; Bullet imports none here.
        world
            .multibody_joints
            .get_multibody_mut(multibody)
            .expect("the arm multibody exists")
            .damping_mut()
            .fill(0.0);
        world.add_drag_body(link0);
        // Bullet drags the fingertip as its own link.
        world.add_drag_body_with_parts(link1, &[link_part, fingertip_part]);
        world.finalize_mass_properties();
        let mut env = Self {
            world,
            links: [link0, link1],
            multibody,
            explicit_terms: ExplicitVelocityTerms::new(2),
            target: [0.0; 2],
            reported_fingertip: [0.0; 2],
            potential: 0.0,
            terms: [0.0; 3],
            steps: 0,
            poisoned: false,
        };
        env.set_state([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        env
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("the arm multibody exists")
    }

    /// `(θ, θ̇, γ, γ̇)`, as PyBullet's `getJointState` of the shoulder and the elbow.
    pub fn joint_state(&self) -> JointState {
        let mb = self.multibody();
        let qd = mb.generalized_velocity();
        let angle = |link: usize| mb.link(link).expect("arm link").joint.coords()[HINGE_AXIS];
        [angle(LINK0), qd[0], angle(LINK1), qd[1]]
    }

    /// The target (world x, y).
    pub fn target(&self) -> [Real; 2] {
        self.target
    }

    /// The fingertip now (world x, y).
    pub fn fingertip(&self) -> [Real; 2] {
        let pose = self.world.bodies[self.links[1]].position();
        let tip = pose * Vector::new(FINGERTIP_OFFSET, 0.0, 0.0);
        [tip.x, tip.y]
    }

    /// The fingertip as the observation and the reward read it (see the module docs).
    pub fn reported_fingertip(&self) -> [Real; 2] {
        self.reported_fingertip
    }

    /// The last step's reward terms: `[progress, electricity, stuck joint]`.
    pub fn reward_terms(&self) -> [f64; 3] {
        self.terms
    }

    /// Forces `(θ, θ̇, γ, γ̇, t_x, t_y)` (the hinges read back exactly by
    /// [`Self::joint_state`]) and moves the bodies there; the reported fingertip and the
    /// potential become the current ones, as after PyBullet's reset. The step count is left
    /// alone.
    pub fn set_state(&mut self, [theta, thetad, gamma, gammad, tx, ty]: FullState) {
        self.world
            .set_multibody_state(self.multibody, &[theta, gamma], &[thetad, gammad]);
        self.target = [tx, ty];
        self.reported_fingertip = self.fingertip();
        self.potential = self.potential_of(self.reported_fingertip);
    }

    /// `−100·|fingertip − target|` (f64, as PyBullet's numpy).
    fn potential_of(&self, fingertip: [Real; 2]) -> f64 {
        let dx = fingertip[0] as f64 - self.target[0] as f64;
        let dy = fingertip[1] as f64 - self.target[1] as f64;
        -POTENTIAL_SCALE * (dx * dx + dy * dy).sqrt()
    }

    /// Writes the observation of the current state (a non-finite entry as 0).
    pub fn write_obs(&self, obs: &mut [f32]) {
        let [theta, thetad, gamma, gammad] = self.joint_state();
        let phi = relative_position(theta as f64, SHOULDER_LIMITS);
        let gamma_rel = relative_position(gamma as f64, [-ELBOW_LIMIT as f64, ELBOW_LIMIT as f64]);
        let [tx, ty] = self.target;
        let [fx, fy] = self.reported_fingertip;
        let values = [
            tx as f64,
            ty as f64,
            fx as f64 - tx as f64,
            fy as f64 - ty as f64,
            phi.cos(),
            phi.sin(),
            0.1 * thetad as f64,
            gamma_rel,
            0.1 * gammad as f64,
        ];
        for (o, v) in obs[..OBS_DIM].iter_mut().zip(values) {
            *o = if v.is_finite() { v as f32 } else { 0.0 };
        }
    }
}

impl Env for Reacher {
    fn id(&self) -> EnvId {
        EnvId::Reacher
    }

    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        // A fresh world per episode: see the NOTE in `Ant::reset`.
        *self = Self::new();
        // PyBullet's order: the target, then the shoulder and the elbow.
        let tx = rng.uniform_range(-TARGET_RANGE, TARGET_RANGE) as Real;
        let ty = rng.uniform_range(-TARGET_RANGE, TARGET_RANGE) as Real;
        let theta = rng.uniform_range(-JOINT_RESET_RANGE, JOINT_RESET_RANGE) as Real;
        let gamma = rng.uniform_range(-JOINT_RESET_RANGE, JOINT_RESET_RANGE) as Real;
        self.set_state([theta, 0.0, gamma, 0.0, tx, ty]);
        self.steps = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepResult {
        if self.poisoned {
            obs[..OBS_DIM].fill(0.0);
            return StepResult::NON_FINITE;
        }
        let a = [action[0], action[1]];
        if !a.iter().all(|v| v.is_finite()) {
            // As the pendulums: end the episode without stepping; the state stays intact.
            self.write_obs(obs);
            return StepResult::NON_FINITE;
        }
        let torques = a.map(|v| TORQUE_GAIN * v.clamp(-1.0, 1.0));
        let before = self.fingertip();
        let ([link0, link1], multibody, gravity, dt) = (
            self.links,
            self.multibody,
            self.world.gravity,
            self.world.params.dt,
        );
        let explicit_terms = &mut self.explicit_terms;
        let finite = self.world.step_with(1, |bodies, multibodies| {
            if let Some(mb) = multibodies.get_multibody_mut(multibody) {
                if let Some(link) = mb.link_mut(LINK1) {
                    let penetration = link.joint.coords()[HINGE_AXIS].abs() - ELBOW_LIMIT;
                    link.joint.data.softness =
                        bullet_limit_softness(penetration, BULLET_LIMIT_ERP, dt);
                    // Nothing else constrains the arm: while the elbow is inside its limit the
                    // explicit step may pass rapier's energy guard.
                    explicit_terms.set_guard_bypass(penetration <= 0.0);
                }
            }
            // The axes stay vertical: each torque pair acts on its hinge only (the base is
            // fixed and needs none).
            bodies[link0].add_torque(Vector::new(0.0, 0.0, torques[0] - torques[1]), false);
            bodies[link1].add_torque(Vector::new(0.0, 0.0, torques[1]), false);
            // Last: the correction reads every other force of the substep off the bodies.
            if let Some(mb) = multibodies.get_multibody(multibody) {
                explicit_terms.apply(mb, bodies, gravity, dt);
            }
            if let Some(mb) = multibodies.get_multibody_mut(multibody) {
                explicit_terms.set_guard_armature(mb);
            }
        });
        if finite {
            self.world
                .clamp_coordinate_velocities(multibody, MAX_JOINT_SPEED);
        }
        let after = self.joint_state();
        if !(finite && after.iter().all(|v| v.is_finite())) {
            self.poisoned = true;
            obs[..OBS_DIM].fill(0.0);
            return StepResult::NON_FINITE;
        }
        self.reported_fingertip = before;
        self.steps += 1;
        self.write_obs(obs);
        let potential = self.potential_of(before);
        let progress = potential - self.potential;
        self.potential = potential;
        let [_, thetad, gamma, gammad] = after;
        let (a0, a1) = (a[0] as f64, a[1] as f64);
        let electricity = -ELECTRICITY_COST
            * ((a0 * 0.1 * thetad as f64).abs() + (a1 * 0.1 * gammad as f64).abs())
            - STALL_TORQUE_COST * (a0.abs() + a1.abs());
        let gamma_rel = relative_position(gamma as f64, [-ELBOW_LIMIT as f64, ELBOW_LIMIT as f64]);
        let stuck = if (gamma_rel.abs() - 1.0).abs() < 0.01 {
            -STUCK_JOINT_COST
        } else {
            0.0
        };
        self.terms = [progress, electricity, stuck];
        StepResult {
            reward: (progress + electricity + stuck) as f32,
            terminated: false,
            truncated: self.steps >= MAX_STEPS,
            non_finite: false,
        }
    }

    /// The two links, the fingertip and the target, in that order (spheres for the last two).
    fn segments(&self) -> Vec<Segment> {
        let link = |handle: RigidBodyHandle| {
            let pose = self.world.bodies[handle].position();
            Segment {
                a: (pose * Vector::ZERO).to_array(),
                b: (pose * Vector::new(LINK_LENGTH, 0.0, 0.0)).to_array(),
                radius: LINK_RADIUS,
            }
        };
        let [fx, fy] = self.fingertip();
        let [tx, ty] = self.target;
        let ball = |x: Real, y: Real, radius: Real| Segment {
            a: [x, y, HEIGHT],
            b: [x, y, HEIGHT],
            radius,
        };
        vec![
            link(self.links[0]),
            link(self.links[1]),
            ball(fx, fy, FINGERTIP_RADIUS),
            ball(tx, ty, TARGET_RADIUS),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::velocity_terms::{assert_stepped_explicitly, GuardCoverage};

    fn env_at(state: FullState) -> Reacher {
        let mut env = Reacher::new();
        env.set_state(state);
        env
    }

    #[test]
    fn the_fingertip_is_the_two_links_forward_kinematics() {
        let (theta, gamma) = (0.7, -1.9);
        let env = env_at([theta, 0.0, gamma, 0.0, 0.1, -0.2]);
        let [x, y] = env.fingertip();
        let expected_x = 0.1 * theta.cos() + 0.11 * (theta + gamma).cos();
        let expected_y = 0.1 * theta.sin() + 0.11 * (theta + gamma).sin();
        assert!((x - expected_x).abs() < 1e-6 && (y - expected_y).abs() < 1e-6);
        assert_eq!(env.joint_state(), [theta, 0.0, gamma, 0.0]);
    }

    #[test]
    fn the_observation_reads_the_shoulder_as_pybullet_normalizes_it() {
        // PyBullet's first reset of seed 0: θ −2.8827, γ −3.0362, the target (0.0740, −0.1243);
        // its observation, measured.
        let env = env_at([
            -2.882_686_3,
            0.0,
            -3.036_206_4,
            0.0,
            0.073_959_31,
            -0.124_315_17,
        ]);
        let mut obs = [0.0; OBS_DIM];
        env.write_obs(&mut obs);
        let pybullet = [
            0.073_959_31,
            -0.124_315_17,
            -0.067_845,
            0.137_904_54,
            0.885_982_8,
            0.463_718_13,
            0.0,
            -1.012_068_8,
            0.0,
        ];
        for (i, (ours, theirs)) in obs.iter().zip(pybullet).enumerate() {
            assert!(
                (ours - theirs).abs() < 2e-6,
                "obs[{i}]: {ours} against {theirs}"
            );
        }
    }

    #[test]
    fn progress_and_distance_lag_the_joints_by_one_step() {
        let mut env = env_at([0.3, 0.0, 1.2, 0.0, 0.15, 0.1]);
        let mut obs = [0.0; OBS_DIM];
        let start = env.fingertip();
        let first = env.step(&[1.0, -1.0], &mut obs);
        // The first step reports the fingertip from before it: no progress, whatever it moved.
        assert_eq!(env.reported_fingertip(), start);
        assert_ne!(env.fingertip(), start);
        assert_eq!(env.reward_terms()[0], 0.0);
        assert_eq!(obs[2], (start[0] as f64 - 0.15f32 as f64) as f32);
        let moved = env.fingertip();
        env.step(&[0.0, 0.0], &mut obs);
        assert_eq!(env.reported_fingertip(), moved);
        assert!(env.reward_terms()[0] != 0.0);
        assert!(
            first.reward < 0.0,
            "the stall cost of a full push: {}",
            first.reward
        );
    }

    #[test]
    fn each_step_is_bullets_explicit_acceleration() {
        // Both hinges spinning: rapier's semi-implicit velocity terms would bend the
        // accelerations; the correction makes the step Bullet's M⁻¹·(Q − c).
        let start = [0.4, 12.0, -0.8, -20.0, 0.0, 0.0];
        let mut env = env_at(start);
        let mut obs = [0.0; OBS_DIM];
        env.step(&[1.0, -0.5], &mut obs);
        assert!(env.explicit_terms.corrected());
        let explicit = env.explicit_terms.explicit_acceleration().clone();
        let after = env.joint_state();
        for (dof, (v0, v1)) in [(start[1], after[1]), (start[3], after[3])]
            .into_iter()
            .enumerate()
        {
            assert_stepped_explicitly(dof, (v0, v1), &explicit, DT, 1.0);
        }
    }

    /// rapier's energy guard would reject the explicit step on about a quarter of a random
    /// policy's steps; with the bypass every step with the elbow inside its limit is Bullet's,
    /// and only steps that start with it past the limit (where the limit acts) are left alone.
    #[test]
    fn random_episodes_keep_bullets_explicit_step_inside_the_elbow_limit() {
        let mut env = Reacher::new();
        let mut rng = Rng::new(3);
        let mut obs = [0.0; OBS_DIM];
        let mut coverage = GuardCoverage::default();
        for _ in 0..50 {
            env.reset(&mut rng, &mut obs);
            for _ in 0..MAX_STEPS {
                let before = env.joint_state();
                let elbow_inside = before[2].abs() <= ELBOW_LIMIT;
                let action = [0, 1].map(|_| rng.uniform_range(-1.0, 1.0) as f32);
                env.step(&action, &mut obs);
                let after = env.joint_state();
                if coverage.record(elbow_inside, &env.explicit_terms) {
                    let explicit = env.explicit_terms.explicit_acceleration();
                    let crossed = after[2].abs() > ELBOW_LIMIT;
                    for (dof, k) in [(0, 1), (1, 3)] {
                        // A step ending past the limit is still free (Bullet's limit acts from
                        // the next one); only the speed bound changes the free result.
                        if crossed || after[k].abs() == MAX_JOINT_SPEED {
                            continue;
                        }
                        assert_stepped_explicitly(dof, (before[k], after[k]), explicit, DT, 100.0);
                    }
                }
            }
        }
        coverage.assert_covered(5000);
    }

    /// A steady push spins the light arm up to Bullet's 100 rad/s bound within the episode, and
    /// no joint goes faster (without the bound it would run away and go non-finite).
    #[test]
    fn a_steady_push_reaches_bullets_joint_speed_bound_and_stays_there() {
        let mut env = env_at([2.99, 0.0, -2.63, 0.0, 0.24, 0.0]);
        let mut obs = [0.0; OBS_DIM];
        let mut fastest: Real = 0.0;
        for _ in 0..MAX_STEPS {
            let r = env.step(&[0.5, 0.5], &mut obs);
            assert!(!r.non_finite);
            let [_, thetad, _, gammad] = env.joint_state();
            fastest = fastest.max(thetad.abs()).max(gammad.abs());
        }
        assert_eq!(fastest, MAX_JOINT_SPEED);
    }

    #[test]
    fn the_elbow_stops_where_pybullets_does_past_its_limit() {
        // PyBullet from (0, 0, 2.9, 0) under a = (0, 1): the elbow reaches 3.04668 in 6 steps
        // and stays (a penetration deeper than the split threshold is stopped, never pushed
        // back); 0.0156 past the "stuck" band, so it costs nothing there (measured).
        let mut env = env_at([0.0, 0.0, 2.9, 0.0, 0.0, 0.0]);
        let mut obs = [0.0; OBS_DIM];
        for _ in 0..60 {
            env.step(&[0.0, 1.0], &mut obs);
            assert_eq!(env.reward_terms()[2], 0.0);
        }
        let [_, _, gamma, gammad] = env.joint_state();
        assert!((gamma - 3.046_681).abs() < 1e-4, "elbow at {gamma}");
        assert!(gammad.abs() < 1e-3, "elbow moving at {gammad}");
    }

    #[test]
    fn an_elbow_within_a_hundredth_of_its_limit_is_stuck() {
        let mut obs = [0.0; OBS_DIM];
        for (gamma, cost) in [(2.98, -0.1), (-2.98, -0.1), (2.9, 0.0), (0.0, 0.0)] {
            let mut env = env_at([0.0, 0.0, gamma, 0.0, 0.0, 0.0]);
            env.step(&[0.0, 0.0], &mut obs);
            assert_eq!(env.reward_terms()[2], cost, "γ = {gamma}");
        }
    }

    #[test]
    fn resets_spread_the_target_and_the_hinges_over_their_ranges() {
        let mut env = Reacher::new();
        let mut obs = [0.0; OBS_DIM];
        let (mut thetas, mut targets) = (Vec::new(), Vec::new());
        for seed in 0..100 {
            env.reset(&mut Rng::new(seed), &mut obs);
            let [theta, thetad, gamma, gammad] = env.joint_state();
            assert_eq!([thetad, gammad], [0.0; 2]);
            let range = JOINT_RESET_RANGE as Real;
            assert!(theta.abs() <= range && gamma.abs() <= range);
            let [tx, ty] = env.target();
            assert!(tx.abs() <= 0.27 && ty.abs() <= 0.27);
            assert_eq!([obs[0], obs[1]], [tx, ty]);
            thetas.push(theta);
            targets.push(tx);
        }
        assert!(thetas.iter().any(|&t| t > 2.0) && thetas.iter().any(|&t| t < -2.0));
        assert!(targets.iter().any(|&t| t > 0.2) && targets.iter().any(|&t| t < -0.2));
    }

    #[test]
    fn episodes_run_the_registered_150_steps() {
        let mut env = Reacher::new();
        let mut rng = Rng::new(4);
        let mut obs = [0.0; OBS_DIM];
        env.reset(&mut rng, &mut obs);
        for step in 1..=MAX_STEPS {
            let action = [
                rng.uniform_range(-1.0, 1.0) as f32,
                rng.uniform_range(-1.0, 1.0) as f32,
            ];
            let r = env.step(&action, &mut obs);
            assert!(!r.terminated && !r.non_finite);
            assert_eq!(r.truncated, step == MAX_STEPS, "step {step}");
            assert!(obs.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn a_non_finite_action_ends_the_episode_without_stepping() {
        let start = [0.5, 1.0, -0.5, 2.0, 0.1, 0.1];
        let mut env = env_at(start);
        let mut obs = [0.0; OBS_DIM];
        let r = env.step(&[0.3, f32::NAN], &mut obs);
        assert!(r.non_finite && r.terminated);
        assert_eq!(env.joint_state(), [start[0], start[1], start[2], start[3]]);
    }
}
