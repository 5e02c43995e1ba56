//! Determinism: same seed, same trajectory; the pinned trajectory hash; non-finite states and
//! actions; `make`.

use super::*;

/// Invariant: the same seed gives the same trajectory, bit for bit, whether the env is fresh
/// or was used before; another seed gives another one.
#[test]
fn same_seed_same_trajectory() {
    let episode = |env: &mut Ant, seed: u64| {
        let mut rng = Rng::new(seed);
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(&mut rng, &mut obs);
        let mut traj = vec![(obs, 0.0f32)];
        for _ in 0..300 {
            let r = env.step(&random_action(&mut rng), &mut obs);
            traj.push((obs, r.reward));
        }
        traj
    };
    let fresh = episode(&mut Ant::new(), 42);
    let mut used = Ant::new();
    episode(&mut used, 7);
    let mut obs = [0.0f32; OBS_DIM];
    for t in 0..100 {
        used.step(&bang_bang(t), &mut obs); // ends on the floor, feet in contact
    }
    assert_eq!(episode(&mut used, 42), fresh);
    assert_ne!(episode(&mut used, 43), fresh);
}

/// Invariant: `reset_with_joints` is `reset` with the joint draw given: the joint angles read
/// back exactly, and the episode equals, bit for bit, the one a seed whose draws are those
/// angles gives; other angles give another episode.
#[test]
fn reset_with_joints_is_reset_with_given_draws() {
    let mut rng = Rng::new(42);
    let mut q = [0.0; ACT_DIM];
    for qj in &mut q {
        *qj = rng.uniform_range(-0.1, 0.1) as Real;
    }
    let episode = |env: &mut Ant, start: &dyn Fn(&mut Ant, &mut [f32])| {
        let mut obs = [0.0f32; OBS_DIM];
        start(env, &mut obs);
        let mut traj = vec![(obs, 0.0f32)];
        for t in 0..200 {
            let r = env.step(&bang_bang(t), &mut obs);
            traj.push((obs, r.reward));
        }
        traj
    };
    let seeded = episode(&mut Ant::new(), &|env, obs| {
        env.reset(&mut Rng::new(42), obs)
    });
    let mut env = Ant::new();
    let forced = episode(&mut env, &|env, obs| {
        env.reset_with_joints(&q, obs);
        assert_eq!(env.joint_positions(), q);
        assert_eq!(env.steps(), 0);
    });
    assert_eq!(forced, seeded);
    let mut other = q;
    other[1] += 0.01;
    let moved = episode(&mut env, &|env, obs| env.reset_with_joints(&other, obs));
    assert_ne!(moved, seeded);
}

/// FNV-1a (64-bit) over 32-bit words: a fingerprint of a trajectory's exact floats.
struct Fnv(u64);

impl Fnv {
    fn word(&mut self, w: u32) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn floats(&mut self, xs: &[f32]) {
        for x in xs {
            self.word(x.to_bits());
        }
    }
}

/// Invariant: the physics is pinned bit for bit: from a fixed reset seed, 40 zero-action
/// steps (a fall, so the episode ends and resets) then a fixed pseudo-random action sequence
/// give exactly the observations, rewards, reward terms and end flags recorded when this
/// test was written (last re-recorded for the explicit velocity terms). A refactor that
/// changes any float operation changes the hash.
#[test]
fn trajectory_hash_is_pinned() {
    let mut env = Ant::new();
    let mut rng = Rng::new(2024);
    let mut obs = [0.0f32; OBS_DIM];
    let mut hash = Fnv(0xcbf2_9ce4_8422_2325);
    env.reset(&mut rng, &mut obs);
    hash.floats(&obs);
    // xorshift64, independent of the `rng` crate so only the env can move the hash.
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut ends = 0;
    for t in 0..300 {
        let a: [f32; ACT_DIM] = if t < 40 {
            [0.0; ACT_DIM]
        } else {
            std::array::from_fn(|_| uniform())
        };
        let r = env.step(&a, &mut obs);
        hash.floats(&obs);
        hash.floats(&[r.reward]);
        hash.floats(&env.reward_terms());
        hash.word(r.terminated as u32 | (r.truncated as u32) << 1 | (r.non_finite as u32) << 2);
        if r.terminated || r.truncated {
            ends += 1;
            env.reset(&mut rng, &mut obs);
            hash.floats(&obs);
        }
    }
    assert!(ends >= 1, "the zero-action start ends an episode");
    assert_eq!(
        hash.0, 0x75e2_efbb_ea86_26cc,
        "trajectory hash {:#018x}",
        hash.0
    );
}

/// Invariant: a non-finite state ends the episode as terminated with `non_finite`, never
/// panics nor emits NaN; the next reset rebuilds and starts a normal episode. A non-finite
/// action ends it the same way.
#[test]
fn non_finite_state_ends_episode() {
    let reference = |env: &mut Ant| {
        let mut rng = Rng::new(9);
        let mut obs = [0.0f32; OBS_DIM];
        env.reset(&mut rng, &mut obs);
        (0..50)
            .map(|_| {
                let r = env.step(&random_action(&mut rng), &mut obs);
                (obs, r.reward)
            })
            .collect::<Vec<_>>()
    };
    let expected = reference(&mut Ant::new());

    let mut env = Ant::new();
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(&mut Rng::new(1), &mut obs);
    for t in 0..30 {
        env.step(&bang_bang(t), &mut obs);
    }
    let mb = env
        .sim
        .world
        .multibody_joints
        .get_multibody_mut(env.sim.multibody)
        .unwrap();
    mb.generalized_velocity_mut()[7] = f32::NAN;
    let r = env.step(&[0.0; ACT_DIM], &mut obs);
    assert!(r.terminated && r.non_finite && !r.truncated, "{r:?}");
    assert!(obs.iter().all(|o| o.is_finite()), "{obs:?}");
    let r = env.step(&[0.0; ACT_DIM], &mut obs);
    assert!(r.terminated && r.non_finite && obs.iter().all(|o| o.is_finite()));
    assert_eq!(reference(&mut env), expected);

    for bad in [f32::NAN, f32::INFINITY] {
        let mut a = [0.0f32; ACT_DIM];
        a[3] = bad;
        let r = env.step(&a, &mut obs);
        assert!(r.terminated && r.non_finite, "{bad}: {r:?}");
        assert!(obs.iter().all(|o| o.is_finite()));
    }
    // The state was left intact by the bad actions: stepping on continues the episode.
    assert!(!env.step(&[0.0; ACT_DIM], &mut obs).non_finite);
}

/// Invariant: `make` builds this env with the right id and dimensions.
#[test]
fn make_builds_the_ant() {
    let mut env = crate::make(EnvId::Ant);
    assert_eq!(env.id(), EnvId::Ant);
    assert_eq!(
        (EnvId::Ant.obs_dim(), EnvId::Ant.act_dim()),
        (OBS_DIM, ACT_DIM)
    );
    let mut obs = vec![f32::NAN; EnvId::Ant.obs_dim()];
    env.reset(&mut Rng::new(0), &mut obs);
    let r = env.step(&[0.0; ACT_DIM], &mut obs);
    assert!(obs.iter().all(|o| o.is_finite()) && !r.terminated);
}
