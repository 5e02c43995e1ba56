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
//! NOTE: multibody joints (reduced coordinates, like Bullet's `btMultiBody`), not impulse joints,
//! chosen by measurement (`tests::print_joint_type_comparison`: the same ant with impulse joints,
//! same masses, drag, contacts and solver settings; 3000 steps from a standing start, one core of
//! a 2-core machine):
//! - multibody: 6.6k–6.9k env steps/s; lowest geom 6.2 / 6.8 / 3.5 mm into the floor and largest
//!   outward limit overshoot 1.1° / 8.4° / 3.3° under uniform random / bang-bang / random ±1
//!   actions (PyBullet on the same sequences: 4.3 / 9.2 / 2.7 mm, 1.7° / 9.1° / 2.5°); joints
//!   cannot drift; finite throughout.
//! - impulse joints: ~3× faster (15k–20k steps/s), but the joints drift apart by 5.8 / 13.7 /
//!   7.4 mm and limits overshoot 2.7° / 14.9° / 5.0° (rapier's default solver settings: 17–52 mm
//!   and 36°–58°). Worse, they cannot reproduce what makes the statistics match: a limit row
//!   that only stops (their softness is shared with the locked axes) and the ankle-axis quirk
//!   ([`ANKLE_AXIS_LENGTH`]), which only exists in reduced coordinates.
//!
//! NOTE: solver settings, by comparison with PyBullet's statistics under uniform random actions
//! (100 episodes each; PyBullet 3.2.7 measured here: mean return 382, 65% of the episodes full
//! length, mean per-step terms [0.999, −0.0007, −0.093, −0.421, 0], torso z p10/p50/p90
//! 0.309/0.362/0.367, mean |q̇| hip 0.92 ankle 0.20 rad/s):
//! - 5 PGS iterations per substep, no unbiased stabilization pass, no contact warm start (what
//!   Bullet's multibody solver does; [`AntConfig::default`]): 383, 68%, [0.999, −0.0003, −0.095,
//!   −0.414, 0], z 0.325/0.362/0.366, |q̇| 0.98 / 0.19;
//! - the same with warm-started contacts (40 episodes): 502, 100%: the feet slide where
//!   PyBullet's stick (a hip or ankle push on a standing ant moves it, PyBullet's does not);
//! - with one stabilization pass (40 episodes): 259, 40%; rapier's defaults (1 PGS iteration,
//!   stabilization, warm start; 40 episodes): 434, 85%, hips 20% too fast;
//! - unit ankle axes, i.e. without the ankle-axis quirk (40 episodes): 500–525, 100%, terms
//!   [1.0, 0.0, −0.107…−0.117, −0.36…−0.39].
//!
//! NOTE: speed: 6.5k–7.5k env steps/s with uniform random actions in release on one core
//! (`tests::steps_per_second`; PyBullet's AntBulletEnv-v0 measured on this machine: 1.9k–2.1k;
//! MuJoCo Ant-v5 ~5k). ~40% of the time is rapier's dense multibody mass matrix (two 14×14
//! assemblies and LU factorizations per substep), which is why the four upper segments are
//! welded into the torso body (9 links instead of 13) and the ankle correction only moves the
//! feet: together 5.2k → 7.3k steps/s. The step path allocates nothing here (rapier's multibody
//! solve allocates internally: LU, workspaces). No CCD, no contact recycling (Bullet recomputes
//! the contacts every substep).
//!
//! PyBullet quirks reproduced, and where:
//! - the ankle axes are unnormalized in Bullet: [`ANKLE_AXIS_LENGTH`] (torque in
//!   `Ant::substep_hook`, position integration in `Ant::scale_ankle_increments`, reported speed in
//!   `Ant::state`, limit ERP in `Ant::substep_hook`);
//! - joint limits only stop motion past the split-impulse threshold and are never pushed back
//!   from deeper: `physics::bullet_limit_softness`, chosen per substep in `Ant::substep_hook`;
//! - multibody contacts are not warm-started: [`AntConfig::default`];
//! - x̄, ȳ average 22 positions including the floor's origin and the 8 massless joint links, read
//!   at the COM: [`NUM_PARTS`], `Ant::state`;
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

use super::physics::{bullet_limit_softness, erp_softness, World, BULLET_LIMIT_ERP};
use super::{Env, StepResult};
use protocol::EnvId;
use rapier3d::prelude::*;
use rng::Rng;

/// Env step length (s).
pub const DT: Real = 0.0165;
/// Physics substeps per env step (Bullet's `numSubSteps`).
pub const SUBSTEPS: usize = 4;
/// One physics substep (s).
pub const SUBSTEP_DT: Real = DT / SUBSTEPS as Real;
/// Joint torque per unit action (N·m): `power 2.5 × power_coef 100`.
pub const TORQUE_GAIN: Real = 250.0;
/// Episode length (steps).
pub const MAX_STEPS: u32 = 1000;
/// Observation length.
pub const OBS_DIM: usize = 28;
/// Action length.
pub const ACT_DIM: usize = 8;
/// Torso height at reset; `obs[0]` is `z − INITIAL_Z` (PyBullet's `initial_z`, the z at reset).
pub const INITIAL_Z: Real = 0.75;
/// Alive while the torso is above this height (the torso radius is 0.25).
pub const ALIVE_Z: Real = 0.26;
/// The walk target (m).
pub const TARGET: [f64; 2] = [1000.0, 0.0];
/// Observation entries are clipped to ±this.
pub const OBS_CLIP: f32 = 5.0;
/// A joint whose scaled position exceeds this in magnitude counts as at its limit.
pub const AT_LIMIT: f32 = 0.99;
/// Reward coefficients (PyBullet's `WalkerBaseBulletEnv`).
pub const ELECTRICITY_COST: f32 = -2.0;
pub const STALL_TORQUE_COST: f32 = -0.1;
pub const JOINTS_AT_LIMIT_COST: f32 = -0.1;
/// Positions averaged into x̄, ȳ: the 21 ant link frames (PyBullet's `parts`, read at the link
/// COM, which for the 8 massless joint links is the joint position) and the floor's origin.
pub const NUM_PARTS: usize = 22;

const GRAVITY: Real = -9.8;
const TORSO_RADIUS: Real = 0.25;
const LEG_RADIUS: Real = 0.08;
/// Masses and principal inertias (about the COM, axes aligned with the link frame, which at zero
/// joint angles is the world frame), PyBullet's `getDynamicsInfo` to f32 precision.
const TORSO_MASS: Real = 65.449_85;
const TORSO_INERTIA: Real = 1.636_246_2;
const SEGMENT_MASS: Real = 7.831_550_4;
const SEGMENT_INERTIA: [Real; 3] = [0.163_940_45, 0.163_940_45, 0.252_698_03];
const FOOT_MASS: Real = 13.518_44;
const FOOT_INERTIA: [Real; 3] = [0.526_317_95, 0.526_317_95, 0.922_858_9];
/// Ant geoms' friction and restitution; the floor's. Both combine as the product.
const ANT_FRICTION: Real = 1.5;
const ANT_RESTITUTION: Real = 0.0;
const FLOOR_FRICTION: Real = 0.8;
const FLOOR_RESTITUTION: Real = 0.5;
/// PyBullet's `setDefaultContactERP(0.9)`.
const CONTACT_ERP: Real = 0.9;
/// Bullet's solver iterations per physics step (`numSolverIterations`).
const SOLVER_ITERATIONS: usize = 5;
/// The hip range (rad), ±40°.
const HIP_LIMIT: Real = 0.698_131_7;
/// Spatial axis of a revolute joint's angle in its coordinates (its free angular axis).
const HINGE_AXIS: usize = 3;

/// PyBullet quirk (reproduced): the MJCF ankle axes (`±1 1 0`) reach Bullet unnormalized, length
/// √2. `btMultiBody` rotates the link by the joint angle q about the normalized axis, but its
/// velocity model (the joint's motion subspace, hence the mass matrix, the contact and drag
/// velocities) uses the raw axis: the link's angular velocity is `q̇·a`, √2·q̇ about the unit
/// axis, while q itself advances by `q̇·dt`. Measured in PyBullet: one full ankle push in the air
/// gives q̇ = 1.77 rad/s where a unit axis gives 3.52 (the hips, unit axes, agree to 1e-3).
///
/// Reproduced with a unit-axis rapier joint whose generalized velocity ψ̇ is the model's angular
/// speed (ψ̇ = √2·q̇): the torque is applied as τ/√2 (Bullet's generalized force on q is τ), the
/// reported velocity is ψ̇/√2, and after each substep the angle's increment is scaled by 1/√2
/// (`Ant::scale_ankle_increments`), so q advances by q̇·dt as in Bullet. Mass matrix, contacts,
/// drag and limits then see exactly Bullet's equations. The ankles are half as quick as with a
/// unit axis, which is what keeps PyBullet's ankles near their starting angles and makes some
/// random-action episodes end in a fall.
pub const ANKLE_AXIS_LENGTH: Real = std::f32::consts::SQRT_2;

/// One leg: its direction `d = (sx, sy, 0)` (|sx| = |sy| = 1), the ankle axis and range (rad).
#[derive(Debug, Clone, Copy)]
pub struct LegSpec {
    pub name: &'static str,
    pub d: [Real; 2],
    pub ankle_axis: [Real; 3],
    pub ankle_range: [Real; 2],
}

const DEG: Real = std::f32::consts::PI / 180.0;

/// The legs in action order (`front_left, front_right, left_back, right_back`).
pub const LEGS: [LegSpec; 4] = [
    LegSpec {
        name: "front_left",
        d: [1.0, 1.0],
        ankle_axis: [-1.0, 1.0, 0.0],
        ankle_range: [30.0 * DEG, 100.0 * DEG],
    },
    LegSpec {
        name: "front_right",
        d: [-1.0, 1.0],
        ankle_axis: [1.0, 1.0, 0.0],
        ankle_range: [-100.0 * DEG, -30.0 * DEG],
    },
    LegSpec {
        name: "left_back",
        d: [-1.0, -1.0],
        ankle_axis: [-1.0, 1.0, 0.0],
        ankle_range: [-100.0 * DEG, -30.0 * DEG],
    },
    LegSpec {
        name: "right_back",
        d: [1.0, -1.0],
        ankle_axis: [1.0, 1.0, 0.0],
        ankle_range: [30.0 * DEG, 100.0 * DEG],
    },
];

/// The range `[lo, hi]` of joint `j` in action order (even: hip, odd: ankle).
pub fn joint_range(j: usize) -> [Real; 2] {
    if j.is_multiple_of(2) {
        [-HIP_LIMIT, HIP_LIMIT]
    } else {
        LEGS[j / 2].ankle_range
    }
}

/// How far `q` is past the range of joint `j` (≤ 0 inside).
fn penetration(j: usize, q: Real) -> Real {
    let [lo, hi] = joint_range(j);
    (lo - q).max(q - hi)
}

/// Length of joint `j`'s axis as Bullet has it (see [`ANKLE_AXIS_LENGTH`]).
fn axis_length(j: usize) -> Real {
    if j.is_multiple_of(2) {
        1.0
    } else {
        ANKLE_AXIS_LENGTH
    }
}

/// Simulator settings that were chosen by measurement; [`AntConfig::default`] is what the env
/// uses, the others are kept so the measurements in the notes can be rerun.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntConfig {
    /// PGS iterations per substep.
    pub pgs_iterations: usize,
    /// rapier's unbiased stabilization passes per substep (0: the position-correction velocity
    /// stays in the velocity, as in Bullet's combined-rhs rows).
    pub stabilization_iterations: usize,
    /// Warm-start coefficient of the contacts.
    pub warmstart: Real,
}

impl Default for AntConfig {
    fn default() -> Self {
        Self {
            pgs_iterations: SOLVER_ITERATIONS,
            stabilization_iterations: 0,
            warmstart: 0.0,
        }
    }
}

/// The multibody links and rigid bodies of one leg (its upper segment is part of the torso body).
#[derive(Debug, Clone, Copy)]
struct Leg {
    /// Bodies: thigh (after the hip), foot (after the ankle).
    thigh: RigidBodyHandle,
    foot: RigidBodyHandle,
    foot_collider: ColliderHandle,
    /// Multibody link ids of the thigh and the foot (their joints are the hip and the ankle).
    thigh_link: usize,
    foot_link: usize,
    /// Index of the hip's and the ankle's DoF in the generalized velocities.
    hip_dof: usize,
    ankle_dof: usize,
    /// Hip and ankle axes in the thigh's and the foot's frame (unit).
    hip_axis: Vector,
    ankle_axis: Vector,
}

/// Each link's COM in its own frame.
fn upper_com(d: Vector) -> Vector {
    0.1 * d
}
fn thigh_com(d: Vector) -> Vector {
    0.1 * d
}
fn foot_com(d: Vector) -> Vector {
    0.2 * d
}

/// The joint state and torso kinematics an observation is made of.
#[derive(Debug, Clone, Copy)]
struct State {
    q: [Real; ACT_DIM],
    qd: [Real; ACT_DIM],
    torso: Pose,
    torso_linvel: Vector,
    /// x̄, ȳ: mean of the 22 part positions.
    mean_xy: [f64; 2],
}

impl State {
    fn is_finite(&self) -> bool {
        self.q.iter().chain(&self.qd).all(|x| x.is_finite())
            && self.torso.is_finite()
            && self.torso_linvel.is_finite()
            && self.mean_xy.iter().all(|x| x.is_finite())
    }

    fn torso_z(&self) -> Real {
        self.torso.translation.z
    }

    /// PyBullet's potential `−‖target − (x̄, ȳ)‖ / dt` (f64: at 1000 m an f32 distance would
    /// quantize the progress term to ±0.004).
    fn potential(&self) -> f64 {
        let dx = TARGET[0] - self.mean_xy[0];
        let dy = TARGET[1] - self.mean_xy[1];
        -(dx * dx + dy * dy).sqrt() / DT as f64
    }
}

/// Bullet's `getEulerFromQuaternion`: (roll, pitch, yaw) with R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn euler_from_quaternion(q: Rotation) -> [Real; 3] {
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    let (sqx, sqy, sqz, squ) = (x * x, y * y, z * z, w * w);
    let sarg = -2.0 * (x * z - w * y);
    if sarg <= -0.99999 {
        [0.0, -0.5 * std::f32::consts::PI, 2.0 * x.atan2(-y)]
    } else if sarg >= 0.99999 {
        [0.0, 0.5 * std::f32::consts::PI, 2.0 * (-x).atan2(y)]
    } else {
        [
            (2.0 * (y * z + w * x)).atan2(squ - sqx - sqy + sqz),
            sarg.asin(),
            (2.0 * (x * y + w * z)).atan2(squ + sqx - sqy - sqz),
        ]
    }
}

/// The Ant. Owns its rapier world.
pub struct Ant {
    world: World,
    config: AntConfig,
    torso: RigidBodyHandle,
    floor_collider: ColliderHandle,
    multibody: MultibodyIndex,
    legs: [Leg; 4],
    steps: u32,
    /// Φ of the last state (f64, see [`State::potential`]).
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
        let mut world = World::new(Vector::new(0.0, 0.0, GRAVITY), SUBSTEP_DT);
        world.params.num_internal_pgs_iterations = config.pgs_iterations;
        world.params.num_internal_stabilization_iterations = config.stabilization_iterations;
        world.params.warmstart_coefficient = config.warmstart;
        // Bullet recomputes the contacts every substep.
        world.params.contact_recycling = false;
        // Every contact is with the (fixed) floor.
        world.params.static_contact_softness = erp_softness(CONTACT_ERP, SUBSTEP_DT);
        world.params.contact_softness = erp_softness(CONTACT_ERP, SUBSTEP_DT);

        // Only ant–floor pairs are ever tested: self-collision is on in PyBullet but never
        // happens in practice (ENVS.md), and rapier skips same-multibody pairs anyway.
        let ant_groups =
            InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);
        let floor_groups =
            InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
        let ant_collider = |shape: SharedShape| {
            ColliderBuilder::new(shape)
                .density(0.0)
                .friction(ANT_FRICTION)
                .restitution(ANT_RESTITUTION)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution_combine_rule(CoefficientCombineRule::Multiply)
                .collision_groups(ant_groups)
        };

        let floor = world.bodies.insert(RigidBodyBuilder::fixed());
        let floor_collider = world.colliders.insert_with_parent(
            ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
                .friction(FLOOR_FRICTION)
                .restitution(FLOOR_RESTITUTION)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution_combine_rule(CoefficientCombineRule::Multiply)
                .collision_groups(floor_groups),
            floor,
            &mut world.bodies,
        );

        let dynamic = |mprops: MassProperties| {
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .additional_mass_properties(mprops)
        };
        let dir = |spec: &LegSpec| Vector::new(spec.d[0], spec.d[1], 0.0);
        // The four upper segments are fixed to the torso: one rigid body with five geoms (the
        // same rigid dynamics as Bullet's fixed-joint links, 4 multibody links fewer, ~30% faster).
        // Each part keeps its own drag (`add_drag_body_with_parts`).
        let torso_part =
            MassProperties::new(Vector::ZERO, TORSO_MASS, Vector::splat(TORSO_INERTIA));
        let upper_part = |d: Vector| {
            MassProperties::new(
                upper_com(d),
                SEGMENT_MASS,
                Vector::from_array(SEGMENT_INERTIA),
            )
        };
        let mut torso_parts = vec![torso_part];
        torso_parts.extend(LEGS.iter().map(|spec| upper_part(dir(spec))));
        let torso_mprops = torso_parts[1..].iter().fold(torso_part, |acc, p| acc + *p);
        let torso = world
            .bodies
            .insert(dynamic(torso_mprops).translation(Vector::new(0.0, 0.0, INITIAL_Z)));
        world.colliders.insert_with_parent(
            ant_collider(SharedShape::ball(TORSO_RADIUS)),
            torso,
            &mut world.bodies,
        );

        let mut handles = Vec::with_capacity(4);
        for spec in &LEGS {
            let d = dir(spec);
            world.colliders.insert_with_parent(
                ant_collider(SharedShape::capsule(Vector::ZERO, 0.2 * d, LEG_RADIUS)),
                torso,
                &mut world.bodies,
            );
            let at = |v: Vector| Vector::new(0.0, 0.0, INITIAL_Z) + v;
            // Each body's frame is its joint's position (Bullet's link frames).
            let thigh = world.bodies.insert(
                dynamic(MassProperties::new(
                    thigh_com(d),
                    SEGMENT_MASS,
                    Vector::from_array(SEGMENT_INERTIA),
                ))
                .translation(at(0.2 * d)),
            );
            world.colliders.insert_with_parent(
                ant_collider(SharedShape::capsule(Vector::ZERO, 0.2 * d, LEG_RADIUS)),
                thigh,
                &mut world.bodies,
            );
            let foot = world.bodies.insert(
                dynamic(MassProperties::new(
                    foot_com(d),
                    FOOT_MASS,
                    Vector::from_array(FOOT_INERTIA),
                ))
                .translation(at(0.4 * d)),
            );
            let foot_collider = world.colliders.insert_with_parent(
                ant_collider(SharedShape::capsule(Vector::ZERO, 0.4 * d, LEG_RADIUS)),
                foot,
                &mut world.bodies,
            );

            let stop = erp_softness(0.0, SUBSTEP_DT);
            let hip_axis = Vector::Z;
            let hip = RevoluteJointBuilder::new(hip_axis)
                .local_anchor1(0.2 * d)
                .local_anchor2(Vector::ZERO)
                .limits([-HIP_LIMIT, HIP_LIMIT])
                .softness(stop)
                .build();
            world
                .multibody_joints
                .insert(torso, thigh, hip, true)
                .expect("a new hip joint is valid");
            let ankle_axis = Vector::from_array(spec.ankle_axis).normalize();
            let ankle = RevoluteJointBuilder::new(ankle_axis)
                .local_anchor1(0.2 * d)
                .local_anchor2(Vector::ZERO)
                .limits(spec.ankle_range)
                .softness(stop)
                .build();
            world
                .multibody_joints
                .insert(thigh, foot, ankle, true)
                .expect("a new ankle joint is valid");
            handles.push((thigh, foot, foot_collider, hip_axis, ankle_axis));
        }

        let multibody = world
            .multibody_joints
            .rigid_body_link(torso)
            .expect("the torso is a multibody link")
            .multibody;
        let link_id = |world: &World, h: RigidBodyHandle| {
            world
                .multibody_joints
                .rigid_body_link(h)
                .expect("every ant body is a multibody link")
                .id
        };
        let legs: Vec<Leg> = handles
            .iter()
            .map(|&(thigh, foot, foot_collider, hip_axis, ankle_axis)| {
                let thigh_link = link_id(&world, thigh);
                let foot_link = link_id(&world, foot);
                Leg {
                    thigh,
                    foot,
                    foot_collider,
                    thigh_link,
                    foot_link,
                    hip_dof: 0,
                    ankle_dof: 0,
                    hip_axis,
                    ankle_axis,
                }
            })
            .collect();
        let mut legs: [Leg; 4] = legs.try_into().expect("four legs");
        {
            let mb = world
                .multibody_joints
                .get_multibody_mut(multibody)
                .expect("the ant multibody exists");
            // Settle the free root (6 DoFs) before reading the assembly ids.
            mb.forward_kinematics(&world.bodies, true);
            // rapier gives angular DoFs a default damping of 0.1; Bullet has none (the MJCF
            // damping is ignored): the velocity drag is all there is.
            mb.damping_mut().fill(0.0);
            for leg in &mut legs {
                leg.hip_dof = mb.link(leg.thigh_link).expect("thigh link").assembly_id();
                leg.ankle_dof = mb.link(leg.foot_link).expect("foot link").assembly_id();
            }
            assert_eq!(mb.ndofs(), 6 + ACT_DIM);
        }

        world.add_drag_body_with_parts(torso, &torso_parts);
        for leg in &legs {
            world.add_drag_body(leg.thigh);
            world.add_drag_body(leg.foot);
        }

        let mut env = Self {
            world,
            config,
            torso,
            floor_collider,
            multibody,
            legs,
            steps: 0,
            potential: 0.0,
            feet_contact: [0.0; 4],
            terms: [0.0; 5],
            last_obs: [0.0; OBS_DIM],
            poisoned: false,
        };
        env.set_state(
            Pose::from_translation(Vector::new(0.0, 0.0, INITIAL_Z)),
            &[0.0; ACT_DIM],
        );
        env
    }

    /// The reward terms of the last step: `[alive, progress, electricity, joints_at_limit,
    /// feet_collision]` (their sum is the reward).
    pub fn reward_terms(&self) -> [f32; 5] {
        self.terms
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("the ant multibody exists")
    }

    /// Joint angles in action order (PyBullet's `getJointState`).
    pub fn joint_positions(&self) -> [Real; ACT_DIM] {
        let mb = self.multibody();
        let mut q = [0.0; ACT_DIM];
        for (i, leg) in self.legs.iter().enumerate() {
            q[2 * i] = mb.link(leg.thigh_link).expect("thigh").joint.coords()[HINGE_AXIS];
            q[2 * i + 1] = mb.link(leg.foot_link).expect("foot").joint.coords()[HINGE_AXIS];
        }
        q
    }

    /// The torso pose.
    pub fn torso_pose(&self) -> Pose {
        *self.world.bodies[self.torso].position()
    }

    fn state(&self) -> State {
        let mb = self.multibody();
        let qd_all = mb.generalized_velocity();
        let mut q = [0.0; ACT_DIM];
        let mut qd = [0.0; ACT_DIM];
        // Poses from the rigid bodies: current after a step for every link, and for the feet also
        // after the ankle correction (`scale_ankle_increments`).
        let pose = |h: RigidBodyHandle| *self.world.bodies[h].position();
        let torso = pose(self.torso);
        let mut sum = [torso.translation.x as f64, torso.translation.y as f64];
        let mut add = |p: Vector| {
            sum[0] += p.x as f64;
            sum[1] += p.y as f64;
        };
        for (i, (leg, spec)) in self.legs.iter().zip(&LEGS).enumerate() {
            let d = Vector::new(spec.d[0], spec.d[1], 0.0);
            let thigh = mb.link(leg.thigh_link).expect("thigh");
            let foot = mb.link(leg.foot_link).expect("foot");
            q[2 * i] = thigh.joint.coords()[HINGE_AXIS];
            q[2 * i + 1] = foot.joint.coords()[HINGE_AXIS];
            qd[2 * i] = qd_all[leg.hip_dof];
            qd[2 * i + 1] = qd_all[leg.ankle_dof] / ANKLE_AXIS_LENGTH;
            // The upper segment's COM, the hip's frame, the thigh's COM, the ankle's frame, the
            // foot's COM (the massless joint links' COM is their frame's origin).
            let (thigh_pose, foot_pose) = (pose(leg.thigh), pose(leg.foot));
            add(torso * upper_com(d));
            add(thigh_pose.translation);
            add(thigh_pose * thigh_com(d));
            add(foot_pose.translation);
            add(foot_pose * foot_com(d));
        }
        // The floor's origin (0, 0, 0) is the 22nd part.
        let n = NUM_PARTS as f64;
        let (torso_linvel, _) = self.world.body_velocity(self.torso);
        State {
            q,
            qd,
            torso,
            torso_linvel,
            mean_xy: [sum[0] / n, sum[1] / n],
        }
    }

    /// Sets the torso pose (zero velocity) and the joint angles (zero velocity) exactly,
    /// independent of the previous state, and moves the bodies there.
    fn set_state(&mut self, torso: Pose, q: &[Real; ACT_DIM]) {
        self.set_full_state(torso, [Vector::ZERO; 2], q, &[0.0; ACT_DIM]);
    }

    /// Sets the torso pose, its velocity `[linear, angular]` (world frame) and the joint angles
    /// and velocities (Bullet's q̇, see [`ANKLE_AXIS_LENGTH`]) exactly, independent of the
    /// previous state, and moves the bodies there. No allocation.
    fn set_full_state(
        &mut self,
        torso: Pose,
        torso_vel: [Vector; 2],
        q: &[Real; ACT_DIM],
        qd: &[Real; ACT_DIM],
    ) {
        self.world.bodies[self.torso].set_position(torso, true);
        let mut positions = [0.0; 6 + ACT_DIM];
        // The free root's generalized velocity: COM linear velocity (the torso's COM is its
        // origin), then angular velocity, both in the world frame.
        let mut velocities = [0.0; 6 + ACT_DIM];
        velocities[..3].copy_from_slice(&torso_vel[0].to_array());
        velocities[3..6].copy_from_slice(&torso_vel[1].to_array());
        for (i, leg) in self.legs.iter().enumerate() {
            positions[leg.hip_dof] = q[2 * i];
            positions[leg.ankle_dof] = q[2 * i + 1];
            velocities[leg.hip_dof] = qd[2 * i];
            velocities[leg.ankle_dof] = qd[2 * i + 1] * ANKLE_AXIS_LENGTH;
        }
        self.world
            .set_multibody_state(self.multibody, &positions, &velocities);
    }

    /// Writes the observation of `state` (PyBullet's `calc_state`), with the foot contacts of
    /// the previous step; every entry clipped to ±5, a non-finite one written as 0.
    fn write_obs(&self, s: &State, obs: &mut [f32]) {
        let [roll, pitch, yaw] = euler_from_quaternion(s.torso.rotation);
        let target_theta = (TARGET[1] - s.mean_xy[1]).atan2(TARGET[0] - s.mean_xy[0]);
        let angle_to_target = target_theta - yaw as f64;
        let (sin_y, cos_y) = (-yaw).sin_cos();
        let v = s.torso_linvel;
        let vx = cos_y * v.x - sin_y * v.y;
        let vy = sin_y * v.x + cos_y * v.y;
        let mut out = [0.0f32; OBS_DIM];
        out[0] = s.torso_z() - INITIAL_Z;
        out[1] = angle_to_target.sin() as f32;
        out[2] = angle_to_target.cos() as f32;
        out[3] = 0.3 * vx;
        out[4] = 0.3 * vy;
        out[5] = 0.3 * v.z;
        out[6] = roll;
        out[7] = pitch;
        for j in 0..ACT_DIM {
            out[8 + 2 * j] = scaled_position(j, s.q[j]);
            out[9 + 2 * j] = 0.1 * s.qd[j];
        }
        out[24..28].copy_from_slice(&self.feet_contact);
        for (o, v) in obs[..OBS_DIM].iter_mut().zip(out) {
            *o = if v.is_finite() {
                v.clamp(-OBS_CLIP, OBS_CLIP)
            } else {
                0.0
            };
        }
    }

    /// Whether each foot touches the floor (has a solver contact, speculative ones included, as
    /// Bullet's manifold points within the contact threshold).
    fn foot_contacts(&self) -> [f32; 4] {
        let mut c = [0.0; 4];
        for (out, leg) in c.iter_mut().zip(&self.legs) {
            let touching = self
                .world
                .narrow_phase
                .contact_pair(leg.foot_collider, self.floor_collider)
                .is_some_and(|p| p.has_any_active_contact());
            *out = touching as u8 as f32;
        }
        c
    }

    fn non_finite_result(&mut self, obs: &mut [f32]) -> StepResult {
        obs[..OBS_DIM].copy_from_slice(&self.last_obs);
        self.terms = [0.0; 5];
        StepResult {
            reward: 0.0,
            terminated: true,
            truncated: false,
            non_finite: true,
        }
    }

    fn ankle_angles(&self) -> [Real; 4] {
        let mb = self.multibody();
        self.legs
            .map(|leg| mb.link(leg.foot_link).expect("foot").joint.coords()[HINGE_AXIS])
    }

    /// Bullet's ankle position integration (see [`ANKLE_AXIS_LENGTH`]): scales each ankle
    /// angle's increment over the last substep by `1/ANKLE_AXIS_LENGTH`, then moves the bodies
    /// there. No allocation.
    fn scale_ankle_increments(&mut self, before: &[Real; 4]) {
        let Some(mb) = self
            .world
            .multibody_joints
            .get_multibody_mut(self.multibody)
        else {
            return;
        };
        for (leg, &q0) in self.legs.iter().zip(before) {
            let joint = &mut mb.link_mut(leg.foot_link).expect("foot").joint;
            let q = joint.coords()[HINGE_AXIS];
            joint.apply_displacement(&[(q - q0) * (1.0 / ANKLE_AXIS_LENGTH - 1.0)]);
            // The feet are leaves: only their poses change. Placing their bodies (flagged, so the
            // colliders follow) is enough; the next rapier step's forward kinematics refreshes the
            // multibody's own link poses and Jacobians from the coordinates. Until then only the
            // drag sees the foot Jacobians of before the correction (a (1 − 1/√2)·q̇·dt rotation).
            let pose = self.world.bodies[leg.thigh].position()
                * mb.link(leg.foot_link).expect("foot").joint.body_to_parent();
            self.world.bodies[leg.foot].set_position(pose, false);
        }
    }

    /// Applies the held torques and the Bullet limit softness for one substep.
    fn substep_hook(
        legs: &[Leg; 4],
        torso: RigidBodyHandle,
        multibody: MultibodyIndex,
        torques: &[Real; ACT_DIM],
        bodies: &mut RigidBodySet,
        multibodies: &mut MultibodyJointSet,
    ) {
        if let Some(mb) = multibodies.get_multibody_mut(multibody) {
            for (i, leg) in legs.iter().enumerate() {
                for (j, link) in [(2 * i, leg.thigh_link), (2 * i + 1, leg.foot_link)] {
                    if let Some(link) = mb.link_mut(link) {
                        let q = link.joint.coords()[HINGE_AXIS];
                        // Bullet's ERP is on q; rapier's coordinate moves at 1/axis_length
                        // of its velocity (see ANKLE_AXIS_LENGTH).
                        let erp = BULLET_LIMIT_ERP * axis_length(j);
                        link.joint.data.softness =
                            bullet_limit_softness(penetration(j, q), erp, SUBSTEP_DT);
                    }
                }
            }
        }
        for (i, leg) in legs.iter().enumerate() {
            for (tau, parent, child, axis) in [
                (torques[2 * i], torso, leg.thigh, leg.hip_axis),
                (
                    torques[2 * i + 1] / ANKLE_AXIS_LENGTH,
                    leg.thigh,
                    leg.foot,
                    leg.ankle_axis,
                ),
            ] {
                // The axis is fixed in both frames; the torque pair acts on the joint DoF only.
                let world_axis = *bodies[child].rotation() * axis;
                bodies[child].add_torque(tau * world_axis, false);
                bodies[parent].add_torque(-tau * world_axis, false);
            }
        }
    }
}

/// PyBullet's `current_relative_position` position: `2·(q − mid)/(hi − lo)`.
pub fn scaled_position(j: usize, q: Real) -> f32 {
    let [lo, hi] = joint_range(j);
    2.0 * (q - 0.5 * (lo + hi)) / (hi - lo)
}

impl Env for Ant {
    fn id(&self) -> EnvId {
        EnvId::Ant
    }

    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        // NOTE: every episode starts in a freshly built world, so it depends only on the reset's
        // random draws and the actions: nothing of the last episode carries over (contact
        // warm-start impulses, a non-finite state), and replaying an episode's actions in a new
        // env reproduces it bit for bit, which exact resume relies on (`rollout::Collector`).
        // Building costs ~0.1 ms, once per episode.
        *self = Self::with_config(self.config);
        let mut q = [0.0; ACT_DIM];
        for qj in &mut q {
            *qj = rng.uniform_range(-0.1, 0.1) as Real;
        }
        self.set_state(Pose::from_translation(Vector::new(0.0, 0.0, INITIAL_Z)), &q);
        self.steps = 0;
        self.feet_contact = [0.0; 4];
        self.terms = [0.0; 5];
        let s = self.state();
        self.potential = s.potential();
        let mut first = [0.0f32; OBS_DIM];
        self.write_obs(&s, &mut first);
        self.last_obs = first;
        obs[..OBS_DIM].copy_from_slice(&first);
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
        let (legs, torso, multibody) = (self.legs, self.torso, self.multibody);
        let mut finite = true;
        for _ in 0..SUBSTEPS {
            let before = self.ankle_angles();
            finite = self.world.step_with(1, |bodies, multibodies| {
                Self::substep_hook(&legs, torso, multibody, &torques, bodies, multibodies)
            });
            if !finite {
                break;
            }
            self.scale_ankle_increments(&before);
        }
        let s = self.state();
        if !(finite && s.is_finite()) {
            self.poisoned = true;
            return self.non_finite_result(obs);
        }
        self.steps += 1;
        // The observation uses the contacts of the previous step (PyBullet updates
        // `feet_contact` after `calc_state`).
        let mut o = [0.0f32; OBS_DIM];
        self.write_obs(&s, &mut o);
        self.feet_contact = self.foot_contacts();

        let alive: f32 = if s.torso_z() > ALIVE_Z { 1.0 } else { -1.0 };
        let potential = s.potential();
        let progress = (potential - self.potential) as f32;
        self.potential = potential;
        let mut power = 0.0f32;
        let mut stall = 0.0f32;
        let mut at_limit = 0u32;
        for (j, &aj) in a.iter().enumerate() {
            // PyBullet multiplies the action by the joint speeds of the observation, 0.1·q̇.
            power += (aj * 0.1 * s.qd[j]).abs();
            stall += aj * aj;
            at_limit += (scaled_position(j, s.q[j]).abs() > AT_LIMIT) as u32;
        }
        let electricity =
            ELECTRICITY_COST * power / ACT_DIM as f32 + STALL_TORQUE_COST * stall / ACT_DIM as f32;
        let joints_at_limit = JOINTS_AT_LIMIT_COST * at_limit as f32;
        self.terms = [alive, progress, electricity, joints_at_limit, 0.0];
        self.last_obs = o;
        obs[..OBS_DIM].copy_from_slice(&o);
        StepResult {
            reward: self.terms.iter().sum(),
            terminated: alive < 0.0,
            truncated: self.steps >= MAX_STEPS,
            non_finite: false,
        }
    }

    /// The torso sphere first, then per leg in action order its upper segment, thigh and foot.
    fn segments(&self) -> Vec<super::Segment> {
        let pose = |h: RigidBodyHandle| *self.world.bodies[h].position();
        let capsule = |pose: Pose, a: Vector, b: Vector, radius: Real| super::Segment {
            a: (pose * a).to_array(),
            b: (pose * b).to_array(),
            radius,
        };
        let torso = pose(self.torso);
        let mut out = vec![capsule(torso, Vector::ZERO, Vector::ZERO, TORSO_RADIUS)];
        for (leg, spec) in self.legs.iter().zip(&LEGS) {
            // Each body's frame is at its joint, so the capsules start at the frame's origin.
            let d = Vector::new(spec.d[0], spec.d[1], 0.0);
            out.push(capsule(torso, Vector::ZERO, 0.2 * d, LEG_RADIUS));
            out.push(capsule(pose(leg.thigh), Vector::ZERO, 0.2 * d, LEG_RADIUS));
            out.push(capsule(pose(leg.foot), Vector::ZERO, 0.4 * d, LEG_RADIUS));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env_at(q: [Real; ACT_DIM]) -> (Ant, [f32; OBS_DIM]) {
        let mut env = Ant::new();
        let mut obs = [0.0f32; OBS_DIM];
        reset_to(&mut env, q, &mut obs);
        (env, obs)
    }

    /// Reset, then replace the reset's joint draw by `q` (zero velocities).
    fn reset_to(env: &mut Ant, q: [Real; ACT_DIM], obs: &mut [f32]) {
        env.reset(&mut Rng::new(0), obs);
        set_and_observe(
            env,
            Pose::from_translation(Vector::new(0.0, 0.0, INITIAL_Z)),
            [Vector::ZERO; 2],
            q,
            [0.0; ACT_DIM],
            obs,
        );
    }

    /// Sets a hand-built state as the episode's current one (potential included) and writes its
    /// observation.
    fn set_and_observe(
        env: &mut Ant,
        torso: Pose,
        torso_vel: [Vector; 2],
        q: [Real; ACT_DIM],
        qd: [Real; ACT_DIM],
        obs: &mut [f32],
    ) {
        env.set_full_state(torso, torso_vel, &q, &qd);
        let s = env.state();
        env.potential = s.potential();
        env.write_obs(&s, obs);
    }

    fn random_action(rng: &mut Rng) -> [f32; ACT_DIM] {
        std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32)
    }

    fn bang_bang(t: usize) -> [f32; ACT_DIM] {
        std::array::from_fn(|j| {
            if ((t / 7) + j).is_multiple_of(2) {
                1.0
            } else {
                -1.0
            }
        })
    }

    /// Ankles just inside their ranges (31° into the range side), hips at 0: the ant lands on
    /// its feet.
    fn standing_q() -> [Real; ACT_DIM] {
        let r = 31.0 * DEG;
        [0.0, r, 0.0, -r, 0.0, -r, 0.0, r]
    }

    /// The largest outward excursion of any joint past its range (rad), where a joint that
    /// started outside its range counts from its starting angle (one-sided limits: it may stay
    /// there).
    fn outward_excess(q0: &[Real; ACT_DIM], q: &[Real; ACT_DIM]) -> Real {
        (0..ACT_DIM)
            .map(|j| {
                let [lo, hi] = joint_range(j);
                (lo.min(q0[j]) - q[j]).max(q[j] - hi.max(q0[j]))
            })
            .fold(Real::MIN, Real::max)
    }

    /// Invariant: obs = [z − 0.75, sin and cos of (heading to (1000, 0) − yaw), 0.3·(torso velocity
    /// rotated by −yaw), roll, pitch, per joint (2(q − mid)/(hi − lo), 0.1·q̇), 4 contact flags],
    /// every entry clipped to ±5; checked on a hand-built state with a known pose and velocity.
    #[test]
    fn observation_layout_and_scalings() {
        let (mut env, mut obs) = env_at([0.0; ACT_DIM]);
        let (roll, pitch, yaw): (Real, Real, Real) = (0.1, -0.2, 0.7);
        let rot = Rotation::from_rotation_z(yaw)
            * Rotation::from_rotation_y(pitch)
            * Rotation::from_rotation_x(roll);
        let torso = Pose::from_parts(Vector::new(3.0, -2.0, 1.4), rot);
        let v = Vector::new(1.0, 2.0, -0.5);
        let q: [Real; ACT_DIM] = [
            0.3,
            60.0 * DEG,
            -0.5,
            -40.0 * DEG,
            0.1,
            -95.0 * DEG,
            -0.69,
            100.0 * DEG,
        ];
        let qd: [Real; ACT_DIM] = [1.0, -2.0, 3.0, -4.0, 0.5, -0.25, 70.0, -80.0];
        set_and_observe(
            &mut env,
            torso,
            [v, Vector::new(0.1, 0.2, 0.3)],
            q,
            qd,
            &mut obs,
        );
        let s = env.state();

        assert!((obs[0] - (1.4 - 0.75)).abs() < 1e-6, "{}", obs[0]);
        let heading = (-s.mean_xy[1]).atan2(1000.0 - s.mean_xy[0]) as Real - yaw;
        assert!((obs[1] - heading.sin()).abs() < 1e-5 && (obs[2] - heading.cos()).abs() < 1e-5);
        // x̄, ȳ: the 21 parts of an ant whose origin is at (3, −2), plus the floor's (0, 0): near
        // 21/22 of the torso's position.
        assert!(
            (s.mean_xy[0] - 3.0 * 21.0 / 22.0).abs() < 0.1
                && (s.mean_xy[1] + 2.0 * 21.0 / 22.0).abs() < 0.1
        );
        let (c, sn) = (yaw.cos(), yaw.sin());
        let expected_v = [
            0.3 * (c * v.x + sn * v.y),
            0.3 * (-sn * v.x + c * v.y),
            0.3 * v.z,
        ];
        for k in 0..3 {
            assert!((obs[3 + k] - expected_v[k]).abs() < 1e-5, "{k}: {obs:?}");
        }
        assert!(
            (obs[6] - roll).abs() < 1e-5 && (obs[7] - pitch).abs() < 1e-5,
            "{obs:?}"
        );
        for j in 0..ACT_DIM {
            let [lo, hi] = joint_range(j);
            let scaled = 2.0 * (q[j] - 0.5 * (lo + hi)) / (hi - lo);
            assert!((obs[8 + 2 * j] - scaled).abs() < 1e-5, "joint {j} position");
            let speed = (0.1 * qd[j]).clamp(-5.0, 5.0);
            assert!(
                (obs[9 + 2 * j] - speed).abs() < 1e-4,
                "joint {j} speed {}",
                obs[9 + 2 * j]
            );
        }
        // 0.1·70 and 0.1·(−80) are clipped.
        assert_eq!((obs[21], obs[23]), (5.0, -5.0));
        assert_eq!(&obs[24..28], &[0.0; 4]);

        // A fast torso: 0.3·30 m/s is clipped to 5; everything stays in [−5, 5].
        set_and_observe(
            &mut env,
            torso,
            [Vector::new(-30.0, 0.0, 40.0), Vector::ZERO],
            q,
            qd,
            &mut obs,
        );
        assert_eq!((obs[5], obs[3].abs().max(obs[4].abs()) <= 5.0), (5.0, true));
        assert!(obs.iter().all(|o| o.is_finite() && o.abs() <= 5.0));
    }

    /// Invariant: x̄, ȳ are PyBullet's: the mean of the torso, each upper segment's and thigh's
    /// and foot's COM, the hip and ankle positions and the floor's origin (PyBullet 3.2.7 for
    /// these joint angles, torso at the reset pose: x̄ = −0.0080684, ȳ = 0.0202947). This also
    /// checks the joints' axes and senses of rotation.
    #[test]
    fn mean_position_matches_pybullet() {
        let (env, _) = env_at([0.3, 1.0, -0.5, -0.7, 0.1, -1.6, -0.6, 1.7]);
        let [x, y] = env.state().mean_xy;
        assert!(
            (x + 0.008_068_4).abs() < 1e-6 && (y - 0.020_294_7).abs() < 1e-6,
            "{x} {y}"
        );
    }

    /// Invariant: Bullet's Euler angles: R = Rz(yaw)·Ry(pitch)·Rx(roll) gives back
    /// (roll, pitch, yaw).
    #[test]
    fn euler_angles_round_trip() {
        for (roll, pitch, yaw) in [(0.3, 0.2, -2.5), (-1.2, -0.9, 0.4), (2.9, 1.3, 3.0)] {
            let r = Rotation::from_rotation_z(yaw)
                * Rotation::from_rotation_y(pitch)
                * Rotation::from_rotation_x(roll);
            let [a, b, c] = euler_from_quaternion(r);
            assert!(
                (a - roll).abs() < 1e-4 && (b - pitch).abs() < 1e-4 && (c - yaw).abs() < 1e-4,
                "{a} {b} {c}"
            );
        }
    }

    /// Invariant: the foot contact flags of an observation are those after the previous step
    /// (PyBullet computes them after the observation); 0 right after reset.
    #[test]
    fn foot_contacts_lag_one_step() {
        let (mut env, mut obs) = env_at(standing_q());
        assert_eq!(&obs[24..28], &[0.0; 4]);
        let mut previous = [0.0f32; 4];
        let mut touched = false;
        for _ in 0..40 {
            env.step(&[0.0; ACT_DIM], &mut obs);
            assert_eq!(&obs[24..28], &previous);
            previous = env.foot_contacts();
            touched |= previous.iter().all(|&c| c == 1.0);
        }
        assert!(touched, "the ant lands on its four feet");
    }

    /// Invariant: standing still (free fall right after reset, zero action) gives alive +1,
    /// no progress, no electricity and −0.1 per joint past 0.99 of its range (the four ankles,
    /// which start outside their ranges): PyBullet's first zero-action step, [1, 0, 0, −0.4, 0].
    #[test]
    fn reward_terms_standing_still() {
        let mut env = Ant::new();
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(&mut Rng::new(4), &mut obs);
        let r = env.step(&[0.0; ACT_DIM], &mut obs);
        let t = env.reward_terms();
        assert_eq!((t[0], t[2], t[3], t[4]), (1.0, 0.0, -0.4, 0.0), "{t:?}");
        assert!(t[1].abs() < 1e-3, "{t:?}");
        assert!((r.reward - t.iter().sum::<f32>()).abs() < 1e-6);
        assert!(!r.terminated && !r.truncated);
    }

    /// Invariant: electricity = −2·mean|a·0.1q̇| − 0.1·mean a² with q̇ the joint speeds after the
    /// step (the observation's entries) and a clipped to [−1, 1].
    #[test]
    fn electricity_term() {
        let (mut env, mut obs) = env_at(standing_q());
        let a = [0.5f32, -1.0, 0.25, 3.0, -0.75, 0.1, -7.0, 0.0];
        let clipped = a.map(|x| x.clamp(-1.0, 1.0));
        for _ in 0..3 {
            env.step(&a, &mut obs);
            let s = env.state();
            let mut power = 0.0;
            let mut stall = 0.0;
            for j in 0..ACT_DIM {
                assert!((obs[9 + 2 * j] - 0.1 * s.qd[j]).abs() < 1e-6);
                power += (clipped[j] * obs[9 + 2 * j]).abs();
                stall += clipped[j] * clipped[j];
            }
            let expected = -2.0 * power / 8.0 - 0.1 * stall / 8.0;
            let t = env.reward_terms();
            assert!(
                (t[2] - expected).abs() < 1e-6 && power > 0.0,
                "{t:?} vs {expected}"
            );
        }
    }

    /// Invariant: moving the whole ant forward at speed v gives a progress of (21/22)·v·dt/0.0165
    /// = (21/22)·v per step (the floor's origin is the 22nd averaged position), backwards its
    /// negative, sideways about 0.
    #[test]
    fn progress_at_known_speed() {
        for (v, expected) in [
            (Vector::new(1.5, 0.0, 0.0), 1.5 * 21.0 / 22.0),
            (Vector::new(-2.0, 0.0, 0.0), -2.0 * 21.0 / 22.0),
            (Vector::new(0.0, 1.0, 0.0), 0.0),
        ] {
            let (mut env, mut obs) = env_at(standing_q());
            let torso = Pose::from_translation(Vector::new(0.0, 0.0, 2.0));
            set_and_observe(
                &mut env,
                torso,
                [v, Vector::ZERO],
                standing_q(),
                [0.0; ACT_DIM],
                &mut obs,
            );
            env.step(&[0.0; ACT_DIM], &mut obs);
            let progress = env.reward_terms()[1];
            // The drag slows the ant by k·(1 + |v|) per second: under 0.2% in one step.
            assert!(
                (progress - expected).abs() < 0.005 * v.length() + 1e-3,
                "v {v:?}: {progress} vs {expected}"
            );
        }
    }

    /// Invariant: the joints-at-limit term is −0.1 per joint with |scaled q| > 0.99: a hip at its
    /// limit counts, joints inside their ranges do not.
    #[test]
    fn joints_at_limit_term() {
        let mut q = [
            0.0,
            65.0 * DEG,
            0.2,
            -65.0 * DEG,
            -0.3,
            -65.0 * DEG,
            0.0,
            65.0 * DEG,
        ];
        let (mut env, mut obs) = env_at(q);
        env.step(&[0.0; ACT_DIM], &mut obs);
        assert_eq!(env.reward_terms()[3], 0.0);
        q[0] = HIP_LIMIT;
        q[6] = -HIP_LIMIT * 0.995;
        let (mut env, mut obs) = env_at(q);
        env.step(&[0.0; ACT_DIM], &mut obs);
        assert!(
            obs[8].abs() > 0.99 && obs[8 + 2 * 6].abs() > 0.99,
            "{obs:?}"
        );
        assert!(
            (env.reward_terms()[3] + 0.2).abs() < 1e-6,
            "{:?}",
            env.reward_terms()
        );
    }

    /// Invariant: zero action: the ant falls flat and the episode terminates (alive −1) when the
    /// torso is at or below z = 0.26, at step 20 as in PyBullet, the torso resting at z ≈ 0.25.
    #[test]
    fn zero_action_collapses_and_terminates() {
        let mut env = Ant::new();
        let mut obs = [0.0f32; OBS_DIM];
        for seed in 0..3 {
            env.reset(&mut Rng::new(seed), &mut obs);
            let mut steps = 0;
            loop {
                let r = env.step(&[0.0; ACT_DIM], &mut obs);
                steps += 1;
                let z = env.torso_pose().translation.z;
                assert_eq!(r.terminated, z <= ALIVE_Z, "step {steps}: z {z}");
                assert_eq!(env.reward_terms()[0], if r.terminated { -1.0 } else { 1.0 });
                if r.terminated {
                    assert!((z - 0.25).abs() < 0.005, "z {z}");
                    break;
                }
                assert!(steps < 40, "no termination");
            }
            assert!((19..=21).contains(&steps), "terminated at {steps}");
        }
    }

    /// Invariant: an episode that stays alive is truncated exactly at step 1000 (not before, not
    /// terminated).
    #[test]
    fn truncation_at_1000_steps() {
        let (mut env, mut obs) = env_at(standing_q());
        // Half-power ankles pushing into their ranges: the ant stands.
        let a = [0.0, 0.5, 0.0, -0.5, 0.0, -0.5, 0.0, 0.5];
        for t in 1..=MAX_STEPS {
            let r = env.step(&a, &mut obs);
            assert!(!r.terminated, "fell at {t}");
            assert_eq!(r.truncated, t == MAX_STEPS, "step {t}");
        }
        assert_eq!(env.steps(), MAX_STEPS);
    }

    /// Invariant: reset puts the torso at (0, 0, 0.75), upright and still, every joint at
    /// U(−0.1, 0.1) rad (absolute) and still, contacts 0: obs [0, ~0, ~1, 0 × 5, joints, 0 × 4].
    #[test]
    fn reset_distribution() {
        let mut env = Ant::new();
        let mut obs = [9.0f32; OBS_DIM];
        let mut rng = Rng::new(21);
        let (mut lo, mut hi, mut sum, mut n) = (Real::MAX, Real::MIN, 0.0, 0.0);
        for _ in 0..200 {
            env.reset(&mut rng, &mut obs);
            assert_eq!(env.steps(), 0);
            let pose = env.torso_pose();
            assert!((pose.translation - Vector::new(0.0, 0.0, INITIAL_Z)).length() < 1e-6);
            assert!(pose.rotation.angle_between(Rotation::IDENTITY) < 1e-6);
            assert_eq!(obs[0], 0.0);
            assert!(
                obs[1].abs() < 1e-4 && (obs[2] - 1.0).abs() < 1e-6,
                "{obs:?}"
            );
            assert_eq!(&obs[3..8], &[0.0; 5]);
            assert_eq!(&obs[24..28], &[0.0; 4]);
            let q = env.joint_positions();
            for j in 0..ACT_DIM {
                assert!(q[j].abs() <= 0.1, "{q:?}");
                assert_eq!(obs[8 + 2 * j], scaled_position(j, q[j]));
                assert_eq!(obs[9 + 2 * j], 0.0);
                lo = lo.min(q[j]);
                hi = hi.max(q[j]);
                sum += q[j];
                n += 1.0;
            }
            // Every ankle starts 30°–40° outside its range.
            for l in 0..4 {
                let out = penetration(2 * l + 1, q[2 * l + 1]) / DEG;
                assert!((24.0..=36.0).contains(&out), "ankle {l}: {out}° out");
            }
        }
        assert!(
            lo < -0.098 && hi > 0.098 && (sum / n).abs() < 0.01,
            "{lo} {hi} {}",
            sum / n
        );
    }

    /// Invariant: limits are one-sided: a joint outside its range is not pushed back, further
    /// outward motion is blocked (full outward torque moves it by at most a fraction of a degree),
    /// inward motion is free.
    #[test]
    fn limits_are_one_sided() {
        // Ankles at 0 (30° outside), in the air.
        let (mut env, mut obs) = env_at([0.0; ACT_DIM]);
        for _ in 0..10 {
            env.step(&[0.0; ACT_DIM], &mut obs);
        }
        let q = env.joint_positions();
        assert!(q.iter().all(|q| q.abs() < 1e-3), "pushed back: {q:?}");
        // Full outward torque on every ankle (towards −q for the positive ranges).
        let out = [0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0];
        for _ in 0..10 {
            env.step(&out, &mut obs);
        }
        let q = env.joint_positions();
        for l in 0..4 {
            assert!(
                penetration(2 * l + 1, q[2 * l + 1]) < 30.0 * DEG + 0.005,
                "ankle {l}: {q:?}"
            );
        }
        for _ in 0..10 {
            env.step(&out.map(|a| -a), &mut obs);
        }
        let q = env.joint_positions();
        for l in 0..4 {
            assert!(
                penetration(2 * l + 1, q[2 * l + 1]) < 20.0 * DEG,
                "ankle {l} did not move in: {q:?}"
            );
        }
    }

    /// Invariant: the ankle-axis quirk: one full push in the air gives PyBullet's joint speeds
    /// (measured: ankle 1.7676 rad/s and 1.046° after one step with a = +1 on ankle 1; hip
    /// 3.1042 rad/s with a = +1 on hip 1), within 1%.
    #[test]
    fn single_pushes_match_pybullet() {
        let r = 60.0 * DEG;
        let in_range = [0.0, r, 0.0, -r, 0.0, -r, 0.0, r];
        for (j, qd, dq) in [(1, 1.7676, Some(1.046 * DEG)), (0, 3.1042, None)] {
            let (mut env, mut obs) = env_at(in_range);
            let mut a = [0.0f32; ACT_DIM];
            a[j] = 1.0;
            env.step(&a, &mut obs);
            let s = env.state();
            assert!(
                (s.qd[j] - qd).abs() < 0.01 * qd,
                "joint {j}: {} vs {qd}",
                s.qd[j]
            );
            if let Some(dq) = dq {
                assert!(
                    (s.q[j] - in_range[j] - dq).abs() < 0.01 * dq,
                    "joint {j}: {}",
                    s.q[j] - in_range[j]
                );
            }
        }
    }

    /// Invariant: landing on ankles stuck 8° outside their ranges, the limits only stop them, the
    /// torso sinks slowly and the episode terminates near PyBullet's step 59 (measured with the
    /// same start); within ±8 steps.
    #[test]
    fn stuck_ankles_creep_as_in_pybullet() {
        let r = 22.0 * DEG;
        let (mut env, mut obs) = env_at([0.03, r, -0.02, -r, 0.01, -r, -0.04, r]);
        let mut end = None;
        for t in 1..=150 {
            if env.step(&[0.0; ACT_DIM], &mut obs).terminated {
                end = Some(t);
                break;
            }
        }
        let end = end.expect("terminates");
        assert!((51..=67).contains(&end), "terminated at {end}");
    }

    /// Per-step mean terms, mean return, and the fraction of full-length episodes over seeded
    /// uniform-random episodes.
    fn random_episodes(seeds: std::ops::Range<u64>) -> ([f64; 5], f64, f64) {
        let mut env = Ant::new();
        let mut obs = [0.0f32; OBS_DIM];
        let (mut terms, mut n, mut ret, mut full) = ([0.0f64; 5], 0.0, 0.0, 0.0);
        let episodes = (seeds.end - seeds.start) as f64;
        for seed in seeds {
            let mut rng = Rng::new(seed);
            env.reset(&mut rng, &mut obs);
            loop {
                let r = env.step(&random_action(&mut rng), &mut obs);
                ret += r.reward as f64;
                n += 1.0;
                for (t, x) in terms.iter_mut().zip(env.reward_terms()) {
                    *t += x as f64;
                }
                if r.terminated || r.truncated {
                    full += (r.truncated && !r.terminated) as u8 as f64;
                    break;
                }
            }
        }
        (terms.map(|t| t / n), ret / episodes, full / episodes)
    }

    /// Invariant: under uniform random actions the statistics match PyBullet's (100 episodes
    /// measured: mean return 382, 65% full length, per-step terms [0.999, −0.0007, −0.093,
    /// −0.421, 0]; our 100 episodes: 383, 68%, [0.999, −0.0003, −0.095, −0.414, 0]; these 12
    /// seeded episodes: 410, 8 of 12, [0.999, −0.002, −0.100, −0.403, 0]). The return's episode
    /// SD is ~185, so ±150 is ~3 standard errors; the terms are averages over ~8000 steps and get
    /// tight bounds (without the ankle-axis quirk they are −0.117 and −0.361, outside them).
    #[test]
    fn random_actions_match_pybullet() {
        let (terms, ret, full) = random_episodes(1000..1012);
        assert!((230.0..=530.0).contains(&ret), "mean return {ret}");
        // Most episodes are full length, but not all: PyBullet falls in 35% of them, so 12 full
        // ones would have a probability of 0.6% (≤ 4 full ones: 2%).
        assert!(
            (5.0 / 12.0..1.0).contains(&full),
            "full-length fraction {full}"
        );
        assert!(terms[0] > 0.99, "{terms:?}");
        assert!(terms[1].abs() < 0.01, "{terms:?}");
        assert!(
            (-0.105..=-0.085).contains(&terms[2]),
            "electricity {terms:?}"
        );
        assert!(
            (-0.44..=-0.39).contains(&terms[3]),
            "joints at limit {terms:?}"
        );
        assert_eq!(terms[4], 0.0);
    }

    /// Invariant: at full torque (random, random ±1 and bang-bang actions for 3000 steps) no
    /// joint leaves its range outward by more than a few degrees (PyBullet on the same sequences:
    /// 1.7°, 2.5°, 9.1°) and no geom sinks into the floor by more than 1.5 cm.
    #[test]
    fn joints_stay_near_their_ranges_at_full_torque() {
        let mut rng = Rng::new(5);
        let mut random = |_t: usize| random_action(&mut rng);
        let mut rng2 = Rng::new(6);
        let mut random_sign = |_t: usize| -> [f32; ACT_DIM] {
            std::array::from_fn(|_| if rng2.uniform() < 0.5 { 1.0 } else { -1.0 })
        };
        let mut bang = bang_bang;
        type Actions<'a> = &'a mut dyn FnMut(usize) -> [f32; ACT_DIM];
        let cases: [(Actions, Real); 3] = [
            (&mut random, 3.0),
            (&mut random_sign, 5.0),
            (&mut bang, 11.0),
        ];
        for (actions, bound) in cases {
            let (mut env, mut obs) = env_at(standing_q());
            let q0 = env.joint_positions();
            let (mut excess, mut lowest): (Real, Real) = (0.0, Real::MAX);
            for t in 0..3000 {
                let r = env.step(&actions(t), &mut obs);
                assert!(!r.non_finite);
                excess = excess.max(outward_excess(&q0, &env.joint_positions()));
                lowest = lowest.min(lowest_point(&env.world, env.floor_collider));
            }
            assert!(
                excess / DEG <= bound,
                "{}° past a range (bound {bound}°)",
                excess / DEG
            );
            assert!(lowest > -0.015, "sank {lowest} m into the floor");
        }
        // Random episodes from the reset distribution (ankles starting outside their ranges).
        let mut env = Ant::new();
        let mut obs = [0.0f32; OBS_DIM];
        let mut rng = Rng::new(77);
        for _ in 0..3 {
            env.reset(&mut rng, &mut obs);
            let q0 = env.joint_positions();
            for _ in 0..MAX_STEPS {
                let r = env.step(&random_action(&mut rng), &mut obs);
                let e = outward_excess(&q0, &env.joint_positions()) / DEG;
                assert!(e <= 3.0, "{e}° past a range");
                if r.terminated || r.truncated {
                    break;
                }
            }
        }
    }

    /// Invariant: a long run of random and bang-bang actions stays finite: no non-finite flag,
    /// finite observations in [−5, 5], the torso near the floor.
    #[test]
    fn long_random_run_stays_finite() {
        let mut env = Ant::new();
        let mut obs = [0.0f32; OBS_DIM];
        let mut rng = Rng::new(99);
        env.reset(&mut rng, &mut obs);
        for t in 0..15_000 {
            let a = if (t / 500) % 3 == 2 {
                bang_bang(t)
            } else {
                random_action(&mut rng)
            };
            let r = env.step(&a, &mut obs);
            assert!(!r.non_finite, "step {t}");
            assert!(
                obs.iter().all(|o| o.is_finite() && o.abs() <= 5.0),
                "step {t}: {obs:?}"
            );
            assert!(r.reward.is_finite());
            let z = env.torso_pose().translation.z;
            assert!((0.2..1.5).contains(&z), "step {t}: z {z}");
            if r.terminated || r.truncated {
                env.reset(&mut rng, &mut obs);
            }
        }
    }

    /// Invariant: the same seed gives the same trajectory, bit for bit, whether the env is fresh
    /// or was used before; another seed gives another one.
    #[test]
    fn same_seed_same_trajectory() {
        let episode = |env: &mut Ant, seed: u64| {
            let mut rng = Rng::new(seed);
            let mut obs = [0.0f32; OBS_DIM];
            env.reset(&mut rng, &mut obs);
            let mut traj = vec![(obs, 0.0f32)];
            for _ in 0..300 {
                let r = env.step(&random_action(&mut rng), &mut obs);
                traj.push((obs, r.reward));
            }
            traj
        };
        let fresh = episode(&mut Ant::new(), 42);
        let mut used = Ant::new();
        episode(&mut used, 7);
        let mut obs = [0.0f32; OBS_DIM];
        for t in 0..100 {
            used.step(&bang_bang(t), &mut obs); // ends on the floor, feet in contact
        }
        assert_eq!(episode(&mut used, 42), fresh);
        assert_ne!(episode(&mut used, 43), fresh);
    }

    /// FNV-1a (64-bit) over 32-bit words: a fingerprint of a trajectory's exact floats.
    struct Fnv(u64);

    impl Fnv {
        fn word(&mut self, w: u32) {
            for b in w.to_le_bytes() {
                self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        fn floats(&mut self, xs: &[f32]) {
            for x in xs {
                self.word(x.to_bits());
            }
        }
    }

    /// Invariant: the physics is pinned bit for bit: from a fixed reset seed, 40 zero-action
    /// steps (a fall, so the episode ends and resets) then a fixed pseudo-random action sequence
    /// give exactly the observations, rewards, reward terms and end flags recorded when this
    /// test was written. A refactor that changes any float operation changes the hash.
    #[test]
    fn trajectory_hash_is_pinned() {
        let mut env = Ant::new();
        let mut rng = Rng::new(2024);
        let mut obs = [0.0f32; OBS_DIM];
        let mut hash = Fnv(0xcbf2_9ce4_8422_2325);
        env.reset(&mut rng, &mut obs);
        hash.floats(&obs);
        // xorshift64, independent of the `rng` crate so only the env can move the hash.
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let mut ends = 0;
        for t in 0..300 {
            let a: [f32; ACT_DIM] = if t < 40 {
                [0.0; ACT_DIM]
            } else {
                std::array::from_fn(|_| uniform())
            };
            let r = env.step(&a, &mut obs);
            hash.floats(&obs);
            hash.floats(&[r.reward]);
            hash.floats(&env.reward_terms());
            hash.word(r.terminated as u32 | (r.truncated as u32) << 1 | (r.non_finite as u32) << 2);
            if r.terminated || r.truncated {
                ends += 1;
                env.reset(&mut rng, &mut obs);
                hash.floats(&obs);
            }
        }
        assert!(ends >= 1, "the zero-action start ends an episode");
        assert_eq!(
            hash.0, 0xd3dc_a2a1_d046_e5aa,
            "trajectory hash {:#018x}",
            hash.0
        );
    }

    /// Invariant: a non-finite state ends the episode as terminated with `non_finite`, never
    /// panics nor emits NaN; the next reset rebuilds and starts a normal episode. A non-finite
    /// action ends it the same way.
    #[test]
    fn non_finite_state_ends_episode() {
        let reference = |env: &mut Ant| {
            let mut rng = Rng::new(9);
            let mut obs = [0.0f32; OBS_DIM];
            env.reset(&mut rng, &mut obs);
            (0..50)
                .map(|_| {
                    let r = env.step(&random_action(&mut rng), &mut obs);
                    (obs, r.reward)
                })
                .collect::<Vec<_>>()
        };
        let expected = reference(&mut Ant::new());

        let mut env = Ant::new();
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(&mut Rng::new(1), &mut obs);
        for t in 0..30 {
            env.step(&bang_bang(t), &mut obs);
        }
        let mb = env
            .world
            .multibody_joints
            .get_multibody_mut(env.multibody)
            .unwrap();
        mb.generalized_velocity_mut()[7] = f32::NAN;
        let r = env.step(&[0.0; ACT_DIM], &mut obs);
        assert!(r.terminated && r.non_finite && !r.truncated, "{r:?}");
        assert!(obs.iter().all(|o| o.is_finite()), "{obs:?}");
        let r = env.step(&[0.0; ACT_DIM], &mut obs);
        assert!(r.terminated && r.non_finite && obs.iter().all(|o| o.is_finite()));
        assert_eq!(reference(&mut env), expected);

        for bad in [f32::NAN, f32::INFINITY] {
            let mut a = [0.0f32; ACT_DIM];
            a[3] = bad;
            let r = env.step(&a, &mut obs);
            assert!(r.terminated && r.non_finite, "{bad}: {r:?}");
            assert!(obs.iter().all(|o| o.is_finite()));
        }
        // The state was left intact by the bad actions: stepping on continues the episode.
        assert!(!env.step(&[0.0; ACT_DIM], &mut obs).non_finite);
    }

    /// Invariant: `make` builds this env with the right id and dimensions.
    #[test]
    fn make_builds_the_ant() {
        let mut env = super::super::make(EnvId::Ant);
        assert_eq!(env.id(), EnvId::Ant);
        assert_eq!(
            (EnvId::Ant.obs_dim(), EnvId::Ant.act_dim()),
            (OBS_DIM, ACT_DIM)
        );
        let mut obs = vec![f32::NAN; EnvId::Ant.obs_dim()];
        env.reset(&mut Rng::new(0), &mut obs);
        let r = env.step(&[0.0; ACT_DIM], &mut obs);
        assert!(obs.iter().all(|o| o.is_finite()) && !r.terminated);
    }

    /// Diagnostics of random-action episodes, as /tmp/ref7.py prints them for PyBullet.
    fn diagnostics(config: AntConfig, episodes: u64, seed: u64) {
        let mut env = Ant::with_config(config);
        let mut obs = [0.0f32; OBS_DIM];
        let (mut z, mut hip_s, mut hip_lim, mut ank_s, mut ank_lim, mut qd_h, mut qd_a, mut c) = (
            0.0f64,
            [0.0f64; 4],
            [0.0f64; 4],
            [0.0f64; 4],
            [0.0f64; 4],
            0.0f64,
            0.0f64,
            [0.0f64; 4],
        );
        let mut zs = vec![];
        let mut terms = [0.0f64; 5];
        let mut lens = vec![];
        let mut ret = 0.0;
        let mut n = 0.0;
        for ep in 0..episodes {
            let mut rng = Rng::new(seed + ep);
            env.reset(&mut rng, &mut obs);
            for t in 0..MAX_STEPS {
                let a: [f32; ACT_DIM] =
                    std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32);
                let r = env.step(&a, &mut obs);
                ret += r.reward as f64;
                n += 1.0;
                let zz = env.torso_pose().translation.z as f64;
                z += zz;
                zs.push(zz);
                for l in 0..4 {
                    let h = obs[8 + 4 * l] as f64;
                    let k = obs[10 + 4 * l] as f64;
                    hip_s[l] += h.abs();
                    hip_lim[l] += (h.abs() > 0.99) as u8 as f64;
                    ank_s[l] += k;
                    ank_lim[l] += (k.abs() > 0.99) as u8 as f64;
                    qd_h += 10.0 * (obs[9 + 4 * l] as f64).abs() / 4.0;
                    qd_a += 10.0 * (obs[11 + 4 * l] as f64).abs() / 4.0;
                    c[l] += obs[24 + l] as f64;
                }
                for (tt, x) in terms.iter_mut().zip(env.reward_terms()) {
                    *tt += x as f64;
                }
                if r.terminated || r.truncated {
                    lens.push(t + 1);
                    break;
                }
            }
        }
        zs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let pct = |p: f64| zs[((zs.len() - 1) as f64 * p) as usize];
        let full = lens.iter().filter(|&&l| l == 1000).count() as f64 / episodes as f64;
        println!("{config:?}");
        println!(
            "  ret {:.1} full {full:.2} lens {lens:?}",
            ret / episodes as f64
        );
        println!("  terms {:?}", terms.map(|t| (t / n * 1e4).round() / 1e4));
        println!(
            "  z mean {:.3} p10 {:.3} p50 {:.3} p90 {:.3}",
            z / n,
            pct(0.1),
            pct(0.5),
            pct(0.9)
        );
        println!(
            "  hip |scaled| {:?} frac>0.99 {:?}",
            hip_s.map(|x| (x / n * 1e3).round() / 1e3),
            hip_lim.map(|x| (x / n * 1e3).round() / 1e3)
        );
        println!(
            "  ankle scaled {:?} frac>0.99 {:?}",
            ank_s.map(|x| (x / n * 1e3).round() / 1e3),
            ank_lim.map(|x| (x / n * 1e3).round() / 1e3)
        );
        println!(
            "  |qd| hip {:.3} ankle {:.3} contact {:?}",
            qd_h / n,
            qd_a / n,
            c.map(|x| (x / n * 1e3).round() / 1e3)
        );
    }

    /// The simulator settings of the report tests: the default, or `PGS`, `STAB`, `WARM` from the
    /// environment (to rerun the NOTE's comparisons).
    fn config_from_env() -> AntConfig {
        let var = |k: &str, d: f64| std::env::var(k).map_or(d, |s| s.parse().unwrap());
        let base = AntConfig::default();
        AntConfig {
            pgs_iterations: var("PGS", base.pgs_iterations as f64) as usize,
            stabilization_iterations: var("STAB", base.stabilization_iterations as f64) as usize,
            warmstart: var("WARM", base.warmstart as f64) as Real,
        }
    }

    /// Report, not an invariant: the numbers compared with PyBullet in the notes
    /// (`cargo test --release -p actor env::ant::tests::print_reference_numbers -- --ignored
    /// --nocapture`; `EPISODES=100` for the random-action statistics, `PGS`/`STAB`/`WARM` for
    /// other solver settings).
    #[test]
    #[ignore]
    fn print_reference_numbers() {
        let config = config_from_env();
        let mut env = Ant::with_config(config);
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(&mut Rng::new(0), &mut obs);
        let mut steps = 0;
        loop {
            steps += 1;
            let r = env.step(&[0.0; ACT_DIM], &mut obs);
            if steps == 1 {
                println!("zero action: first-step terms {:?}", env.reward_terms());
            }
            if r.terminated {
                println!(
                    "zero action: terminated at {steps}, z {:.4}",
                    env.torso_pose().translation.z
                );
                break;
            }
        }
        let r = 60.0 * DEG;
        for j in [1, 0] {
            reset_to(&mut env, [0.0, r, 0.0, -r, 0.0, -r, 0.0, r], &mut obs);
            let mut a = [0.0f32; ACT_DIM];
            a[j] = 1.0;
            env.step(&a, &mut obs);
            println!("air push on joint {j}: q̇ {:?}", env.state().qd);
        }
        let r = 22.0 * DEG;
        reset_to(&mut env, [0.03, r, -0.02, -r, 0.01, -r, -0.04, r], &mut obs);
        for t in 1..=150 {
            if env.step(&[0.0; ACT_DIM], &mut obs).terminated {
                println!(
                    "ankles stuck at 22°: terminated at {t}, q {:?}",
                    env.joint_positions().map(|q| q / DEG)
                );
                break;
            }
        }
        let episodes = std::env::var("EPISODES").map_or(20, |s| s.parse().unwrap());
        diagnostics(config, episodes, 1000);
    }

    /// Timing, not an invariant: `cargo test --release -p actor env::ant::tests::steps_per_second
    /// -- --ignored --nocapture` prints env steps per second with uniform random actions.
    #[test]
    #[ignore]
    fn steps_per_second() {
        let mut env = Ant::new();
        let mut rng = Rng::new(1);
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(&mut rng, &mut obs);
        let n = std::env::var("STEPS").map_or(20_000, |s| s.parse().unwrap());
        let start = std::time::Instant::now();
        let mut resets = 0;
        for _ in 0..n {
            let a: [f32; ACT_DIM] = std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32);
            let r = env.step(&a, &mut obs);
            if r.terminated || r.truncated {
                env.reset(&mut rng, &mut obs);
                resets += 1;
            }
        }
        let secs = start.elapsed().as_secs_f64();
        println!(
            "ant: {:.0} env steps/s ({n} steps, {resets} resets)",
            n as f64 / secs
        );
    }

    /// Lowest point of any ant geom above the floor (negative: sunk into it).
    fn lowest_point(world: &World, floor: ColliderHandle) -> Real {
        let mut lowest = Real::MAX;
        for (h, co) in world.colliders.iter() {
            if h == floor {
                continue;
            }
            let rb = &world.bodies[co.parent().unwrap()];
            let pose = rb.position() * co.position_wrt_parent().unwrap();
            let shape = co.shape();
            let z = if let Some(b) = shape.as_ball() {
                pose.translation.z - b.radius
            } else {
                let c = shape.as_capsule().unwrap();
                (pose * c.segment.a).z.min((pose * c.segment.b).z) - c.radius
            };
            lowest = lowest.min(z);
        }
        lowest
    }

    /// The measurement behind the joint-type NOTE: the same ant with impulse joints (9 bodies, 8
    /// revolute joints with rapier's limits, no Bullet quirks), for stability and speed only.
    struct ImpulseAnt {
        world: World,
        floor: ColliderHandle,
        torso: RigidBodyHandle,
        /// Per joint in action order: (parent, child, unit axis in the parent frame, anchor in the
        /// parent frame).
        joints: Vec<(RigidBodyHandle, RigidBodyHandle, Vector, Vector)>,
    }

    impl ImpulseAnt {
        fn new(q_ankle: Real, rapier_defaults: bool) -> Self {
            let mut world = World::new(Vector::new(0.0, 0.0, GRAVITY), SUBSTEP_DT);
            if !rapier_defaults {
                world.params.num_internal_pgs_iterations = SOLVER_ITERATIONS;
                world.params.num_internal_stabilization_iterations = 0;
                world.params.warmstart_coefficient = 0.0;
            } else {
                world.params.warmstart_joints = true;
            }
            world.params.contact_recycling = false;
            world.params.static_contact_softness = erp_softness(CONTACT_ERP, SUBSTEP_DT);
            let ant_groups =
                InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);
            let floor_groups =
                InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
            let geom = |shape: SharedShape| {
                ColliderBuilder::new(shape)
                    .density(0.0)
                    .friction(ANT_FRICTION)
                    .friction_combine_rule(CoefficientCombineRule::Multiply)
                    .restitution_combine_rule(CoefficientCombineRule::Multiply)
                    .collision_groups(ant_groups)
            };
            let floor_body = world.bodies.insert(RigidBodyBuilder::fixed());
            let floor = world.colliders.insert_with_parent(
                ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
                    .friction(FLOOR_FRICTION)
                    .restitution(FLOOR_RESTITUTION)
                    .friction_combine_rule(CoefficientCombineRule::Multiply)
                    .restitution_combine_rule(CoefficientCombineRule::Multiply)
                    .collision_groups(floor_groups),
                floor_body,
                &mut world.bodies,
            );
            let mut torso_mp =
                MassProperties::new(Vector::ZERO, TORSO_MASS, Vector::splat(TORSO_INERTIA));
            for spec in &LEGS {
                let d = Vector::new(spec.d[0], spec.d[1], 0.0);
                torso_mp += MassProperties::new(
                    upper_com(d),
                    SEGMENT_MASS,
                    Vector::from_array(SEGMENT_INERTIA),
                );
            }
            let base = Vector::new(0.0, 0.0, INITIAL_Z);
            let torso = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .can_sleep(false)
                    .translation(base)
                    .additional_mass_properties(torso_mp),
            );
            world.colliders.insert_with_parent(
                geom(SharedShape::ball(TORSO_RADIUS)),
                torso,
                &mut world.bodies,
            );
            let mut joints = vec![];
            for spec in &LEGS {
                let d = Vector::new(spec.d[0], spec.d[1], 0.0);
                world.colliders.insert_with_parent(
                    geom(SharedShape::capsule(Vector::ZERO, 0.2 * d, LEG_RADIUS)),
                    torso,
                    &mut world.bodies,
                );
                let thigh = world.bodies.insert(
                    RigidBodyBuilder::dynamic()
                        .can_sleep(false)
                        .translation(base + 0.2 * d)
                        .additional_mass_properties(MassProperties::new(
                            thigh_com(d),
                            SEGMENT_MASS,
                            Vector::from_array(SEGMENT_INERTIA),
                        )),
                );
                world.colliders.insert_with_parent(
                    geom(SharedShape::capsule(Vector::ZERO, 0.2 * d, LEG_RADIUS)),
                    thigh,
                    &mut world.bodies,
                );
                let axis = Vector::from_array(spec.ankle_axis).normalize();
                let sign = if spec.ankle_range[0] > 0.0 { 1.0 } else { -1.0 };
                let rot = Rotation::from_axis_angle(axis, sign * q_ankle);
                let foot = world.bodies.insert(
                    RigidBodyBuilder::dynamic()
                        .can_sleep(false)
                        .pose(Pose::from_parts(base + 0.4 * d, rot))
                        .additional_mass_properties(MassProperties::new(
                            foot_com(d),
                            FOOT_MASS,
                            Vector::from_array(FOOT_INERTIA),
                        )),
                );
                world.colliders.insert_with_parent(
                    geom(SharedShape::capsule(Vector::ZERO, 0.4 * d, LEG_RADIUS)),
                    foot,
                    &mut world.bodies,
                );
                let hip = RevoluteJointBuilder::new(Vector::Z)
                    .local_anchor1(0.2 * d)
                    .limits([-HIP_LIMIT, HIP_LIMIT])
                    .build();
                world.impulse_joints.insert(torso, thigh, hip, true);
                let ankle = RevoluteJointBuilder::new(axis)
                    .local_anchor1(0.2 * d)
                    .limits(spec.ankle_range)
                    .build();
                world.impulse_joints.insert(thigh, foot, ankle, true);
                joints.push((torso, thigh, Vector::Z, 0.2 * d));
                joints.push((thigh, foot, axis, 0.2 * d));
                world.add_drag_body(thigh);
                world.add_drag_body(foot);
            }
            world.add_drag_body(torso);
            Self {
                world,
                floor,
                torso,
                joints,
            }
        }

        fn step(&mut self, a: &[f32; ACT_DIM]) -> bool {
            let joints = self.joints.clone();
            self.world.step(SUBSTEPS, |bodies| {
                for (j, &(p, c, axis, _)) in joints.iter().enumerate() {
                    let w = *bodies[p].rotation() * axis;
                    let tau = TORQUE_GAIN * a[j].clamp(-1.0, 1.0);
                    bodies[c].add_torque(tau * w, false);
                    bodies[p].add_torque(-tau * w, false);
                }
            })
        }

        /// Joint angles (relative rotation about the axis) and the largest anchor separation.
        fn joint_state(&self) -> ([Real; ACT_DIM], Real) {
            let mut q = [0.0; ACT_DIM];
            let mut drift: Real = 0.0;
            for (j, &(p, c, axis, anchor)) in self.joints.iter().enumerate() {
                let (pp, pc) = (
                    self.world.bodies[p].position(),
                    self.world.bodies[c].position(),
                );
                let rel = pp.rotation.inverse() * pc.rotation;
                let s = Vector::new(rel.x, rel.y, rel.z).dot(axis);
                q[j] = 2.0 * s.atan2(rel.w);
                drift = drift.max((pp * anchor - pc.translation).length());
            }
            (q, drift)
        }
    }

    /// Stability and speed of one joint type under an action sequence: (steps/s, lowest point
    /// of any geom, largest outward limit overshoot (deg), largest joint drift (m), finite).
    fn stability_run(
        impulse: Option<bool>,
        actions: &mut dyn FnMut(usize) -> [f32; ACT_DIM],
        steps: usize,
    ) -> (f64, Real, Real, Real, bool) {
        let start_q = 31.0 * DEG;
        let mut lowest = Real::MAX;
        let mut over: Real = 0.0;
        let mut drift: Real = 0.0;
        let mut finite = true;
        let t0 = std::time::Instant::now();
        match impulse {
            Some(defaults) => {
                let mut ant = ImpulseAnt::new(start_q, defaults);
                for t in 0..steps {
                    finite &= ant.step(&actions(t));
                    let (q, d) = ant.joint_state();
                    drift = drift.max(d);
                    for (j, &qj) in q.iter().enumerate() {
                        over = over.max(penetration(j, qj));
                    }
                    lowest = lowest.min(lowest_point(&ant.world, ant.floor));
                    if !finite || ant.world.bodies[ant.torso].translation().z.abs() > 100.0 {
                        finite = false;
                        break;
                    }
                }
            }
            None => {
                let mut env = Ant::new();
                let mut obs = [0.0f32; OBS_DIM];
                let r = start_q;
                reset_to(&mut env, [0.0, r, 0.0, -r, 0.0, -r, 0.0, r], &mut obs);
                for t in 0..steps {
                    let res = env.step(&actions(t), &mut obs);
                    finite &= !res.non_finite;
                    for (j, &qj) in env.joint_positions().iter().enumerate() {
                        over = over.max(penetration(j, qj));
                    }
                    lowest = lowest.min(lowest_point(&env.world, env.floor_collider));
                    if !finite {
                        break;
                    }
                }
            }
        }
        let sps = steps as f64 / t0.elapsed().as_secs_f64();
        (sps, lowest, over / DEG, drift, finite)
    }

    /// Report behind the joint-type NOTE: multibody vs impulse joints at full torque.
    #[test]
    #[ignore]
    fn print_joint_type_comparison() {
        let steps = std::env::var("STEPS").map_or(3000, |s| s.parse().unwrap());
        for (name, variant) in [
            ("multibody", None),
            ("impulse (Bullet-like params)", Some(false)),
            ("impulse (rapier defaults)", Some(true)),
        ] {
            let mut rng = Rng::new(5);
            let mut random = |_t: usize| -> [f32; ACT_DIM] {
                std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32)
            };
            let r = stability_run(variant, &mut random, steps);
            println!("{name}: random   {:.0} steps/s, lowest {:.4} m, overshoot {:.2} deg, drift {:.5} m, finite {}", r.0, r.1, r.2, r.3, r.4);
            let mut bang = |t: usize| -> [f32; ACT_DIM] {
                std::array::from_fn(|j| {
                    if ((t / 7) + j).is_multiple_of(2) {
                        1.0
                    } else {
                        -1.0
                    }
                })
            };
            let r = stability_run(variant, &mut bang, steps);
            println!("{name}: bang-bang {:.0} steps/s, lowest {:.4} m, overshoot {:.2} deg, drift {:.5} m, finite {}", r.0, r.1, r.2, r.3, r.4);
            let mut rng = Rng::new(6);
            let mut bang_random = |_t: usize| -> [f32; ACT_DIM] {
                std::array::from_fn(|_| if rng.uniform() < 0.5 { 1.0 } else { -1.0 })
            };
            let r = stability_run(variant, &mut bang_random, steps);
            println!("{name}: random ±1 {:.0} steps/s, lowest {:.4} m, overshoot {:.2} deg, drift {:.5} m, finite {}", r.0, r.1, r.2, r.3, r.4);
        }
    }
}
