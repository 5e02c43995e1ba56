//! The model as numbers: timing, dimensions, reward coefficients, masses, friction, solver
//! settings, the legs and their joint ranges, and [`AntConfig`]. Knows no rapier world.

use rapier3d::prelude::*;

pub use crate::walker::spec::{
    AT_LIMIT, DT, ELECTRICITY_COST, JOINTS_AT_LIMIT_COST, MAX_STEPS, OBS_CLIP, STALL_TORQUE_COST,
    SUBSTEPS, SUBSTEP_DT, TARGET,
};
pub(super) use crate::walker::spec::{
    CONTACT_ERP, FLOOR_FRICTION, FLOOR_RESTITUTION, GRAVITY, SOLVER_ITERATIONS,
};

/// Joint torque per unit action (N·m): `power 2.5 × power_coef 100`.
pub const TORQUE_GAIN: Real = 250.0;
/// Observation length.
pub const OBS_DIM: usize = 28;
/// Action length.
pub const ACT_DIM: usize = 8;
/// Torso height at reset; `obs[0]` is `z − INITIAL_Z` (PyBullet's `initial_z`, the z at reset).
pub const INITIAL_Z: Real = 0.75;
/// Alive while the torso is above this height (the torso radius is 0.25).
pub const ALIVE_Z: Real = 0.26;
/// Positions averaged into x̄, ȳ: the 21 ant link frames (PyBullet's `parts`, read at the link
/// COM, which for the 8 massless joint links is the joint position) and the floor's origin.
pub const NUM_PARTS: usize = 22;

pub(super) const TORSO_RADIUS: Real = 0.25;
pub(super) const LEG_RADIUS: Real = 0.08;
/// Masses and principal inertias (about the COM, axes aligned with the link frame, which at zero
/// joint angles is the world frame), PyBullet's `getDynamicsInfo` to f32 precision.
pub(super) const TORSO_MASS: Real = 65.449_85;
pub(super) const TORSO_INERTIA: Real = 1.636_246_2;
pub(super) const SEGMENT_MASS: Real = 7.831_550_4;
pub(super) const SEGMENT_INERTIA: [Real; 3] = [0.163_940_45, 0.163_940_45, 0.252_698_03];
pub(super) const FOOT_MASS: Real = 13.518_44;
pub(super) const FOOT_INERTIA: [Real; 3] = [0.526_317_95, 0.526_317_95, 0.922_858_9];
/// Ant geoms' friction and restitution (the floor's: `walker::spec`). Both combine as the
/// product.
pub(super) const ANT_FRICTION: Real = 1.5;
pub(super) const ANT_RESTITUTION: Real = 0.0;
/// Bullet's contact threshold for a foot on the floor (m): a foot–floor contact point exists,
/// and joins the solve, while the gap is below it. Measured in PyBullet 3.2.7 (a foot is
/// in contact at a gap of 0.00936 m and not at 0.00938); Bullet derives it from the shape, as
/// `gContactBreakingThreshold` (0.02) times the foot compound's bounding-sphere "angular motion
/// disc", so it is not a round number.
pub(super) const CONTACT_THRESHOLD: Real = 0.009_37;
/// The hip range (rad), ±40°.
pub(super) const HIP_LIMIT: Real = 0.698_131_7;
/// Spatial axis of a revolute joint's angle in its coordinates (its free angular axis).
pub(super) const HINGE_AXIS: usize = 3;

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
/// (`Sim::scale_ankle_increments`), so q advances by q̇·dt as in Bullet. Mass matrix, contacts,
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

pub(super) const DEG: Real = std::f32::consts::PI / 180.0;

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
pub(super) fn penetration(j: usize, q: Real) -> Real {
    let [lo, hi] = joint_range(j);
    (lo - q).max(q - hi)
}

/// Length of joint `j`'s axis as Bullet has it (see [`ANKLE_AXIS_LENGTH`]).
pub(super) fn axis_length(j: usize) -> Real {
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
    /// Bullet's explicit velocity-product terms (`crate::velocity_terms`); false: rapier's
    /// semi-implicit ones.
    pub explicit_velocity_terms: bool,
    /// Gap below which a contact joins the solve (m; rapier's prediction distance).
    pub contact_threshold: Real,
}

impl Default for AntConfig {
    fn default() -> Self {
        Self {
            pgs_iterations: SOLVER_ITERATIONS,
            stabilization_iterations: 0,
            warmstart: 0.0,
            explicit_velocity_terms: true,
            contact_threshold: CONTACT_THRESHOLD,
        }
    }
}

/// Each link's COM in its own frame.
pub(super) fn upper_com(d: Vector) -> Vector {
    0.1 * d
}
pub(super) fn thigh_com(d: Vector) -> Vector {
    0.1 * d
}
pub(super) fn foot_com(d: Vector) -> Vector {
    0.2 * d
}

/// PyBullet's `current_relative_position` position: `2·(q − mid)/(hi − lo)`.
pub fn scaled_position(j: usize, q: Real) -> f32 {
    crate::walker::spec::scaled_position(joint_range(j), q)
}
