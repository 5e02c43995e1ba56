//! The reward terms and the episode ends (termination by falling, truncation at 1000 steps).

use super::*;

/// Invariant: standing still (free fall right after reset, zero action) gives alive +1,
/// no progress, no electricity and −0.1 per joint past 0.99 of its range (the four ankles,
/// which start outside their ranges): PyBullet's first zero-action step, [1, 0, 0, −0.4, 0].
#[test]
fn reward_terms_standing_still() {
    let mut env = Ant::new();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(&mut Rng::new(4), &mut obs);
    let r = env.step(&[0.0; ACT_DIM], &mut obs);
    let t = env.reward_terms();
    assert_eq!((t[0], t[2], t[3], t[4]), (1.0, 0.0, -0.4, 0.0), "{t:?}");
    assert!(t[1].abs() < 1e-3, "{t:?}");
    assert!((r.reward - t.iter().sum::<f32>()).abs() < 1e-6);
    assert!(!r.terminated && !r.truncated);
}

/// Invariant: electricity = −2·mean|a·0.1q̇| − 0.1·mean a² with q̇ the joint speeds after the
/// step (the observation's entries) and a clipped to [−1, 1].
#[test]
fn electricity_term() {
    let (mut env, mut obs) = env_at(standing_q());
    let a = [0.5f32, -1.0, 0.25, 3.0, -0.75, 0.1, -7.0, 0.0];
    let clipped = a.map(|x| x.clamp(-1.0, 1.0));
    for _ in 0..3 {
        env.step(&a, &mut obs);
        let s = env.sim.state();
        let mut power = 0.0;
        let mut stall = 0.0;
        for j in 0..ACT_DIM {
            assert!((obs[9 + 2 * j] - 0.1 * s.qd[j]).abs() < 1e-6);
            power += (clipped[j] * obs[9 + 2 * j]).abs();
            stall += clipped[j] * clipped[j];
        }
        let expected = -2.0 * power / 8.0 - 0.1 * stall / 8.0;
        let t = env.reward_terms();
        assert!(
            (t[2] - expected).abs() < 1e-6 && power > 0.0,
            "{t:?} vs {expected}"
        );
    }
}

/// Invariant: moving the whole ant forward at speed v gives a progress of (21/22)·v·dt/0.0165
/// = (21/22)·v per step (the floor's origin is the 22nd averaged position), backwards its
/// negative, sideways about 0.
#[test]
fn progress_at_known_speed() {
    for (v, expected) in [
        (Vector::new(1.5, 0.0, 0.0), 1.5 * 21.0 / 22.0),
        (Vector::new(-2.0, 0.0, 0.0), -2.0 * 21.0 / 22.0),
        (Vector::new(0.0, 1.0, 0.0), 0.0),
    ] {
        let (mut env, mut obs) = env_at(standing_q());
        let torso = Pose::from_translation(Vector::new(0.0, 0.0, 2.0));
        set_and_observe(
            &mut env,
            torso,
            [v, Vector::ZERO],
            standing_q(),
            [0.0; ACT_DIM],
            &mut obs,
        );
        env.step(&[0.0; ACT_DIM], &mut obs);
        let progress = env.reward_terms()[1];
        // The drag slows the ant by k·(1 + |v|) per second: under 0.2% in one step.
        assert!(
            (progress - expected).abs() < 0.005 * v.length() + 1e-3,
            "v {v:?}: {progress} vs {expected}"
        );
    }
}

/// Invariant: the joints-at-limit term is −0.1 per joint with |scaled q| > 0.99: a hip at its
/// limit counts, joints inside their ranges do not.
#[test]
fn joints_at_limit_term() {
    let mut q = [
        0.0,
        65.0 * DEG,
        0.2,
        -65.0 * DEG,
        -0.3,
        -65.0 * DEG,
        0.0,
        65.0 * DEG,
    ];
    let (mut env, mut obs) = env_at(q);
    env.step(&[0.0; ACT_DIM], &mut obs);
    assert_eq!(env.reward_terms()[3], 0.0);
    q[0] = HIP_LIMIT;
    q[6] = -HIP_LIMIT * 0.995;
    let (mut env, mut obs) = env_at(q);
    env.step(&[0.0; ACT_DIM], &mut obs);
    assert!(
        obs[8].abs() > 0.99 && obs[8 + 2 * 6].abs() > 0.99,
        "{obs:?}"
    );
    assert!(
        (env.reward_terms()[3] + 0.2).abs() < 1e-6,
        "{:?}",
        env.reward_terms()
    );
}

/// Invariant: zero action: the ant falls flat and the episode terminates (alive −1) when the
/// torso is at or below z = 0.26, at step 20 as in PyBullet, the torso resting at z ≈ 0.25.
#[test]
fn zero_action_collapses_and_terminates() {
    let mut env = Ant::new();
    let mut obs = [0.0f32; OBS_DIM];
    for seed in 0..3 {
        env.reset(&mut Rng::new(seed), &mut obs);
        let mut steps = 0;
        loop {
            let r = env.step(&[0.0; ACT_DIM], &mut obs);
            steps += 1;
            let z = env.torso_pose().translation.z;
            assert_eq!(r.terminated, z <= ALIVE_Z, "step {steps}: z {z}");
            assert_eq!(env.reward_terms()[0], if r.terminated { -1.0 } else { 1.0 });
            if r.terminated {
                assert!((z - 0.25).abs() < 0.005, "z {z}");
                break;
            }
            assert!(steps < 40, "no termination");
        }
        assert!((19..=21).contains(&steps), "terminated at {steps}");
    }
}

/// Invariant: an episode that stays alive is truncated exactly at step 1000 (not before, not
/// terminated).
#[test]
fn truncation_at_1000_steps() {
    let (mut env, mut obs) = env_at(standing_q());
    // Half-power ankles pushing into their ranges: the ant stands.
    let a = [0.0, 0.5, 0.0, -0.5, 0.0, -0.5, 0.0, 0.5];
    for t in 1..=MAX_STEPS {
        let r = env.step(&a, &mut obs);
        assert!(!r.terminated, "fell at {t}");
        assert_eq!(r.truncated, t == MAX_STEPS, "step {t}");
    }
    assert_eq!(env.steps(), MAX_STEPS);
}
