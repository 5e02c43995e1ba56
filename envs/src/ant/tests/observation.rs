//! The observation: layout and scalings, x̄ and ȳ, Euler angles, the lagging foot contacts,
//! the reset distribution.

use super::*;

/// Invariant: obs = [z − 0.75, sin and cos of (heading to (1000, 0) − yaw), 0.3·(torso velocity
/// rotated by −yaw), roll, pitch, per joint (2(q − mid)/(hi − lo), 0.1·q̇), 4 contact flags],
/// every entry clipped to ±5; checked on a hand-built state with a known pose and velocity.
#[test]
fn observation_layout_and_scalings() {
    let (mut env, mut obs) = env_at([0.0; ACT_DIM]);
    let (roll, pitch, yaw): (Real, Real, Real) = (0.1, -0.2, 0.7);
    let rot = Rotation::from_rotation_z(yaw)
        * Rotation::from_rotation_y(pitch)
        * Rotation::from_rotation_x(roll);
    let torso = Pose::from_parts(Vector::new(3.0, -2.0, 1.4), rot);
    let v = Vector::new(1.0, 2.0, -0.5);
    let q: [Real; ACT_DIM] = [
        0.3,
        60.0 * DEG,
        -0.5,
        -40.0 * DEG,
        0.1,
        -95.0 * DEG,
        -0.69,
        100.0 * DEG,
    ];
    let qd: [Real; ACT_DIM] = [1.0, -2.0, 3.0, -4.0, 0.5, -0.25, 70.0, -80.0];
    set_and_observe(
        &mut env,
        torso,
        [v, Vector::new(0.1, 0.2, 0.3)],
        q,
        qd,
        &mut obs,
    );
    let s = env.sim.state();

    assert!((obs[0] - (1.4 - 0.75)).abs() < 1e-6, "{}", obs[0]);
    let heading = (-s.mean_xy[1]).atan2(1000.0 - s.mean_xy[0]) as Real - yaw;
    assert!((obs[1] - heading.sin()).abs() < 1e-5 && (obs[2] - heading.cos()).abs() < 1e-5);
    // x̄, ȳ: the 21 parts of an ant whose origin is at (3, −2), plus the floor's (0, 0): near
    // 21/22 of the torso's position.
    assert!(
        (s.mean_xy[0] - 3.0 * 21.0 / 22.0).abs() < 0.1
            && (s.mean_xy[1] + 2.0 * 21.0 / 22.0).abs() < 0.1
    );
    let (c, sn) = (yaw.cos(), yaw.sin());
    let expected_v = [
        0.3 * (c * v.x + sn * v.y),
        0.3 * (-sn * v.x + c * v.y),
        0.3 * v.z,
    ];
    for k in 0..3 {
        assert!((obs[3 + k] - expected_v[k]).abs() < 1e-5, "{k}: {obs:?}");
    }
    assert!(
        (obs[6] - roll).abs() < 1e-5 && (obs[7] - pitch).abs() < 1e-5,
        "{obs:?}"
    );
    for j in 0..ACT_DIM {
        let [lo, hi] = joint_range(j);
        let scaled = 2.0 * (q[j] - 0.5 * (lo + hi)) / (hi - lo);
        assert!((obs[8 + 2 * j] - scaled).abs() < 1e-5, "joint {j} position");
        let speed = (0.1 * qd[j]).clamp(-5.0, 5.0);
        assert!(
            (obs[9 + 2 * j] - speed).abs() < 1e-4,
            "joint {j} speed {}",
            obs[9 + 2 * j]
        );
    }
    // 0.1·70 and 0.1·(−80) are clipped.
    assert_eq!((obs[21], obs[23]), (5.0, -5.0));
    assert_eq!(&obs[24..28], &[0.0; 4]);

    // A fast torso: 0.3·30 m/s is clipped to 5; everything stays in [−5, 5].
    set_and_observe(
        &mut env,
        torso,
        [Vector::new(-30.0, 0.0, 40.0), Vector::ZERO],
        q,
        qd,
        &mut obs,
    );
    assert_eq!((obs[5], obs[3].abs().max(obs[4].abs()) <= 5.0), (5.0, true));
    assert!(obs.iter().all(|o| o.is_finite() && o.abs() <= 5.0));
}

/// Invariant: x̄, ȳ are PyBullet's: the mean of the torso, each upper segment's and thigh's
/// and foot's COM, the hip and ankle positions and the floor's origin (PyBullet 3.2.7 for
/// these joint angles, torso at the reset pose: x̄ = −0.0080684, ȳ = 0.0202947). This also
/// checks the joints' axes and senses of rotation.
#[test]
fn mean_position_matches_pybullet() {
    let (env, _) = env_at([0.3, 1.0, -0.5, -0.7, 0.1, -1.6, -0.6, 1.7]);
    let [x, y] = env.sim.state().mean_xy;
    assert!(
        (x + 0.008_068_4).abs() < 1e-6 && (y - 0.020_294_7).abs() < 1e-6,
        "{x} {y}"
    );
}

/// Invariant: Bullet's Euler angles: R = Rz(yaw)·Ry(pitch)·Rx(roll) gives back
/// (roll, pitch, yaw).
#[test]
fn euler_angles_round_trip() {
    for (roll, pitch, yaw) in [(0.3, 0.2, -2.5), (-1.2, -0.9, 0.4), (2.9, 1.3, 3.0)] {
        let r = Rotation::from_rotation_z(yaw)
            * Rotation::from_rotation_y(pitch)
            * Rotation::from_rotation_x(roll);
        let [a, b, c] = euler_from_quaternion(r);
        assert!(
            (a - roll).abs() < 1e-4 && (b - pitch).abs() < 1e-4 && (c - yaw).abs() < 1e-4,
            "{a} {b} {c}"
        );
    }
}

/// Invariant: the foot contact flags of an observation are those after the previous step
/// (PyBullet computes them after the observation); 0 right after reset.
#[test]
fn foot_contacts_lag_one_step() {
    let (mut env, mut obs) = env_at(standing_q());
    assert_eq!(&obs[24..28], &[0.0; 4]);
    let mut previous = [0.0f32; 4];
    let mut touched = false;
    for _ in 0..40 {
        env.step(&[0.0; ACT_DIM], &mut obs);
        assert_eq!(&obs[24..28], &previous);
        previous = env.sim.foot_contacts();
        touched |= previous.iter().all(|&c| c == 1.0);
    }
    assert!(touched, "the ant lands on its four feet");
}

/// Invariant: reset puts the torso at (0, 0, 0.75), upright and still, every joint at
/// U(−0.1, 0.1) rad (absolute) and still, contacts 0: obs [0, ~0, ~1, 0 × 5, joints, 0 × 4].
#[test]
fn reset_distribution() {
    let mut env = Ant::new();
    let mut obs = [9.0f32; OBS_DIM];
    let mut rng = Rng::new(21);
    let (mut lo, mut hi, mut sum, mut n) = (Real::MAX, Real::MIN, 0.0, 0.0);
    for _ in 0..200 {
        env.reset(&mut rng, &mut obs);
        assert_eq!(env.steps(), 0);
        let pose = env.torso_pose();
        assert!((pose.translation - Vector::new(0.0, 0.0, INITIAL_Z)).length() < 1e-6);
        assert!(pose.rotation.angle_between(Rotation::IDENTITY) < 1e-6);
        assert_eq!(obs[0], 0.0);
        assert!(
            obs[1].abs() < 1e-4 && (obs[2] - 1.0).abs() < 1e-6,
            "{obs:?}"
        );
        assert_eq!(&obs[3..8], &[0.0; 5]);
        assert_eq!(&obs[24..28], &[0.0; 4]);
        let q = env.joint_positions();
        for j in 0..ACT_DIM {
            assert!(q[j].abs() <= 0.1, "{q:?}");
            assert_eq!(obs[8 + 2 * j], scaled_position(j, q[j]));
            assert_eq!(obs[9 + 2 * j], 0.0);
            lo = lo.min(q[j]);
            hi = hi.max(q[j]);
            sum += q[j];
            n += 1.0;
        }
        // Every ankle starts 30°–40° outside its range.
        for l in 0..4 {
            let out = penetration(2 * l + 1, q[2 * l + 1]) / DEG;
            assert!((24.0..=36.0).contains(&out), "ankle {l}: {out}° out");
        }
    }
    assert!(
        lo < -0.098 && hi > 0.098 && (sum / n).abs() < 0.01,
        "{lo} {hi} {}",
        sum / n
    );
}
