//! Ignored reports behind the NOTEs: the reference numbers compared with PyBullet, and speed.

use super::*;

/// Diagnostics of random-action episodes, as /tmp/ref7.py prints them for PyBullet.
fn diagnostics(config: AntConfig, episodes: u64, seed: u64) {
    let mut env = Ant::with_config(config);
    let mut obs = [0.0f32; OBS_DIM];
    let (mut z, mut hip_s, mut hip_lim, mut ank_s, mut ank_lim, mut qd_h, mut qd_a, mut c) = (
        0.0f64,
        [0.0f64; 4],
        [0.0f64; 4],
        [0.0f64; 4],
        [0.0f64; 4],
        0.0f64,
        0.0f64,
        [0.0f64; 4],
    );
    let mut zs = vec![];
    let mut terms = [0.0f64; 5];
    let mut lens = vec![];
    let mut ret = 0.0;
    let mut n = 0.0;
    for ep in 0..episodes {
        let mut rng = Rng::new(seed + ep);
        env.reset(&mut rng, &mut obs);
        for t in 0..MAX_STEPS {
            let a: [f32; ACT_DIM] = std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32);
            let r = env.step(&a, &mut obs);
            ret += r.reward as f64;
            n += 1.0;
            let zz = env.torso_pose().translation.z as f64;
            z += zz;
            zs.push(zz);
            for l in 0..4 {
                let h = obs[8 + 4 * l] as f64;
                let k = obs[10 + 4 * l] as f64;
                hip_s[l] += h.abs();
                hip_lim[l] += (h.abs() > 0.99) as u8 as f64;
                ank_s[l] += k;
                ank_lim[l] += (k.abs() > 0.99) as u8 as f64;
                qd_h += 10.0 * (obs[9 + 4 * l] as f64).abs() / 4.0;
                qd_a += 10.0 * (obs[11 + 4 * l] as f64).abs() / 4.0;
                c[l] += obs[24 + l] as f64;
            }
            for (tt, x) in terms.iter_mut().zip(env.reward_terms()) {
                *tt += x as f64;
            }
            if r.terminated || r.truncated {
                lens.push(t + 1);
                break;
            }
        }
    }
    zs.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let pct = |p: f64| zs[((zs.len() - 1) as f64 * p) as usize];
    let full = lens.iter().filter(|&&l| l == 1000).count() as f64 / episodes as f64;
    println!("{config:?}");
    println!(
        "  ret {:.1} full {full:.2} lens {lens:?}",
        ret / episodes as f64
    );
    println!("  terms {:?}", terms.map(|t| (t / n * 1e4).round() / 1e4));
    println!(
        "  z mean {:.3} p10 {:.3} p50 {:.3} p90 {:.3}",
        z / n,
        pct(0.1),
        pct(0.5),
        pct(0.9)
    );
    println!(
        "  hip |scaled| {:?} frac>0.99 {:?}",
        hip_s.map(|x| (x / n * 1e3).round() / 1e3),
        hip_lim.map(|x| (x / n * 1e3).round() / 1e3)
    );
    println!(
        "  ankle scaled {:?} frac>0.99 {:?}",
        ank_s.map(|x| (x / n * 1e3).round() / 1e3),
        ank_lim.map(|x| (x / n * 1e3).round() / 1e3)
    );
    println!(
        "  |qd| hip {:.3} ankle {:.3} contact {:?}",
        qd_h / n,
        qd_a / n,
        c.map(|x| (x / n * 1e3).round() / 1e3)
    );
}

/// The simulator settings of the report tests: the default, or `PGS`, `STAB`, `WARM`, `EXPLICIT`, `THRESHOLD` from the
/// environment (to rerun the NOTE's comparisons).
fn config_from_env() -> AntConfig {
    let var = |k: &str, d: f64| std::env::var(k).map_or(d, |s| s.parse().unwrap());
    let base = AntConfig::default();
    AntConfig {
        pgs_iterations: var("PGS", base.pgs_iterations as f64) as usize,
        stabilization_iterations: var("STAB", base.stabilization_iterations as f64) as usize,
        warmstart: var("WARM", base.warmstart as f64) as Real,
        explicit_velocity_terms: var("EXPLICIT", 1.0) != 0.0,
        contact_threshold: var("THRESHOLD", base.contact_threshold as f64) as Real,
    }
}

/// Report, not an invariant: the numbers compared with PyBullet in the notes
/// (`cargo test --release -p envs ant::tests::reports::print_reference_numbers -- --ignored
/// --nocapture`; `EPISODES=100` for the random-action statistics, `PGS`/`STAB`/`WARM` for
/// other solver settings).
#[test]
#[ignore]
fn print_reference_numbers() {
    let config = config_from_env();
    let mut env = Ant::with_config(config);
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(&mut Rng::new(0), &mut obs);
    let mut steps = 0;
    loop {
        steps += 1;
        let r = env.step(&[0.0; ACT_DIM], &mut obs);
        if steps == 1 {
            println!("zero action: first-step terms {:?}", env.reward_terms());
        }
        if r.terminated {
            println!(
                "zero action: terminated at {steps}, z {:.4}",
                env.torso_pose().translation.z
            );
            break;
        }
    }
    let r = 60.0 * DEG;
    for j in [1, 0] {
        reset_to(&mut env, [0.0, r, 0.0, -r, 0.0, -r, 0.0, r], &mut obs);
        let mut a = [0.0f32; ACT_DIM];
        a[j] = 1.0;
        env.step(&a, &mut obs);
        println!("air push on joint {j}: q̇ {:?}", env.sim.state().qd);
    }
    let r = 22.0 * DEG;
    reset_to(&mut env, [0.03, r, -0.02, -r, 0.01, -r, -0.04, r], &mut obs);
    for t in 1..=150 {
        if env.step(&[0.0; ACT_DIM], &mut obs).terminated {
            println!(
                "ankles stuck at 22°: terminated at {t}, q {:?}",
                env.joint_positions().map(|q| q / DEG)
            );
            break;
        }
    }
    let episodes = std::env::var("EPISODES").map_or(20, |s| s.parse().unwrap());
    diagnostics(config, episodes, 1000);
}

/// Timing, not an invariant: `cargo test --release -p envs ant::tests::reports::steps_per_second
/// -- --ignored --nocapture` prints env steps per second with uniform random actions (the
/// simulator settings from the environment, see `config_from_env`).
#[test]
#[ignore]
fn steps_per_second() {
    let mut env = Ant::with_config(config_from_env());
    let mut rng = Rng::new(1);
    let mut obs = [0.0f32; OBS_DIM];
    env.reset(&mut rng, &mut obs);
    let n = std::env::var("STEPS").map_or(20_000, |s| s.parse().unwrap());
    let start = std::time::Instant::now();
    let mut resets = 0;
    for _ in 0..n {
        let a: [f32; ACT_DIM] = std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32);
        let r = env.step(&a, &mut obs);
        if r.terminated || r.truncated {
            env.reset(&mut rng, &mut obs);
            resets += 1;
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "ant: {:.0} env steps/s ({n} steps, {resets} resets)",
        n as f64 / secs
    );
}
