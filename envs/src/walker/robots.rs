//! The planar walkers as numbers: PyBullet's `Hopper`, `Walker2D` and `HalfCheetah`
//! (`pybullet_envs/robot_locomotors.py`) and their MJCF files (`pybullet_data/mjcf/`), as Bullet
//! 3.2.7 loads them. Masses, inertias, COMs, joint positions, limits, torque gains and contact
//! thresholds are read back from PyBullet by `tools/pybullet-check/walker_model.py` (its
//! output is in `docs/fidelity.md`); the capsules are the MJCF's, whose volumes at density 1000
//! give those masses.
//!
//! Everything is in world coordinates at the zero pose (every joint at 0, the root at its
//! anchor), where every link frame and inertial frame of these models is unrotated.
//!
//! PyBullet quirks kept as they are:
//! - the MJCF joint damping, armature and stiffness (HalfCheetah's joint springs) are ignored
//!   by Bullet's importer: the links feel only the velocity drag;
//! - HalfCheetah's `settotalmass` is ignored (density 1000 everywhere, the feet's `<inertial
//!   mass="10"/>` kept) and each link's COM sits at its joint, not at its capsule's centre;
//! - HalfCheetah's `ffoot` range is [−3.1, −0.3] rad, so its reset angle U(−0.1, 0.1) is past
//!   the upper limit (Bullet stops it there and never pushes it back, `physics::
//!   bullet_limit_softness`), and its scaled position counts as "at limit" from the start.

use super::spec::{AliveRule, BodySpec, Capsule, LimbSpec, RobotSpec};
use protocol::EnvId;

/// Bullet's link and floor friction (the MJCF's 0.8, PyBullet's `lateralFriction=0.8` on the
/// floor); combined as the product.
const FRICTION: f32 = 0.8;

const HOPPER_TORSO: BodySpec = BodySpec {
    name: "torso",
    mass: 3.665_192,
    inertia: [0.112_644, 0.112_644, 0.019_792],
    com: [0.0, 0.0, 1.25],
    capsules: &[Capsule::Segment {
        a: [0.0, 0.0, 1.45],
        b: [0.0, 0.0, 1.05],
        radius: 0.05,
    }],
    contact_threshold: 0.006_334,
};

const THIGH: BodySpec = BodySpec {
    name: "thigh",
    mass: 4.057_89,
    inertia: [0.145_171, 0.145_171, 0.021_913],
    com: [0.0, 0.0, 0.825],
    capsules: &[Capsule::Segment {
        a: [0.0, 0.0, 1.05],
        b: [0.0, 0.0, 0.6],
        radius: 0.05,
    }],
    contact_threshold: 0.006_795,
};

const LEG: BodySpec = BodySpec {
    name: "leg",
    mass: 2.781_357,
    inertia: [0.106_897, 0.106_897, 0.011_867],
    com: [0.0, 0.0, 0.35],
    capsules: &[Capsule::Segment {
        a: [0.0, 0.0, 0.6],
        b: [0.0, 0.0, 0.1],
        radius: 0.04,
    }],
    contact_threshold: 0.006_977,
};

/// The hips, knees and ankles of the hopper and the walker turn about −y.
const MINUS_Y: [f32; 3] = [0.0, -1.0, 0.0];
const PLUS_Y: [f32; 3] = [0.0, 1.0, 0.0];
/// −150° (Bullet's f32 of the MJCF's degrees).
const MINUS_150_DEG: f32 = -2.617_994;
const DEG_45: f32 = std::f32::consts::FRAC_PI_4;

const fn limb(
    body: BodySpec,
    parent: usize,
    anchor: [f32; 3],
    axis: [f32; 3],
    range: [f32; 2],
    torque_gain: f32,
) -> LimbSpec {
    LimbSpec {
        body,
        parent,
        anchor,
        axis,
        range,
        torque_gain,
    }
}

/// `HopperBulletEnv-v0`: power 0.75, every joint's power coefficient 100.
pub const HOPPER: RobotSpec = RobotSpec {
    env: EnvId::Hopper,
    root_anchor: [0.0, 0.0, 0.0],
    torso: HOPPER_TORSO,
    limbs: &[
        limb(
            THIGH,
            0,
            [0.0, 0.0, 1.05],
            MINUS_Y,
            [MINUS_150_DEG, 0.0],
            75.0,
        ),
        limb(LEG, 1, [0.0, 0.0, 0.6], MINUS_Y, [MINUS_150_DEG, 0.0], 75.0),
        limb(
            BodySpec {
                name: "foot",
                mass: 5.315_574,
                inertia: [0.035_437, 0.171_915, 0.171_915],
                com: [0.065, 0.0, 0.1],
                capsules: &[Capsule::Segment {
                    a: [-0.13, 0.0, 0.1],
                    b: [0.26, 0.0, 0.1],
                    radius: 0.06,
                }],
                contact_threshold: 0.006_543,
            },
            2,
            [0.0, 0.0, 0.1],
            MINUS_Y,
            [-DEG_45, DEG_45],
            75.0,
        ),
    ],
    feet: &[3],
    alive: AliveRule::Upright {
        min_z: 0.8,
        max_abs_pitch: 1.0,
    },
    terminates: true,
    initial_z: 1.25,
    friction: FRICTION,
};

const WALKER_FOOT: BodySpec = BodySpec {
    name: "foot",
    mass: 3.166_725,
    inertia: [0.021_112, 0.052_779, 0.052_779],
    com: [0.1, 0.0, 0.1],
    capsules: &[Capsule::Segment {
        a: [0.0, 0.0, 0.1],
        b: [0.2, 0.0, 0.1],
        radius: 0.06,
    }],
    contact_threshold: 0.004_899,
};

const fn renamed(body: BodySpec, name: &'static str) -> BodySpec {
    BodySpec { name, ..body }
}

/// `Walker2DBulletEnv-v0`: power 0.40, power coefficient 100 but 30 on the feet. Both legs are
/// the same leg in the same place; Bullet never collides them (the MJCF's `conaffinity="0"`;
/// measured: no self-contact under random actions).
pub const WALKER2D: RobotSpec = RobotSpec {
    env: EnvId::Walker2d,
    root_anchor: [0.0, 0.0, 0.0],
    torso: HOPPER_TORSO,
    limbs: &[
        limb(
            THIGH,
            0,
            [0.0, 0.0, 1.05],
            MINUS_Y,
            [MINUS_150_DEG, 0.0],
            40.0,
        ),
        limb(LEG, 1, [0.0, 0.0, 0.6], MINUS_Y, [MINUS_150_DEG, 0.0], 40.0),
        limb(
            WALKER_FOOT,
            2,
            [0.0, 0.0, 0.1],
            MINUS_Y,
            [-DEG_45, DEG_45],
            12.0,
        ),
        limb(
            renamed(THIGH, "thigh_left"),
            0,
            [0.0, 0.0, 1.05],
            MINUS_Y,
            [MINUS_150_DEG, 0.0],
            40.0,
        ),
        limb(
            renamed(LEG, "leg_left"),
            4,
            [0.0, 0.0, 0.6],
            MINUS_Y,
            [MINUS_150_DEG, 0.0],
            40.0,
        ),
        limb(
            renamed(WALKER_FOOT, "foot_left"),
            5,
            [0.0, 0.0, 0.1],
            MINUS_Y,
            [-DEG_45, DEG_45],
            12.0,
        ),
    ],
    feet: &[3, 6],
    alive: AliveRule::Upright {
        min_z: 0.8,
        max_abs_pitch: 1.0,
    },
    terminates: true,
    initial_z: 1.25,
    friction: FRICTION,
};

const CHEETAH_RADIUS: f32 = 0.046;

/// A HalfCheetah capsule: its MJCF body's world position plus the geom's `pos`, turned by its
/// `axisangle` about +y, with half-length `size[1]`.
const fn tilted(body: [f32; 3], pos: [f32; 3], angle: f32, half_length: f32) -> Capsule {
    Capsule::Tilted {
        center: [body[0] + pos[0], body[1] + pos[1], body[2] + pos[2]],
        angle_about_y: angle,
        half_length,
        radius: CHEETAH_RADIUS,
    }
}

const CHEETAH_TORSO_AT: [f32; 3] = [0.0, 0.0, 0.7];
const BTHIGH_AT: [f32; 3] = [-0.5, 0.0, 0.7];
const BSHIN_AT: [f32; 3] = [-0.34, 0.0, 0.45];
const BFOOT_AT: [f32; 3] = [-0.62, 0.0, 0.31];
const FTHIGH_AT: [f32; 3] = [0.5, 0.0, 0.7];
const FSHIN_AT: [f32; 3] = [0.36, 0.0, 0.46];
const FFOOT_AT: [f32; 3] = [0.49, 0.0, 0.28];

const fn cheetah_body(
    name: &'static str,
    mass: f32,
    inertia: [f32; 3],
    com: [f32; 3],
    capsules: &'static [Capsule],
    contact_threshold: f32,
) -> BodySpec {
    BodySpec {
        name,
        mass,
        inertia,
        com,
        capsules,
        contact_threshold,
    }
}

/// `HalfCheetahBulletEnv-v0`: power 0.90, power coefficients 120, 90, 60, 140, 60, 30 (the
/// front thigh's 140 is PyBullet's, the MJCF gear says 120). Alive while |pitch| < 1 and no
/// shin or thigh touches the floor (the contacts of the step before, as PyBullet reads them);
/// an alive of −1 costs but ends nothing.
pub const HALF_CHEETAH: RobotSpec = RobotSpec {
    env: EnvId::HalfCheetah,
    root_anchor: CHEETAH_TORSO_AT,
    torso: cheetah_body(
        "torso",
        9.457_333,
        [0.118_51, 1.564_635, 1.492_756],
        CHEETAH_TORSO_AT,
        &[
            Capsule::Segment {
                a: [-0.5, 0.0, 0.7],
                b: [0.5, 0.0, 0.7],
                radius: CHEETAH_RADIUS,
            },
            tilted(CHEETAH_TORSO_AT, [0.6, 0.0, 0.1], 0.87, 0.15),
        ],
        0.016_807,
    ),
    limbs: &[
        limb(
            cheetah_body(
                "bthigh",
                2.335_527,
                [0.026_653, 0.043_289, 0.019_931],
                BTHIGH_AT,
                &[tilted(BTHIGH_AT, [0.1, 0.0, -0.13], -3.8, 0.145)],
                0.008_085,
            ),
            0,
            BTHIGH_AT,
            PLUS_Y,
            [-0.52, 1.05],
            108.0,
        ),
        limb(
            cheetah_body(
                "bshin",
                2.402_003,
                [0.014_835, 0.043_925, 0.032_479],
                BSHIN_AT,
                &[tilted(BSHIN_AT, [-0.14, 0.0, -0.07], -2.03, 0.15)],
                0.007_904,
            ),
            1,
            BSHIN_AT,
            PLUS_Y,
            [-0.785, 0.785],
            81.0,
        ),
        limb(
            cheetah_body(
                "bfoot",
                10.0,
                [0.079_277, 0.094_46, 0.029_29],
                BFOOT_AT,
                &[tilted(BFOOT_AT, [0.03, 0.0, -0.097], -0.27, 0.094)],
                0.005_521,
            ),
            2,
            BFOOT_AT,
            PLUS_Y,
            [-0.4, 0.785],
            54.0,
        ),
        limb(
            cheetah_body(
                "fthigh",
                2.175_984,
                [0.024_567, 0.035_076, 0.013_579],
                FTHIGH_AT,
                &[tilted(FTHIGH_AT, [-0.07, 0.0, -0.12], 0.52, 0.133)],
                0.007_272,
            ),
            0,
            FTHIGH_AT,
            PLUS_Y,
            [-1.5, 0.8],
            126.0,
        ),
        limb(
            cheetah_body(
                "fshin",
                1.817_013,
                [0.015_169, 0.023_169, 0.010_563],
                FSHIN_AT,
                &[tilted(FSHIN_AT, [0.065, 0.0, -0.09], -0.6, 0.106)],
                0.006_239,
            ),
            4,
            FSHIN_AT,
            PLUS_Y,
            [-1.2, 1.1],
            54.0,
        ),
        limb(
            cheetah_body(
                "ffoot",
                10.0,
                [0.056_433, 0.085_062, 0.042_736],
                FFOOT_AT,
                &[tilted(FFOOT_AT, [0.045, 0.0, -0.07], -0.6, 0.07)],
                0.004_989,
            ),
            5,
            FFOOT_AT,
            PLUS_Y,
            [-3.1, -0.3],
            27.0,
        ),
    ],
    // PyBullet's foot list: ffoot, fshin, fthigh, bfoot, bshin, bthigh (body indices).
    feet: &[6, 5, 4, 3, 2, 1],
    alive: AliveRule::NoKneeContact {
        max_abs_pitch: 1.0,
        // feet_contact[1, 2, 4, 5]: fshin, fthigh, bshin, bthigh.
        forbidden_feet: &[1, 2, 4, 5],
    },
    terminates: false,
    initial_z: 0.7,
    friction: FRICTION,
};

/// The spec of a planar walker's env id.
pub fn spec_of(env: EnvId) -> Option<&'static RobotSpec> {
    match env {
        EnvId::Hopper => Some(&HOPPER),
        EnvId::Walker2d => Some(&WALKER2D),
        EnvId::HalfCheetah => Some(&HALF_CHEETAH),
        _ => None,
    }
}
