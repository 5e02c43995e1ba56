//! The actor's stages (simulator, actor loop, forward, snapshot), measured by `actor bench` in
//! an actor process, as a run uses them.

use super::*;

/// What `actor bench` measures: the study preset's initial policy, T of a study run.
pub(super) fn actor_bench_spec(config: &ValidConfig, sizes: &Sizes) -> ActorBenchSpec {
    let ppo = config.ppo();
    ActorBenchSpec {
        seed: SEED,
        steps_per_actor: config.derived().steps_per_actor,
        envs_per_actor: ENVS_PER_ACTOR.to_vec(),
        simulator_budget_s: sizes.simulator_budget_s,
        actor_budget_s: sizes.actor_budget_s,
        snapshot_steps: sizes.snapshot_steps,
        policy: PolicySpec {
            hidden_sizes: ppo.hidden_sizes.clone(),
            tanh_mean: ppo.tanh_mean,
            activation: ppo.activation,
            state_dependent_noise: ppo.state_dependent_noise,
            sde_sample_freq: ppo.sde_sample_freq,
            ortho_init: ppo.ortho_init,
            init_log_std: config.derived().init_log_std,
            normalize_obs: ppo.normalize_obs,
            norm_eps: ppo.norm_eps,
            obs_clip: ppo.obs_clip,
        },
    }
}

/// Runs `actor bench` (one actor process, as a run starts it) and reads its JSON report.
pub(super) fn actor_bench(
    actor_binary: &Path,
    spec: &ActorBenchSpec,
) -> Result<ActorBenchReport, BenchError> {
    let spec = serde_json::to_string(spec).map_err(|e| BenchError::ActorBench(e.to_string()))?;
    let output = std::process::Command::new(actor_binary)
        .args(protocol::ActorBenchArgs { spec }.to_args())
        .stdin(std::process::Stdio::null())
        .output()
        .map_err(|source| BenchError::Io {
            what: format!("cannot run {}", actor_binary.display()),
            source,
        })?;
    if !output.status.success() {
        return Err(BenchError::ActorBench(format!(
            "{} ({})",
            String::from_utf8_lossy(&output.stderr).trim(),
            output.status
        )));
    }
    serde_json::from_slice(&output.stdout)
        .map_err(|e| BenchError::ActorBench(format!("unreadable report: {e}")))
}
