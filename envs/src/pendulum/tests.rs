//! Tests of the swing-up pendulum: dynamics, observation, reward, limits and forced states.
use super::*;
use std::f32::consts::{FRAC_PI_2, PI};

/// The initial angle of the reference episode, recovered by fitting: with θ₀ = 3.1415 + 0.0275
/// an independent Bullet-style integration of the spec's cart-pole reproduces every reference
/// number at once (x after 1/10/20/30 pushes to 4 decimals, ẋ₁ = 0.1325, the rest at 1.0505,
/// the zero-action return −999.85 and the ~4 mm drift), so the reference was one seed with
/// u ≈ +0.0275 (θ₀ = 3.1415 exactly gives −1000.00 and rest 1.0546 instead).
const REFERENCE_THETA0: Real = THETA0 as Real + 0.0275;

fn env_at(theta: Real) -> PendulumSwingup {
    let mut env = PendulumSwingup::new();
    env.set_state(0.0, 0.0, theta, 0.0);
    env
}

fn pole_up_axis(env: &PendulumSwingup) -> Vector {
    let pole = env.multibody().link(POLE_LINK).unwrap().rigid_body_handle();
    *env.world.bodies[pole].rotation() * Vector::Z
}

fn cart_x(env: &PendulumSwingup) -> Real {
    env.world.bodies[env.cart].translation().x
}

fn run(env: &mut PendulumSwingup, actions: impl Iterator<Item = f32>) -> Vec<([f32; 5], f32)> {
    let mut obs = [0.0; 5];
    actions
        .map(|a| {
            let r = env.step(&[a], &mut obs);
            (obs, r.reward)
        })
        .collect()
}

/// Largest |θ − π| over the period (85 steps of 0.0165 s ≈ 1.40 s) following step `n`.
fn amplitude_after(thetas: &[Real], n: usize) -> Real {
    thetas[n..n + 85]
        .iter()
        .map(|t| (t - PI).abs())
        .fold(0.0, Real::max)
}

/// Invariant: obs = [x (m), ẋ (m/s), cos θ, sin θ, θ̇ (rad/s)] in raw SI units; x is the cart's
/// position, θ = 0 upright and positive θ tilts the tip towards +x (pole axis (sin θ, 0, cos θ)),
/// the velocities are the derivatives of the positions, and θ is unwrapped.
#[test]
fn observation_layout_and_units() {
    let mut env = PendulumSwingup::new();
    let mut obs = [9.0f32; 5];
    env.reset(&mut Rng::new(3), &mut obs);
    let (_, _, theta0, _) = env.joint_state();
    assert_eq!(obs, [0.0, 0.0, theta0.cos(), theta0.sin(), 0.0]);

    let mut prev = (0.0f32, theta0);
    for step in 0..25 {
        env.step(&[1.0], &mut obs);
        let (x, _, theta, _) = env.joint_state();
        assert!(
            (obs[0] - cart_x(&env)).abs() < 1e-6,
            "x is the cart position"
        );
        let up = pole_up_axis(&env);
        assert!(
            (obs[3] - up.x).abs() < 1e-5 && (obs[2] - up.z).abs() < 1e-5,
            "{up:?}"
        );
        assert!(up.y.abs() < 1e-6);
        // Semi-implicit Euler: q_{t+1} = q_t + dt·q̇_{t+1}.
        assert!((obs[1] - (x - prev.0) / DT).abs() < 1e-3, "step {step}: ẋ");
        assert!(
            (obs[4] - (theta - prev.1) / DT).abs() < 1e-3,
            "step {step}: θ̇"
        );
        prev = (x, theta);
    }
    // A push to +x moves the cart to +x and swings the hanging pole's tip back, towards −x:
    // θ grows past π, sin θ < 0.
    assert!(obs[0] > 0.5 && obs[1] > 0.0, "{obs:?}");
    assert!(prev.1 > PI && obs[3] < -0.5 && obs[4] > 0.0, "{obs:?}");

    // Spin the pole over the top several times: θ keeps growing past 2π, obs stays consistent.
    env.set_state(0.0, 0.0, PI, 25.0);
    let mut last = PI;
    for _ in 0..100 {
        env.step(&[0.0], &mut obs);
        let (_, _, theta, thetad) = env.joint_state();
        assert!(theta > last && thetad > 0.0, "θ unwrapped and increasing");
        let up = pole_up_axis(&env);
        assert!((obs[3] - up.x).abs() < 1e-4 && (obs[2] - up.z).abs() < 1e-4);
        last = theta;
    }
    assert!(last > 3.0 * PI, "θ = {last} was wrapped");
}

/// Invariant: the reward of a step is cos θ of the state after it (obs[2]).
#[test]
fn reward_is_cos_theta() {
    let mut env = PendulumSwingup::new();
    let mut rng = Rng::new(11);
    let mut obs = [0.0f32; 5];
    env.reset(&mut rng, &mut obs);
    for _ in 0..500 {
        let a = rng.uniform_range(-1.0, 1.0) as f32;
        let r = env.step(&[a], &mut obs);
        assert_eq!(r.reward, obs[2]);
        assert!((r.reward - pole_up_axis(&env).z).abs() < 1e-5);
    }
}

/// Invariant: an episode is truncated exactly at step 1000 and never terminated.
#[test]
fn truncates_exactly_at_step_1000_and_never_terminates() {
    let mut env = PendulumSwingup::new();
    let mut rng = Rng::new(5);
    let mut obs = [0.0f32; 5];
    for episode in 0..3 {
        env.reset(&mut rng, &mut obs);
        for t in 1..=MAX_STEPS {
            let a = match episode {
                0 => rng.uniform_range(-1.0, 1.0) as f32,
                1 => 1.0,
                _ => {
                    if (t / 40) % 2 == 0 {
                        1.0
                    } else {
                        -1.0
                    }
                }
            };
            let r = env.step(&[a], &mut obs);
            assert!(!r.terminated && !r.non_finite, "episode {episode} step {t}");
            assert_eq!(r.truncated, t == MAX_STEPS, "episode {episode} step {t}");
        }
    }
}

/// Invariant: reset puts x = ẋ = θ̇ = 0 and θ = 3.1415 + U(−0.1, 0.1), covering that range.
#[test]
fn reset_ranges_over_seeds() {
    let mut env = PendulumSwingup::new();
    let mut obs = [0.0f32; 5];
    let (mut lo, mut hi, mut sum) = (f32::MAX, f32::MIN, 0.0f64);
    let n = 2000;
    for seed in 0..n {
        env.reset(&mut Rng::new(seed), &mut obs);
        let (x, xd, theta, thetad) = env.joint_state();
        // Exactly 3.1415 + the first uniform draw of the seed's stream.
        let draw = Rng::new(seed).uniform_range(-0.1, 0.1);
        assert_eq!(theta, (THETA0 + draw) as Real, "seed {seed}");
        assert_eq!((x, xd, thetad), (0.0, 0.0, 0.0));
        assert_eq!((obs[0], obs[1], obs[4]), (0.0, 0.0, 0.0));
        assert_eq!((obs[2], obs[3]), (theta.cos(), theta.sin()));
        let u = theta - THETA0 as f32;
        assert!(
            (-0.1 - 1e-6..0.1 + 1e-6).contains(&u),
            "seed {seed}: u = {u}"
        );
        lo = lo.min(u);
        hi = hi.max(u);
        sum += u as f64;
        // Also step it once so the next reset starts from a moved state.
        env.step(&[1.0], &mut obs);
    }
    assert!(lo < -0.099 && hi > 0.099, "range [{lo}, {hi}]");
    assert!((sum / n as f64).abs() < 0.005);
}

/// Invariant: actions are clipped to [−1, 1] (a = 5 is a = 1, a = −3 is a = −1), and a
/// smaller action is not.
#[test]
fn actions_are_clipped() {
    let push = |a: f32| run(&mut env_at(REFERENCE_THETA0), std::iter::repeat_n(a, 200));
    assert_eq!(push(5.0), push(1.0));
    assert_eq!(push(-3.0), push(-1.0));
    assert_ne!(push(0.5), push(1.0));
}

/// Invariant: under a constant full push the cart follows the reference: x = 0.0022, 0.1181,
/// 0.4267, 0.8853 after 1, 10, 20, 30 steps and ẋ = 0.1325 after the first.
///
/// Tolerance 1e-3 m: the reference has 4 decimals and a fitted θ₀; we are within 5e-4. A 1%
/// force, mass or drag error moves x(30) by ~9e-3.
#[test]
fn constant_push_matches_reference() {
    let traj = run(&mut env_at(REFERENCE_THETA0), std::iter::repeat_n(1.0, 30));
    for (step, want) in [(1, 0.0022), (10, 0.1181), (20, 0.4267), (30, 0.8853)] {
        let x = traj[step - 1].0[0];
        assert!((x - want).abs() < 1e-3, "x after {step}: {x} vs {want}");
    }
    let xd = traj[0].0[1];
    assert!((xd - 0.1325).abs() < 5e-4, "ẋ after 1: {xd}");
}

/// Invariant: zero action for 1000 steps returns the reference −999.85, the cart drifting ~4 mm.
///
/// Tolerance 0.05 (we get −999.848): θ₀ = 3.1415 instead of the fitted angle gives −1000.00.
#[test]
fn zero_action_return_matches_reference() {
    let traj = run(
        &mut env_at(REFERENCE_THETA0),
        std::iter::repeat_n(0.0, 1000),
    );
    let ret: f64 = traj.iter().map(|(_, r)| *r as f64).sum();
    assert!((ret - -999.85).abs() < 0.05, "return {ret}");
    let drift = traj.last().unwrap().0[0].abs();
    assert!((0.003..0.005).contains(&drift), "drift {drift}");
}

/// Invariant: uniform random actions return about the reference −904 on average.
///
/// The reference is a 10-episode mean (episodes −951 … −834). Over 200 episodes we get
/// −927 ± 3 (sd 45), and an independent Bullet-style integration of the same model gives −926,
/// so −904 is 1.6 standard errors of a 10-episode mean above ours. A 20-episode mean has a
/// standard error of ~10; ±40 around −904 allows both sampling errors (~2.3σ) and still fails
/// for a missing drag or limit, a wrong force gain, or a pole that does not swing.
#[test]
fn random_action_mean_return_near_reference() {
    let mut env = PendulumSwingup::new();
    let mut obs = [0.0f32; 5];
    let episodes = 20;
    let mut total = 0.0f64;
    for seed in 0..episodes {
        let mut rng = Rng::new(1000 + seed);
        env.reset(&mut rng, &mut obs);
        for _ in 0..MAX_STEPS {
            let a = rng.uniform_range(-1.0, 1.0) as f32;
            total += env.step(&[a], &mut obs).reward as f64;
        }
    }
    let mean = total / episodes as f64;
    assert!((mean - -904.0).abs() < 40.0, "mean return {mean}");
}

/// Invariant: the limits are soft as in PyBullet: under a constant full push the cart comes
/// to rest at x = 1.0505 with zero velocity (a crossing deeper than 4 cm is never pushed back),
/// while a crossing shallower than 4 cm is pulled back to the limit; the same at −1.
#[test]
fn soft_limit_rest_position() {
    let traj = run(&mut env_at(REFERENCE_THETA0), std::iter::repeat_n(1.0, 100));
    for step in [50, 75, 100] {
        let [x, xd, ..] = traj[step - 1].0;
        assert!((x - 1.0505).abs() < 2e-3, "x after {step}: {x}");
        assert!(xd.abs() < 1e-4, "ẋ after {step}: {xd}");
    }
    // From θ₀ = 3.0915 the cart crosses slower (1.7 cm deep): pulled back to 1.
    let traj = run(
        &mut env_at(THETA0 as Real - 0.05),
        std::iter::repeat_n(1.0, 100),
    );
    let x = traj[99].0[0];
    assert!(
        (x - 1.0).abs() < 1e-3 && traj.iter().all(|(o, _)| o[0] < 1.04),
        "x {x}"
    );
    // The lower limit.
    let traj = run(
        &mut env_at(REFERENCE_THETA0),
        std::iter::repeat_n(-1.0, 100),
    );
    let [x, xd, ..] = traj[99].0;
    assert!(
        (-1.07..=-0.999).contains(&x) && xd.abs() < 1e-4,
        "x {x}, ẋ {xd}"
    );
}

/// Invariant: the velocity drag (k = 0.04 on both bodies) makes a free swing from θ = π/2,
/// cart held still, decay to amplitude 0.557 after 1000 steps and 0.200 after 2800.
///
/// Amplitude = largest |θ − π| in the period after the step (we get 0.5569 and 0.2001, as a
/// plain semi-implicit Euler integration of the same pendulum does). Tolerance 1%: the
/// reference has 3 decimals and does not say exactly where it samples; a 5% error in k moves
/// the amplitudes by −3.5% and −8%, and no drag leaves 1.57.
#[test]
fn free_swing_drag_decay() {
    let mut env = PendulumSwingup::build(true, PendulumTask::Swingup);
    env.set_state(0.0, 0.0, FRAC_PI_2, 0.0);
    let mut obs = [0.0f32; 5];
    let mut thetas = vec![];
    for _ in 0..3000 {
        let r = env.step(&[0.0], &mut obs);
        assert!(!r.non_finite);
        assert_eq!(cart_x(&env), 0.0, "the cart is held");
        thetas.push(env.joint_state().2);
    }
    for (n, want) in [(1000, 0.557), (2800, 0.200)] {
        let amp = amplitude_after(&thetas, n);
        assert!(
            ((amp - want) / want).abs() < 0.01,
            "amplitude after {n}: {amp} vs {want}"
        );
    }
}

/// Invariant: the same seed gives the same trajectory, bit for bit, whether the env is fresh
/// or was used before; another seed gives another one.
#[test]
fn same_seed_same_trajectory() {
    let episode = |env: &mut PendulumSwingup, seed: u64| {
        let mut rng = Rng::new(seed);
        let mut obs = [0.0f32; 5];
        env.reset(&mut rng, &mut obs);
        let mut traj = vec![(obs, 0.0)];
        traj.extend(run(
            env,
            (0..400).map(|_| rng.uniform_range(-1.0, 1.0) as f32),
        ));
        traj
    };
    let fresh = episode(&mut PendulumSwingup::new(), 42);
    let mut used = PendulumSwingup::new();
    episode(&mut used, 7);
    run(&mut used, std::iter::repeat_n(1.0, 80)); // leaves it at the limit, moving
    assert_eq!(episode(&mut used, 42), fresh);
    assert_ne!(episode(&mut used, 43), fresh);
}

/// Invariant: a non-finite state ends the episode as terminated with `non_finite`, never
/// panics nor emits NaN; the next reset starts a normal episode again. A non-finite action
/// ends it the same way.
#[test]
fn non_finite_state_ends_episode() {
    let mut env = PendulumSwingup::new();
    let mut obs = [0.0f32; 5];
    let reference = {
        let mut fresh = PendulumSwingup::new();
        fresh.reset(&mut Rng::new(9), &mut obs);
        run(&mut fresh, std::iter::repeat_n(0.3, 50))
    };

    env.reset(&mut Rng::new(1), &mut obs);
    run(&mut env, std::iter::repeat_n(1.0, 10));
    env.world
        .multibody_joints
        .get_multibody_mut(env.multibody)
        .unwrap()
        .generalized_velocity_mut()[1] = f32::NAN;
    let r = env.step(&[0.0], &mut obs);
    assert!(r.terminated && r.non_finite && !r.truncated, "{r:?}");
    assert!(obs.iter().all(|o| o.is_finite()), "{obs:?}");
    let r = env.step(&[0.0], &mut obs);
    assert!(r.terminated && r.non_finite && obs.iter().all(|o| o.is_finite()));

    env.reset(&mut Rng::new(9), &mut obs);
    assert!(obs.iter().all(|o| o.is_finite()));
    assert_eq!(run(&mut env, std::iter::repeat_n(0.3, 50)), reference);

    for bad in [f32::NAN, f32::INFINITY] {
        let r = env.step(&[bad], &mut obs);
        assert!(r.terminated && r.non_finite, "{bad}: {r:?}");
        assert!(obs.iter().all(|o| o.is_finite()));
    }
}

/// Invariant: a forced state reads back exactly, and stepping from it is deterministic: two
/// fresh envs forced to the same state follow the same trajectory bit for bit; another
/// state gives another trajectory.
#[test]
fn forced_state_reads_back_and_steps_deterministically() {
    let state = (0.3, -0.7, 2.5, 1.25);
    let actions = || (0..300).map(|t| (t as f32 * 0.05).sin());
    let forced = |(x, xd, theta, thetad): (Real, Real, Real, Real)| {
        let mut env = PendulumSwingup::new();
        env.set_state(x, xd, theta, thetad);
        assert_eq!(env.joint_state(), (x, xd, theta, thetad));
        run(&mut env, actions())
    };
    let expected = forced(state);
    assert_eq!(forced(state), expected);
    assert_ne!(
        forced((state.0, state.1, state.2 + 0.01, state.3)),
        expected
    );
}

/// Invariant: `make` builds this env with the right id and dimensions.
#[test]
fn make_builds_the_pendulum() {
    let mut env = super::super::make(EnvId::PendulumSwingup);
    assert_eq!(env.id(), EnvId::PendulumSwingup);
    assert_eq!(EnvId::PendulumSwingup.obs_dim(), OBS_DIM);
    let mut obs = vec![f32::NAN; EnvId::PendulumSwingup.obs_dim()];
    env.reset(&mut Rng::new(0), &mut obs);
    let r = env.step(&[0.0; 1], &mut obs);
    assert!(obs.iter().all(|o| o.is_finite()) && !r.terminated);
}

/// Report, not an invariant: prints the numbers compared with the reference (run with
/// `-- --ignored --nocapture`).
#[test]
#[ignore]
fn print_reference_numbers() {
    let traj = run(&mut env_at(REFERENCE_THETA0), std::iter::repeat_n(1.0, 100));
    println!(
        "push x {:?} xd1 {} rest {:?}",
        [traj[0].0[0], traj[9].0[0], traj[19].0[0], traj[29].0[0]],
        traj[0].0[1],
        traj[99].0
    );
    let traj = run(
        &mut env_at(REFERENCE_THETA0),
        std::iter::repeat_n(0.0, 1000),
    );
    println!(
        "zero ret {} drift {}",
        traj.iter().map(|(_, r)| *r as f64).sum::<f64>(),
        traj[999].0[0]
    );
    let mut env = PendulumSwingup::build(true, PendulumTask::Swingup);
    env.set_state(0.0, 0.0, FRAC_PI_2, 0.0);
    let mut obs = [0.0f32; 5];
    let mut th = vec![];
    for _ in 0..3000 {
        env.step(&[0.0], &mut obs);
        th.push(env.joint_state().2);
    }
    println!(
        "amp {} {}",
        amplitude_after(&th, 1000),
        amplitude_after(&th, 2800)
    );
    let mut env = PendulumSwingup::new();
    let mut total = 0.0f64;
    let mut lo = 0.0f64;
    let mut hi = -2000.0f64;
    for seed in 0..20u64 {
        let mut rng = Rng::new(1000 + seed);
        env.reset(&mut rng, &mut obs);
        let mut ret = 0.0f64;
        for _ in 0..MAX_STEPS {
            let a = rng.uniform_range(-1.0, 1.0) as f32;
            ret += env.step(&[a], &mut obs).reward as f64;
        }
        total += ret;
        lo = lo.min(ret);
        hi = hi.max(ret);
    }
    println!("random mean {} [{lo}, {hi}]", total / 20.0);
}

/// Timing, not an invariant: `cargo test --release -p actor env::pendulum -- --ignored
/// --nocapture` prints env steps per second with uniform random actions.
#[test]
#[ignore]
fn steps_per_second() {
    let mut env = PendulumSwingup::new();
    let mut rng = Rng::new(1);
    let mut obs = [0.0f32; 5];
    env.reset(&mut rng, &mut obs);
    let n = 500_000;
    let start = std::time::Instant::now();
    for _ in 0..n {
        let a = rng.uniform_range(-1.0, 1.0) as f32;
        if env.step(&[a], &mut obs).truncated {
            env.reset(&mut rng, &mut obs);
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!("pendulum-swingup: {:.0} env steps/s", n as f64 / secs);
}

/// An independent model of the cart-pole as Bullet's `btMultiBody` steps it, in f64: Lagrangian
/// mass matrix and velocity terms, the spec's drag at each COM, explicit accelerations
/// `M·a = Q − c`, then the velocity and position updates, and the slider limit as a unilateral
/// velocity row built from the position at the start of the step (ERP 0.2 below the split
/// threshold, a pure stop beyond). Returns `(x, ẋ, θ, θ̇)` after each action.
fn bullet_reference(start: (f64, f64, f64, f64), actions: &[f32]) -> Vec<(f64, f64, f64, f64)> {
    let (mc, mp, iyy) = (CART_MASS as f64, POLE_MASS as f64, POLE_INERTIA[1] as f64);
    let (ca, cb) = (POLE_COM[0] as f64, POLE_COM[2] as f64);
    let (k, dt, g) = (0.04, DT as f64, GRAVITY as f64);
    let (mut x, mut xd, mut th, mut thd) = start;
    let mut out = Vec::with_capacity(actions.len());
    for &a in actions {
        let push = FORCE_GAIN as f64 * (a as f64).clamp(-1.0, 1.0);
        let (sin, cos) = th.sin_cos();
        // COM offset from the hinge (world x, z) and its derivative in θ.
        let (sx, sz) = (ca * cos + cb * sin, -ca * sin + cb * cos);
        let (jx, jz) = (sz, -sx);
        let m = [
            [mc + mp, mp * jx],
            [mp * jx, mp * (sx * sx + sz * sz) + iyy],
        ];
        let (vx, vz) = (xd + thd * jx, thd * jz);
        let speed = (vx * vx + vz * vz).sqrt();
        let (fx, fz) = (
            -mp * vx * (k + k * speed),
            -mp * vz * (k + k * speed) + mp * g,
        );
        let q_x = push - mc * xd * (k + k * xd.abs()) + fx + mp * thd * thd * sx;
        let q_th = fx * jx + fz * jz - iyy * thd * (k + k * thd.abs());
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let inv = [
            [m[1][1] / det, -m[0][1] / det],
            [-m[1][0] / det, m[0][0] / det],
        ];
        xd += dt * (inv[0][0] * q_x + inv[0][1] * q_th);
        thd += dt * (inv[1][0] * q_x + inv[1][1] * q_th);
        let penetration = x.abs() - X_LIMIT as f64;
        if penetration > 0.0 {
            let outward = x.signum();
            let erp = if penetration < 0.04 { 0.2 } else { 0.0 };
            let target = -outward * erp * penetration / dt;
            if outward * xd > outward * target {
                let impulse = (target - xd) / inv[0][0];
                xd += inv[0][0] * impulse;
                thd += inv[1][0] * impulse;
            }
        }
        x += dt * xd;
        th += dt * thd;
        out.push((x, xd, th, thd));
    }
    out
}

/// Largest |θ − θ_reference| over a run from `start` under `actions`.
fn max_theta_error(start: (Real, Real, Real, Real), actions: &[f32]) -> f64 {
    let mut env = PendulumSwingup::new();
    env.set_state(start.0, start.1, start.2, start.3);
    let (x, xd, th, thd) = start;
    let reference = bullet_reference((x as f64, xd as f64, th as f64, thd as f64), actions);
    let mut obs = [0.0f32; 5];
    let mut worst: f64 = 0.0;
    for (&a, r) in actions.iter().zip(&reference) {
        env.step(&[a], &mut obs);
        worst = worst.max((env.joint_state().2 as f64 - r.2).abs());
    }
    worst
}

/// Invariant: the swinging pole follows Bullet's explicit integration of the velocity terms,
/// not rapier's semi-implicit one: from hanging and from a swinging start, under a smooth push
/// that reaches the slider limit, θ stays within 2 mrad of the independent model over 400 steps
/// (rapier's own solve was 1.1 rad off from hanging, 1.3 from swinging; PyBullet itself is
/// within 1e-4 of this model, `docs/fidelity.md`).
#[test]
fn swinging_pole_integrates_velocity_terms_explicitly() {
    let sine: Vec<f32> = (0..400)
        .map(|t| 0.8 * (std::f32::consts::TAU * t as f32 / 60.0).sin())
        .collect();
    for start in [
        (0.0, 0.0, THETA0 as Real + 0.05, 0.0),
        (0.2, -0.5, 2.0, 1.5),
    ] {
        let error = max_theta_error(start, &sine);
        assert!(error < 2e-3, "from {start:?}: max |Δθ| {error} rad");
    }
    // Full pushes switching every 25 steps, into the limit: the limit rows too (3.2 rad off
    // with rapier's own solve; f32 rounding, amplified, leaves about 0.02).
    let bang_bang: Vec<f32> = (0..400)
        .map(|t| if (t / 25) % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    let error = max_theta_error((0.0, 0.0, THETA0 as Real + 0.05, 0.0), &bang_bang);
    assert!(error < 0.05, "bang-bang: max |Δθ| {error} rad");
}

/// Invariant: a forced state with velocity steps the same in a fresh env as in a used one (a
/// fresh rapier world used to skip the drag of its first step: its mass properties were only
/// computed during that step).
#[test]
fn forced_state_steps_the_same_in_a_fresh_and_a_used_env() {
    let state = (0.2, -0.5, 2.0, 1.5);
    let step_from = |warm: bool| {
        let mut env = PendulumSwingup::new();
        let mut obs = [0.0f32; 5];
        if warm {
            env.step(&[0.3], &mut obs);
        }
        env.set_state(state.0, state.1, state.2, state.3);
        env.step(&[0.0], &mut obs);
        env.joint_state()
    };
    assert_eq!(step_from(false), step_from(true));
}

/// Invariant: the balance task (`inverted-pendulum`) resets upright, θ = U(−0.1, 0.1) with
/// x = ẋ = θ̇ = 0, covering that range, and names itself.
#[test]
fn balance_resets_upright() {
    let mut env = PendulumSwingup::with_task(PendulumTask::Balance);
    assert_eq!(env.id(), EnvId::InvertedPendulum);
    let mut obs = [0.0f32; 5];
    let (mut lo, mut hi) = (f32::MAX, f32::MIN);
    for seed in 0..500 {
        env.reset(&mut Rng::new(seed), &mut obs);
        let (x, xd, theta, thetad) = env.joint_state();
        assert_eq!((x, xd, thetad), (0.0, 0.0, 0.0));
        assert!(theta.abs() <= 0.1, "seed {seed}: θ = {theta}");
        assert_eq!(obs, [0.0, 0.0, theta.cos(), theta.sin(), 0.0]);
        lo = lo.min(theta);
        hi = hi.max(theta);
    }
    assert!(lo < -0.09 && hi > 0.09, "θ ranged over [{lo}, {hi}]");
}

/// Invariant: the balance task pays 1 per step and ends with the first step whose |θ| exceeds
/// 0.2, not before; an unpushed pole falls within a few dozen steps.
#[test]
fn balance_ends_when_the_pole_leans_past_its_bound() {
    let mut env = PendulumSwingup::with_task(PendulumTask::Balance);
    let mut obs = [0.0f32; 5];
    for seed in 0..20 {
        env.reset(&mut Rng::new(seed), &mut obs);
        let mut steps = 0;
        loop {
            let r = env.step(&[0.0], &mut obs);
            steps += 1;
            let theta = env.joint_state().2;
            assert_eq!(r.reward, 1.0);
            assert_eq!(
                r.terminated,
                theta.abs() > 0.2,
                "seed {seed} step {steps}: θ {theta}"
            );
            if r.terminated {
                break;
            }
            assert!(steps < 200, "seed {seed}: still up after {steps} steps");
        }
        assert!(steps >= 5, "seed {seed}: fell after {steps} steps");
    }
}

/// Invariant: the two tasks share one physics: from the same forced state under the same
/// pushes, the balance pendulum moves exactly as the swing-up does.
#[test]
fn both_tasks_step_the_same_physics() {
    let mut swingup = PendulumSwingup::new();
    let mut balance = PendulumSwingup::with_task(PendulumTask::Balance);
    let (mut a, mut b) = ([0.0f32; 5], [0.0f32; 5]);
    swingup.set_state(0.1, 0.0, 0.05, 0.0);
    balance.set_state(0.1, 0.0, 0.05, 0.0);
    let mut rng = Rng::new(3);
    for _ in 0..15 {
        let push = rng.uniform_range(-1.0, 1.0) as f32;
        swingup.step(&[push], &mut a);
        balance.step(&[push], &mut b);
        assert_eq!(a, b);
    }
}
