//! What the env reads off its world: the joint state and torso kinematics ([`State`]), Bullet's
//! Euler angles, the observation, the foot contacts; and setting a state exactly.

use super::build::Sim;
use super::spec::{
    foot_com, scaled_position, thigh_com, upper_com, ACT_DIM, ANKLE_AXIS_LENGTH, DT, HINGE_AXIS,
    INITIAL_Z, LEGS, NUM_PARTS, OBS_CLIP, OBS_DIM, TARGET,
};
use rapier3d::prelude::*;

/// The joint state and torso kinematics an observation is made of.
#[derive(Debug, Clone, Copy)]
pub(super) struct State {
    pub(super) q: [Real; ACT_DIM],
    pub(super) qd: [Real; ACT_DIM],
    pub(super) torso: Pose,
    pub(super) torso_linvel: Vector,
    /// x̄, ȳ: mean of the 22 part positions.
    pub(super) mean_xy: [f64; 2],
}

impl State {
    pub(super) fn is_finite(&self) -> bool {
        self.q.iter().chain(&self.qd).all(|x| x.is_finite())
            && self.torso.is_finite()
            && self.torso_linvel.is_finite()
            && self.mean_xy.iter().all(|x| x.is_finite())
    }

    pub(super) fn torso_z(&self) -> Real {
        self.torso.translation.z
    }

    /// PyBullet's potential `−‖target − (x̄, ȳ)‖ / dt` (f64: at 1000 m an f32 distance would
    /// quantize the progress term to ±0.004).
    pub(super) fn potential(&self) -> f64 {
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

impl Sim {
    pub(super) fn multibody(&self) -> &Multibody {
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

    pub(super) fn state(&self) -> State {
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
    pub(super) fn set_state(&mut self, torso: Pose, q: &[Real; ACT_DIM]) {
        self.set_full_state(torso, [Vector::ZERO; 2], q, &[0.0; ACT_DIM]);
    }

    /// Sets the torso pose, its velocity `[linear, angular]` (world frame) and the joint angles
    /// and velocities (Bullet's q̇, see [`ANKLE_AXIS_LENGTH`]) exactly, independent of the
    /// previous state, and moves the bodies there. No allocation.
    pub(super) fn set_full_state(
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

    /// Whether each foot touches the floor (has a solver contact, speculative ones included, as
    /// Bullet's manifold points within the contact threshold).
    pub(super) fn foot_contacts(&self) -> [f32; 4] {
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
}

/// Writes the observation of `state` (PyBullet's `calc_state`), with the foot contacts of
/// the previous step; every entry clipped to ±5, a non-finite one written as 0.
pub(super) fn write_obs(s: &State, feet_contact: &[f32; 4], obs: &mut [f32]) {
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
    out[24..28].copy_from_slice(feet_contact);
    for (o, v) in obs[..OBS_DIM].iter_mut().zip(out) {
        *o = if v.is_finite() {
            v.clamp(-OBS_CLIP, OBS_CLIP)
        } else {
            0.0
        };
    }
}
