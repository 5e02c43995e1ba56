//! Steps one environment under uniform random actions for `perf` to sample: where a simulator's
//! time goes, without the actor, the channels or the policy around it (docs/fidelity.md).
//!
//!     cargo build --release -p envs --example step_profile
//!     perf record -o /tmp/perf.data target/release/examples/step_profile half-cheetah 30000
//!     perf report -i /tmp/perf.data --no-children --sort symbol

use std::process::ExitCode;
use std::time::Instant;

use protocol::EnvId;
use rng::Rng;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(id), Some(steps)) = (
        args.first().and_then(|name| EnvId::from_name(name)),
        args.get(1).and_then(|n| n.parse::<u64>().ok()),
    ) else {
        let names: Vec<&str> = EnvId::ALL.iter().map(|env| env.name()).collect();
        eprintln!(
            "usage: step_profile ENV STEPS, ENV one of {}",
            names.join(", ")
        );
        return ExitCode::from(2);
    };
    let mut env = envs::make(id);
    let mut rng = Rng::new(1);
    let mut obs = vec![0.0f32; id.obs_dim()];
    let mut action = vec![0.0f32; id.act_dim()];
    env.reset(&mut rng, &mut obs);
    let started = Instant::now();
    for _ in 0..steps {
        for a in action.iter_mut() {
            *a = rng.uniform_range(-1.0, 1.0) as f32;
        }
        let result = env.step(&action, &mut obs);
        if result.terminated || result.truncated {
            env.reset(&mut rng, &mut obs);
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{}: {steps} steps in {seconds:.2} s, {:.0} steps/s (resets counted)",
        id.name(),
        steps as f64 / seconds
    );
    ExitCode::SUCCESS
}
