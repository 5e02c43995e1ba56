//! What every PyBullet walker shares (`WalkerBase` and `WalkerBaseBulletEnv`): timing, reward
//! coefficients, the floor, Bullet's solver settings; and the types a planar robot is written
//! in ([`RobotSpec`]). The Ant takes the shared numbers from here too. Knows no rapier world.

use protocol::EnvId;
use rapier3d::prelude::*;

/// Env step length (s): PyBullet's 0.0165 / 4 timestep, frame skip 4.
pub const DT: Real = 0.0165;
/// Physics substeps per env step (Bullet's `numSubSteps`).
pub const SUBSTEPS: usize = 4;
/// One physics substep (s).
pub const SUBSTEP_DT: Real = DT / SUBSTEPS as Real;
/// Episode length (steps, the registered time limit).
pub const MAX_STEPS: u32 = 1000;
/// The walk target (m), 1 km along +x.
pub const TARGET: [f64; 2] = [1000.0, 0.0];
/// Observation entries are clipped to ±this.
pub const OBS_CLIP: f32 = 5.0;
/// A joint whose scaled position exceeds this in magnitude counts as at its limit.
pub const AT_LIMIT: f32 = 0.99;
/// Reward coefficients (PyBullet's `WalkerBaseBulletEnv`).
pub const ELECTRICITY_COST: f32 = -2.0;
pub const STALL_TORQUE_COST: f32 = -0.1;
pub const JOINTS_AT_LIMIT_COST: f32 = -0.1;
pub(crate) const GRAVITY: Real = -9.8;
/// The floor's friction and restitution (PyBullet's `changeDynamics` on the stadium plane); both
/// combine with a link's as the product.
pub(crate) const FLOOR_FRICTION: Real = 0.8;
pub(crate) const FLOOR_RESTITUTION: Real = 0.5;
/// PyBullet's `setDefaultContactERP(0.9)`.
pub(crate) const CONTACT_ERP: Real = 0.9;
/// Bullet's solver iterations per physics step (`numSolverIterations`).
pub const SOLVER_ITERATIONS: usize = 5;

/// PyBullet's `current_relative_position` position: `2·(q − mid)/(hi − lo)`.
pub fn scaled_position(range: [Real; 2], q: Real) -> f32 {
    let [lo, hi] = range;
    2.0 * (q - 0.5 * (lo + hi)) / (hi - lo)
}

/// A capsule geom in world coordinates at the zero pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Capsule {
    /// MJCF `fromto`.
    Segment {
        a: [Real; 3],
        b: [Real; 3],
        radius: Real,
    },
    /// MJCF `pos` + `axisangle="0 1 0 angle"` + `size="radius half_length"`: a capsule along
    /// the geom's z axis turned by `angle_about_y`.
    Tilted {
        center: [Real; 3],
        angle_about_y: Real,
        half_length: Real,
        radius: Real,
    },
}

impl Capsule {
    /// End points and radius, world coordinates at the zero pose.
    pub fn segment(&self) -> ([Real; 3], [Real; 3], Real) {
        match *self {
            Capsule::Segment { a, b, radius } => (a, b, radius),
            Capsule::Tilted {
                center,
                angle_about_y,
                half_length,
                radius,
            } => {
                // R_y(angle)·ẑ = (sin, 0, cos).
                let (s, c) = angle_about_y.sin_cos();
                let d = [half_length * s, 0.0, half_length * c];
                (
                    [center[0] - d[0], center[1], center[2] - d[2]],
                    [center[0] + d[0], center[1], center[2] + d[2]],
                    radius,
                )
            }
        }
    }
}

/// One Bullet link that carries mass (its massless joint link merged into it).
#[derive(Debug, Clone, Copy)]
pub struct BodySpec {
    pub name: &'static str,
    pub mass: Real,
    /// Principal inertia about the COM; the inertial frame is unrotated at the zero pose.
    pub inertia: [Real; 3],
    /// COM, world coordinates at the zero pose.
    pub com: [Real; 3],
    pub capsules: &'static [Capsule],
    /// The gap to the floor below which Bullet has a contact point for this link (m).
    pub contact_threshold: Real,
}

/// A body hinged to another: one actuated joint, in action order.
#[derive(Debug, Clone, Copy)]
pub struct LimbSpec {
    pub body: BodySpec,
    /// The body it hangs from: 0 the torso, `i` the `i − 1`-th limb.
    pub parent: usize,
    /// The hinge's position, world coordinates at the zero pose.
    pub anchor: [Real; 3],
    /// The hinge axis (unit), world frame at the zero pose.
    pub axis: [Real; 3],
    /// The joint range `[lo, hi]` (rad).
    pub range: [Real; 2],
    /// Torque per unit action (N·m): PyBullet's `power · power_coef`.
    pub torque_gain: Real,
}

/// When a step keeps the robot alive (PyBullet's `alive_bonus` is +1, else −1 and the episode
/// ends).
#[derive(Debug, Clone, Copy)]
pub enum AliveRule {
    /// Hopper, Walker2D: the torso COM above `min_z` and |pitch| below `max_abs_pitch`.
    Upright { min_z: Real, max_abs_pitch: Real },
    /// HalfCheetah: |pitch| below `max_abs_pitch` and none of the foot-list entries
    /// `forbidden_feet` touching the floor (the contacts PyBullet holds from the step before).
    NoKneeContact {
        max_abs_pitch: Real,
        forbidden_feet: &'static [usize],
    },
}

/// A planar walker: a torso on Bullet's planar root (slide x, slide z, hinge y, in that order,
/// all about `root_anchor`) and a tree of hinged limbs.
#[derive(Debug, Clone, Copy)]
pub struct RobotSpec {
    pub env: EnvId,
    /// Where the root's joints act (world, zero pose): the torso's frame origin.
    pub root_anchor: [Real; 3],
    pub torso: BodySpec,
    pub limbs: &'static [LimbSpec],
    /// PyBullet's `foot_list` as body indices (0 the torso, `i` the `i − 1`-th limb), in its order:
    /// the observation's contact flags.
    pub feet: &'static [usize],
    pub alive: AliveRule,
    /// Whether an alive of −1 ends the episode (PyBullet's `_isDone`; HalfCheetah's returns
    /// false: its episodes always run the 1000 steps, the −1 only costs).
    pub terminates: bool,
    /// The torso COM height at reset; `obs[0]` is `z − initial_z`.
    pub initial_z: Real,
    /// The links' friction (restitution 0).
    pub friction: Real,
}

impl RobotSpec {
    pub fn act_dim(&self) -> usize {
        self.limbs.len()
    }

    pub fn obs_dim(&self) -> usize {
        8 + 2 * self.limbs.len() + self.feet.len()
    }

    /// The body of index `i` (0 the torso).
    pub fn body(&self, i: usize) -> &BodySpec {
        if i == 0 {
            &self.torso
        } else {
            &self.limbs[i - 1].body
        }
    }

    /// Positions averaged into x̄, ȳ: PyBullet's `parts`, i.e. the three root joint links, the
    /// torso, a joint link and a mass link per limb, and the floor.
    pub fn num_parts(&self) -> usize {
        3 + 1 + 2 * self.limbs.len() + 1
    }

    /// The largest contact threshold of its links (the world's prediction distance).
    pub fn max_contact_threshold(&self) -> Real {
        (0..=self.limbs.len())
            .map(|i| self.body(i).contact_threshold)
            .fold(0.0, Real::max)
    }
}
