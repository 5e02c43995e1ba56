//! Per-iteration metrics: one JSON object per line in `metrics.jsonl` and one tracing line,
//! under fixed, namespaced names (CleanRL style).

use serde_json::{Map, Value};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Everything reported about one iteration.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IterationMetrics {
    pub iteration: u64,
    pub global_step: u64,
    pub policy_version: u64,
    /// Mean raw return of the episodes that ended in this iteration (None if none did).
    pub episodic_return: Option<f64>,
    pub episodic_length: Option<f64>,
    pub episodes: usize,
    pub sps: f64,
    pub collect_s: f64,
    pub update_s: f64,
    pub policy_lag: f64,
    pub learning_rate: f64,
    pub stats: crate::ppo::update::UpdateStats,
    pub batches_consumed: u64,
    pub batches_discarded: u64,
    pub non_finite_steps: u64,
    pub actor_restarts: u64,
    /// The process behind each trained batch, in actor order.
    pub actor_pids: Vec<u32>,
}

impl IterationMetrics {
    /// The metrics as a flat JSON object with the names `metrics.jsonl` promises.
    pub fn to_json(&self) -> Map<String, Value> {
        let mut m = Map::new();
        let mut put = |k: &str, v: Value| {
            m.insert(k.to_owned(), v);
        };
        let num = |x: f64| serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number);
        put("iteration", self.iteration.into());
        put("global_step", self.global_step.into());
        put("policy_version", self.policy_version.into());
        put(
            "charts/episodic_return",
            self.episodic_return.map_or(Value::Null, num),
        );
        put(
            "charts/episodic_length",
            self.episodic_length.map_or(Value::Null, num),
        );
        put("charts/episodes", self.episodes.into());
        put("charts/sps", num(self.sps));
        put("charts/learning_rate", num(self.learning_rate));
        let s = &self.stats;
        put("losses/policy_loss", num(s.policy_loss));
        put("losses/value_loss", num(s.value_loss));
        put("losses/entropy", num(s.entropy));
        put("losses/approx_kl", num(s.approx_kl));
        put("losses/clipfrac", num(s.clipfrac));
        put("losses/explained_variance", num(s.explained_variance));
        put("losses/kl_beta", num(s.kl_beta));
        put("losses/grad_norm", num(s.grad_norm));
        put("losses/epochs_run", s.epochs_run.into());
        put("losses/skipped_steps", s.skipped_steps.into());
        put("system/collect_s", num(self.collect_s));
        put("system/update_s", num(self.update_s));
        put("system/policy_lag", num(self.policy_lag));
        put("system/batches_consumed", self.batches_consumed.into());
        put("system/batches_discarded", self.batches_discarded.into());
        put("system/non_finite_steps", self.non_finite_steps.into());
        put("system/actor_restarts", self.actor_restarts.into());
        put("system/actor_pids", self.actor_pids.clone().into());
        m
    }

    /// The one log line per iteration.
    pub fn log(&self) {
        tracing::info!(
            iteration = self.iteration,
            global_step = self.global_step,
            sps = format_args!("{:.0}", self.sps),
            collect_s = format_args!("{:.3}", self.collect_s),
            update_s = format_args!("{:.3}", self.update_s),
            episodic_return = format_args!(
                "{}",
                self.episodic_return
                    .map_or("-".into(), |r| format!("{r:.1}"))
            ),
            episodes = self.episodes,
            policy_loss = format_args!("{:.4}", self.stats.policy_loss),
            value_loss = format_args!("{:.4}", self.stats.value_loss),
            entropy = format_args!("{:.3}", self.stats.entropy),
            approx_kl = format_args!("{:.4}", self.stats.approx_kl),
            clipfrac = format_args!("{:.3}", self.stats.clipfrac),
            explained_variance = format_args!("{:.3}", self.stats.explained_variance),
            grad_norm = format_args!("{:.3}", self.stats.grad_norm),
            "iteration"
        );
    }
}

/// Appends one JSON line per iteration, flushed each time so a crash loses at most the line
/// being written.
pub struct MetricsWriter {
    out: BufWriter<File>,
}

impl MetricsWriter {
    pub fn open(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        Ok(Self {
            out: BufWriter::new(file),
        })
    }

    pub fn write(&mut self, metrics: &IterationMetrics) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, &Value::Object(metrics.to_json()))?;
        self.out.write_all(b"\n")?;
        self.out.flush()
    }
}
