//! One planar walker's rapier world: building it from a [`RobotSpec`] (bodies, colliders and
//! joints inserted in a fixed order, since rapier's handles and solver order follow insertion),
//! stepping it under held torques with Bullet's limit behaviour, and reading its state.

use super::spec::{
    scaled_position, RobotSpec, CONTACT_ERP, DT, FLOOR_FRICTION, FLOOR_RESTITUTION, GRAVITY,
    SUBSTEPS, SUBSTEP_DT, TARGET,
};
use crate::bullet_manifold::BulletManifolds;
use crate::physics::{
    bullet_limit_softness, contact_threshold_user_data, erp_softness, ContactModel, World,
    BULLET_LIMIT_ERP,
};
use crate::velocity_terms::ExplicitVelocityTerms;
use rapier3d::prelude::*;

/// Spatial axis of a limb hinge's angle in its coordinates: the frames' y (see
/// [`hinge_frame_rotation`]).
const HINGE_AXIS: usize = 4;
/// The planar root's free axes: slide x, slide z, hinge y (Bullet's `ignorex`, `ignorez`,
/// `ignorey`), one generic multibody joint.
const ROOT_FREE_AXES: [usize; 3] = [0, 2, 4];
/// Most limbs a walker has.
pub(super) const MAX_LIMBS: usize = 8;

/// The world and the handles into it.
pub(super) struct Sim {
    pub(super) world: World,
    pub(super) floor_collider: ColliderHandle,
    pub(super) multibody: MultibodyIndex,
    /// Body 0 the torso, body `i` the `i − 1`-th limb.
    pub(super) bodies: Vec<RigidBodyHandle>,
    pub(super) colliders: Vec<Vec<ColliderHandle>>,
    /// Multibody link id of each body.
    pub(super) links: Vec<usize>,
    /// The generalized-velocity index of each limb's hinge, and of the root's x.
    pub(super) hinge_dofs: Vec<usize>,
    pub(super) root_dof: usize,
    /// Each limb's hinge axis in its body's frame.
    pub(super) axes: Vec<Vector>,
    /// Bullet's explicit velocity-product terms on top of rapier's semi-implicit ones.
    pub(super) explicit_terms: ExplicitVelocityTerms,
    /// Each body's pose as PyBullet's `getLinkState` reports it after a step: Bullet caches a
    /// link's world transform when a substep starts, so after the step it is the pose before the
    /// last substep (the planar walkers' torso is a link, unlike the Ant's base). After a reset
    /// or a forced state, the current poses.
    pub(super) reported_poses: [Pose; MAX_LIMBS + 1],
}

/// The joint state and torso kinematics an observation and a reward are made of.
#[derive(Debug, Clone, Copy)]
pub(super) struct State {
    pub(super) q: [Real; MAX_LIMBS],
    pub(super) qd: [Real; MAX_LIMBS],
    pub(super) torso: Pose,
    /// The torso's COM position and velocity (world).
    pub(super) torso_com: Vector,
    pub(super) torso_linvel: Vector,
    /// x̄, ȳ: the mean of PyBullet's part positions.
    pub(super) mean_xy: [f64; 2],
}

impl State {
    pub(super) fn is_finite(&self) -> bool {
        self.q.iter().chain(&self.qd).all(|x| x.is_finite())
            && self.torso.is_finite()
            && self.torso_com.is_finite()
            && self.torso_linvel.is_finite()
            && self.mean_xy.iter().all(|x| x.is_finite())
    }

    /// PyBullet's potential `−‖target − (x̄, ȳ)‖ / dt` (f64, as the Ant's).
    pub(super) fn potential(&self) -> f64 {
        let dx = TARGET[0] - self.mean_xy[0];
        let dy = TARGET[1] - self.mean_xy[1];
        -(dx * dx + dy * dy).sqrt() / DT as f64
    }
}

/// The hinge frames' rotation that puts their y exactly on `axis` (every walker hinge turns
/// about ±y): none for +y, a half turn about z (quaternion entries 0 and 1) for −y.
///
/// NOTE: rapier's revolute builder turns its frames' x onto the axis by a quarter turn, whose
/// √½ entries leave an f32 residue (6e-8) that tilts the hinge out of the plane. The planar
/// root locks y, so the tilt leaves that direction a near-zero (not zero) effective mass; a
/// floor contact's friction row along it (rapier's first tangent of a vertical normal is ±y)
/// then takes the whole friction cone and leaves none along x: the feet slid without friction.
fn hinge_frame_rotation(axis: [Real; 3]) -> Rotation {
    match axis {
        [0.0, 1.0, 0.0] => Rotation::IDENTITY,
        [0.0, -1.0, 0.0] => Rotation::from_xyzw(0.0, 0.0, 1.0, 0.0),
        _ => panic!("a planar walker's hinge turns about ±y, not {axis:?}"),
    }
}

/// Each of `handles`' current pose into `out`, in order.
fn copy_poses(out: &mut [Pose], handles: &[RigidBodyHandle], set: &RigidBodySet) {
    for (pose, &handle) in out.iter_mut().zip(handles) {
        *pose = *set[handle].position();
    }
}

fn vector(v: [Real; 3]) -> Vector {
    Vector::from_array(v)
}

/// Builds the robot at the zero pose (root at its anchor, every joint at 0), at rest, its solver
/// running `solver_iterations` PGS iterations per substep (Bullet's `numSolverIterations`).
pub(super) fn build_sim(spec: &RobotSpec, solver_iterations: usize) -> Sim {
    let mut world = World::new(Vector::new(0.0, 0.0, GRAVITY), SUBSTEP_DT);
    world.params.num_internal_pgs_iterations = solver_iterations;
    world.params.num_internal_stabilization_iterations = 0;
    // Bullet's multibody contacts are not warm-started and are recomputed every substep.
    world.params.warmstart_coefficient = 0.0;
    world.params.contact_recycling = false;
    world.params.static_contact_softness = erp_softness(CONTACT_ERP, SUBSTEP_DT);
    world.params.contact_softness = erp_softness(CONTACT_ERP, SUBSTEP_DT);
    world.params.normalized_prediction_distance = spec.max_contact_threshold();
    // Each link's threshold, and Bullet's one new point per substep on a capsule's lowest end.
    world.contact_model = ContactModel::BulletManifolds(BulletManifolds::default());

    // The floor on its own fixed body: rapier never collides links of one multibody, and the
    // root's anchor body is one.
    let floor = world.bodies.insert(RigidBodyBuilder::fixed());
    let floor_collider = world.colliders.insert_with_parent(
        ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
            .friction(FLOOR_FRICTION)
            .restitution(FLOOR_RESTITUTION)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .restitution_combine_rule(CoefficientCombineRule::Multiply)
            .collision_groups(floor_groups()),
        floor,
        &mut world.bodies,
    );
    let anchor = world.bodies.insert(RigidBodyBuilder::fixed());

    let n = spec.limbs.len();
    assert!(n <= MAX_LIMBS, "more than {MAX_LIMBS} limbs");
    let origin = |i: usize| {
        if i == 0 {
            vector(spec.root_anchor)
        } else {
            vector(spec.limbs[i - 1].anchor)
        }
    };
    let mut bodies = Vec::with_capacity(n + 1);
    let mut colliders = Vec::with_capacity(n + 1);
    let mut axes = Vec::with_capacity(n);
    for i in 0..=n {
        let (handle, shapes) = build_body(&mut world, spec, i, origin(i));
        bodies.push(handle);
        colliders.push(shapes);
        let joint: GenericJoint = if i == 0 {
            GenericJointBuilder::new(
                JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z,
            )
            .local_anchor1(origin(0))
            .local_anchor2(Vector::ZERO)
            .build()
        } else {
            let limb = &spec.limbs[i - 1];
            let axis = vector(limb.axis);
            axes.push(axis);
            let turn = hinge_frame_rotation(limb.axis);
            GenericJointBuilder::new(
                JointAxesMask::LIN_AXES | JointAxesMask::ANG_X | JointAxesMask::ANG_Z,
            )
            .local_frame1(Pose::from_parts(origin(i) - origin(limb.parent), turn))
            .local_frame2(Pose::from_parts(Vector::ZERO, turn))
            .limits(JointAxis::AngY, limb.range)
            .softness(erp_softness(0.0, SUBSTEP_DT))
            .build()
        };
        let parent = if i == 0 {
            anchor
        } else {
            bodies[spec.limbs[i - 1].parent]
        };
        world
            .multibody_joints
            .insert(parent, handle, joint, true)
            .expect("a new walker joint is valid");
    }
    let multibody = world
        .multibody_joints
        .rigid_body_link(bodies[0])
        .expect("the torso is a multibody link")
        .multibody;
    let links: Vec<usize> = bodies
        .iter()
        .map(|&h| {
            world
                .multibody_joints
                .rigid_body_link(h)
                .expect("every walker body is a multibody link")
                .id
        })
        .collect();
    let (root_dof, hinge_dofs) = {
        let mb = world
            .multibody_joints
            .get_multibody_mut(multibody)
            .expect("the walker multibody exists");
        mb.forward_kinematics(&world.bodies, true);
        // rapier gives angular DoFs a default damping of 0.1; Bullet has none.
        mb.damping_mut().fill(0.0);
        assert_eq!(mb.ndofs(), 3 + n);
        let dof = |link: usize| mb.link(link).expect("walker link").assembly_id();
        (dof(links[0]), links[1..].iter().map(|&l| dof(l)).collect())
    };
    for &h in &bodies {
        world.add_drag_body(h);
    }
    world.finalize_mass_properties();
    let mut sim = Sim {
        world,
        floor_collider,
        multibody,
        bodies,
        colliders,
        links,
        hinge_dofs,
        root_dof,
        axes,
        explicit_terms: ExplicitVelocityTerms::new(3 + n),
        reported_poses: [Pose::IDENTITY; MAX_LIMBS + 1],
    };
    sim.report_current_poses();
    sim
}

/// Only robot–floor pairs are tested: Bullet's self-collision never fires on these models
/// (their MJCF `conaffinity="0"`, or a single chain whose parents are excluded; measured: no
/// self-contact point under random actions).
fn robot_groups() -> InteractionGroups {
    InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And)
}
fn floor_groups() -> InteractionGroups {
    InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And)
}

/// Body `i` of `spec` with its frame at `origin` (its joint) and its capsules.
fn build_body(
    world: &mut World,
    spec: &RobotSpec,
    i: usize,
    origin: Vector,
) -> (RigidBodyHandle, Vec<ColliderHandle>) {
    let body = spec.body(i);
    let mprops = MassProperties::new(vector(body.com) - origin, body.mass, vector(body.inertia));
    let handle = world.bodies.insert(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .additional_mass_properties(mprops)
            .translation(origin),
    );
    let shapes = body
        .capsules
        .iter()
        .map(|capsule| {
            let (a, b, radius) = capsule.segment();
            let collider = ColliderBuilder::new(SharedShape::capsule(
                vector(a) - origin,
                vector(b) - origin,
                radius,
            ))
            .density(0.0)
            .friction(spec.friction)
            .restitution(0.0)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .restitution_combine_rule(CoefficientCombineRule::Multiply)
            .collision_groups(robot_groups())
            .active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS)
            .user_data(contact_threshold_user_data(body.contact_threshold));
            world
                .colliders
                .insert_with_parent(collider, handle, &mut world.bodies)
        })
        .collect();
    (handle, shapes)
}

impl Sim {
    pub(super) fn mb(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get_multibody(self.multibody)
            .expect("the walker multibody exists")
    }

    pub(super) fn pose(&self, body: usize) -> Pose {
        *self.world.bodies[self.bodies[body]].position()
    }

    /// The root's `[x, z, pitch angle]` coordinates and the hinge angles.
    pub(super) fn coordinates(&self, q: &mut [Real]) -> [Real; 3] {
        let mb = self.mb();
        for (qj, &link) in q.iter_mut().zip(&self.links[1..]) {
            *qj = mb.link(link).expect("limb link").joint.coords()[HINGE_AXIS];
        }
        let root = mb.link(self.links[0]).expect("torso link").joint.coords();
        ROOT_FREE_AXES.map(|axis| root[axis])
    }

    /// The root's generalized velocities `[ẋ, ż, pitch rate]`.
    pub(super) fn root_velocity(&self) -> [Real; 3] {
        let v = self.mb().generalized_velocity();
        [v[self.root_dof], v[self.root_dof + 1], v[self.root_dof + 2]]
    }

    /// The bodies' current poses become the reported ones.
    fn report_current_poses(&mut self) {
        copy_poses(&mut self.reported_poses, &self.bodies, &self.world.bodies);
    }

    /// The torso pose, COMs and part positions as PyBullet's observation reads them, one substep
    /// old ([`Self::reported_poses`]); the joint states and the torso's velocity are current, as
    /// PyBullet's (measured: the velocity one substep old, or turned by the older frame, parts
    /// from PyBullet's by up to 0.01 in the observation where the current one agrees to 1e-3).
    pub(super) fn state(&self, spec: &RobotSpec) -> State {
        let n = spec.limbs.len();
        let mut q = [0.0; MAX_LIMBS];
        self.coordinates(&mut q[..n]);
        let v = self.mb().generalized_velocity();
        let mut qd = [0.0; MAX_LIMBS];
        for (qdj, &dof) in qd.iter_mut().zip(&self.hinge_dofs) {
            *qdj = v[dof];
        }
        let torso = self.reported_poses[0];
        let com_of = |i: usize| {
            let local = self.world.bodies[self.bodies[i]]
                .mass_properties()
                .local_mprops
                .local_com;
            self.reported_poses[i] * local
        };
        let part_origin = |i: usize| self.reported_poses[i].translation;
        // The three root joint links sit at the torso's frame origin, each limb's joint link at
        // its body's frame origin; the floor's origin (0, 0, 0) is the last part.
        let mut sum = [0.0f64; 2];
        let mut add = |p: Vector, times: f64| {
            sum[0] += times * p.x as f64;
            sum[1] += times * p.y as f64;
        };
        add(torso.translation, 3.0);
        add(com_of(0), 1.0);
        for i in 1..=n {
            add(part_origin(i), 1.0);
            add(com_of(i), 1.0);
        }
        let parts = spec.num_parts() as f64;
        let (torso_linvel, _) = self.world.body_velocity(self.bodies[0]);
        State {
            q,
            qd,
            torso,
            torso_com: com_of(0),
            torso_linvel,
            mean_xy: [sum[0] / parts, sum[1] / parts],
        }
    }

    /// Sets the root coordinates `[x, z, pitch]` and their velocities, and the hinge angles
    /// and velocities, exactly (independent of the previous state), and moves the bodies there.
    pub(super) fn set_state(
        &mut self,
        root: [Real; 3],
        root_vel: [Real; 3],
        q: &[Real],
        qd: &[Real],
    ) {
        let n = self.hinge_dofs.len();
        let mut positions = [0.0; 3 + MAX_LIMBS];
        let mut velocities = [0.0; 3 + MAX_LIMBS];
        positions[self.root_dof..self.root_dof + 3].copy_from_slice(&root);
        velocities[self.root_dof..self.root_dof + 3].copy_from_slice(&root_vel);
        for (j, &dof) in self.hinge_dofs.iter().enumerate() {
            positions[dof] = q[j];
            velocities[dof] = qd[j];
        }
        self.world
            .set_multibody_state(self.multibody, &positions[..3 + n], &velocities[..3 + n]);
        self.report_current_poses();
    }

    /// Whether body `i` touches the floor (a solver contact within its threshold, speculative
    /// ones included, as Bullet's manifold points).
    pub(super) fn touches_floor(&self, body: usize) -> bool {
        self.colliders[body].iter().any(|&c| {
            self.world
                .narrow_phase
                .contact_pair(c, self.floor_collider)
                .is_some_and(|p| p.has_any_active_contact())
        })
    }

    /// Advances one env step under the held `torques` (N·m, action order); false when rapier
    /// produced a non-finite state.
    pub(super) fn advance(&mut self, spec: &RobotSpec, torques: &[Real]) -> bool {
        let (multibody, links, bodies, axes) =
            (self.multibody, &self.links, &self.bodies, &self.axes);
        let (gravity, dt) = (self.world.gravity, self.world.params.dt);
        for substep in 0..SUBSTEPS {
            if substep == SUBSTEPS - 1 {
                copy_poses(&mut self.reported_poses, bodies, &self.world.bodies);
            }
            let explicit_terms = &mut self.explicit_terms;
            let finite = self.world.step_with(1, |rigid_bodies, multibodies| {
                if let Some(mb) = multibodies.get_multibody_mut(multibody) {
                    for (limb, &link) in spec.limbs.iter().zip(&links[1..]) {
                        if let Some(link) = mb.link_mut(link) {
                            let q = link.joint.coords()[HINGE_AXIS];
                            let [lo, hi] = limb.range;
                            link.joint.data.softness = bullet_limit_softness(
                                (lo - q).max(q - hi),
                                BULLET_LIMIT_ERP,
                                SUBSTEP_DT,
                            );
                        }
                    }
                }
                for (j, limb) in spec.limbs.iter().enumerate() {
                    let (parent, child) = (bodies[limb.parent], bodies[j + 1]);
                    // The axis is fixed in both frames; the torque pair acts on the hinge only.
                    let world_axis = *rigid_bodies[child].rotation() * axes[j];
                    rigid_bodies[child].add_torque(torques[j] * world_axis, false);
                    rigid_bodies[parent].add_torque(-torques[j] * world_axis, false);
                }
                // Last: the correction reads every other force of the substep off the bodies.
                if let Some(mb) = multibodies.get_multibody(multibody) {
                    explicit_terms.apply(mb, rigid_bodies, gravity, dt);
                }
            });
            if !finite {
                return false;
            }
        }
        true
    }
}

/// Each joint's scaled position (PyBullet's `current_relative_position`).
pub(super) fn scaled_positions(spec: &RobotSpec, q: &[Real], out: &mut [f32]) {
    for ((o, limb), &qj) in out.iter_mut().zip(spec.limbs).zip(q) {
        *o = scaled_position(limb.range, qj);
    }
}
