//! One PPO update at the study preset on a synthetic batch: the fused update on one and two
//! threads, the candle reference on one thread and on its pool.

use super::*;

/// `rows` samples as a first iteration would have them: normal observations, actions drawn
/// from `model` (so the ratio starts at 1), its log-probs and values, normal advantages.
pub(super) fn synthetic_batch(
    model: &ActorCritic,
    layout: &ParamLayout,
    rows: usize,
    rng: &mut Rng,
) -> Result<TrainingBatch, BenchError> {
    let obs: Vec<f32> = (0..rows * layout.obs_dim)
        .map(|_| rng.normal() as f32)
        .collect();
    let input = Tensor::from_slice(&obs, (rows, layout.obs_dim), &Device::Cpu)?;
    let means = model.mean(&input)?.to_vec2::<f32>()?;
    let old_values = model.value(&input)?.to_vec1::<f32>()?;
    let log_std = model.log_std.to_vec1::<f32>()?;
    let mut actions = Vec::with_capacity(rows * layout.act_dim);
    let mut old_log_probs = Vec::with_capacity(rows);
    for mean in &means {
        let action: Vec<f32> = mean
            .iter()
            .zip(&log_std)
            .map(|(m, ls)| m + ls.exp() * rng.normal() as f32)
            .collect();
        old_log_probs.push(gaussian_log_prob(mean, &log_std, &action));
        actions.extend(action);
    }
    let advantages: Vec<f32> = (0..rows).map(|_| rng.normal() as f32).collect();
    let returns = old_values
        .iter()
        .zip(&advantages)
        .map(|(v, a)| v + a)
        .collect();
    Ok(TrainingBatch {
        obs,
        actions,
        old_log_probs,
        old_values,
        advantages,
        returns,
        rows,
    })
}

/// Median seconds of `updates` PPO updates with `backend` on one synthetic batch of N·T rows of
/// `config`'s environment; candle's thread count is whatever `RAYON_NUM_THREADS` says now, the
/// fused update's is `fused_threads`.
pub(super) fn update_seconds(
    config: &ValidConfig,
    backend: UpdateBackend,
    fused_threads: usize,
    updates: usize,
) -> Result<f64, BenchError> {
    let ppo = config.ppo();
    let layout = config.param_layout();
    let mut rng = Rng::new(SEED);
    let mut learner = learner::train::state::fresh_learner(config, &layout, &mut rng)?;
    let model = learner.model(ppo.tanh_mean)?;
    let batch = synthetic_batch(&model, &layout, config.derived().batch_size, &mut rng)?;
    let settings = learner::ppo::update::UpdateSettings::from_config(config);
    let mut times = Vec::with_capacity(updates);
    for _ in 0..updates.max(1) {
        let start = Instant::now();
        match backend {
            UpdateBackend::Candle => {
                learner.update(&batch, &settings, ppo.learning_rate, &mut rng)?
            }
            UpdateBackend::Fused => learner.update_fused_on(
                &batch,
                &settings,
                ppo.learning_rate,
                &mut rng,
                fused_threads,
            )?,
        };
        times.push(start.elapsed().as_secs_f64());
    }
    Ok(median(times))
}
