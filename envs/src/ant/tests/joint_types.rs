//! The ignored measurement behind the joint-type NOTE: the same ant built with impulse joints,
//! compared with the multibody one for stability and speed.

use super::*;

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
                lowest = lowest.min(lowest_point(&env.sim.world, env.sim.floor_collider));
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
