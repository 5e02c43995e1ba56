//! The dynamics against PyBullet: one-sided limits, single pushes, creeping ankles, random-action
//! statistics; and stability at full torque and over long runs.

use super::*;
use crate::velocity_terms::ExplicitVelocityTerms;

/// Invariant: limits are one-sided: a joint outside its range is not pushed back, further
/// outward motion is blocked (full outward torque moves it by at most a fraction of a degree),
/// inward motion is free.
#[test]
fn limits_are_one_sided() {
    // Ankles at 0 (30° outside), in the air.
    let (mut env, mut obs) = env_at([0.0; ACT_DIM]);
    for _ in 0..10 {
        env.step(&[0.0; ACT_DIM], &mut obs);
    }
    let q = env.joint_positions();
    assert!(q.iter().all(|q| q.abs() < 1e-3), "pushed back: {q:?}");
    // Full outward torque on every ankle (towards −q for the positive ranges).
    let out = [0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0];
    for _ in 0..10 {
        env.step(&out, &mut obs);
    }
    let q = env.joint_positions();
    for l in 0..4 {
        assert!(
            penetration(2 * l + 1, q[2 * l + 1]) < 30.0 * DEG + 0.005,
            "ankle {l}: {q:?}"
        );
    }
    for _ in 0..10 {
        env.step(&out.map(|a| -a), &mut obs);
    }
    let q = env.joint_positions();
    for l in 0..4 {
        assert!(
            penetration(2 * l + 1, q[2 * l + 1]) < 20.0 * DEG,
            "ankle {l} did not move in: {q:?}"
        );
    }
}

/// Invariant: the ankle-axis quirk: one full push in the air gives PyBullet's joint speeds
/// (measured: ankle 1.7676 rad/s and 1.046° after one step with a = +1 on ankle 1; hip
/// 3.1042 rad/s with a = +1 on hip 1), within 1%.
#[test]
fn single_pushes_match_pybullet() {
    let r = 60.0 * DEG;
    let in_range = [0.0, r, 0.0, -r, 0.0, -r, 0.0, r];
    for (j, qd, dq) in [(1, 1.7676, Some(1.046 * DEG)), (0, 3.1042, None)] {
        let (mut env, mut obs) = env_at(in_range);
        let mut a = [0.0f32; ACT_DIM];
        a[j] = 1.0;
        env.step(&a, &mut obs);
        let s = env.sim.state();
        assert!(
            (s.qd[j] - qd).abs() < 0.01 * qd,
            "joint {j}: {} vs {qd}",
            s.qd[j]
        );
        if let Some(dq) = dq {
            assert!(
                (s.q[j] - in_range[j] - dq).abs() < 0.01 * dq,
                "joint {j}: {}",
                s.q[j] - in_range[j]
            );
        }
    }
}

/// Invariant: landing on ankles stuck 8° outside their ranges, the limits only stop them, the
/// torso sinks slowly and the episode terminates near PyBullet's step 59 (measured with the
/// same start); within ±8 steps.
#[test]
fn stuck_ankles_creep_as_in_pybullet() {
    let r = 22.0 * DEG;
    let (mut env, mut obs) = env_at([0.03, r, -0.02, -r, 0.01, -r, -0.04, r]);
    let mut end = None;
    for t in 1..=150 {
        if env.step(&[0.0; ACT_DIM], &mut obs).terminated {
            end = Some(t);
            break;
        }
    }
    let end = end.expect("terminates");
    assert!((51..=67).contains(&end), "terminated at {end}");
}

/// Per-step mean terms, mean return, and the fraction of full-length episodes over seeded
/// uniform-random episodes.
fn random_episodes(seeds: std::ops::Range<u64>) -> ([f64; 5], f64, f64) {
    let mut env = Ant::new();
    let mut obs = [0.0f32; OBS_DIM];
    let (mut terms, mut n, mut ret, mut full) = ([0.0f64; 5], 0.0, 0.0, 0.0);
    let episodes = (seeds.end - seeds.start) as f64;
    for seed in seeds {
        let mut rng = Rng::new(seed);
        env.reset(&mut rng, &mut obs);
        loop {
            let r = env.step(&random_action(&mut rng), &mut obs);
            ret += r.reward as f64;
            n += 1.0;
            for (t, x) in terms.iter_mut().zip(env.reward_terms()) {
                *t += x as f64;
            }
            if r.terminated || r.truncated {
                full += (r.truncated && !r.terminated) as u8 as f64;
                break;
            }
        }
    }
    (terms.map(|t| t / n), ret / episodes, full / episodes)
}

/// Invariant: under uniform random actions the statistics match PyBullet's (100 episodes
/// measured: mean return 382, 65% full length, per-step terms [0.999, −0.0007, −0.093,
/// −0.421, 0]; our 100 episodes: 383, 68%, [0.999, −0.0003, −0.095, −0.414, 0]; these 12
/// seeded episodes: 410, 8 of 12, [0.999, −0.002, −0.100, −0.403, 0]). The return's episode
/// SD is ~185, so ±150 is ~3 standard errors; the terms are averages over ~8000 steps and get
/// tight bounds (without the ankle-axis quirk they are −0.117 and −0.361, outside them).
#[test]
fn random_actions_match_pybullet() {
    let (terms, ret, full) = random_episodes(1000..1012);
    assert!((230.0..=530.0).contains(&ret), "mean return {ret}");
    // Most episodes are full length, but not all: PyBullet falls in 35% of them, so 12 full
    // ones would have a probability of 0.6% (≤ 4 full ones: 2%).
    assert!(
        (5.0 / 12.0..1.0).contains(&full),
        "full-length fraction {full}"
    );
    assert!(terms[0] > 0.99, "{terms:?}");
    assert!(terms[1].abs() < 0.01, "{terms:?}");
    assert!(
        (-0.105..=-0.085).contains(&terms[2]),
        "electricity {terms:?}"
    );
    assert!(
        (-0.44..=-0.39).contains(&terms[3]),
        "joints at limit {terms:?}"
    );
    assert_eq!(terms[4], 0.0);
}

/// Invariant: at full torque (random, random ±1 and bang-bang actions for 3000 steps) no
/// joint leaves its range outward by more than a few degrees (PyBullet on the same sequences:
/// 1.7°, 2.5°, 9.1°) and no geom sinks into the floor by more than 1.5 cm.
#[test]
fn joints_stay_near_their_ranges_at_full_torque() {
    let mut rng = Rng::new(5);
    let mut random = |_t: usize| random_action(&mut rng);
    let mut rng2 = Rng::new(6);
    let mut random_sign = |_t: usize| -> [f32; ACT_DIM] {
        std::array::from_fn(|_| if rng2.uniform() < 0.5 { 1.0 } else { -1.0 })
    };
    let mut bang = bang_bang;
    type Actions<'a> = &'a mut dyn FnMut(usize) -> [f32; ACT_DIM];
    let cases: [(Actions, Real); 3] = [
        (&mut random, 3.0),
        (&mut random_sign, 5.0),
        (&mut bang, 11.0),
    ];
    for (actions, bound) in cases {
        let (mut env, mut obs) = env_at(standing_q());
        let q0 = env.joint_positions();
        let (mut excess, mut lowest): (Real, Real) = (0.0, Real::MAX);
        for t in 0..3000 {
            let r = env.step(&actions(t), &mut obs);
            assert!(!r.non_finite);
            excess = excess.max(outward_excess(&q0, &env.joint_positions()));
            lowest = lowest.min(lowest_point(&env.sim.world, env.sim.floor_collider));
        }
        assert!(
            excess / DEG <= bound,
            "{}° past a range (bound {bound}°)",
            excess / DEG
        );
        assert!(lowest > -0.015, "sank {lowest} m into the floor");
    }
    // Random episodes from the reset distribution (ankles starting outside their ranges).
    let mut env = Ant::new();
    let mut obs = [0.0f32; OBS_DIM];
    let mut rng = Rng::new(77);
    for _ in 0..3 {
        env.reset(&mut rng, &mut obs);
        let q0 = env.joint_positions();
        for _ in 0..MAX_STEPS {
            let r = env.step(&random_action(&mut rng), &mut obs);
            let e = outward_excess(&q0, &env.joint_positions()) / DEG;
            assert!(e <= 3.0, "{e}° past a range");
            if r.terminated || r.truncated {
                break;
            }
        }
    }
}

/// Invariant: a long run of random and bang-bang actions stays finite: no non-finite flag,
/// finite observations in [−5, 5], the torso near the floor.
#[test]
fn long_random_run_stays_finite() {
    let mut env = Ant::new();
    let mut obs = [0.0f32; OBS_DIM];
    let mut rng = Rng::new(99);
    env.reset(&mut rng, &mut obs);
    for t in 0..15_000 {
        let a = if (t / 500) % 3 == 2 {
            bang_bang(t)
        } else {
            random_action(&mut rng)
        };
        let r = env.step(&a, &mut obs);
        assert!(!r.non_finite, "step {t}");
        assert!(
            obs.iter().all(|o| o.is_finite() && o.abs() <= 5.0),
            "step {t}: {obs:?}"
        );
        assert!(r.reward.is_finite());
        let z = env.torso_pose().translation.z;
        assert!((0.2..1.5).contains(&z), "step {t}: z {z}");
        if r.terminated || r.truncated {
            env.reset(&mut rng, &mut obs);
        }
    }
}

/// Steps one env step (its substeps as `Sim::advance` does) under `torques` and returns the
/// largest difference, relative to the largest entry, between rapier's free acceleration of a
/// substep and Bullet's explicit one computed from the state before it.
fn step_against_explicit(env: &mut Ant, torques: &[Real; ACT_DIM]) -> f64 {
    let sim = &mut env.sim;
    let (legs, torso, multibody) = (sim.legs, sim.torso, sim.multibody);
    let (gravity, dt) = (sim.world.gravity, sim.world.params.dt);
    let mut terms = sim.explicit_terms.take();
    let mut reference = ExplicitVelocityTerms::new(14);
    let mut worst: f64 = 0.0;
    for _ in 0..SUBSTEPS {
        let before = sim.ankle_angles();
        sim.world.step_with(1, |bodies, multibodies| {
            Sim::substep_hook(&legs, torso, multibody, torques, bodies, multibodies);
            let mb = multibodies.get_multibody(multibody).unwrap();
            // The explicit acceleration of this state, from a probe whose forces are discarded.
            reference.apply(mb, &mut bodies.clone(), gravity, dt);
            if let Some(terms) = terms.as_mut() {
                terms.apply(mb, bodies, gravity, dt);
            }
        });
        sim.scale_ankle_increments(&before);
        let expected = reference.explicit_acceleration();
        let mb = sim.world.multibody_joints.get_multibody(multibody).unwrap();
        let error = mb
            .generalized_acceleration()
            .iter()
            .zip(expected.iter())
            .map(|(a, e)| (*a as f64 - e).abs())
            .fold(0.0, f64::max);
        worst = worst.max(error / expected.amax().max(1.0));
    }
    sim.explicit_terms = terms;
    worst
}

/// Invariant: the ant's free motion is Bullet's explicit `M·a = Q − c(q̇)`, not rapier's
/// semi-implicit solve: high in the air (no contact), spinning and with every joint moving
/// inside its range under alternating torques, rapier's acceleration of each substep equals the
/// explicit one (to f32 rounding), while with the correction off it differs by the `dt·D` term.
#[test]
fn free_motion_integrates_velocity_terms_explicitly() {
    let error_with = |explicit: bool| {
        let mut env = Ant::with_config(AntConfig {
            explicit_velocity_terms: explicit,
            ..AntConfig::default()
        });
        env.sim.set_full_state(
            Pose::from_translation(Vector::new(0.0, 0.0, 20.0)),
            [Vector::new(0.5, -0.3, 0.0), Vector::new(1.5, -1.0, 2.0)],
            &[0.1, 0.9, -0.1, -0.9, 0.2, -0.9, -0.2, 0.9],
            &[3.0, -2.0, -4.0, 2.5, 2.0, 3.0, -3.0, -2.0],
        );
        (0..3)
            .map(|step| {
                let sign = if step % 2 == 0 { 1.0 } else { -1.0 };
                step_against_explicit(&mut env, &[75.0 * sign; ACT_DIM])
            })
            .fold(0.0, f64::max)
    };
    let explicit = error_with(true);
    let implicit = error_with(false);
    assert!(explicit < 1e-4, "explicit: relative error {explicit}");
    assert!(implicit > 1e-3, "semi-implicit: relative error {implicit}");
}

/// Invariant: on the floor too, under random and bang-bang torques (contacts, limits, the ankle
/// correction between substeps), every substep's free acceleration is the explicit one: the
/// link Jacobians the correction reads are current, and rapier's energy fallback, which would
/// undo it, never triggers.
#[test]
fn walking_motion_integrates_velocity_terms_explicitly() {
    let mut env = Ant::new();
    let mut rng = Rng::new(5);
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(&mut rng, &mut obs);
    let mut worst: f64 = 0.0;
    for t in 0..1500 {
        let a = if t % 2 == 0 {
            random_action(&mut rng)
        } else {
            bang_bang(t)
        };
        worst = worst.max(step_against_explicit(&mut env, &a.map(|x| 250.0 * x)));
    }
    assert!(worst < 1e-3, "relative error {worst}");
}

/// The ant at rest in `standing_q`, its lowest foot `gap` above the floor, stepped one substep:
/// whether each foot has a contact in the solve.
fn contacts_at_gap(config: AntConfig, gap: Real) -> [f32; 4] {
    let mut env = Ant::with_config(config);
    let q = standing_q();
    env.sim.set_full_state(
        Pose::from_translation(Vector::new(0.0, 0.0, 1.0)),
        [Vector::ZERO; 2],
        &q,
        &[0.0; ACT_DIM],
    );
    let lowest = env
        .segments()
        .iter()
        .map(|s| s.a[2].min(s.b[2]) - s.radius)
        .fold(Real::INFINITY, Real::min);
    let torso = Pose::from_translation(Vector::new(0.0, 0.0, 1.0 - lowest + gap));
    env.sim
        .set_full_state(torso, [Vector::ZERO; 2], &q, &[0.0; ACT_DIM]);
    env.sim.world.step(1, |_| {});
    env.sim.foot_contacts()
}

/// Invariant: a foot joins the contact solve while its gap to the floor is below Bullet's
/// contact threshold (PyBullet 3.2.7: in contact at 9.36 mm, not at 9.38 mm), as a speculative
/// row; further away it has none. (rapier's default, 20 mm, made feet that land fast stop short
/// of the floor where Bullet's penetrate and are pushed out.)
#[test]
fn feet_join_the_solve_within_bullets_contact_threshold() {
    let config = AntConfig::default();
    // One substep from rest lowers the ant by g·dt²/2 ≈ 0.08 mm.
    assert_eq!(
        contacts_at_gap(config, CONTACT_THRESHOLD - 0.000_3),
        [1.0; 4]
    );
    assert_eq!(
        contacts_at_gap(config, CONTACT_THRESHOLD + 0.000_3),
        [0.0; 4]
    );
    let wide = AntConfig {
        contact_threshold: 0.02,
        ..config
    };
    assert_eq!(contacts_at_gap(wide, CONTACT_THRESHOLD + 0.000_3), [1.0; 4]);
}
