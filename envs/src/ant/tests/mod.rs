//! The Ant's tests, one file per topic, and the helpers they share. Tests marked `#[ignore]` are
//! measurements that print comparisons (run them with `-- --ignored --nocapture`).

mod determinism;
mod dynamics;
mod joint_types;
mod observation;
mod reports;
mod reward;

use super::spec::*;
use super::state::write_obs;
use super::*;
use crate::physics::erp_softness;
use crate::physics::World;

fn env_at(q: [Real; ACT_DIM]) -> (Ant, [f32; OBS_DIM]) {
    let mut env = Ant::new();
    let mut obs = [0.0f32; OBS_DIM];
    reset_to(&mut env, q, &mut obs);
    (env, obs)
}

/// Reset, then replace the reset's joint draw by `q` (zero velocities).
fn reset_to(env: &mut Ant, q: [Real; ACT_DIM], obs: &mut [f32]) {
    env.reset(&mut Rng::new(0), obs);
    set_and_observe(
        env,
        Pose::from_translation(Vector::new(0.0, 0.0, INITIAL_Z)),
        [Vector::ZERO; 2],
        q,
        [0.0; ACT_DIM],
        obs,
    );
}

/// Sets a hand-built state as the episode's current one (potential included) and writes its
/// observation.
fn set_and_observe(
    env: &mut Ant,
    torso: Pose,
    torso_vel: [Vector; 2],
    q: [Real; ACT_DIM],
    qd: [Real; ACT_DIM],
    obs: &mut [f32],
) {
    env.sim.set_full_state(torso, torso_vel, &q, &qd);
    let s = env.sim.state();
    env.potential = s.potential();
    write_obs(&s, &env.feet_contact, obs);
}

fn random_action(rng: &mut Rng) -> [f32; ACT_DIM] {
    std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32)
}

fn bang_bang(t: usize) -> [f32; ACT_DIM] {
    std::array::from_fn(|j| {
        if ((t / 7) + j).is_multiple_of(2) {
            1.0
        } else {
            -1.0
        }
    })
}

/// Ankles just inside their ranges (31° into the range side), hips at 0: the ant lands on
/// its feet.
fn standing_q() -> [Real; ACT_DIM] {
    let r = 31.0 * DEG;
    [0.0, r, 0.0, -r, 0.0, -r, 0.0, r]
}

/// The largest outward excursion of any joint past its range (rad), where a joint that
/// started outside its range counts from its starting angle (one-sided limits: it may stay
/// there).
fn outward_excess(q0: &[Real; ACT_DIM], q: &[Real; ACT_DIM]) -> Real {
    (0..ACT_DIM)
        .map(|j| {
            let [lo, hi] = joint_range(j);
            (lo.min(q0[j]) - q[j]).max(q[j] - hi.max(q0[j]))
        })
        .fold(Real::MIN, Real::max)
}

/// Lowest point of any ant geom above the floor (negative: sunk into it).
fn lowest_point(world: &World, floor: ColliderHandle) -> Real {
    let mut lowest = Real::MAX;
    for (h, co) in world.colliders.iter() {
        if h == floor {
            continue;
        }
        let rb = &world.bodies[co.parent().unwrap()];
        let pose = rb.position() * co.position_wrt_parent().unwrap();
        let shape = co.shape();
        let z = if let Some(b) = shape.as_ball() {
            pose.translation.z - b.radius
        } else {
            let c = shape.as_capsule().unwrap();
            (pose * c.segment.a).z.min((pose * c.segment.b).z) - c.radius
        };
        lowest = lowest.min(z);
    }
    lowest
}
