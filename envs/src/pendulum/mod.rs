//! `pendulum-swingup`: PyBullet's `InvertedPendulumSwingupBulletEnv-v0` re-created in rapier3d
//! (`shared/specs/ENVS.md`, "Common engine facts" and "pendulum-swingup"), and
//! `inverted-pendulum`, its `InvertedPendulumBulletEnv-v0`: the same robot
//! (`inverted_pendulum.xml`) and physics, another task ([`PendulumTask`]).
//!
//! A cart slides along x on a prismatic joint from a static rail (soft limits ±1 m); a pole hangs
//! from a revolute joint about y at the cart origin. The action pushes the cart with `100·a` N.
//! Observation `[x, ẋ, cos θ, sin θ, θ̇]`, 1000 steps. The swing-up starts hanging, θ = 3.1415 +
//! U(−0.1, 0.1), is rewarded `cos θ` and never terminated; the balance task starts upright,
//! θ = U(−0.1, 0.1), is rewarded 1 per step and ends after the step that leaves |θ| > 0.2
//! (`gym_pendulum_envs.py`).
//!
//! NOTE: multibody joints, not impulse joints. The rail, cart and pole are one rapier multibody
//! (reduced coordinates, as Bullet's `btMultiBody` that PyBullet builds this robot from): x and
//! θ are the joint coordinates themselves (θ unwrapped by construction, the hinge cannot drift),
//! the integration is Bullet's semi-implicit Euler with one substep, and the limit is a row on
//! the slider coordinate like `btMultiBodyJointLimitConstraint`. Measured with the same masses
//! and drag, θ₀ = 3.1415 + 0.0275 (see the tests), free-swing amplitude as in
//! `free_swing_drag_decay`, one core of a loaded 2-core machine:
//! - multibody, 1 substep: x after 30 full pushes 0.8853 (reference 0.8853), free-swing amplitude
//!   0.557 / 0.200 after 1000 / 2800 steps (reference 0.557 / 0.200), 215k–300k env steps/s;
//! - impulse joints, 1 substep: x 0.8851, but amplitude 0.450 / 0.163 (the hinge drifts 4 mm and
//!   the joint solve damps the swing), 127k steps/s for the bare physics step;
//! - impulse joints, 4 substeps: amplitude 0.524 / 0.189 (hinge drift 0.25 mm), and x 0.8656 as
//!   substepping changes the integrator, 53k steps/s.
//!
//! So impulse joints are neither as accurate nor faster.

pub mod double;

use super::physics::World;
use super::{Env, StepResult};
use protocol::EnvId;
use rapier3d::prelude::*;
use rng::Rng;

/// Env step length (s); one physics substep per env step.
pub const DT: Real = 0.0165;
/// Slider force per unit action (N).
pub const FORCE_GAIN: Real = 100.0;
/// Cart travel limits along the rail (m).
pub const X_LIMIT: Real = 1.0;
/// Episode length (steps).
pub const MAX_STEPS: u32 = 1000;
/// The initial hinge angle is `THETA0 + U(−0.1, 0.1)`; PyBullet uses 3.1415, not π.
#[allow(clippy::approx_constant)] // PyBullet's literal, on purpose
pub const THETA0: f64 = 3.1415;
/// Observation length.
pub const OBS_DIM: usize = 5;
/// The balance task ends once |θ| exceeds this (rad; PyBullet's `np.abs(theta) > .2`).
pub const BALANCE_LIMIT: f64 = 0.2;

/// Which of PyBullet's two tasks on the one cart-pole robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PendulumTask {
    /// `InvertedPendulumSwingupBulletEnv-v0`: swing up from hanging and hold.
    Swingup,
    /// `InvertedPendulumBulletEnv-v0`: keep an upright pole within 0.2 rad.
    Balance,
}

impl PendulumTask {
    /// The task `env` names, or `None` when it is not a cart-pole env.
    pub fn of(env: EnvId) -> Option<Self> {
        match env {
            EnvId::PendulumSwingup => Some(PendulumTask::Swingup),
            EnvId::InvertedPendulum => Some(PendulumTask::Balance),
            _ => None,
        }
    }

    pub fn env_id(self) -> EnvId {
        match self {
            PendulumTask::Swingup => EnvId::PendulumSwingup,
            PendulumTask::Balance => EnvId::InvertedPendulum,
        }
    }

    /// The hinge angle a reset draws its U(−0.1, 0.1) around.
    fn reset_center(self) -> f64 {
        match self {
            PendulumTask::Swingup => THETA0,
            PendulumTask::Balance => 0.0,
        }
    }
}

const GRAVITY: Real = -9.8;
const CART_MASS: Real = 10.471976;
const CART_INERTIA: [Real; 3] = [0.06981, 0.17453, 0.17453];
const POLE_MASS: Real = 5.018592;
/// Pole COM from the hinge, in the pole frame (the capsule runs to (0.001, 0, 0.6)).
const POLE_COM: [Real; 3] = [0.0005, 0.0, 0.3];
/// Pole principal inertia about its COM, taken as aligned with the pole frame (the capsule's
/// 0.0017 rad tilt from the frame's z axis changes the inertia by less than 1e-6).
const POLE_INERTIA: [Real; 3] = [0.26639, 0.26654, 0.02665];

/// PyBullet quirk (reproduced): `btMultiBodyJointLimitConstraint::createConstraintRows` corrects
/// a limit penetration shallower than the split-impulse threshold (4 cm) with the non-contact ERP
/// in the velocity row; a deeper one goes to the split-impulse term, which the multibody solver
/// never applies, so it only stops the motion and is never pushed back. That is why the cart,
/// pushed at full force, comes to rest at x ≈ 1.05 (it crossed the limit deeper than 4 cm in one
/// step) while a slow crossing is pulled back to 1.
const BULLET_SPLIT_THRESHOLD: Real = 0.04;
/// Bullet's default non-contact ERP (`btContactSolverInfo::m_erp`; PyBullet's envs only change
/// the contact ERP).
const BULLET_LIMIT_ERP: Real = 0.2;

/// Multibody links: 0 the rail (fixed root), 1 the cart, 2 the pole.
const CART_LINK: usize = 1;
const POLE_LINK: usize = 2;
/// Spatial axis of the hinge angle in the revolute joint's coordinates (its free angular axis).
const HINGE_AXIS: usize = 3;

/// The cart-pole of both pendulum tasks (the swing-up unless built with [`Self::with_task`]).
/// Owns its rapier world. This code allocates nothing per step (rapier's
/// multibody solve itself still makes ~17 small allocations per step, which cannot be avoided
/// from outside).
pub struct PendulumSwingup {
    world: World,
    cart: RigidBodyHandle,
    pole: RigidBodyHandle,
    multibody: MultibodyIndex,
    /// Limit softness beyond the split threshold: no position correction (ERP 0, CFM 0).
    limit_stop: SpringCoefficients<Real>,
    /// Limit softness for a shallow penetration: Bullet's ERP with (almost) no CFM.
    limit_erp: SpringCoefficients<Real>,
    steps: u32,
    /// The state went non-finite: no further step until the next reset.
    poisoned: bool,
    /// Test hook: the slider is a fixed joint (the cart held still); the hinge is the only DoF.
    hold_cart: bool,
    task: PendulumTask,
}

impl Default for PendulumSwingup {
    fn default() -> Self {
        Self::new()
    }
}

impl PendulumSwingup {
    pub fn new() -> Self {
        Self::with_task(PendulumTask::Swingup)
    }

    /// The cart-pole set up for `task`; its physics are the same for both.
    pub fn with_task(task: PendulumTask) -> Self {
        Self::build(false, task)
    }

    pub fn task(&self) -> PendulumTask {
        self.task
    }

    fn build(hold_cart: bool, task: PendulumTask) -> Self {
        let mut world = World::new(Vector::new(0.0, 0.0, GRAVITY), DT);
        // The only constraint rows are the slider limits. No unbiased (stabilization) pass, so a
        // limit's correction velocity stays in the velocity, as in Bullet's combined-rhs row.
        world.params.num_internal_stabilization_iterations = 0;

        // Natural frequency 0: ERP 0 and CFM 0, a pure velocity stop.
        let limit_stop = SpringCoefficients::new(0.0, 1.0);
        // erp = dt·ω / (dt·ω + 2ζ) and cfm_coeff ≈ 0.8 / ζ² at erp 0.2: a large ζ keeps the
        // row rigid while dt·ω = 2ζ·erp / (1 − erp) sets the ERP.
        let zeta: Real = 1000.0;
        let omega = 2.0 * zeta * BULLET_LIMIT_ERP / (1.0 - BULLET_LIMIT_ERP) / DT;
        let limit_erp = SpringCoefficients::new(omega / std::f32::consts::TAU, zeta);

        let slider: GenericJoint = if hold_cart {
            FixedJointBuilder::new().build().into()
        } else {
            PrismaticJointBuilder::new(Vector::X)
                .limits([-X_LIMIT, X_LIMIT])
                .softness(limit_stop)
                .build()
                .into()
        };
        let (_, cart) = insert_rail_and_cart(&mut world, slider);
        let pole = world.bodies.insert(
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(
                    Vector::from_array(POLE_COM),
                    POLE_MASS,
                    Vector::from_array(POLE_INERTIA),
                )),
        );

        // Revolute about +y: a positive angle turns the pole's z axis towards +x.
        let hinge = RevoluteJointBuilder::new(Vector::Y).build();
        world
            .multibody_joints
            .insert(cart, pole, hinge, true)
            .expect("a new cart-pole joint is valid");
        let multibody = world
            .multibody_joints
            .rigid_body_link(pole)
            .expect("the pole is a multibody link")
            .multibody;
        // rapier gives revolute DoFs a default joint damping of 0.1; Bullet has none here (the
        // MJCF damping is ignored), the velocity drag is all there is.
        world
            .multibody_joints
            .get_multibody_mut(multibody)
            .expect("the pendulum multibody exists")
            .damping_mut()
            .fill(0.0);

        world.add_drag_body(cart);
        world.add_drag_body(pole);
        world.finalize_mass_properties();

        let mut env = Self {
            world,
            cart,
            pole,
            multibody,
            limit_stop,
            limit_erp,
            steps: 0,
            poisoned: false,
            hold_cart,
            task,
        };
        env.set_state(0.0, 0.0, task.reset_center() as Real, 0.0);
        env
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("the pendulum multibody exists")
    }

    /// `(x, ẋ, θ, θ̇)`: the joint positions and velocities (PyBullet reads `getJointState`); θ
    /// unwrapped, 0 upright.
    pub fn joint_state(&self) -> (Real, Real, Real, Real) {
        let mb = self.multibody();
        let qd = mb.generalized_velocity();
        let theta = mb.link(POLE_LINK).expect("pole link").joint.coords()[HINGE_AXIS];
        if self.hold_cart {
            return (0.0, 0.0, theta, qd[0]);
        }
        let x = mb.link(CART_LINK).expect("cart link").joint.coords()[0];
        (x, qd[0], theta, qd[1])
    }

    /// Forces the joint state `(x, ẋ, θ, θ̇)` (the coordinates of [`Self::joint_state`], which
    /// reads it back exactly) independent of the previous state, and moves the bodies there; as
    /// PyBullet's `reset_current_position` on the slider and the hinge, this is how both engines
    /// start from the same state (`learner trajectory`). The step count is left alone. The values
    /// must be finite (a non-finite one ends the next step as `non_finite`).
    ///
    /// Exact on a fresh env (`new`): on a used one rapier still holds the joint velocities of the
    /// last step in private caches its next step's Coriolis terms read, so that step differs
    /// slightly (measured: 2e-3 rad/s in θ̇).
    pub fn set_state(&mut self, x: Real, xd: Real, theta: Real, thetad: Real) {
        if self.hold_cart {
            self.world
                .set_multibody_state(self.multibody, &[theta], &[thetad]);
        } else {
            self.world
                .set_multibody_state(self.multibody, &[x, theta], &[xd, thetad]);
        }
    }

    /// Writes `[x, ẋ, cos θ, sin θ, θ̇]`; a non-finite entry is written as 0.
    fn write_obs((x, xd, theta, thetad): (Real, Real, Real, Real), obs: &mut [f32]) {
        let values = [x, xd, theta.cos(), theta.sin(), thetad];
        for (o, v) in obs[..OBS_DIM].iter_mut().zip(values) {
            *o = if v.is_finite() { v } else { 0.0 };
        }
    }

    /// The Bullet limit quirk (see [`BULLET_SPLIT_THRESHOLD`]): chooses the limit row's
    /// softness from the penetration at the start of the step, as Bullet builds the row.
    fn update_limit_softness(&mut self, x: Real) {
        if self.hold_cart {
            return;
        }
        let penetration = x.abs() - X_LIMIT;
        let softness = if penetration > 0.0 && penetration < BULLET_SPLIT_THRESHOLD {
            self.limit_erp
        } else {
            self.limit_stop
        };
        let mb = self
            .world
            .multibody_joints
            .get_multibody_mut(self.multibody)
            .expect("the pendulum multibody exists");
        mb.link_mut(CART_LINK)
            .expect("cart link")
            .joint
            .data
            .softness = softness;
    }
}

impl Env for PendulumSwingup {
    fn id(&self) -> EnvId {
        self.task.env_id()
    }

    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        // A fresh world per episode: see the NOTE in `Ant::reset`.
        *self = Self::build(self.hold_cart, self.task);
        let theta = (self.task.reset_center() + rng.uniform_range(-0.1, 0.1)) as Real;
        self.set_state(0.0, 0.0, theta, 0.0);
        self.steps = 0;
        Self::write_obs(self.joint_state(), obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepResult {
        if self.poisoned {
            obs[..OBS_DIM].fill(0.0);
            return StepResult::NON_FINITE;
        }
        let before = self.joint_state();
        let a = action[0];
        if !a.is_finite() {
            // A NaN force would make the state non-finite (or be silently zeroed inside rapier):
            // end the episode the same way, without stepping; the state stays intact.
            Self::write_obs(before, obs);
            return StepResult::NON_FINITE;
        }
        let force = FORCE_GAIN * a.clamp(-1.0, 1.0);
        self.update_limit_softness(before.0);
        let (cart, pole, hold_cart, dt) =
            (self.cart, self.pole, self.hold_cart, self.world.params.dt);
        let finite = self.world.step(1, |bodies| {
            bodies[cart].add_force(Vector::new(force, 0.0, 0.0), false);
            if !hold_cart {
                let correction =
                    explicit_velocity_terms_force(&bodies[cart], &bodies[pole], before, dt);
                bodies[cart].add_force(Vector::new(correction, 0.0, 0.0), false);
            }
        });
        let after = self.joint_state();
        let (x, xd, theta, thetad) = after;
        if !(finite && x.is_finite() && xd.is_finite() && theta.is_finite() && thetad.is_finite()) {
            self.poisoned = true;
            // The last finite observation (zeros where even that was not finite).
            Self::write_obs(before, obs);
            return StepResult::NON_FINITE;
        }
        self.steps += 1;
        Self::write_obs(after, obs);
        let (reward, terminated) = match self.task {
            PendulumTask::Swingup => (theta.cos(), false),
            // PyBullet compares the f64 joint position; the f32 angle widened is that value's
            // nearest f32, which decides the same except within 1e-8 rad of the bound.
            PendulumTask::Balance => (1.0, (theta as f64).abs() > BALANCE_LIMIT),
        };
        StepResult {
            reward,
            terminated,
            truncated: self.steps >= MAX_STEPS,
            non_finite: false,
        }
    }

    /// The rail, the cart and the pole, in that order (ENVS.md's capsules; the rail, which has
    /// no geometry in the simulation, spans the cart's travel).
    fn segments(&self) -> Vec<super::Segment> {
        const POLE_TIP: [Real; 3] = [0.001, 0.0, 0.6];
        const POLE_RADIUS: Real = 0.049;
        let mb = self.multibody();
        let pose = |link: usize| {
            let handle = mb.link(link).expect("pendulum link").rigid_body_handle();
            *self.world.bodies[handle].position()
        };
        let pole = pose(POLE_LINK);
        let mut segments = rail_and_cart_segments(pose(0), pose(CART_LINK)).to_vec();
        segments.push(super::Segment {
            a: (pole * Vector::ZERO).to_array(),
            b: (pole * Vector::from_array(POLE_TIP)).to_array(),
            radius: POLE_RADIUS,
        });
        segments
    }
}

/// Inserts the rail (the multibody's fixed root) and the cart jointed to it by `slider`, with
/// the cart's measured mass properties; returns their handles. Both cart-poles start so.
fn insert_rail_and_cart(
    world: &mut World,
    slider: GenericJoint,
) -> (RigidBodyHandle, RigidBodyHandle) {
    // No colliders at all: nothing collides, and the mass properties are set explicitly.
    let rail = world.bodies.insert(RigidBodyBuilder::fixed());
    let cart = world.bodies.insert(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .additional_mass_properties(MassProperties::new(
                Vector::ZERO,
                CART_MASS,
                Vector::from_array(CART_INERTIA),
            )),
    );
    world
        .multibody_joints
        .insert(rail, cart, slider, true)
        .expect("a new rail-cart joint is valid");
    (rail, cart)
}

/// The rail and the cart as capsules at their poses (ENVS.md's; the rail, which has no geometry
/// in the simulation, spans the cart's travel).
fn rail_and_cart_segments(rail: Pose, cart: Pose) -> [super::Segment; 2] {
    const RAIL_RADIUS: Real = 0.02;
    const CART_HALF_LENGTH: Real = 0.1;
    const CART_RADIUS: Real = 0.1;
    let capsule = |pose: Pose, half: Real, radius: Real| super::Segment {
        a: (pose * Vector::new(-half, 0.0, 0.0)).to_array(),
        b: (pose * Vector::new(half, 0.0, 0.0)).to_array(),
        radius,
    };
    [
        capsule(rail, X_LIMIT, RAIL_RADIUS),
        capsule(cart, CART_HALF_LENGTH, CART_RADIUS),
    ]
}

/// The extra cart force that makes rapier's step integrate the cart-pole's velocity-product
/// terms explicitly, as Bullet's `btMultiBody` does, given the user forces already on the bodies
/// (drag and push) and the joint state `(x, ẋ, θ, θ̇)` at the start of the step.
///
/// NOTE: rapier solves the free motion semi-implicitly, `(M + dt·D)·a = Q − c`, where `D` is its
/// linearization of the Coriolis/centripetal terms (`Multibody::update_mass_matrix`); Bullet
/// solves `M·a = Q − c`. Chaos makes the difference visible within 20–70 steps of a swinging
/// pole (`docs/fidelity.md`). For this cart-pole `D` has one entry, `D[x][θ] = −2·m_p·θ̇·s_x`
/// (`s` the hinge-to-COM vector), so adding `dt·D·a_e` to the cart's force, with `a_e` Bullet's
/// explicit acceleration, makes rapier's solve return exactly `a_e`. rapier falls back to
/// `M·a = Q − c` by itself when its implicit result gains more energy than the forces supply
/// (`free_velocity_energy_guard`); the same test is evaluated here for both candidate forces,
/// and where the corrected solve would trip it but the uncorrected one trips it too, no
/// correction is added and rapier's fallback is already Bullet's explicit step. Measured against
/// PyBullet 3.2.7 (`tools/pybullet-check`): from hanging, max |Δθ| over 400 steps went from 1.08
/// to 1e-4 rad under a sine push and from 3.2 to 0.01 under bang-bang into the slider limit.
fn explicit_velocity_terms_force(
    cart: &RigidBody,
    pole: &RigidBody,
    (_, xd, theta, thetad): (Real, Real, Real, Real),
    dt: Real,
) -> Real {
    let (xd, theta, thetad, dt) = (xd as f64, theta as f64, thetad as f64, dt as f64);
    let (m_cart, m_pole) = (CART_MASS as f64, POLE_MASS as f64);
    let (com_x, com_z) = (POLE_COM[0] as f64, POLE_COM[2] as f64);
    let (sin, cos) = theta.sin_cos();
    // Hinge-to-COM vector (world x, z) and the COM's velocity per unit θ̇.
    let (s_x, s_z) = (com_x * cos + com_z * sin, -com_x * sin + com_z * cos);
    let (j_x, j_z) = (s_z, -s_x);
    let mass = [
        [m_cart + m_pole, m_pole * j_x],
        [
            m_pole * j_x,
            m_pole * (s_x * s_x + s_z * s_z) + POLE_INERTIA[1] as f64,
        ],
    ];
    // Generalized applied forces (user forces and gravity; the cart's gravity is normal to x).
    let (f_cart, f_pole, torque) = (cart.user_force(), pole.user_force(), pole.user_torque());
    let pole_fz = f_pole.z as f64 + m_pole * GRAVITY as f64;
    let applied = [
        (f_cart.x + f_pole.x) as f64,
        f_pole.x as f64 * j_x + pole_fz * j_z + torque.y as f64,
    ];
    // Minus the velocity-product terms: the pole's centripetal force along x.
    let velocity_terms = [m_pole * thetad * thetad * s_x, 0.0];
    let solve = |m: [[f64; 2]; 2], b: [f64; 2]| {
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        [
            (m[1][1] * b[0] - m[0][1] * b[1]) / det,
            (m[0][0] * b[1] - m[1][0] * b[0]) / det,
        ]
    };
    let explicit = solve(mass, [applied[0] + velocity_terms[0], applied[1]]);
    let coriolis_xtheta = -2.0 * m_pole * thetad * s_x;
    let correction = dt * coriolis_xtheta * explicit[1];

    // rapier's energy test of its implicit solve with `extra` added to the cart force.
    let implicit_mass = [
        [mass[0][0], mass[0][1] + dt * coriolis_xtheta],
        [mass[1][0], mass[1][1]],
    ];
    let v = [xd, thetad];
    let dot = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
    let mul = |m: [[f64; 2]; 2], a: [f64; 2]| [dot(m[0], a), dot(m[1], a)];
    let trips_guard = |extra: f64| {
        let pos_forces = [applied[0] + extra, applied[1]];
        let forces = [pos_forces[0] + velocity_terms[0], pos_forces[1]];
        let acc = solve(implicit_mass, forces);
        let m_acc = mul(mass, acc);
        let energy_delta = dt * dot(v, m_acc) + 0.5 * dt * dt * dot(acc, m_acc);
        let work = dt * dot(v, forces) + 0.5 * dt * dt * dot(acc, pos_forces);
        let margin = 1.0e-2 * 0.5 * dot(v, mul(mass, v)) + 1.0e-8;
        energy_delta - work - margin > 0.0
    };
    let guard_active = dt * xd.abs().max(thetad.abs()) >= 1.0e-3;
    if guard_active && trips_guard(correction) && trips_guard(0.0) {
        0.0
    } else {
        correction as Real
    }
}

#[cfg(test)]
mod tests;
