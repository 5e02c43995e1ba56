//! Per-iteration metrics: one JSON object per line in `metrics.jsonl` and one tracing line,
//! under fixed, namespaced names (CleanRL style).

use super::metric_names;
use serde::ser::{Serialize, SerializeMap, Serializer};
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
    /// Seconds since the run started (actors' start-up included), at the end of the iteration.
    pub wall_s: f64,
    pub collect_s: f64,
    pub update_s: f64,
    pub policy_lag: f64,
    pub learning_rate: f64,
    /// The clip range ε this iteration's update used (`anneal_clip` lowers it).
    pub clip_range: f64,
    pub stats: crate::ppo::update::UpdateStats,
    pub batches_consumed: u64,
    pub batches_discarded: u64,
    pub non_finite_steps: u64,
    pub actor_restarts: u64,
    /// The process behind each trained batch, in actor order.
    pub actor_pids: Vec<u32>,
    /// With remote actors: batches received over the network, and network messages discarded
    /// (unauthenticated, of another run, malformed, oversized), both since the start.
    pub remote: Option<RemoteCounts>,
    /// The evaluation of the version this iteration trained, when one was due.
    pub eval: Option<crate::train::evaluation::EvalSummary>,
    /// That evaluation's episode returns, in episode order (empty when none was due).
    pub eval_returns: Vec<f64>,
    /// Seconds that evaluation ran (on its own thread); logged, not in `metrics.jsonl`.
    pub eval_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RemoteCounts {
    pub batches: u64,
    pub discarded: u64,
}

/// The line of `metrics.jsonl`: every name of [`metric_names`] in its order (sorted, as earlier
/// versions wrote them). A non-finite value is written as `null`. TRPO's own names are only in
/// the lines of a TRPO run, so the PPO objectives' lines are as they were; the evaluation's names
/// only in the lines of evaluated iterations, so runs that do not evaluate write the lines they
/// wrote before evaluations existed; the remote actors' names only in the lines of a run that
/// listens for them. `eval_s` is logged, not written.
impl Serialize for IterationMetrics {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use metric_names as name;
        let s = &self.stats;
        let mut line = serializer.serialize_map(None)?;
        line.serialize_entry(name::CLIP_RANGE, &self.clip_range)?;
        line.serialize_entry(name::EPISODES, &self.episodes)?;
        line.serialize_entry(name::EPISODIC_LENGTH, &self.episodic_length)?;
        line.serialize_entry(name::EPISODIC_RETURN, &self.episodic_return)?;
        line.serialize_entry(name::LEARNING_RATE, &self.learning_rate)?;
        line.serialize_entry(name::SPS, &self.sps)?;
        if let Some(eval) = &self.eval {
            line.serialize_entry(name::EVAL_RETURN, &eval.mean)?;
            line.serialize_entry(name::EVAL_RETURN_STD, &eval.std)?;
            line.serialize_entry(name::EVAL_RETURNS, &self.eval_returns)?;
        }
        line.serialize_entry(name::GLOBAL_STEP, &self.global_step)?;
        line.serialize_entry(name::ITERATION, &self.iteration)?;
        line.serialize_entry(name::APPROX_KL, &s.approx_kl)?;
        line.serialize_entry(name::CLIPFRAC, &s.clipfrac)?;
        line.serialize_entry(name::ENTROPY, &s.entropy)?;
        line.serialize_entry(name::EPOCHS_RUN, &s.epochs_run)?;
        line.serialize_entry(name::EXPLAINED_VARIANCE, &s.explained_variance)?;
        line.serialize_entry(name::GRAD_NORM, &s.grad_norm)?;
        line.serialize_entry(name::KL_BETA, &s.kl_beta)?;
        line.serialize_entry(name::POLICY_LOSS, &s.policy_loss)?;
        line.serialize_entry(name::SKIPPED_STEPS, &s.skipped_steps)?;
        if let Some(trpo) = &s.trpo {
            line.serialize_entry(name::SURROGATE_IMPROVEMENT, &trpo.surrogate_improvement)?;
            line.serialize_entry(name::TRPO_BACKTRACKS, &trpo.backtracks)?;
            line.serialize_entry(name::TRPO_REJECTED, &u8::from(trpo.rejected))?;
        }
        line.serialize_entry(name::VALUE_LOSS, &s.value_loss)?;
        line.serialize_entry(name::POLICY_VERSION, &self.policy_version)?;
        line.serialize_entry(name::ACTOR_PIDS, &self.actor_pids)?;
        line.serialize_entry(name::ACTOR_RESTARTS, &self.actor_restarts)?;
        line.serialize_entry(name::BATCHES_CONSUMED, &self.batches_consumed)?;
        line.serialize_entry(name::BATCHES_DISCARDED, &self.batches_discarded)?;
        line.serialize_entry(name::COLLECT_S, &self.collect_s)?;
        line.serialize_entry(name::NON_FINITE_STEPS, &self.non_finite_steps)?;
        line.serialize_entry(name::POLICY_LAG, &self.policy_lag)?;
        if let Some(remote) = &self.remote {
            line.serialize_entry(name::REMOTE_BATCHES, &remote.batches)?;
            line.serialize_entry(name::REMOTE_DISCARDED, &remote.discarded)?;
        }
        line.serialize_entry(name::UPDATE_S, &self.update_s)?;
        line.serialize_entry(name::WALL_S, &self.wall_s)?;
        line.end()
    }
}

impl IterationMetrics {
    /// Every number of the metrics line by its name, in the line's order: what
    /// `--tensorboard` records (nulls and the pid list are left out).
    pub fn scalars(&self) -> Vec<(String, f64)> {
        let Ok(serde_json::Value::Object(line)) = serde_json::to_value(self) else {
            return Vec::new();
        };
        line.into_iter()
            .filter_map(|(name, value)| Some((name, value.as_f64()?)))
            .collect()
    }

    /// Which side this iteration waited on: `learner` when the update took longer than the
    /// wait for the batches (the actors sat idle), else `actors`.
    pub fn bottleneck(&self) -> &'static str {
        bottleneck(self.collect_s, self.update_s)
    }

    /// The one log line per iteration.
    pub fn log(&self) {
        tracing::info!(
            iteration = self.iteration,
            global_step = self.global_step,
            sps = self.sps.round() as u64,
            collect_s = rounded(self.collect_s, 3),
            update_s = rounded(self.update_s, 3),
            bottleneck = self.bottleneck(),
            episodic_return = self.episodic_return.map(|r| rounded(r, 1)),
            episodes = self.episodes,
            eval_return = self.eval.map(|e| rounded(e.mean, 1)),
            eval_return_std = self.eval.map(|e| rounded(e.std, 1)),
            eval_s = self.eval_s.map(|s| rounded(s, 3)),
            policy_loss = rounded(self.stats.policy_loss, 4),
            value_loss = rounded(self.stats.value_loss, 4),
            entropy = rounded(self.stats.entropy, 3),
            approx_kl = rounded(self.stats.approx_kl, 4),
            clipfrac = rounded(self.stats.clipfrac, 3),
            explained_variance = rounded(self.stats.explained_variance, 3),
            grad_norm = rounded(self.stats.grad_norm, 3),
            "iteration"
        );
    }
}

/// `x` to `decimals` places, so a log line shows what matters and `--log-json` carries numbers
/// (the full values are in `metrics.jsonl`).
pub fn rounded(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}

/// `learner` when `update_s` exceeds `collect_s` (the actors waited for weights), else `actors`
/// (the learner waited for batches).
pub fn bottleneck(collect_s: f64, update_s: f64) -> &'static str {
    if update_s > collect_s {
        "learner"
    } else {
        "actors"
    }
}

/// The wall time of a run by what it waited on, and what to change, for the end-of-run line.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Throughput {
    /// The learner waiting for batches (the actors' share).
    pub collect_s: f64,
    /// The K epochs (the learner's share; in sync mode the actors wait meanwhile).
    pub update_s: f64,
}

impl Throughput {
    pub fn add(&mut self, metrics: &IterationMetrics) {
        self.collect_s += metrics.collect_s;
        self.update_s += metrics.update_s;
    }

    /// What to change to go faster, given which side was the bottleneck.
    pub fn advice(&self, pipelined: bool, host: Host) -> String {
        let compare = "so compare returns, not steps/s alone";
        let learner_bound = bottleneck(self.collect_s, self.update_s) == "learner";
        if pipelined {
            return if learner_bound {
                "the update dominates: try a larger M or a smaller K (and --update-backend fused on a candle run; M and K change what is learned per env step); more actors would only wait".into()
            } else {
                format!("collection dominates: try --envs-per-actor E (batched inference) or more --actors (up to the cores); both shorten each rollout, {compare}")
            };
        }
        let sync_s = self.collect_s + self.update_s;
        let estimate = self.pipelined_estimate_s(host);
        let (or_pipelining, not_pipelining) = match estimate {
            Some(estimate) if estimate < 0.9 * sync_s => (
                format!(", --policy-lag 1 (collect while training: about {estimate:.1} s here against {sync_s:.1} s, staler data)"),
                String::new(),
            ),
            Some(estimate) => (
                String::new(),
                format!(
                    "; --policy-lag 1 would not be a tenth faster here (about {estimate:.1} s against {sync_s:.1} s: its update runs on one thread, beside the {} local actor{} on {} cores)",
                    host.local_actors,
                    if host.local_actors == 1 { "" } else { "s" },
                    host.cores
                ),
            ),
            None => (String::new(), String::new()),
        };
        if learner_bound {
            format!("the update dominates: try a larger M or a smaller K{or_pipelining} (and --update-backend fused on a candle run); all but the backend change what is learned per env step, {compare}{not_pipelining}")
        } else {
            format!("collection dominates: try --envs-per-actor E (batched inference), more --actors (up to the cores){or_pipelining}; each changes what is learned per env step, {compare}{not_pipelining}")
        }
    }

    /// The run's wall time had the update overlapped collection (`--policy-lag 1`), as the
    /// work allows: no shorter than either side alone, nor than all of it spread over the
    /// cores. Under lag the update runs on one thread, so it is counted as the CPU time it took
    /// here (its wall time × its threads, which spin while they wait); the actors' collection as
    /// their wall time, one core each. `None` where the host's cores are unknown.
    pub fn pipelined_estimate_s(&self, host: Host) -> Option<f64> {
        if host.cores == 0 {
            return None;
        }
        let update_cpu_s = self.update_s * host.update_threads.max(1) as f64;
        let all_work_s =
            (host.local_actors as f64 * self.collect_s + update_cpu_s) / host.cores as f64;
        Some(self.collect_s.max(update_cpu_s).max(all_work_s))
    }

    pub fn log(&self, pipelined: bool, host: Host) {
        let total = (self.collect_s + self.update_s).max(1e-9);
        tracing::info!(
            collect_s = rounded(self.collect_s, 1),
            update_s = rounded(self.update_s, 1),
            update_share = rounded(self.update_s / total, 2),
            bottleneck = bottleneck(self.collect_s, self.update_s),
            "throughput: {}",
            self.advice(pipelined, host)
        );
    }
}

/// What the end-of-run advice needs of the machine and the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Host {
    /// Cores this process can use; 0 if unknown.
    pub cores: usize,
    /// The run's actors on this host (all but the remote ones).
    pub local_actors: usize,
    /// Threads the update ran on.
    pub update_threads: usize,
}

/// Appends one JSON line per iteration, flushed each time so a crash loses at most the line
/// being written.
pub struct MetricsWriter {
    out: BufWriter<File>,
}

impl MetricsWriter {
    /// Opens `path` to append the lines of iteration `next_iteration` on, first dropping a
    /// last line cut off by a crash (no newline at its end), with a warning: the next line would
    /// run into it, leaving both unparseable. Then the lines of iterations from `next_iteration`
    /// on are dropped: a resume trains those again from its checkpoint, and they would
    /// otherwise be in the file twice (or, where the runs parted, describe training that no
    /// checkpoint holds).
    pub fn open(path: &Path, next_iteration: u64) -> std::io::Result<Self> {
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(path)?;
        let dropped = drop_cut_off_line(&mut file)?;
        if dropped > 0 {
            tracing::warn!(
                path = %path.display(),
                dropped_bytes = dropped,
                "metrics.jsonl ended in a cut-off line (no newline at its end, as a crash mid-write leaves it): dropped its {dropped} bytes"
            );
        }
        let retrained = drop_lines_from(&mut file, next_iteration)?;
        if retrained > 0 {
            tracing::info!(
                path = %path.display(),
                lines = retrained,
                "dropped the metrics lines of the iterations after the checkpoint: the resume trains them again"
            );
        }
        Ok(Self {
            out: BufWriter::new(file),
        })
    }

    pub fn write(&mut self, metrics: &IterationMetrics) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, metrics)?;
        self.out.write_all(b"\n")?;
        self.out.flush()
    }
}

/// Truncates `file` before its first line whose `iteration` is at least `next` (lines are in
/// iteration order, so the rest are too); the number of lines dropped. A line that does not
/// parse before it ends the search: the file is left as it is.
fn drop_lines_from(file: &mut File, next: u64) -> std::io::Result<usize> {
    use std::io::{BufRead, BufReader, Seek, SeekFrom};
    file.seek(SeekFrom::Start(0))?;
    let mut lines = BufReader::new(&mut *file).lines();
    let mut offset = 0u64;
    let mut cut = None;
    for line in lines.by_ref() {
        let line = line?;
        let iteration = serde_json::from_str::<serde_json::Value>(&line)
            .ok()
            .and_then(|v| v.get("iteration").and_then(serde_json::Value::as_u64));
        match iteration {
            Some(i) if i >= next => {
                cut = Some(offset);
                break;
            }
            Some(_) => offset += line.len() as u64 + 1,
            None => return Ok(0),
        }
    }
    let Some(cut) = cut else {
        return Ok(0);
    };
    let dropped = 1 + lines.count();
    file.set_len(cut)?;
    Ok(dropped)
}

/// Truncates `file` to just after its last newline (to nothing if it has none); the number of
/// bytes dropped.
fn drop_cut_off_line(file: &mut File) -> std::io::Result<u64> {
    use std::io::{Read, Seek, SeekFrom};
    let len = file.metadata()?.len();
    let mut chunk = [0u8; 4096];
    let mut end = len;
    let mut keep = 0;
    while end > 0 {
        let start = end.saturating_sub(chunk.len() as u64);
        let bytes = &mut chunk[..(end - start) as usize];
        file.seek(SeekFrom::Start(start))?;
        file.read_exact(bytes)?;
        if let Some(newline) = bytes.iter().rposition(|&b| b == b'\n') {
            keep = start + newline as u64 + 1;
            break;
        }
        end = start;
    }
    if keep < len {
        file.set_len(keep)?;
    }
    Ok(len - keep)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the reference page of the outputs (`docs/outputs.md`) names every name a line
    /// can carry (an evaluated iteration of a TRPO run with remote actors has them all), so a
    /// new metric cannot go undocumented.
    #[test]
    fn the_outputs_page_names_every_metric() {
        let page = include_str!("../../../docs/outputs.md");
        let metrics = IterationMetrics {
            stats: crate::ppo::update::UpdateStats {
                trpo: Some(crate::ppo::trpo::TrpoStats {
                    backtracks: 1,
                    rejected: false,
                    surrogate_improvement: 0.5,
                }),
                ..Default::default()
            },
            remote: Some(RemoteCounts {
                batches: 1,
                discarded: 0,
            }),
            eval: Some(crate::train::evaluation::EvalSummary {
                mean: 1.0,
                std: 0.0,
            }),
            ..Default::default()
        };
        let line = serde_json::to_value(&metrics).unwrap();
        let names = line.as_object().unwrap().keys();
        assert!(names.clone().eq(metric_names::ALL.iter().copied()));
        let missing: Vec<&String> = names
            .filter(|name| !page.contains(&format!("`{name}`")))
            .collect();
        assert!(
            missing.is_empty(),
            "docs/outputs.md does not name {missing:?}"
        );
    }

    /// Invariant: a line is written byte for byte as before the line was serialized from the
    /// metrics themselves: names in sorted order, numbers as serde_json writes f64 and integers,
    /// NaN and a missing return as null, TRPO's, the evaluation's and the remote actors' names
    /// only where they apply, `eval_s` and the minibatch steps never.
    #[test]
    fn a_line_is_pinned_byte_for_byte() {
        let full = IterationMetrics {
            iteration: 7,
            global_step: 16384,
            policy_version: 8,
            episodic_return: Some(-123.25),
            episodic_length: Some(200.0),
            episodes: 4,
            sps: 4096.5,
            wall_s: 12.75,
            collect_s: 0.5,
            update_s: 0.25,
            policy_lag: 1.0,
            learning_rate: 3e-4,
            clip_range: 0.2,
            stats: crate::ppo::update::UpdateStats {
                policy_loss: -0.0125,
                value_loss: 2.5,
                entropy: 1.375,
                approx_kl: f64::NAN,
                clipfrac: 0.125,
                explained_variance: 0.875,
                grad_norm: 0.75,
                kl_beta: 1.0,
                minibatch_steps: 320,
                epochs_run: 10,
                skipped_steps: 0,
                trpo: Some(crate::ppo::trpo::TrpoStats {
                    backtracks: 2,
                    rejected: true,
                    surrogate_improvement: 0.0625,
                }),
            },
            batches_consumed: 16,
            batches_discarded: 1,
            non_finite_steps: 3,
            actor_restarts: 1,
            actor_pids: vec![101, 102],
            remote: Some(RemoteCounts {
                batches: 5,
                discarded: 0,
            }),
            eval: Some(crate::train::evaluation::EvalSummary {
                mean: 850.5,
                std: 12.25,
            }),
            eval_returns: vec![838.25, 862.75],
            eval_s: Some(0.5),
        };
        assert_eq!(
            serde_json::to_string(&full).unwrap(),
            concat!(
                r#"{"charts/clip_range":0.2,"charts/episodes":4,"charts/episodic_length":200.0,"#,
                r#""charts/episodic_return":-123.25,"charts/learning_rate":0.0003,"#,
                r#""charts/sps":4096.5,"eval/episodic_return":850.5,"#,
                r#""eval/episodic_return_std":12.25,"eval/episodic_returns":[838.25,862.75],"#,
                r#""global_step":16384,"iteration":7,"#,
                r#""losses/approx_kl":null,"losses/clipfrac":0.125,"losses/entropy":1.375,"#,
                r#""losses/epochs_run":10,"losses/explained_variance":0.875,"#,
                r#""losses/grad_norm":0.75,"losses/kl_beta":1.0,"losses/policy_loss":-0.0125,"#,
                r#""losses/skipped_steps":0,"losses/surrogate_improvement":0.0625,"#,
                r#""losses/trpo_backtracks":2,"losses/trpo_rejected":1,"#,
                r#""losses/value_loss":2.5,"policy_version":8,"system/actor_pids":[101,102],"#,
                r#""system/actor_restarts":1,"system/batches_consumed":16,"#,
                r#""system/batches_discarded":1,"system/collect_s":0.5,"#,
                r#""system/non_finite_steps":3,"system/policy_lag":1.0,"#,
                r#""system/remote_batches":5,"system/remote_discarded":0,"#,
                r#""system/update_s":0.25,"system/wall_s":12.75}"#,
            )
        );
        assert_eq!(
            serde_json::to_string(&IterationMetrics::default()).unwrap(),
            concat!(
                r#"{"charts/clip_range":0.0,"charts/episodes":0,"charts/episodic_length":null,"#,
                r#""charts/episodic_return":null,"charts/learning_rate":0.0,"charts/sps":0.0,"#,
                r#""global_step":0,"iteration":0,"losses/approx_kl":0.0,"losses/clipfrac":0.0,"#,
                r#""losses/entropy":0.0,"losses/epochs_run":0,"losses/explained_variance":0.0,"#,
                r#""losses/grad_norm":0.0,"losses/kl_beta":0.0,"losses/policy_loss":0.0,"#,
                r#""losses/skipped_steps":0,"losses/value_loss":0.0,"policy_version":0,"#,
                r#""system/actor_pids":[],"system/actor_restarts":0,"#,
                r#""system/batches_consumed":0,"system/batches_discarded":0,"#,
                r#""system/collect_s":0.0,"system/non_finite_steps":0,"system/policy_lag":0.0,"#,
                r#""system/update_s":0.0,"system/wall_s":0.0}"#,
            )
        );
        let mut sorted = metric_names::ALL;
        sorted.sort_unstable();
        assert_eq!(sorted, metric_names::ALL);
    }

    /// Invariant: a line carries every promised name, sorted, with non-finite values as null
    /// (JSON has no NaN) and a missing return as null.
    #[test]
    fn a_line_has_every_name_sorted_and_nan_as_null() {
        let metrics = IterationMetrics {
            iteration: 3,
            episodic_return: None,
            episodic_length: Some(12.5),
            stats: crate::ppo::update::UpdateStats {
                approx_kl: f64::NAN,
                ..Default::default()
            },
            actor_pids: vec![7, 8],
            ..Default::default()
        };
        let text = serde_json::to_string(&metrics).unwrap();
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        let object = value.as_object().unwrap();
        assert_eq!(object.len(), 28);
        let keys: Vec<&str> = text
            .split(',')
            .filter_map(|field| field.trim_start_matches('{').split('"').nth(1))
            .collect();
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        assert_eq!(keys, sorted);
        assert!(object["losses/approx_kl"].is_null());
        assert!(object["charts/episodic_return"].is_null());
        assert_eq!(object["charts/episodic_length"], 12.5);
        assert_eq!(object["system/actor_pids"], serde_json::json!([7, 8]));
        assert_eq!(object["iteration"], 3);
        assert!(!text.contains("trpo"), "no TRPO names in a PPO line");
        assert!(!text.contains("eval/"), "{text}");
    }

    /// The iteration's log line under `--log-json` carries numbers (rounded as the text line
    /// shows them), and leaves out a return no episode produced.
    #[test]
    fn the_json_log_line_carries_numbers() {
        let metrics = IterationMetrics {
            iteration: 4,
            sps: 4843.6,
            collect_s: 0.40249,
            episodic_return: None,
            stats: crate::ppo::update::UpdateStats {
                policy_loss: -0.002_249,
                approx_kl: f64::NAN,
                ..Default::default()
            },
            ..Default::default()
        };
        let ((), text) = logged(true, || metrics.log());
        let line: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
        let fields = &line["fields"];
        assert_eq!(fields["message"], "iteration", "{text}");
        assert_eq!(fields["iteration"], 4);
        assert_eq!(fields["sps"], 4844);
        assert_eq!(fields["collect_s"], 0.402);
        assert_eq!(fields["policy_loss"], -0.0022);
        assert!(fields["approx_kl"].is_null(), "NaN is null: {text}");
        assert!(fields.get("episodic_return").is_none(), "{text}");
    }

    /// A TRPO iteration's line adds its three names, in sorted order with the others.
    #[test]
    fn a_trpo_line_has_its_names_sorted() {
        let metrics = IterationMetrics {
            stats: crate::ppo::update::UpdateStats {
                trpo: Some(crate::ppo::trpo::TrpoStats {
                    backtracks: 2,
                    rejected: true,
                    surrogate_improvement: 0.0,
                }),
                ..Default::default()
            },
            ..Default::default()
        };
        let text = serde_json::to_string(&metrics).unwrap();
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        let object = value.as_object().unwrap();
        assert_eq!(object.len(), 31);
        assert_eq!(object["losses/trpo_backtracks"], 2);
        assert_eq!(object["losses/trpo_rejected"], 1);
        assert_eq!(object["losses/surrogate_improvement"], 0.0);
        let keys: Vec<&str> = text
            .split(',')
            .filter_map(|field| field.trim_start_matches('{').split('"').nth(1))
            .collect();
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        assert_eq!(keys, sorted);
    }

    /// Invariant: the scalars are the line's numbers, no more (not the pids, not a null).
    #[test]
    fn scalars_are_the_numbers_of_the_line() {
        let metrics = IterationMetrics {
            global_step: 4096,
            episodic_return: None,
            episodic_length: Some(12.5),
            actor_pids: vec![7, 8],
            ..Default::default()
        };
        let scalars = metrics.scalars();
        assert_eq!(scalars.len(), 28 - 2);
        let get = |name: &str| scalars.iter().find(|(n, _)| n == name).map(|(_, v)| *v);
        assert_eq!(get("global_step"), Some(4096.0));
        assert_eq!(get("charts/episodic_length"), Some(12.5));
        assert_eq!(get("charts/episodic_return"), None);
        assert_eq!(get("system/actor_pids"), None);
    }

    /// Invariant: an evaluated iteration's line has the evaluation's three names (the episode
    /// returns as an array, which TensorBoard leaves out) besides the others, still sorted.
    #[test]
    fn an_evaluated_line_has_the_evaluation() {
        let metrics = IterationMetrics {
            eval: Some(crate::train::evaluation::EvalSummary {
                mean: 850.5,
                std: 12.25,
            }),
            eval_returns: vec![838.25, 862.75],
            eval_s: Some(0.5),
            ..Default::default()
        };
        let text = serde_json::to_string(&metrics).unwrap();
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        let object = value.as_object().unwrap();
        assert_eq!(object.len(), 31);
        assert_eq!(object["eval/episodic_return"], 850.5);
        assert_eq!(object["eval/episodic_return_std"], 12.25);
        assert_eq!(
            object["eval/episodic_returns"],
            serde_json::json!([838.25, 862.75])
        );
        let position = |name: &str| text.find(&format!("\"{name}\"")).unwrap();
        assert!(position("charts/sps") < position("eval/episodic_return"));
        assert!(position("eval/episodic_return_std") < position("eval/episodic_returns"));
        assert!(position("eval/episodic_returns") < position("global_step"));
        let scalars = metrics.scalars();
        assert!(scalars
            .iter()
            .all(|(name, _)| name != "eval/episodic_returns"));
    }

    /// Invariant: the bottleneck is the side that took longer, and the advice names a change
    /// for that side that the mode does not already use, pipelining only where the cores let
    /// the update overlap collection by a tenth of the run or more.
    #[test]
    fn bottleneck_and_advice_follow_the_larger_share() {
        let host = |cores, update_threads| Host {
            cores,
            local_actors: 2,
            update_threads,
        };
        let learner_bound = Throughput {
            collect_s: 2.0,
            update_s: 8.0,
        };
        let says = |throughput: &Throughput, pipelined, host, text: &str| {
            let advice = throughput.advice(pipelined, host);
            assert!(advice.contains(text), "{advice}");
        };
        let never_says = |throughput: &Throughput, pipelined, host, text: &str| {
            let advice = throughput.advice(pipelined, host);
            assert!(!advice.contains(text), "{advice}");
        };
        assert_eq!(bottleneck(2.0, 8.0), "learner");
        // One update thread beside two actors on three cores: the update hides the collection.
        assert_eq!(learner_bound.pipelined_estimate_s(host(3, 1)), Some(8.0));
        let faster = "--policy-lag 1 (collect while training: about 8.0 s here against 10.0 s";
        says(&learner_bound, false, host(3, 1), faster);
        never_says(&learner_bound, true, host(3, 1), "--policy-lag");
        // The update took two threads: on one it would take up to 16 s, longer than now.
        let slower = "--policy-lag 1 would not be a tenth faster here (about 16.0 s against 10.0 s";
        says(&learner_bound, false, host(3, 2), slower);
        let actor_bound = Throughput {
            collect_s: 5.0,
            update_s: 1.0,
        };
        assert_eq!(bottleneck(5.0, 1.0), "actors");
        says(&actor_bound, true, host(2, 1), "--envs-per-actor");
        never_says(&actor_bound, true, host(2, 1), "--policy-lag");
        // Two actors on two cores: the update's second of CPU has no core to overlap on.
        assert_eq!(actor_bound.pipelined_estimate_s(host(2, 1)), Some(5.5));
        let no_core = "--policy-lag 1 would not be a tenth faster here (about 5.5 s against 6.0 s";
        says(&actor_bound, false, host(2, 1), no_core);
        assert_eq!(actor_bound.pipelined_estimate_s(host(0, 1)), None);
        let mut total = Throughput::default();
        total.add(&IterationMetrics {
            collect_s: 0.5,
            update_s: 0.25,
            ..Default::default()
        });
        assert_eq!(
            total,
            Throughput {
                collect_s: 0.5,
                update_s: 0.25
            }
        );
    }

    /// What `f` logs while it runs (JSON lines or plain text), with what it returns.
    fn logged<T>(json: bool, f: impl FnOnce() -> T) -> (T, String) {
        use std::sync::{Arc, Mutex};
        #[derive(Clone, Default)]
        struct Buffer(Arc<Mutex<Vec<u8>>>);
        impl std::io::Write for Buffer {
            fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(bytes);
                Ok(bytes.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let buffer = Buffer::default();
        let writer = buffer.clone();
        let builder = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_writer(move || writer.clone());
        let value = if json {
            tracing::subscriber::with_default(builder.json().finish(), f)
        } else {
            tracing::subscriber::with_default(builder.finish(), f)
        };
        let text = String::from_utf8(buffer.0.lock().unwrap().clone()).unwrap();
        (value, text)
    }

    fn line_of(iteration: u64) -> String {
        let metrics = IterationMetrics {
            iteration,
            ..Default::default()
        };
        serde_json::to_string(&metrics).unwrap()
    }

    /// Resuming after a crash cut the last line off: the cut-off bytes are dropped, with a
    /// warning that counts them, so the next line is a line of its own and every line parses.
    #[test]
    fn open_drops_a_cut_off_last_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let whole = format!("{}\n{}\n", line_of(0), line_of(1));
        std::fs::write(&path, format!("{whole}{}", &line_of(2)[..40])).unwrap();
        let (writer, log) = logged(false, || MetricsWriter::open(&path, 2));
        let mut writer = writer.unwrap();
        writer
            .write(&IterationMetrics {
                iteration: 2,
                ..Default::default()
            })
            .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text, format!("{whole}{}\n", line_of(2)));
        for line in text.lines() {
            serde_json::from_str::<serde_json::Value>(line).unwrap();
        }
        assert!(log.contains("WARN"), "{log}");
        assert!(log.contains("dropped its 40 bytes"), "{log}");
    }

    /// A file whose lines are all whole is appended to as it is, without a warning; a missing
    /// one is created.
    #[test]
    fn open_keeps_whole_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let whole = format!("{}\n{}\n", line_of(0), line_of(1));
        std::fs::write(&path, &whole).unwrap();
        let (writer, log) = logged(false, || MetricsWriter::open(&path, 2));
        writer.unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), whole);
        assert!(!log.contains("dropped"), "{log}");

        let missing = dir.path().join("new.jsonl");
        let mut writer = MetricsWriter::open(&missing, 0).unwrap();
        writer.write(&IterationMetrics::default()).unwrap();
        assert_eq!(
            std::fs::read_to_string(&missing).unwrap(),
            format!("{}\n", line_of(0))
        );
    }

    /// A resume from the checkpoint after iteration 2 drops the lines of iterations 2 and 3
    /// (trained again), keeps 0 and 1; a fresh start's empty file stays empty; a line that does
    /// not parse stops the search and nothing is dropped.
    #[test]
    fn open_drops_the_lines_a_resume_trains_again() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let kept = format!("{}\n{}\n", line_of(0), line_of(1));
        std::fs::write(&path, format!("{kept}{}\n{}\n", line_of(2), line_of(3))).unwrap();
        let (writer, log) = logged(false, || MetricsWriter::open(&path, 2));
        writer.unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), kept);
        assert!(log.contains("lines=2"), "{log}");

        let odd = format!("{}\nnot json\n{}\n", line_of(0), line_of(5));
        std::fs::write(&path, &odd).unwrap();
        MetricsWriter::open(&path, 1).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), odd);
    }

    /// The newline is found however far back it is (the file is read from its end in
    /// chunks), and a file without any is emptied.
    #[test]
    fn a_cut_off_line_longer_than_a_chunk_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let long = "x".repeat(10_000);
        for (text, kept) in [
            (
                format!("{}\n{long}", line_of(0)),
                format!("{}\n", line_of(0)),
            ),
            (long.clone(), String::new()),
            (format!("{long}\n{long}"), format!("{long}\n")),
            ("\n".to_string(), "\n".to_string()),
            (String::new(), String::new()),
        ] {
            std::fs::write(&path, &text).unwrap();
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .append(true)
                .open(&path)
                .unwrap();
            let dropped = drop_cut_off_line(&mut file).unwrap();
            assert_eq!(dropped, (text.len() - kept.len()) as u64);
            assert_eq!(std::fs::read_to_string(&path).unwrap(), kept);
        }
    }
}
