//! `inverted-double-pendulum`: PyBullet's `InvertedDoublePendulumBulletEnv-v0`
//! (`inverted_double_pendulum.xml`, `gym_pendulum_envs.py`) on the swing-up's cart and rail: a
//! second pole hinged about y at the first pole's tip, the pair balanced upright.
//!
//! PyBullet's model, measured (`getDynamicsInfo`, `getJointInfo`): the cart as the swing-up's
//! (10.471976 kg), each pole a capsule of radius 0.045 from its hinge to 0.6 m up its axis,
//! 4.198739 kg, COM 0.3 m up, principal inertia (0.217565, 0.217565, 0.020224); no joint
//! damping (the MJCF's 0.05 is not imported), the slider limited to ±1 m, the hinges free.
//! The push is `200·clip(a)` N (the MJCF's gear 500 is unused). Gravity 9.8, one 0.0165 s
//! substep per step.
//!
//! The task: a reset draws both hinge angles from U(−0.1, 0.1), everything else at rest.
//! Observation `[x, ẋ, p_x, cos θ, sin θ, θ̇, cos γ, sin γ, γ̇]` with `p` the second pole's COM;
//! reward `10 − (0.01·p_x² + (p_z + 0.3 − 2)²)`; the episode ends when `p_z + 0.3 ≤ 1`, else
//! after 1000 steps. PyBullet reads `p` with `getLinkState`, whose cached link transform is
//! taken when the step starts: after a step it is the pose before that step (measured: the
//! observation's `p_x` equals the forward kinematics of the state before the step), so the
//! observation's `p_x`, the reward and the end test all lag the joint state by one step, here as
//! there.
//!
//! The multibody is the swing-up's with one more revolute link; its velocity-product terms are
//! integrated explicitly as Bullet does by the walkers' general correction
//! ([`ExplicitVelocityTerms`]), past rapier's energy guard while the cart is inside the rail's
//! limits (its bypass, as Reacher's: in fast swings of the pair the guard would reject Bullet's
//! step), and the slider limit is Bullet's ([`bullet_limit_softness`]).

use super::{insert_rail_and_cart, CART_LINK, DT, GRAVITY, MAX_STEPS, X_LIMIT};
use crate::physics::{bullet_limit_softness, World, BULLET_LIMIT_ERP};
use crate::velocity_terms::ExplicitVelocityTerms;
use crate::{Env, Segment, StepResult};
use protocol::EnvId;
use rapier3d::prelude::*;
use rng::Rng;

/// Slider force per unit action (N).
pub const FORCE_GAIN: Real = 200.0;
/// Observation length.
pub const OBS_DIM: usize = 9;
/// Each pole's length, hinge to tip (m).
pub const POLE_LENGTH: Real = 0.6;
/// The alive bonus per step.
pub const ALIVE_BONUS: f64 = 10.0;
/// The episode ends once the second pole's COM height plus this is at most [`END_HEIGHT`]
/// (PyBullet's `pos_y + 0.3 <= 1`: the +0.3 turns the COM into the tip of MuJoCo's site).
pub const HEIGHT_OFFSET: f64 = 0.3;
pub const END_HEIGHT: f64 = 1.0;
/// The height the distance penalty measures from (PyBullet's `(pos_y + 0.3 − 2)²`).
pub const TARGET_HEIGHT: f64 = 2.0;

const POLE_MASS: Real = 4.198739;
const POLE_COM: [Real; 3] = [0.0, 0.0, 0.3];
const POLE_INERTIA: [Real; 3] = [0.217565, 0.217565, 0.020224];
const POLE_RADIUS: Real = 0.045;
/// Multibody links: 0 the rail, 1 the cart, 2 the first pole, 3 the second.
const POLE_LINK: usize = 2;
const POLE2_LINK: usize = 3;
/// Spatial axis of a hinge angle in a revolute joint's coordinates.
const HINGE_AXIS: usize = 3;

/// The joint state: `(x, ẋ, θ, θ̇, γ, γ̇)`, θ the first hinge (0 upright), γ the second pole's
/// angle relative to the first.
pub type JointState = [Real; 6];

/// The cart with two poles. Owns its rapier world.
pub struct DoublePendulum {
    world: World,
    cart: RigidBodyHandle,
    pole2: RigidBodyHandle,
    multibody: MultibodyIndex,
    explicit_terms: ExplicitVelocityTerms,
    /// The second pole's COM (world x, z) as PyBullet reports it after a step: its pose before
    /// the step; after a reset or a forced state, the current one.
    reported_com: [Real; 2],
    steps: u32,
    /// The state went non-finite: no further step until the next reset.
    poisoned: bool,
}

impl Default for DoublePendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl DoublePendulum {
    pub fn new() -> Self {
        let mut world = World::new(Vector::new(0.0, 0.0, GRAVITY), DT);
        world.params.num_internal_stabilization_iterations = 0;
        let slider = PrismaticJointBuilder::new(Vector::X)
            .limits([-X_LIMIT, X_LIMIT])
            .softness(bullet_limit_softness(0.0, BULLET_LIMIT_ERP, DT))
            .build();
        let (_, cart) = insert_rail_and_cart(&mut world, slider.into());
        let pole_body = || {
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(
                    Vector::from_array(POLE_COM),
                    POLE_MASS,
                    Vector::from_array(POLE_INERTIA),
                ))
        };
        let pole = world.bodies.insert(pole_body());
        let pole2 = world.bodies.insert(pole_body());
        // Revolute about +y: a positive angle turns a pole's z axis towards +x.
        world
            .multibody_joints
            .insert(
                cart,
                pole,
                RevoluteJointBuilder::new(Vector::Y).build(),
                true,
            )
            .expect("a new cart-pole joint is valid");
        let hinge2 = RevoluteJointBuilder::new(Vector::Y)
            .local_anchor1(Vector::new(0.0, 0.0, POLE_LENGTH))
            .build();
        world
            .multibody_joints
            .insert(pole, pole2, hinge2, true)
            .expect("a new pole-pole joint is valid");
        let multibody = world
            .multibody_joints
            .rigid_body_link(pole2)
            .expect("the second pole is a multibody link")
            .multibody;
        // rapier's default revolute damping is 0.1; Bullet imports none here.
        world
            .multibody_joints
            .get_multibody_mut(multibody)
            .expect("the pendulum multibody exists")
            .damping_mut()
            .fill(0.0);
        world.add_drag_body(cart);
        world.add_drag_body(pole);
        world.add_drag_body(pole2);
        world.finalize_mass_properties();
        let mut env = Self {
            world,
            cart,
            pole2,
            multibody,
            explicit_terms: ExplicitVelocityTerms::new(3),
            reported_com: [0.0; 2],
            steps: 0,
            poisoned: false,
        };
        env.set_state([0.0; 6]);
        env
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("the pendulum multibody exists")
    }

    /// `(x, ẋ, θ, θ̇, γ, γ̇)`, as PyBullet's `getJointState` of the slider and both hinges.
    pub fn joint_state(&self) -> JointState {
        let mb = self.multibody();
        let qd = mb.generalized_velocity();
        let coord =
            |link: usize, axis: usize| mb.link(link).expect("pendulum link").joint.coords()[axis];
        [
            coord(CART_LINK, 0),
            qd[0],
            coord(POLE_LINK, HINGE_AXIS),
            qd[1],
            coord(POLE2_LINK, HINGE_AXIS),
            qd[2],
        ]
    }

    /// The second pole's COM now (world x, z).
    fn pole2_com(&self) -> [Real; 2] {
        let com = self.world.bodies[self.pole2].center_of_mass();
        [com.x, com.z]
    }

    /// The second pole's COM as the observation and reward read it (see the module docs).
    pub fn reported_pole2_com(&self) -> [Real; 2] {
        self.reported_com
    }

    /// Forces the joint state `(x, ẋ, θ, θ̇, γ, γ̇)` (read back exactly by
    /// [`Self::joint_state`]) and moves the bodies there; the reported COM becomes the current
    /// one, as after PyBullet's `reset_current_position`. Exact on a fresh env (see
    /// `PendulumSwingup::set_state`). The step count is left alone.
    pub fn set_state(&mut self, [x, xd, theta, thetad, gamma, gammad]: JointState) {
        self.world
            .set_multibody_state(self.multibody, &[x, theta, gamma], &[xd, thetad, gammad]);
        self.reported_com = self.pole2_com();
    }

    /// Writes the observation of the current state (a non-finite entry as 0).
    pub fn write_obs(&self, obs: &mut [f32]) {
        let [x, xd, theta, thetad, gamma, gammad] = self.joint_state();
        let values = [
            x,
            xd,
            self.reported_com[0],
            theta.cos(),
            theta.sin(),
            thetad,
            gamma.cos(),
            gamma.sin(),
            gammad,
        ];
        for (o, v) in obs[..OBS_DIM].iter_mut().zip(values) {
            *o = if v.is_finite() { v } else { 0.0 };
        }
    }

    /// The reward and the end test of the reported COM (f64, as PyBullet's numpy).
    fn reward_and_end([com_x, com_z]: [Real; 2]) -> (f64, bool) {
        let (x, height) = (com_x as f64, com_z as f64 + HEIGHT_OFFSET);
        let distance_penalty = 0.01 * x * x + (height - TARGET_HEIGHT).powi(2);
        (ALIVE_BONUS - distance_penalty, height <= END_HEIGHT)
    }
}

impl Env for DoublePendulum {
    fn id(&self) -> EnvId {
        EnvId::InvertedDoublePendulum
    }

    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        // A fresh world per episode: see the NOTE in `Ant::reset`.
        *self = Self::new();
        let theta = rng.uniform_range(-0.1, 0.1) as Real;
        let gamma = rng.uniform_range(-0.1, 0.1) as Real;
        self.set_state([0.0, 0.0, theta, 0.0, gamma, 0.0]);
        self.steps = 0;
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepResult {
        if self.poisoned {
            obs[..OBS_DIM].fill(0.0);
            return StepResult::NON_FINITE;
        }
        let a = action[0];
        if !a.is_finite() {
            // As the swing-up: end the episode without stepping; the state stays intact.
            self.write_obs(obs);
            return StepResult::NON_FINITE;
        }
        let force = FORCE_GAIN * a.clamp(-1.0, 1.0);
        let before = self.pole2_com();
        let (cart, multibody, gravity, dt) = (
            self.cart,
            self.multibody,
            self.world.gravity,
            self.world.params.dt,
        );
        let explicit_terms = &mut self.explicit_terms;
        let finite = self.world.step_with(1, |bodies, multibodies| {
            if let Some(mb) = multibodies.get_multibody_mut(multibody) {
                if let Some(link) = mb.link_mut(CART_LINK) {
                    let penetration = link.joint.coords()[0].abs() - X_LIMIT;
                    link.joint.data.softness =
                        bullet_limit_softness(penetration, BULLET_LIMIT_ERP, dt);
                    // Nothing else constrains the cart and poles: while the cart is inside the
                    // rail's limits the explicit step may pass rapier's energy guard.
                    explicit_terms.set_guard_bypass(penetration <= 0.0);
                }
            }
            bodies[cart].add_force(Vector::new(force, 0.0, 0.0), false);
            // Last: the correction reads every other force of the substep off the bodies.
            if let Some(mb) = multibodies.get_multibody(multibody) {
                explicit_terms.apply(mb, bodies, gravity, dt);
            }
            if let Some(mb) = multibodies.get_multibody_mut(multibody) {
                explicit_terms.set_guard_armature(mb);
            }
        });
        let after = self.joint_state();
        if !(finite && after.iter().all(|v| v.is_finite())) {
            self.poisoned = true;
            self.write_obs(obs);
            return StepResult::NON_FINITE;
        }
        self.reported_com = before;
        self.steps += 1;
        self.write_obs(obs);
        let (reward, terminated) = Self::reward_and_end(before);
        StepResult {
            reward: reward as f32,
            terminated,
            truncated: self.steps >= MAX_STEPS,
            non_finite: false,
        }
    }

    /// The rail, the cart and the two poles, in that order.
    fn segments(&self) -> Vec<Segment> {
        let mb = self.multibody();
        let pose = |link: usize| {
            let handle = mb.link(link).expect("pendulum link").rigid_body_handle();
            *self.world.bodies[handle].position()
        };
        let capsule = |pose: Pose, a: [Real; 3], b: [Real; 3], radius: Real| Segment {
            a: (pose * Vector::from_array(a)).to_array(),
            b: (pose * Vector::from_array(b)).to_array(),
            radius,
        };
        let mut segments = super::rail_and_cart_segments(pose(0), pose(CART_LINK)).to_vec();
        for link in [POLE_LINK, POLE2_LINK] {
            segments.push(capsule(
                pose(link),
                [0.0; 3],
                [0.0, 0.0, POLE_LENGTH],
                POLE_RADIUS,
            ));
        }
        segments
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::velocity_terms::{assert_stepped_explicitly, GuardCoverage};

    fn env_at(state: JointState) -> DoublePendulum {
        let mut env = DoublePendulum::new();
        env.set_state(state);
        env
    }

    /// The second pole's COM of a fresh env forced to `state` (forward kinematics only).
    fn com_at(state: JointState) -> [Real; 2] {
        env_at(state).pole2_com()
    }

    #[test]
    fn upright_at_rest_is_rewarded_the_alive_bonus_less_the_height_penalty() {
        let mut env = env_at([0.0; 6]);
        let [x, z] = env.reported_pole2_com();
        assert!(x.abs() < 1e-6 && (z - 0.9).abs() < 1e-6, "COM ({x}, {z})");
        let mut obs = [0.0; OBS_DIM];
        let r = env.step(&[0.0], &mut obs);
        // 10 − (0.9 + 0.3 − 2)²: PyBullet's 9.36 for a perfectly upright pair.
        assert!((r.reward - 9.36).abs() < 1e-5, "reward {}", r.reward);
        assert!(!r.terminated && !r.truncated && !r.non_finite);
        assert_eq!(obs[3], 1.0, "cos θ upright");
        assert_eq!(obs[6], 1.0, "cos γ upright");
    }

    #[test]
    fn observation_reward_and_end_read_the_pole_as_it_was_before_the_step() {
        let start = [0.1, 0.3, 0.2, 1.5, -0.3, -2.0];
        let mut env = env_at(start);
        let mut obs = [0.0; OBS_DIM];
        let mut previous = start;
        for _ in 0..5 {
            let r = env.step(&[0.7], &mut obs);
            let lagged = com_at(previous);
            let now = env.pole2_com();
            assert_eq!(obs[2], lagged[0], "p_x is the pre-step pose's");
            assert!(
                (obs[2] - now[0]).abs() > 1e-4,
                "the pole moved within the step"
            );
            let (reward, _) = DoublePendulum::reward_and_end(lagged);
            assert_eq!(r.reward, reward as f32);
            let [x, xd, theta, thetad, gamma, gammad] = env.joint_state();
            assert_eq!(
                obs,
                [
                    x,
                    xd,
                    obs[2],
                    theta.cos(),
                    theta.sin(),
                    thetad,
                    gamma.cos(),
                    gamma.sin(),
                    gammad
                ]
            );
            previous = env.joint_state();
        }
    }

    #[test]
    fn ends_after_the_step_from_a_fallen_pose_not_before() {
        // θ = 1.0: the COM at 0.6·cos 1 + 0.3·cos 1 ≈ 0.49 m, below the 0.7 m end height.
        let mut env = env_at([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let mut obs = [0.0; OBS_DIM];
        assert!(env.step(&[0.0], &mut obs).terminated);
        // Just above the end height at the start of the step: not ended, whatever it falls to.
        let theta = ((0.7 + 0.01) / 0.9f32).acos();
        let mut env = env_at([0.0, 0.0, theta, 3.0, 0.0, 3.0]);
        assert!(!env.step(&[0.0], &mut obs).terminated);
    }

    #[test]
    fn each_step_is_bullets_explicit_acceleration() {
        // Swinging hard, the cart mid-rail: rapier's semi-implicit velocity terms would bend
        // every DoF's acceleration; the correction makes the step Bullet's M⁻¹·(Q − c), the
        // cart's included (its slide is the root joint).
        let start = [0.2, -0.5, 0.4, 3.0, -0.8, -4.0];
        let mut env = env_at(start);
        let mut obs = [0.0; OBS_DIM];
        env.step(&[1.0], &mut obs);
        assert!(env.explicit_terms.corrected());
        let explicit = env.explicit_terms.explicit_acceleration().clone();
        let after = env.joint_state();
        for (dof, (v0, v1)) in [
            (start[1], after[1]),
            (start[3], after[3]),
            (start[5], after[5]),
        ]
        .into_iter()
        .enumerate()
        {
            assert_stepped_explicitly(dof, (v0, v1), &explicit, DT, 1.0);
        }
    }

    #[test]
    fn random_task_episodes_keep_bullets_explicit_step_throughout() {
        // Inside the task's states rapier's energy guard never rejects the corrected solve, so
        // every step is Bullet's (fidelity.md measures the swings beyond the end where it does).
        let mut env = DoublePendulum::new();
        let mut rng = Rng::new(3);
        let mut obs = [0.0; OBS_DIM];
        let mut steps = 0;
        for _ in 0..100 {
            env.reset(&mut rng, &mut obs);
            loop {
                let action = [rng.uniform_range(-1.0, 1.0) as f32];
                let r = env.step(&action, &mut obs);
                steps += 1;
                assert!(
                    env.explicit_terms.corrected(),
                    "step {steps} left uncorrected"
                );
                if r.terminated || r.truncated {
                    break;
                }
            }
        }
        assert!(steps > 1000, "only {steps} steps");
    }

    /// Swung from hanging through the episode's ends (fidelity.md's "hanging" trajectories),
    /// rapier's energy guard would reject the explicit step on dozens of steps; with the bypass
    /// every step that starts with the cart inside the rail's limits is Bullet's, and only steps
    /// that start past them (where the limit acts) may be left alone.
    #[test]
    fn swings_through_the_ends_keep_bullets_explicit_step_inside_the_rail() {
        let mut coverage = GuardCoverage::default();
        let sequences: [fn(usize) -> f32; 2] = [
            |t| if (t / 25) % 2 == 0 { 1.0 } else { -1.0 },
            |t| 0.8 * (2.0 * std::f32::consts::PI * t as f32 / 60.0).sin(),
        ];
        for action in sequences {
            let mut env = env_at([0.0, 0.0, std::f32::consts::PI + 0.05, 0.0, 0.02, 0.0]);
            let mut obs = [0.0; OBS_DIM];
            for t in 0..400 {
                let before = env.joint_state();
                env.step(&[action(t)], &mut obs);
                let after = env.joint_state();
                let inside = before[0].abs() <= X_LIMIT;
                if coverage.record(inside, &env.explicit_terms) && after[0].abs() <= X_LIMIT {
                    let explicit = env.explicit_terms.explicit_acceleration();
                    for (dof, k) in [(0, 1), (1, 3), (2, 5)] {
                        assert_stepped_explicitly(dof, (before[k], after[k]), explicit, DT, 10.0);
                    }
                }
            }
        }
        coverage.assert_covered(700);
    }

    #[test]
    fn resets_both_hinges_within_a_tenth_of_a_radian_at_rest() {
        let mut env = DoublePendulum::new();
        let mut obs = [0.0; OBS_DIM];
        let mut thetas = Vec::new();
        for seed in 0..50 {
            env.reset(&mut Rng::new(seed), &mut obs);
            let [x, xd, theta, thetad, gamma, gammad] = env.joint_state();
            assert_eq!([x, xd, thetad, gammad], [0.0; 4]);
            assert!(
                theta.abs() <= 0.1 && gamma.abs() <= 0.1,
                "θ {theta} γ {gamma}"
            );
            assert_ne!(theta, gamma);
            thetas.push(theta);
        }
        assert!(thetas.iter().any(|&t| t > 0.05) && thetas.iter().any(|&t| t < -0.05));
    }

    #[test]
    fn a_non_finite_action_ends_the_episode_without_stepping() {
        let start = [0.0, 0.0, 0.05, 0.0, -0.02, 0.0];
        let mut env = env_at(start);
        let mut obs = [0.0; OBS_DIM];
        let r = env.step(&[f32::NAN], &mut obs);
        assert!(r.non_finite && r.terminated);
        assert_eq!(env.joint_state(), start);
        assert!(obs.iter().all(|v| v.is_finite()));
    }
}
