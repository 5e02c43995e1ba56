//! One env step's physics and reward: the held torques and Bullet's limit softness per substep,
//! the ankle-axis position correction after it, and the reward terms of the resulting state.

use super::build::{Leg, Sim};
use super::spec::{
    axis_length, penetration, scaled_position, ACT_DIM, ALIVE_Z, ANKLE_AXIS_LENGTH, AT_LIMIT,
    ELECTRICITY_COST, HINGE_AXIS, JOINTS_AT_LIMIT_COST, STALL_TORQUE_COST, SUBSTEPS, SUBSTEP_DT,
};
use super::state::State;
use crate::physics::{bullet_limit_softness, BULLET_LIMIT_ERP};
use rapier3d::prelude::*;

impl Sim {
    /// Advances the world by one env step under the held `torques` (N·m, action order); false
    /// when rapier produced a non-finite state.
    pub(super) fn advance(&mut self, torques: &[Real; ACT_DIM]) -> bool {
        let (legs, torso, multibody) = (self.legs, self.torso, self.multibody);
        let (gravity, dt) = (self.world.gravity, self.world.params.dt);
        let mut explicit_terms = self.explicit_terms.take();
        let mut finite = true;
        for _ in 0..SUBSTEPS {
            let before = self.ankle_angles();
            finite = self.world.step_with(1, |bodies, multibodies| {
                Self::substep_hook(&legs, torso, multibody, torques, bodies, multibodies);
                if let (Some(terms), Some(mb)) = (
                    explicit_terms.as_mut(),
                    multibodies.get_multibody(multibody),
                ) {
                    terms.apply(mb, bodies, gravity, dt);
                }
            });
            if !finite {
                break;
            }
            self.scale_ankle_increments(&before);
        }
        self.explicit_terms = explicit_terms;
        finite
    }

    pub(super) fn ankle_angles(&self) -> [Real; 4] {
        let mb = self.multibody();
        self.legs
            .map(|leg| mb.link(leg.foot_link).expect("foot").joint.coords()[HINGE_AXIS])
    }

    /// Bullet's ankle position integration (see [`ANKLE_AXIS_LENGTH`]): scales each ankle
    /// angle's increment over the last substep by `1/ANKLE_AXIS_LENGTH`, then moves the bodies
    /// there. No allocation.
    pub(super) fn scale_ankle_increments(&mut self, before: &[Real; 4]) {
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
        }
        // The link poses and Jacobians of the corrected coordinates, which the next substep's
        // drag and explicit velocity terms read before rapier's own forward kinematics runs.
        mb.forward_kinematics(&self.world.bodies, false);
        for leg in &self.legs {
            // The feet are leaves: only their poses change. Placing their bodies (flagged, so the
            // colliders follow) is enough.
            let pose = *mb.link(leg.foot_link).expect("foot").local_to_world();
            self.world.bodies[leg.foot].set_position(pose, false);
        }
    }

    /// Applies the held torques and the Bullet limit softness for one substep.
    pub(super) fn substep_hook(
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

/// The reward terms `[alive, progress, electricity, joints_at_limit, feet_collision]` of a step
/// that took the clipped action `a` to the state `s`, given its `progress` (Φ(s) − Φ(before)).
pub(super) fn reward_terms(s: &State, a: &[f32; ACT_DIM], progress: f32) -> [f32; 5] {
    let alive: f32 = if s.torso_z() > ALIVE_Z { 1.0 } else { -1.0 };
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
    [alive, progress, electricity, joints_at_limit, 0.0]
}
