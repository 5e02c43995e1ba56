//! Observation and reward normalization, as SB3's `VecNormalize` does it.
//!
//! The learner owns the statistics: it updates them from the raw observations and rewards the
//! actors publish and ships them with the weights. Actors and learner both normalize through
//! [`normalize_obs`], one f32 function, so the policy sees bit-identical inputs on both sides.

use serde::{Deserialize, Serialize};

/// Running per-dimension mean and population variance (SB3's `RunningMeanStd`), merged batch by
/// batch with the parallel (Chan et al.) update, in f64. The result does not depend on how the
/// samples are split into batches, up to rounding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    /// Samples seen, plus the initial pseudo-count.
    pub count: f64,
}

impl RunningMeanStd {
    /// SB3's prior: a pseudo-count this small of mean 0, variance 1, so the first batch
    /// dominates but a constant first batch does not give a zero variance.
    pub const INITIAL_COUNT: f64 = 1e-4;

    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: Self::INITIAL_COUNT,
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a batch of rows laid out row-major, `batch.len() / dim` rows of `dim` values.
    /// An empty batch changes nothing.
    ///
    /// # Panics
    /// If `batch.len()` is not a multiple of the dimension.
    pub fn update<T: Copy + Into<f64>>(&mut self, batch: &[T]) {
        let dim = self.dim();
        assert!(
            dim > 0 && batch.len().is_multiple_of(dim),
            "batch of {} values is not rows of {dim}",
            batch.len()
        );
        let rows = batch.len() / dim;
        if rows == 0 {
            return;
        }
        let mut batch_mean = vec![0.0f64; dim];
        for row in batch.chunks_exact(dim) {
            for (sum, &x) in batch_mean.iter_mut().zip(row) {
                *sum += x.into();
            }
        }
        for m in &mut batch_mean {
            *m /= rows as f64;
        }
        let mut batch_var = vec![0.0f64; dim];
        for row in batch.chunks_exact(dim) {
            for ((sum, &x), &m) in batch_var.iter_mut().zip(row).zip(&batch_mean) {
                *sum += (x.into() - m).powi(2);
            }
        }
        for v in &mut batch_var {
            *v /= rows as f64;
        }
        self.update_from_moments(&batch_mean, &batch_var, rows as f64);
    }

    /// Merges a batch given by its mean, population variance and size; this also merges
    /// another `RunningMeanStd`'s statistics (e.g. from several sources).
    ///
    /// # Panics
    /// If the moments' lengths differ from the dimension.
    pub fn update_from_moments(&mut self, batch_mean: &[f64], batch_var: &[f64], batch_count: f64) {
        assert_eq!(batch_mean.len(), self.dim(), "batch_mean length");
        assert_eq!(batch_var.len(), self.dim(), "batch_var length");
        let total = self.count + batch_count;
        for ((mean, var), (&b_mean, &b_var)) in self
            .mean
            .iter_mut()
            .zip(self.var.iter_mut())
            .zip(batch_mean.iter().zip(batch_var))
        {
            let delta = b_mean - *mean;
            let m2 = *var * self.count
                + b_var * batch_count
                + delta * delta * self.count * batch_count / total;
            *mean += delta * batch_count / total;
            *var = m2 / total;
        }
        self.count = total;
    }

    /// The mean as the f32 values [`normalize_obs`] takes (what is shipped to actors).
    pub fn mean_f32(&self) -> Vec<f32> {
        self.mean.iter().map(|&m| m as f32).collect()
    }

    /// The variance as the f32 values [`normalize_obs`] takes.
    pub fn var_f32(&self) -> Vec<f32> {
        self.var.iter().map(|&v| v as f32).collect()
    }
}

/// `out = clip((raw − mean) / sqrt(var + eps), −clip, clip)` element-wise, all in f32.
///
/// `raw` may hold several observations back to back (row-major, rows of `mean.len()`). Each
/// operation is a single correctly rounded IEEE op and Rust never fuses them, so every machine
/// computes the same bits from the same statistics. SB3 uses `eps = 1e-8`, `clip = 10`.
///
/// # Panics
/// If the lengths do not fit together.
pub fn normalize_obs(raw: &[f32], mean: &[f32], var: &[f32], eps: f32, clip: f32, out: &mut [f32]) {
    let dim = mean.len();
    assert_eq!(var.len(), dim, "var length");
    assert_eq!(out.len(), raw.len(), "out length");
    assert!(
        dim > 0 && raw.len().is_multiple_of(dim),
        "{} values are not rows of {dim}",
        raw.len()
    );
    for (raw_row, out_row) in raw.chunks_exact(dim).zip(out.chunks_exact_mut(dim)) {
        for (((o, &x), &m), &v) in out_row.iter_mut().zip(raw_row).zip(mean).zip(var) {
            *o = ((x - m) / (v + eps).sqrt()).max(-clip).min(clip);
        }
    }
}

/// VecNormalize's reward scaling over parallel streams (one per actor/environment): each stream
/// keeps a discounted return `ret ← ret·γ + r`; the returns of all streams at a step update one
/// [`RunningMeanStd`]; the reward is divided by that std, `clip(r / sqrt(var + eps), ±clip)`,
/// and the return restarts after a done (terminated or truncated).
///
/// Feeding the learner's batches step by step, `rewards[i]` = actor i's reward at time t,
/// reproduces VecNormalize with one env per actor. The rewards are only rescaled, never
/// re-centred, so their sign is kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    pub gamma: f64,
    pub eps: f64,
    pub clip: f64,
    /// Each stream's running discounted return.
    pub returns: Vec<f64>,
    /// Statistics of the discounted returns; only the variance is used.
    pub return_stats: RunningMeanStd,
}

impl RewardScaler {
    /// A scaler for `streams` parallel streams; SB3 uses `eps = 1e-8`, `clip = 10`.
    pub fn new(streams: usize, gamma: f64, eps: f64, clip: f64) -> Self {
        Self {
            gamma,
            eps,
            clip,
            returns: vec![0.0; streams],
            return_stats: RunningMeanStd::new(1),
        }
    }

    /// One time step of every stream: updates the returns and their statistics, writes the
    /// scaled rewards to `scaled` (using the statistics including this step, as SB3 does), then
    /// restarts the returns of the streams that are done.
    ///
    /// # Panics
    /// If the slices' lengths differ from the number of streams.
    pub fn step(&mut self, rewards: &[f32], dones: &[bool], scaled: &mut [f32]) {
        let streams = self.returns.len();
        assert_eq!(rewards.len(), streams, "rewards length");
        assert_eq!(dones.len(), streams, "dones length");
        assert_eq!(scaled.len(), streams, "scaled length");
        for (ret, &reward) in self.returns.iter_mut().zip(rewards) {
            *ret = *ret * self.gamma + f64::from(reward);
        }
        self.return_stats.update(&self.returns);
        for (out, &reward) in scaled.iter_mut().zip(rewards) {
            *out = self.scale(reward);
        }
        for (ret, &done) in self.returns.iter_mut().zip(dones) {
            if done {
                *ret = 0.0;
            }
        }
    }

    /// A reward scaled by the current statistics, without updating them.
    pub fn scale(&self, reward: f32) -> f32 {
        let std = (self.return_stats.var[0] + self.eps).sqrt();
        (f64::from(reward) / std).max(-self.clip).min(self.clip) as f32
    }
}

/// How observations are normalized for the policy (the learner's statistics of this version).
#[derive(Debug, Clone)]
pub struct ObsNormalization {
    pub enabled: bool,
    pub mean: Vec<f32>,
    pub var: Vec<f32>,
    pub eps: f32,
    pub clip: f32,
}

impl ObsNormalization {
    pub fn apply(&self, raw: &[f32], out: &mut [f32]) {
        if self.enabled {
            normalize_obs(raw, &self.mean, &self.var, self.eps, self.clip, out);
        } else {
            out.copy_from_slice(raw);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    fn golden() -> Value {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../learner/testdata/ppo_golden.json"
        );
        let text = std::fs::read_to_string(path).expect("read golden file");
        serde_json::from_str(&text).expect("parse golden file")
    }

    fn f64s(value: &Value) -> Vec<f64> {
        value
            .as_array()
            .expect("array")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect()
    }

    fn assert_close(actual: &[f64], expected: &[f64], tol: f64, what: &str) {
        assert_eq!(actual.len(), expected.len(), "{what}: length");
        for (i, (&a, &e)) in actual.iter().zip(expected).enumerate() {
            let err = (a - e).abs();
            assert!(
                err <= tol * e.abs().max(1.0),
                "{what}[{i}]: got {a}, expected {e} (error {err:e})"
            );
        }
    }

    /// Mean, variance and count after each golden batch match SB3's RunningMeanStd, and the
    /// observation normalized with the final statistics matches (in f32).
    #[test]
    fn normalize_running_mean_std_matches_golden() {
        let golden = golden();
        let block = &golden["running_mean_std"];
        let dim = block["dim"].as_u64().unwrap() as usize;
        let batches = block["batches"].as_array().unwrap();
        let rows = f64s(&block["batch_rows"]);
        let after = block["after_each_batch"].as_array().unwrap();
        assert_eq!(batches.len(), after.len());

        let mut stats = RunningMeanStd::new(dim);
        for (i, ((batch, rows), expected)) in batches.iter().zip(rows).zip(after).enumerate() {
            let batch: Vec<f32> = f64s(batch).into_iter().map(|x| x as f32).collect();
            assert_eq!(batch.len(), rows as usize * dim);
            stats.update(&batch);
            assert_close(
                &stats.mean,
                &f64s(&expected["mean"]),
                1e-6,
                &format!("mean {i}"),
            );
            assert_close(
                &stats.var,
                &f64s(&expected["var"]),
                1e-6,
                &format!("var {i}"),
            );
            let count = expected["count"].as_f64().unwrap();
            assert!((stats.count - count).abs() < 1e-9, "count {i}");
        }

        let raw: Vec<f32> = f64s(&block["obs"]).into_iter().map(|x| x as f32).collect();
        let mut normalized = vec![0.0f32; dim];
        normalize_obs(
            &raw,
            &stats.mean_f32(),
            &stats.var_f32(),
            1e-8,
            10.0,
            &mut normalized,
        );
        let normalized: Vec<f64> = normalized.into_iter().map(f64::from).collect();
        assert_close(
            &normalized,
            &f64s(&block["obs_normalized"]),
            1e-5,
            "obs_normalized",
        );
    }

    /// The statistics do not depend on how the same samples are split into batches, and
    /// merging a batch by its moments equals updating with its samples.
    #[test]
    fn normalize_batching_does_not_matter() {
        let dim = 3;
        let samples: Vec<f32> = (0..30).map(|i| ((i * 7) % 11) as f32 * 0.5 - 2.0).collect();
        let mut whole = RunningMeanStd::new(dim);
        whole.update(&samples);
        let mut pieces = RunningMeanStd::new(dim);
        for chunk in samples.chunks(2 * dim) {
            pieces.update(chunk);
        }

        let (head, tail) = samples.split_at(4 * dim);
        let tail_rows = (tail.len() / dim) as f64;
        let column = |d: usize| tail.iter().skip(d).step_by(dim).map(|&x| f64::from(x));
        let tail_mean: Vec<f64> = (0..dim)
            .map(|d| column(d).sum::<f64>() / tail_rows)
            .collect();
        let tail_var: Vec<f64> = (0..dim)
            .map(|d| column(d).map(|x| (x - tail_mean[d]).powi(2)).sum::<f64>() / tail_rows)
            .collect();
        let mut merged = RunningMeanStd::new(dim);
        merged.update(head);
        merged.update_from_moments(&tail_mean, &tail_var, tail_rows);

        for stats in [&pieces, &merged] {
            assert!((stats.count - whole.count).abs() < 1e-12);
            for d in 0..dim {
                assert!((stats.mean[d] - whole.mean[d]).abs() < 1e-12);
                assert!((stats.var[d] - whole.var[d]).abs() < 1e-12);
            }
        }
        let mut no_rows = whole.clone();
        no_rows.update::<f32>(&[]);
        assert_eq!(no_rows, whole);
    }

    /// normalize_obs clips to ±clip and handles several rows at once, each with the same
    /// per-dimension statistics.
    #[test]
    fn normalize_obs_clips_and_handles_rows() {
        let mean = [1.0f32, -1.0];
        let var = [4.0f32, 0.25];
        let raw = [3.0f32, -1.0, 1.0e6, -1.0e6];
        let mut out = [0.0f32; 4];
        normalize_obs(&raw, &mean, &var, 0.0, 10.0, &mut out);
        assert_eq!(out, [1.0, 0.0, 10.0, -10.0]);
    }

    /// Reward scaling matches VecNormalize with one env: discounted return accumulated, reset
    /// after a done, reward divided by the running std of the returns, clipped.
    #[test]
    fn normalize_reward_scaling_matches_golden() {
        let golden = golden();
        let block = &golden["reward_scaling"];
        let rewards = f64s(&block["rewards"]);
        let dones = f64s(&block["dones"]);
        let mut scaler = RewardScaler::new(1, 0.99, 1e-8, 10.0);
        let mut got = Vec::new();
        for (&reward, &done) in rewards.iter().zip(&dones) {
            let mut scaled = [0.0f32];
            scaler.step(&[reward as f32], &[done != 0.0], &mut scaled);
            got.push(f64::from(scaled[0]));
        }
        assert_close(&got, &f64s(&block["scaled"]), 1e-5, "scaled");
    }

    /// Each stream keeps its own return and restarts only on its own done; all streams'
    /// returns at a step enter the statistics together.
    #[test]
    fn normalize_reward_streams_are_independent() {
        let mut two = RewardScaler::new(2, 0.9, 1e-8, 10.0);
        let mut scaled = [0.0f32; 2];
        two.step(&[1.0, 2.0], &[true, false], &mut scaled);
        assert_eq!(two.returns, vec![0.0, 2.0]);
        two.step(&[1.0, 1.0], &[false, false], &mut scaled);
        assert_eq!(two.returns[0], 1.0);
        assert!((two.returns[1] - 2.8).abs() < 1e-12);
        assert!((two.return_stats.count - (4.0 + RunningMeanStd::INITIAL_COUNT)).abs() < 1e-12);
        assert!(scaled[0] > 0.0 && scaled[0] == scaled[1]);
    }
}
