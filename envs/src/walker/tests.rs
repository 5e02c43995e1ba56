//! The planar walkers: the spec against the measured model, the episode bookkeeping, and
//! behaviour PyBullet shows under fixed policies (`docs/fidelity.md` has the statistics).

use super::*;
use crate::Env;

const ROBOTS: [&RobotSpec; 3] = [&HOPPER, &WALKER2D, &HALF_CHEETAH];

fn capsule_volume(c: &Capsule) -> f32 {
    let (a, b, r) = c.segment();
    let length = Vector::from_array(a).distance(Vector::from_array(b));
    std::f32::consts::PI * r * r * (length + 4.0 / 3.0 * r)
}

/// Invariant: every transcribed capsule has the volume whose mass at MJCF density 1000 is the
/// mass Bullet reports for its link (HalfCheetah's feet: the MJCF's explicit 10 kg), so a wrong
/// end point, radius or length shows here.
#[test]
fn capsules_give_the_measured_masses() {
    for spec in ROBOTS {
        for i in 0..=spec.limbs.len() {
            let body = spec.body(i);
            let volume: f32 = body.capsules.iter().map(capsule_volume).sum();
            let expected = if body.mass == 10.0 {
                10.0
            } else {
                1000.0 * volume
            };
            assert!(
                (body.mass - expected).abs() < 1e-3 * body.mass,
                "{} {}: mass {} against {expected} from its capsules",
                spec.env,
                body.name,
                body.mass
            );
        }
    }
}

/// Invariant: the specs' dimensions are the env ids' (what the protocol checks batches against).
#[test]
fn dimensions_match_the_env_ids() {
    for spec in ROBOTS {
        assert_eq!(spec.act_dim(), spec.env.act_dim(), "{}", spec.env);
        assert_eq!(spec.obs_dim(), spec.env.obs_dim(), "{}", spec.env);
        assert_eq!(spec_of(spec.env).map(|s| s.env), Some(spec.env));
    }
}

fn episode(
    env: &mut Walker,
    seed: u64,
    action: impl Fn(u32) -> Vec<f32>,
) -> (Vec<Vec<f32>>, f32, u32, bool) {
    let dim = env.spec().obs_dim();
    let mut rng = rng::Rng::new(seed);
    let mut obs = vec![0.0; dim];
    env.reset(&mut rng, &mut obs);
    let mut observations = vec![obs.clone()];
    let mut ret = 0.0;
    for t in 0..MAX_STEPS {
        let r = env.step(&action(t), &mut obs);
        observations.push(obs.clone());
        ret += r.reward;
        if r.terminated || r.truncated {
            return (observations, ret, t + 1, r.terminated);
        }
    }
    unreachable!("the time limit truncates");
}

/// Invariant: a reset starts at the reset height with the drawn joint angles and no contact
/// flag; replaying the same seed and actions in a new env gives the same bits.
#[test]
fn resets_and_replays_are_exact() {
    for spec in ROBOTS {
        let mut env = Walker::new(spec);
        let n = spec.act_dim();
        let wiggle = |t: u32| {
            (0..n)
                .map(|j| ((t as f32) * 0.1 + j as f32).sin())
                .collect()
        };
        let (first, ret, len, _) = episode(&mut env, 7, wiggle);
        let start = &first[0];
        assert_eq!(start[0], 0.0, "{}: obs[0] at reset", spec.env);
        assert!(start[8 + 2 * n..].iter().all(|&c| c == 0.0));
        let state = env.full_state();
        assert_eq!(state.q.len(), n);
        let mut again = Walker::new(spec);
        let (second, ret2, len2, _) = episode(&mut again, 7, wiggle);
        assert_eq!((first, ret, len), (second, ret2, len2), "{}", spec.env);
    }
}

/// Invariant (PyBullet's behaviour under zero torque, ENVS facts): the hopper and the walker
/// fall within a few dozen steps; the cheetah's episode runs the full 1000 steps (its alive
/// goes −1 when a knee touches, which ends nothing) with a cost for it.
#[test]
fn zero_torque_falls_or_stands_as_in_pybullet() {
    for (spec, falls) in [(&HOPPER, true), (&WALKER2D, true), (&HALF_CHEETAH, false)] {
        let n = spec.act_dim();
        let mut env = Walker::new(spec);
        let (_, ret, len, terminated) = episode(&mut env, 3, |_| vec![0.0; n]);
        if falls {
            assert!(
                terminated && len < 100,
                "{}: {len} steps, return {ret}",
                spec.env
            );
        } else {
            assert!(!terminated && len == MAX_STEPS, "{}: {len} steps", spec.env);
            assert!(ret < 0.0, "{}: return {ret} with knees down", spec.env);
        }
    }
}

/// Invariant: a non-finite action ends the episode as non-finite without stepping, and the
/// observation stays the last finite one.
#[test]
fn a_nan_action_ends_the_episode_cleanly() {
    let mut env = Walker::new(&HOPPER);
    let mut obs = vec![0.0; HOPPER.obs_dim()];
    env.reset(&mut rng::Rng::new(1), &mut obs);
    let before = obs.clone();
    let r = env.step(&[f32::NAN, 0.0, 0.0], &mut obs);
    assert!(r.terminated && r.non_finite && r.reward == 0.0);
    assert_eq!(obs, before);
}

/// Invariant: a joint held against its limit stops there (Bullet's limit row: no further than
/// the split-impulse threshold past it) and counts as at its limit in the reward.
#[test]
fn joints_driven_into_a_limit_stop_there() {
    let mut env = Walker::new(&HALF_CHEETAH);
    let mut obs = vec![0.0; HALF_CHEETAH.obs_dim()];
    env.reset_with_joints(&[0.0; 6], &mut obs);
    let mut r = None;
    for _ in 0..60 {
        r = Some(env.step(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &mut obs));
    }
    let q = env.full_state().q;
    let [_, hi] = HALF_CHEETAH.limbs[0].range;
    assert!(
        q[0] > hi - 0.02 && q[0] < hi + crate::physics::BULLET_SPLIT_THRESHOLD,
        "bthigh at {}",
        q[0]
    );
    assert!(
        env.reward_terms()[3] <= -0.1,
        "{:?} {:?}",
        env.reward_terms(),
        r
    );
}

/// Invariant: each link keeps Bullet's own contact threshold: the cheetah's back foot (5.5 mm)
/// hovering 10 mm above the floor, inside the world's prediction distance (the torso's 16.8 mm),
/// has no contact; at 3 mm it has one.
#[test]
fn each_link_keeps_its_own_contact_threshold() {
    let touches_at = |gap: f32| {
        let mut env = Walker::new(&HALF_CHEETAH);
        let foot = 3;
        // The back foot's lowest point at the zero pose, then the root lowered to leave `gap`.
        let (a, b, r) = HALF_CHEETAH.limbs[foot - 1].body.capsules[0].segment();
        let lowest = a[2].min(b[2]) - r;
        env.sim.world.gravity = Vector::ZERO;
        env.sim
            .set_state([0.0, gap - lowest, 0.0], [0.0; 3], &[0.0; 6], &[0.0; 6]);
        env.sim.advance(&HALF_CHEETAH, &[0.0; 6]);
        env.sim.touches_floor(foot)
    };
    assert!(touches_at(0.003));
    assert!(!touches_at(0.010));
}

/// Invariant: a foot resting tilted on the floor, both ends within its contact threshold, has
/// Bullet's one contact point at its lower end (the deepest point, the only one Bullet's
/// convex–plane test finds), not rapier's one per end (`crate::bullet_manifold`).
#[test]
fn a_tilted_foot_touches_with_its_lower_end_only() {
    let mut env = Walker::new(&HOPPER);
    env.sim.world.gravity = Vector::ZERO;
    let foot = 3;
    let collider = env.sim.colliders[foot][0];
    // The foot turned by 5 mrad: its lower end 1 mm above the floor, the other about 3 mm.
    let q = [0.0, 0.0, 0.005];
    let end_gaps = |env: &Walker| {
        // The body's pose: a collider follows a forced body only in the next step.
        let c = &env.sim.world.colliders[collider];
        let capsule = c.shape().as_capsule().expect("a capsule foot");
        let body = env.sim.world.bodies[env.sim.bodies[foot]].position();
        let pose = *body * *c.position_wrt_parent().expect("attached to the foot");
        let (a, b) = (pose * capsule.segment.a, pose * capsule.segment.b);
        let gaps = (a.z - capsule.radius, b.z - capsule.radius);
        (gaps.0.min(gaps.1), gaps.0.max(gaps.1))
    };
    env.sim.set_state([0.0; 3], [0.0; 3], &q, &[0.0; 3]);
    let (lower, _) = end_gaps(&env);
    env.sim
        .set_state([0.0, 0.001 - lower, 0.0], [0.0; 3], &q, &[0.0; 3]);
    let (lower, upper) = end_gaps(&env);
    let threshold = HOPPER.limbs[2].body.contact_threshold;
    assert!((lower - 0.001).abs() < 1e-5 && upper > 0.0025 && upper < threshold);
    env.sim.advance(&HOPPER, &[0.0; 3]);

    let pair = env
        .sim
        .world
        .narrow_phase
        .contact_pair(collider, env.sim.floor_collider)
        .expect("the foot is near the floor");
    let manifold = &pair.manifolds()[0];
    let within = manifold
        .points
        .iter()
        .filter(|p| p.dist <= threshold)
        .count();
    assert_eq!(within, 2, "rapier has a point at each end");
    let solved: Vec<Real> = manifold
        .data
        .solver_contacts
        .iter()
        .map(|c| c.dist)
        .collect();
    assert_eq!(solved.len(), 1, "Bullet's one point: {solved:?}");
    assert!(
        (solved[0] - 0.001).abs() < 1e-4,
        "at the lower end: {solved:?}"
    );
}

/// A Hopper forced to the root's origin with root velocities `root_vel`, hinge angles `q` and
/// joints at rest, and its first observation.
fn hopper_at(root_vel: [Real; 3], q: [Real; 3]) -> (Walker, Vec<f32>) {
    let mut env = Walker::new(&HOPPER);
    let mut obs = vec![0.0; HOPPER.obs_dim()];
    let state = FullState {
        root: [0.0; 3],
        root_vel,
        q: q.to_vec(),
        qd: vec![0.0; 3],
    };
    env.reset_to_state(&state, &mut obs);
    (env, obs)
}

/// Regression: a foot sliding on the floor is braked by friction along x. With hinges tilted
/// out of the plane by f32 residue (rapier's revolute frames), the friction row along the locked
/// y took the whole friction cone and the foot slid on as if on ice (`sim::hinge_frame_rotation`).
#[test]
fn a_sliding_foot_is_braked_by_friction() {
    let (mut env, mut obs) = hopper_at([2.0, 0.0, 0.0], [0.0; 3]);
    let foot = env.sim.bodies[3];
    let mut landed_at = None;
    let mut slowest = f32::INFINITY;
    for step in 0..20 {
        env.step(&[0.0; 3], &mut obs);
        if landed_at.is_none() && env.sim.touches_floor(3) {
            landed_at = Some(step);
        }
        if landed_at.is_some() {
            slowest = slowest.min(env.sim.world.body_velocity(foot).0.x.abs());
        }
    }
    let landed_at = landed_at.expect("the Hopper lands within 20 steps");
    assert!(landed_at < 10, "landed only at step {landed_at}");
    // μ = 0.64 stops the 2 m/s foot within a few steps of landing (before the Hopper topples and
    // drags it on); a frictionless foot keeps sliding at about 2 m/s.
    assert!(slowest < 0.1, "the foot never slowed below {slowest} m/s");
}

/// Invariant: every substep's free generalized acceleration is Bullet's explicit `M⁻¹·(Q − c)`
/// wherever the correction was added, and the correction is skipped (rapier's energy test would
/// reject it) when a torque drives a joint into its limit, which bang-bang torques do.
#[test]
fn free_acceleration_is_bullets_explicit_one() {
    for spec in ROBOTS {
        let mut env = Walker::new(spec);
        let mut obs = vec![0.0; spec.obs_dim()];
        let mut rng = rng::Rng::new(7);
        env.reset(&mut rng, &mut obs);
        let (mut corrected, mut skipped) = (0, 0);
        for step in 0..200u32 {
            let sign = if (step / 8) % 2 == 0 { 1.0 } else { -1.0 };
            let action: Vec<f32> = (0..spec.act_dim())
                .map(|j| if j % 2 == 0 { sign } else { -sign })
                .collect();
            if env.step(&action, &mut obs).terminated {
                env.reset(&mut rng, &mut obs);
                continue;
            }
            let terms = &env.sim.explicit_terms;
            if !terms.corrected() {
                skipped += 1;
                continue;
            }
            corrected += 1;
            let explicit = terms.explicit_acceleration();
            let rapier = env.sim.mb().generalized_acceleration();
            let scale = explicit.amax().max(1.0);
            for (k, (&r, &e)) in rapier.iter().zip(explicit.iter()).enumerate() {
                assert!(
                    (r as f64 - e).abs() <= 1e-3 * scale,
                    "{} step {step} DoF {k}: rapier {r}, Bullet's explicit {e}",
                    spec.env
                );
            }
        }
        assert!(
            corrected > 20,
            "{}: corrected in {corrected} steps",
            spec.env
        );
        assert!(skipped > 0, "{}: the energy test never applied", spec.env);
    }
}

/// PyBullet quirk: its observation reads the torso's pose through `getLinkState`, whose cached
/// link transforms are from the start of the last substep, so the observed pitch trails the
/// state by one substep of rotation (the joints, read by `getJointState`, do not).
#[test]
fn the_observed_pose_trails_the_state_by_one_substep() {
    let (mut env, mut obs) = hopper_at([0.0, 0.0, 2.0], [-0.2, -0.2, 0.0]);
    assert_eq!(obs[7], 0.0, "a forced state is observed as it is");
    env.step(&[0.0; 3], &mut obs);
    let state = env.full_state();
    let one_substep_back = state.root[2] - state.root_vel[2] * spec::SUBSTEP_DT;
    assert!(
        (obs[7] - one_substep_back).abs() < 2e-3 * state.root[2].abs(),
        "observed pitch {}, state's {} one substep back, {} now",
        obs[7],
        one_substep_back,
        state.root[2]
    );
}
