//! Building one ant's rapier world: small `build_*` functions, each returning the handles of what
//! it inserted, called by [`build_sim`] in the order the bodies, colliders and joints must be
//! inserted (rapier's handles and solver order follow insertion, so the order is part of the
//! physics).

use super::spec::{
    foot_com, thigh_com, upper_com, AntConfig, LegSpec, ACT_DIM, ANT_FRICTION, ANT_RESTITUTION,
    CONTACT_ERP, FLOOR_FRICTION, FLOOR_RESTITUTION, FOOT_INERTIA, FOOT_MASS, GRAVITY, HIP_LIMIT,
    INITIAL_Z, LEGS, LEG_RADIUS, SEGMENT_INERTIA, SEGMENT_MASS, SUBSTEP_DT, TORSO_INERTIA,
    TORSO_MASS, TORSO_RADIUS,
};
use crate::physics::{erp_softness, World};
use crate::velocity_terms::ExplicitVelocityTerms;
use rapier3d::prelude::*;

/// One ant's rapier world and the handles into it. The env's episode bookkeeping lives in
/// [`super::Ant`]; everything physical lives here.
pub(super) struct Sim {
    pub(super) world: World,
    pub(super) torso: RigidBodyHandle,
    pub(super) floor_collider: ColliderHandle,
    pub(super) multibody: MultibodyIndex,
    pub(super) legs: [Leg; 4],
    /// Bullet's explicit velocity terms (`None`: rapier's semi-implicit ones, for comparison).
    pub(super) explicit_terms: Option<ExplicitVelocityTerms>,
}

/// The multibody links and rigid bodies of one leg (its upper segment is part of the torso body).
#[derive(Debug, Clone, Copy)]
pub(super) struct Leg {
    /// Bodies: thigh (after the hip), foot (after the ankle).
    pub(super) thigh: RigidBodyHandle,
    pub(super) foot: RigidBodyHandle,
    pub(super) foot_collider: ColliderHandle,
    /// Multibody link ids of the thigh and the foot (their joints are the hip and the ankle).
    pub(super) thigh_link: usize,
    pub(super) foot_link: usize,
    /// Index of the hip's and the ankle's DoF in the generalized velocities.
    pub(super) hip_dof: usize,
    pub(super) ankle_dof: usize,
    /// Hip and ankle axes in the thigh's and the foot's frame (unit).
    pub(super) hip_axis: Vector,
    pub(super) ankle_axis: Vector,
}

/// What [`build_leg`] inserts: a leg's bodies before they are read back as multibody links.
#[derive(Debug, Clone, Copy)]
struct LegBodies {
    thigh: RigidBodyHandle,
    foot: RigidBodyHandle,
    foot_collider: ColliderHandle,
    hip_axis: Vector,
    ankle_axis: Vector,
}

/// The torso body and its parts (the sphere and the four upper segments welded to it), whose
/// drag is computed per part.
struct Torso {
    body: RigidBodyHandle,
    parts: Vec<MassProperties>,
}

/// Builds the ant standing at its reset height with all joints at 0 and no velocity.
pub(super) fn build_sim(config: &AntConfig) -> Sim {
    let mut world = build_world(config);
    let floor_collider = build_floor(&mut world);
    let torso = build_torso(&mut world);
    let mut handles = Vec::with_capacity(4);
    for spec in &LEGS {
        handles.push(build_leg(&mut world, torso.body, spec));
    }
    let (multibody, legs) = build_multibody(&mut world, torso.body, &handles);
    world.add_drag_body_with_parts(torso.body, &torso.parts);
    for leg in &legs {
        world.add_drag_body(leg.thigh);
        world.add_drag_body(leg.foot);
    }
    world.finalize_mass_properties();
    let ndofs = world
        .multibody_joints
        .get_multibody(multibody)
        .expect("the ant multibody exists")
        .ndofs();
    Sim {
        world,
        torso: torso.body,
        floor_collider,
        multibody,
        legs,
        explicit_terms: config
            .explicit_velocity_terms
            .then(|| ExplicitVelocityTerms::new(ndofs)),
    }
}

/// An empty world with the solver settings of `config` and Bullet's contact handling.
fn build_world(config: &AntConfig) -> World {
    let mut world = World::new(Vector::new(0.0, 0.0, GRAVITY), SUBSTEP_DT);
    world.params.num_internal_pgs_iterations = config.pgs_iterations;
    world.params.num_internal_stabilization_iterations = config.stabilization_iterations;
    world.params.warmstart_coefficient = config.warmstart;
    // Bullet recomputes the contacts every substep.
    world.params.contact_recycling = false;
    // Every contact is with the (fixed) floor.
    world.params.static_contact_softness = erp_softness(CONTACT_ERP, SUBSTEP_DT);
    world.params.contact_softness = erp_softness(CONTACT_ERP, SUBSTEP_DT);
    // Contacts within this gap are speculative rows (allowed to close, not to penetrate), as
    // Bullet's points within its contact threshold; a foot landing from further away within
    // one substep penetrates and is pushed out, in both engines. The length unit is 1 m.
    world.params.normalized_prediction_distance = config.contact_threshold;
    world
}

/// Only ant–floor pairs are ever tested: self-collision is on in PyBullet but never happens in
/// practice (ENVS.md), and rapier skips same-multibody pairs anyway.
fn ant_groups() -> InteractionGroups {
    InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And)
}
fn floor_groups() -> InteractionGroups {
    InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And)
}

/// A massless ant geom (the bodies carry the mass properties).
fn ant_collider(shape: SharedShape) -> ColliderBuilder {
    ColliderBuilder::new(shape)
        .density(0.0)
        .friction(ANT_FRICTION)
        .restitution(ANT_RESTITUTION)
        .friction_combine_rule(CoefficientCombineRule::Multiply)
        .restitution_combine_rule(CoefficientCombineRule::Multiply)
        .collision_groups(ant_groups())
}

fn dynamic(mprops: MassProperties) -> RigidBodyBuilder {
    RigidBodyBuilder::dynamic()
        .can_sleep(false)
        .additional_mass_properties(mprops)
}

fn dir(spec: &LegSpec) -> Vector {
    Vector::new(spec.d[0], spec.d[1], 0.0)
}

/// The floor: a fixed half-space z ≤ 0.
fn build_floor(world: &mut World) -> ColliderHandle {
    let floor = world.bodies.insert(RigidBodyBuilder::fixed());
    world.colliders.insert_with_parent(
        ColliderBuilder::new(SharedShape::halfspace(Vector::Z))
            .friction(FLOOR_FRICTION)
            .restitution(FLOOR_RESTITUTION)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .restitution_combine_rule(CoefficientCombineRule::Multiply)
            .collision_groups(floor_groups()),
        floor,
        &mut world.bodies,
    )
}

/// The torso body with its sphere; the upper segments' geoms are added by [`build_leg`].
fn build_torso(world: &mut World) -> Torso {
    // The four upper segments are fixed to the torso: one rigid body with five geoms (the
    // same rigid dynamics as Bullet's fixed-joint links, 4 multibody links fewer, ~30% faster).
    // Each part keeps its own drag (`add_drag_body_with_parts`).
    let torso_part = MassProperties::new(Vector::ZERO, TORSO_MASS, Vector::splat(TORSO_INERTIA));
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
    Torso {
        body: torso,
        parts: torso_parts,
    }
}

/// One leg: its upper segment's geom on the torso, the thigh and the foot with their geoms, and
/// the hip and ankle joints as multibody joints.
fn build_leg(world: &mut World, torso: RigidBodyHandle, spec: &LegSpec) -> LegBodies {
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
    LegBodies {
        thigh,
        foot,
        foot_collider,
        hip_axis,
        ankle_axis,
    }
}

/// Reads the legs back as links of the one multibody the joints made, settles it and takes
/// rapier's default joint damping off.
fn build_multibody(
    world: &mut World,
    torso: RigidBodyHandle,
    handles: &[LegBodies],
) -> (MultibodyIndex, [Leg; 4]) {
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
        .map(|b| {
            let thigh_link = link_id(world, b.thigh);
            let foot_link = link_id(world, b.foot);
            Leg {
                thigh: b.thigh,
                foot: b.foot,
                foot_collider: b.foot_collider,
                thigh_link,
                foot_link,
                hip_dof: 0,
                ankle_dof: 0,
                hip_axis: b.hip_axis,
                ankle_axis: b.ankle_axis,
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
    (multibody, legs)
}
