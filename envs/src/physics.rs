//! Shared rapier3d plumbing for the environments: one struct that owns every rapier set and the
//! pipeline, PyBullet's velocity drag, and the substep loop (`shared/specs/ENVS.md`, "Common
//! engine facts").
//!
//! The environments build their bodies and joints into a [`World`], register the bodies that
//! feel drag with [`World::add_drag_body`] (or [`World::add_drag_body_with_parts`] for a body
//! standing for several welded Bullet links), and advance with [`World::step`] (or
//! [`World::step_with`], whose hook also gets the multibody joints), which per substep clears the
//! user forces, applies the drag, lets the environment add its (held) control forces and steps
//! rapier once. [`erp_softness`] and [`bullet_limit_softness`] express Bullet's constraint ERPs
//! and its joint-limit rows in rapier's softness terms.

use rapier3d::prelude::*;

/// PyBullet's `btMultiBody` damping: linear and angular damping 0.04, each used as both the
/// first- and the second-order coefficient (`k1 = k2 = 0.04`).
pub const BULLET_DRAG: Real = 0.04;

/// Most generalized coordinates a multibody may have for [`World::set_multibody_state`].
pub const MAX_DOFS: usize = 32;

/// PyBullet's velocity drag on one body with COM velocity `v` and angular velocity `w` (world
/// frame): force `−m·v·(k + k·|v|)` and torque `−I·ω·(k + k·|ω|)`, `I` the principal inertia
/// applied in the body's principal inertia frame (Bullet computes it in the link's COM frame,
/// `btMultiBody::computeAccelerationsArticulatedBodyAlgorithmMultiDof`). World frame out.
pub fn bullet_drag(rb: &RigidBody, v: Vector, w: Vector, k: Real) -> (Vector, Vector) {
    // Read each time, not cached: rapier finalizes a body's mass properties in its first step.
    part_drag(&rb.mass_properties().local_mprops, rb.rotation(), v, w, k)
}

/// Bullet's split-impulse penetration threshold (`btContactSolverInfo::m_splitImpulsePenetrationThreshold`,
/// 0.04, in the joint coordinate's unit: m or rad). See [`bullet_limit_softness`].
pub const BULLET_SPLIT_THRESHOLD: Real = 0.04;
/// Bullet's default non-contact ERP (`btContactSolverInfo::m_erp`; PyBullet's envs only change
/// the contact ERP).
pub const BULLET_LIMIT_ERP: Real = 0.2;

/// Softness whose position correction is `erp` of the error per step of `dt` with (almost) no
/// CFM: a rigid row with Bullet's ERP. rapier's `erp = dt·ω / (dt·ω + 2ζ)` and
/// `cfm_coeff ≈ (1/erp − 1)² / (4ζ²/erp)`: a large ζ makes the CFM vanish while
/// `dt·ω = 2ζ·erp / (1 − erp)` sets the ERP. `erp = 0` gives a pure velocity stop.
pub fn erp_softness(erp: Real, dt: Real) -> SpringCoefficients<Real> {
    let zeta: Real = 1000.0;
    let omega = 2.0 * zeta * erp / (1.0 - erp) / dt;
    SpringCoefficients::new(omega / std::f32::consts::TAU, zeta)
}

/// PyBullet quirk: `btMultiBodyJointLimitConstraint::createConstraintRows` only exists while the
/// joint is at or past a limit, blocks only motion further out, and corrects a penetration
/// shallower than the split-impulse threshold with the non-contact ERP in the velocity row; a
/// deeper one goes to the split-impulse term, which the multibody solver never applies, so it is
/// only stopped, never pushed back. Returns the limit row's softness for a joint that is
/// `penetration` past its limit (`≤ 0`: inside the range), with `dt` the substep:
/// `erp_softness(erp, dt)` when `0 < penetration < BULLET_SPLIT_THRESHOLD`, else
/// a pure stop (`erp_softness(0, dt)`). rapier creates the row only outside the range, with
/// unilateral impulse bounds, exactly as Bullet.
///
/// `erp` is the ERP of the shallow case in rapier's coordinate (normally `BULLET_LIMIT_ERP`;
/// scaled where rapier's coordinate moves at another rate than Bullet's).
pub fn bullet_limit_softness(penetration: Real, erp: Real, dt: Real) -> SpringCoefficients<Real> {
    if penetration > 0.0 && penetration < BULLET_SPLIT_THRESHOLD {
        erp_softness(erp, dt)
    } else {
        erp_softness(0.0, dt)
    }
}

/// PyBullet quirk: Bullet's contact threshold (the gap below which a contact point exists and
/// joins the solve) is per shape, `gContactBreakingThreshold` scaled by the shape's bounding
/// sphere, so each link of a robot has its own (measured per link, `tools/pybullet-check/
/// walker_model.py`). rapier has one prediction distance per world: set it to the largest
/// threshold, store each collider's own with this in its `user_data`, and a contact hook
/// ([`crate::bullet_manifold::BulletManifolds`]) keeps each pair to the larger of its two
/// colliders' thresholds (a collider without one, the floor, has 0). Only colliders with
/// `ActiveHooks::MODIFY_SOLVER_CONTACTS` are seen by the hook.
pub fn contact_threshold_user_data(threshold: Real) -> u128 {
    threshold.to_bits() as u128
}

/// The contact threshold stored in collider `h`'s `user_data` ([`contact_threshold_user_data`];
/// 0 for a collider without one).
pub(crate) fn collider_contact_threshold(colliders: &ColliderSet, h: ColliderHandle) -> Real {
    colliders
        .get(h)
        .map_or(0.0, |c| Real::from_bits(c.user_data as u32))
}

/// Which contacts of the colliders with `ActiveHooks::MODIFY_SOLVER_CONTACTS` the solver sees.
#[derive(Debug, Default)]
pub enum ContactModel {
    /// rapier's: every point within the world's prediction distance.
    #[default]
    Rapier,
    /// Bullet's persistent manifolds for a capsule on a plane, every other pair rapier's points
    /// within its threshold ([`crate::bullet_manifold`], [`contact_threshold_user_data`]).
    BulletManifolds(crate::bullet_manifold::BulletManifolds),
}

/// Moves every link body of `multibody` to its link pose (call after `forward_kinematics`).
///
/// NOTE: `Multibody::update_rigid_bodies` moves the bodies without flagging a position change,
/// so their colliders would stay where they were until the end of the next step (a teleported
/// link would collide where it used to be); `RigidBody::set_position` flags it, and the next
/// step moves the colliders first. No allocation.
pub fn place_link_bodies(multibody: &Multibody, bodies: &mut RigidBodySet) {
    for link in multibody.links() {
        if let Some(rb) = bodies.get_mut(link.rigid_body_handle()) {
            rb.set_position(*link.local_to_world(), false);
        }
    }
}

/// [`bullet_drag`] of one rigid part (mass properties in its body's frame, the body rotated by
/// `rotation`) moving with COM velocity `v` and angular velocity `w`: force and torque about the
/// part's COM, world frame.
fn part_drag(
    part: &MassProperties,
    rotation: &Rotation,
    v: Vector,
    w: Vector,
    k: Real,
) -> (Vector, Vector) {
    let force = -part.mass() * v * (k + k * v.length());
    let frame = *rotation * part.principal_inertia_local_frame;
    let i_w = frame * (part.principal_inertia() * (frame.inverse() * w));
    (force, -i_w * (k + k * w.length()))
}

/// A body that feels the velocity drag, and where its velocity is read from.
#[derive(Debug, Clone, Copy)]
struct DragBody {
    handle: RigidBodyHandle,
    /// `(multibody, link id)` when the body is a multibody link: its velocity is then read from
    /// the body Jacobian and the generalized velocities (rapier does not refresh a link's
    /// rigid-body velocity after the last substep, so `RigidBody::linvel` would be a step old).
    link: Option<(MultibodyIndex, usize)>,
    /// `drag_parts[parts.0..parts.1]`: the rigid pieces whose drag the body feels, each computed at its own
    /// COM (a body standing for several Bullet links welded together); empty: the body's own
    /// mass properties.
    parts: (usize, usize),
}

/// Everything rapier needs to simulate one world. All fields are public so an environment can
/// borrow them separately; the step path uses only what is listed here (no query pipeline, no
/// collision pipeline, and with no colliders the broad and narrow phases have nothing to do).
pub struct World {
    pub gravity: Vector,
    pub params: IntegrationParameters,
    pub pipeline: PhysicsPipeline,
    pub islands: IslandManager,
    pub broad_phase: DefaultBroadPhase,
    pub narrow_phase: NarrowPhase,
    pub bodies: RigidBodySet,
    pub colliders: ColliderSet,
    pub impulse_joints: ImpulseJointSet,
    pub multibody_joints: MultibodyJointSet,
    pub soft_bodies: SoftBodySet,
    pub ccd_solver: CCDSolver,
    /// The contacts the solver sees ([`ContactModel`]; rapier's own unless set).
    pub contact_model: ContactModel,
    drag_k: Real,
    drag_bodies: Vec<DragBody>,
    /// Mass properties of drag parts, in their body's local frame (see `DragBody::parts`).
    drag_parts: Vec<MassProperties>,
}

impl World {
    /// An empty world stepping `substep_dt` seconds per rapier step, one solver substep per
    /// rapier step (so `substep_dt` is the integration step, as in Bullet), no CCD.
    pub fn new(gravity: Vector, substep_dt: Real) -> Self {
        let params = IntegrationParameters {
            dt: substep_dt,
            // rapier's "solver iterations" are substeps of `dt`; Bullet integrates once per
            // (physics) step, so one.
            num_solver_iterations: 1,
            max_ccd_substeps: 0,
            ..IntegrationParameters::default()
        };
        Self {
            gravity,
            params,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd_solver: CCDSolver::new(),
            contact_model: ContactModel::Rapier,
            drag_k: BULLET_DRAG,
            drag_bodies: Vec::new(),
            drag_parts: Vec::new(),
        }
    }

    /// Sets the drag coefficient `k` (force `−m·v·(k + k·|v|)`, torque `−I·ω·(k + k·|ω|)`).
    pub fn set_drag_coefficient(&mut self, k: Real) {
        self.drag_k = k;
    }

    /// Registers a dynamic body to feel the velocity drag. Call it after every multibody joint
    /// is inserted (the body's multibody link id is cached here) and after its mass properties
    /// are final.
    pub fn add_drag_body(&mut self, handle: RigidBodyHandle) {
        let link = self
            .multibody_joints
            .rigid_body_link(handle)
            .map(|link| (link.multibody, link.id));
        self.drag_bodies.push(DragBody {
            handle,
            link,
            parts: (0, 0),
        });
    }

    /// Registers a dynamic body that stands for several Bullet links welded together (fixed
    /// joints): it feels the drag of each part at the part's own COM velocity, `v + ω × r`, as
    /// Bullet applies it per link, instead of one drag from its total mass properties. `parts`
    /// are in the body's local frame (their sum should be the body's mass properties). Same
    /// call order as [`Self::add_drag_body`].
    pub fn add_drag_body_with_parts(&mut self, handle: RigidBodyHandle, parts: &[MassProperties]) {
        let start = self.drag_parts.len();
        self.drag_parts.extend_from_slice(parts);
        self.add_drag_body(handle);
        self.drag_bodies.last_mut().expect("just pushed").parts = (start, self.drag_parts.len());
    }

    /// Computes every body's mass properties now instead of in the first step.
    ///
    /// NOTE: rapier finalizes a body's mass properties (from its colliders and additional mass)
    /// during its first step, after the drag of that step was computed from them: a fresh
    /// world forced to a state with velocity would feel no drag in its first step. Irrelevant
    /// for a start at rest (zero drag either way); call it after building, before forcing such
    /// a state.
    pub fn finalize_mass_properties(&mut self) {
        for (_, rb) in self.bodies.iter_mut() {
            rb.recompute_mass_properties_from_colliders(&self.colliders);
        }
    }

    /// Sets a multibody's generalized coordinates and velocities exactly (one value per free DoF,
    /// in assembly order), then runs forward kinematics and moves the link bodies there.
    ///
    /// Coordinates are set for joints with at most one free angular DoF (prismatic, revolute,
    /// fixed, …). A joint with three free angular DoFs (a free root, a spherical joint) keeps its
    /// pose: its entries in `positions` are ignored (set a free root's pose on its rigid body).
    /// `positions` and `velocities` must have `ndofs` entries. No allocation.
    pub fn set_multibody_state(
        &mut self,
        index: MultibodyIndex,
        positions: &[Real],
        velocities: &[Real],
    ) {
        let Some(mb) = self.multibody_joints.get_multibody_mut(index) else {
            return;
        };
        // Settles the root type (a fixed root has no DoFs) and takes a free root's pose from
        // its rigid body.
        mb.forward_kinematics(&self.bodies, true);
        let ndofs = mb.ndofs();
        assert!(positions.len() == ndofs && velocities.len() == ndofs);
        assert!(ndofs <= MAX_DOFS, "more than {MAX_DOFS} DoFs");
        // Two displacements per coordinate, `−q` then `+target`: `q + (−q)` is exactly 0 and
        // `0 + target` exactly `target`, so the result does not depend on the previous state.
        let mut disp: [Real; MAX_DOFS] = [0.0; MAX_DOFS];
        for pass in 0..2 {
            for link in mb.links() {
                let joint = link.joint();
                let locked = joint.data.locked_axes.bits();
                // At most one free angular DoF (two or three locked): its coordinate is the angle.
                let settable = ((locked >> 3) & 0b111).count_ones() >= 2;
                let mut dof = link.assembly_id();
                for (axis, &q) in joint.coords().iter().enumerate() {
                    if locked & (1 << axis) != 0 {
                        continue;
                    }
                    disp[dof] = if !settable {
                        0.0
                    } else if pass == 0 {
                        -q
                    } else {
                        positions[dof]
                    };
                    dof += 1;
                }
            }
            mb.apply_displacements(&disp[..ndofs]);
        }
        mb.generalized_velocity_mut().copy_from_slice(velocities);
        mb.forward_kinematics(&self.bodies, true);
        place_link_bodies(mb, &mut self.bodies);
        // NOTE: rapier's next step reads the links' rigid-body velocities (its Coriolis and
        // centripetal terms) before it writes them from q̇, so they are set to J·q̇ here: without
        // it a forced state's first step would use the velocities of before (zero in a fresh
        // world). With zero velocities, as every reset sets, this writes the zeros already there.
        let num_links = mb.num_links();
        for link_id in 0..num_links {
            let (v, w) = self.link_velocity(index, link_id);
            let Some(link) = self
                .multibody_joints
                .get_multibody(index)
                .and_then(|mb| mb.link(link_id))
            else {
                continue;
            };
            let handle = link.rigid_body_handle();
            let rb = &mut self.bodies[handle];
            rb.set_linvel(v, false);
            rb.set_angvel(w, false);
        }
    }

    /// Bullet's `btMultiBody::m_maxCoordinateVelocity` after a step: each generalized velocity
    /// of the multibody is clamped to ±`max`, and the coordinates are moved back by what the
    /// clamped part carried them in the step's position update (`q += q̇·dt`), as if the clamp
    /// had come before it, where Bullet applies it. Returns whether anything was clamped; a
    /// multibody within the bound is left untouched. Coordinates as [`Self::set_multibody_state`]
    /// sets them (at most one free angular DoF per joint).
    pub fn clamp_coordinate_velocities(&mut self, index: MultibodyIndex, max: Real) -> bool {
        let Some(mb) = self.multibody_joints.get_multibody(index) else {
            return false;
        };
        if mb.generalized_velocity().iter().all(|v| v.abs() <= max) {
            return false;
        }
        let ndofs = mb.ndofs();
        assert!(ndofs <= MAX_DOFS, "more than {MAX_DOFS} DoFs");
        let mut positions: [Real; MAX_DOFS] = [0.0; MAX_DOFS];
        let mut velocities: [Real; MAX_DOFS] = [0.0; MAX_DOFS];
        for link in mb.links() {
            let joint = link.joint();
            let locked = joint.data.locked_axes.bits();
            let mut dof = link.assembly_id();
            for (axis, &q) in joint.coords().iter().enumerate() {
                if locked & (1 << axis) != 0 {
                    continue;
                }
                let v = mb.generalized_velocity()[dof];
                let clamped = v.clamp(-max, max);
                positions[dof] = q - (v - clamped) * self.params.dt;
                velocities[dof] = clamped;
                dof += 1;
            }
        }
        self.set_multibody_state(index, &positions[..ndofs], &velocities[..ndofs]);
        true
    }

    /// The world-frame COM linear velocity and angular velocity of a body, current after the
    /// last step also for multibody links.
    pub fn body_velocity(&self, handle: RigidBodyHandle) -> (Vector, Vector) {
        match self.multibody_joints.rigid_body_link(handle) {
            Some(link) => self.link_velocity(link.multibody, link.id),
            None => {
                let rb = &self.bodies[handle];
                (rb.linvel(), rb.angvel())
            }
        }
    }

    /// `J·q̇` for one multibody link: rows 0–2 of rapier's body Jacobian give the COM linear
    /// velocity, rows 3–5 the angular velocity (world frame). No allocation.
    fn link_velocity(&self, multibody: MultibodyIndex, link_id: usize) -> (Vector, Vector) {
        let Some(mb) = self.multibody_joints.get_multibody(multibody) else {
            return (Vector::ZERO, Vector::ZERO);
        };
        let jac = mb.body_jacobian(link_id);
        let qd = mb.generalized_velocity();
        let mut v: [Real; 6] = [0.0; 6];
        for (col, &q) in qd.iter().enumerate() {
            for (row, out) in v.iter_mut().enumerate() {
                *out += jac[(row, col)] * q;
            }
        }
        (Vector::new(v[0], v[1], v[2]), Vector::new(v[3], v[4], v[5]))
    }

    /// Clears the user forces of every drag body and adds its drag (PyBullet's `btMultiBody`
    /// damping, evaluated with the velocities at the start of the substep, as Bullet does).
    fn apply_drag(&mut self) {
        let k = self.drag_k;
        for i in 0..self.drag_bodies.len() {
            let body = self.drag_bodies[i];
            let (v, w) = match body.link {
                Some((mb, id)) => self.link_velocity(mb, id),
                None => {
                    let rb = &self.bodies[body.handle];
                    (rb.linvel(), rb.angvel())
                }
            };
            let rb = &mut self.bodies[body.handle];
            rb.reset_forces(false);
            rb.reset_torques(false);
            if k == 0.0 {
                continue;
            }
            if body.parts.0 == body.parts.1 {
                let (force, torque) = bullet_drag(rb, v, w, k);
                rb.add_force(force, false);
                rb.add_torque(torque, false);
                continue;
            }
            let pose = *rb.position();
            let com = rb.center_of_mass();
            for part in &self.drag_parts[body.parts.0..body.parts.1] {
                let r = pose * part.local_com - com;
                let (force, torque) = part_drag(part, &pose.rotation, v + w.cross(r), w, k);
                rb.add_force(force, false);
                rb.add_torque(torque + r.cross(force), false);
            }
        }
    }

    /// Advances `substeps` rapier steps. Per substep: the drag bodies' user forces are cleared
    /// and their drag added, then `controls` adds the environment's control forces (the same
    /// ones every substep: a torque set before an env step is held over all its substeps), then
    /// rapier steps once. Only drag bodies have their user forces cleared: `controls` should
    /// only push those (rapier keeps a body's user force until it is reset).
    ///
    /// Returns `false` if the state went non-finite (rapier quarantined a body, or a drag body's
    /// pose or velocity is NaN/inf); the world must then be reset before it is stepped again.
    pub fn step(&mut self, substeps: usize, mut controls: impl FnMut(&mut RigidBodySet)) -> bool {
        self.step_with(substeps, |bodies, _| controls(bodies))
    }

    /// [`Self::step`] whose per-substep hook also gets the multibody joints, for what must be
    /// decided from the state at the start of each substep (Bullet builds its constraint rows
    /// then, e.g. a joint limit's softness, see [`bullet_limit_softness`]). Same contract.
    pub fn step_with(
        &mut self,
        substeps: usize,
        mut controls: impl FnMut(&mut RigidBodySet, &mut MultibodyJointSet),
    ) -> bool {
        for _ in 0..substeps {
            self.apply_drag();
            controls(&mut self.bodies, &mut self.multibody_joints);
            if let ContactModel::BulletManifolds(manifolds) = &mut self.contact_model {
                manifolds.begin_substep();
            }
            self.pipeline.step(
                self.gravity,
                &self.params,
                &mut self.islands,
                &mut self.broad_phase,
                &mut self.narrow_phase,
                &mut self.bodies,
                &mut self.colliders,
                &mut self.impulse_joints,
                &mut self.multibody_joints,
                &mut self.soft_bodies,
                &mut self.ccd_solver,
                match &self.contact_model {
                    ContactModel::Rapier => &() as &dyn PhysicsHooks,
                    ContactModel::BulletManifolds(manifolds) => manifolds,
                },
                &(),
            );
            if !self.is_finite() {
                return false;
            }
        }
        true
    }

    /// Whether nothing was quarantined in the last rapier step and every drag body's pose and
    /// velocity (and every multibody's generalized velocity) is finite.
    pub fn is_finite(&self) -> bool {
        if !self.pipeline.quarantine().is_empty() {
            return false;
        }
        for mb in self.multibody_joints.multibodies() {
            if !mb.generalized_velocity().iter().all(|x| x.is_finite()) {
                return false;
            }
        }
        self.drag_bodies.iter().all(|b| {
            let rb = &self.bodies[b.handle];
            rb.position().is_finite() && (b.link.is_some() || rb.vels().is_finite())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the drag is −m·v·(k + k|v|) and −I·ω·(k + k|ω|) with I applied in the body's
    /// rotated principal frame (checked against the formula evaluated in that frame).
    #[test]
    fn drag_uses_the_principal_frame() {
        let mut world = World::new(Vector::ZERO, 0.01);
        let frame = Rotation::from_rotation_x(0.3);
        let handle = world.bodies.insert(
            RigidBodyBuilder::dynamic()
                .rotation(Vector::new(0.2, -0.5, 0.9))
                .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                    Vector::new(0.1, 0.0, 0.0),
                    2.0,
                    Vector::new(1.0, 2.0, 3.0),
                    frame,
                )),
        );
        world.add_drag_body(handle);
        world.step(1, |_| {}); // rapier computes the mass properties in its first step
        let rb = &world.bodies[handle];
        let (v, w) = (Vector::new(0.3, -1.0, 2.0), Vector::new(-0.7, 0.4, 1.1));
        let (force, torque) = bullet_drag(rb, v, w, 0.04);
        let expected_force = -2.0 * v * (0.04 + 0.04 * v.length());
        assert!((force - expected_force).length() < 1e-6);
        let r = *rb.rotation() * frame;
        let w_local = r.inverse() * w;
        let i_w_local = Vector::new(w_local.x, 2.0 * w_local.y, 3.0 * w_local.z);
        let expected_torque = -(r * i_w_local) * (0.04 + 0.04 * w.length());
        assert!(
            (torque - expected_torque).length() < 1e-5,
            "{torque:?} vs {expected_torque:?}"
        );
        // Not the unrotated inertia.
        let naive = -Vector::new(w.x, 2.0 * w.y, 3.0 * w.z) * (0.04 + 0.04 * w.length());
        assert!((torque - naive).length() > 1e-2);
    }

    /// Invariant: a free rigid body's drag uses its current velocity: one step slows it by
    /// dt·v·k·(1 + |v|) (multibody links are covered by the pendulum's free-swing test).
    #[test]
    fn drag_slows_a_free_body() {
        let mut world = World::new(Vector::ZERO, 0.01);
        let handle = world.bodies.insert(
            RigidBodyBuilder::dynamic()
                .linvel(Vector::new(2.0, 0.0, 0.0))
                .additional_mass_properties(MassProperties::new(Vector::ZERO, 3.0, Vector::ONE)),
        );
        world.add_drag_body(handle);
        assert!(world.step(1, |_| {}));
        let v0 = world.body_velocity(handle).0.x;
        assert!(world.step(1, |_| {}));
        let v1 = world.body_velocity(handle).0.x;
        // v1 = v0 − dt·v0·k·(1 + |v0|) (semi-implicit Euler).
        let expected = v0 - 0.01 * v0 * 0.04 * (1.0 + v0);
        assert!((v1 - expected).abs() < 1e-6, "{v1} vs {expected}");
    }
}
