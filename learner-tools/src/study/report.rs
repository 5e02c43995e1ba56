//! The chapter, as Markdown: a header naming what produced it, how to read it, per environment
//! a table of interval estimates with each setting's comparison with the grid's baseline and
//! its test, the figures, the aggregate over environments, the normalized scores beside the PPO
//! paper's, and every run's own numbers. It is computed from the raw data alone and every
//! interval is seeded, so writing it again gives the same bytes.
//!
//! It ranks nothing in words: a setting differs from the baseline in this chapter only where
//! its Mann–Whitney test, Holm-adjusted over every comparison the chapter prints, says so.

use std::collections::BTreeSet;
use std::fmt::Write as _;

use protocol::EnvId;

use super::aggregate::{RunResult, Summary};
use super::format::{duration, steps, steps_per_s, value};
use super::grid::{Grid, GridEnv};
use super::intervals::{self, Bootstrap, Interval, TimeToThreshold, RESAMPLES};
use super::provenance::utc_date;
use super::stats::{self, LAST_ITERATIONS, SOLVED_WINDOW};
use super::Assets;

/// The seed of every bootstrap of a chapter; each table cell resamples on its own stream.
pub const BOOTSTRAP_SEED: u64 = 2021;
/// The level below which a Holm-adjusted p lets the chapter say two settings differ.
pub const ALPHA: f64 = 0.05;

/// What the chapter is written from.
pub struct Chapter<'a> {
    pub grid: &'a Grid,
    /// The command that trains and aggregates this grid, as the chapter names it.
    pub command: String,
    pub results: &'a [RunResult],
    /// The runs not finished, by name.
    pub missing: Vec<String>,
    pub assets: &'a Assets,
    /// Episodes of each evaluation, as the runs' configs give it.
    pub eval_episodes: usize,
    /// The figures' captions, per environment, in the grid's order.
    pub captions: Vec<String>,
}

/// Each setting's comparison with the baseline on one environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    pub env: usize,
    pub setting: usize,
    /// P(a run of the setting scores above one of the baseline), with its interval.
    pub improvement: Interval,
    pub mann_whitney: intervals::MannWhitney,
    /// `mann_whitney.p`, Holm-adjusted over every comparison of the chapter.
    pub holm_p: f64,
}

/// Every setting other than the baseline against it, per environment, where both have scores;
/// the Holm adjustment runs over all of them.
pub fn comparisons(grid: &Grid, results: &[RunResult], boot: &Bootstrap) -> Vec<Comparison> {
    let mut found = Vec::new();
    for (env_index, env) in grid.envs.iter().enumerate() {
        let summaries = Summary::all(grid, env.name, results, boot);
        let baseline = &summaries[grid.baseline].scores;
        for summary in &summaries {
            if summary.index == grid.baseline || summary.scores.is_empty() || baseline.is_empty() {
                continue;
            }
            let stream = boot.stream(1_000_000 + env_index as u64 * 1000 + summary.index as u64);
            let improvement =
                intervals::probability_of_improvement(&[&summary.scores], &[baseline], &stream);
            let test = intervals::mann_whitney(&summary.scores, baseline);
            if let (Some(improvement), Some(test)) = (improvement, test) {
                found.push(Comparison {
                    env: env_index,
                    setting: summary.index,
                    improvement,
                    mann_whitney: test,
                    holm_p: test.p,
                });
            }
        }
    }
    let adjusted = intervals::holm(&found.iter().map(|c| c.mann_whitney.p).collect::<Vec<_>>());
    for (comparison, p) in found.iter_mut().zip(adjusted) {
        comparison.holm_p = p;
    }
    found
}

/// The chapter's Markdown.
pub fn markdown(chapter: &Chapter) -> String {
    let mut out = String::new();
    let grid = chapter.grid;
    let boot = Bootstrap::new(BOOTSTRAP_SEED);
    let comparisons = comparisons(grid, chapter.results, &boot);
    let _ = writeln!(out, "# Results: {}\n", grid.name);
    if let Some(description) = &grid.description {
        let _ = writeln!(out, "{}\n", description.trim());
    }
    header(&mut out, chapter);
    how_to_read(&mut out, chapter, comparisons.len());
    for (index, env) in grid.envs.iter().enumerate() {
        env_section(&mut out, chapter, index, env, &comparisons, &boot);
    }
    if grid.envs.len() > 1 {
        aggregate_section(&mut out, chapter, &boot);
    }
    if grid.settings.iter().any(|s| s.paper_score.is_some()) {
        normalized_section(&mut out, chapter, &boot);
    }
    runs_section(&mut out, chapter);
    out
}

fn header(out: &mut String, chapter: &Chapter) {
    let sessions: Vec<_> = chapter.results.iter().flat_map(|r| &r.sessions).collect();
    let listed = |items: BTreeSet<String>| {
        if items.is_empty() {
            "unknown".to_string()
        } else {
            items.into_iter().collect::<Vec<_>>().join("; ")
        }
    };
    let commits = listed(sessions.iter().map(|s| format!("`{}`", s.commit)).collect());
    let machines = listed(sessions.iter().map(|s| s.machine()).collect());
    let first = sessions.iter().map(|s| s.started).min();
    let last = sessions.iter().map(|s| s.started).max();
    let dates = match (first, last) {
        (Some(a), Some(b)) if utc_date(a) == utc_date(b) => utc_date(a),
        (Some(a), Some(b)) => format!("{} to {}", utc_date(a), utc_date(b)),
        _ => "unknown".into(),
    };
    let wall: f64 = chapter.results.iter().map(RunResult::wall_s).sum();
    let _ = writeln!(out, "- Command: `{}`", chapter.command);
    let _ = writeln!(out, "- Commit: {commits} (when the runs trained)");
    let _ = writeln!(out, "- Machine: {machines}");
    let _ = writeln!(
        out,
        "- Trained: {dates} (UTC, sessions' start), {}, {} of training wall time in all",
        count(chapter.results.len(), "run"),
        duration(wall)
    );
    let roots: BTreeSet<String> = chapter
        .results
        .iter()
        .map(|r| setting_dir(&r.run_dir))
        .collect();
    let _ = writeln!(
        out,
        "- Trained in: {} (`<env>/<setting>/seed-<seed>`)",
        roots
            .iter()
            .map(|root| format!("`{root}`"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        out,
        "- Data: `{}` (iteration, global_step, wall_s, train_return, eval_return and the \
         evaluated episodes' returns) and `seed-<seed>.run.json` beside each (its run directory, \
         config fingerprint and sessions): `learner study {} --aggregate-only` writes this \
         chapter again from them alone",
        chapter.assets.raw_pattern(),
        chapter.grid.path.display()
    );
    if !chapter.missing.is_empty() {
        let _ = writeln!(
            out,
            "- Not finished, left out: {} (run the command to train them)",
            chapter.missing.join(", ")
        );
    }
}

/// The directory a run directory's `<env>/<setting>/seed-<seed>` hangs from.
fn setting_dir(run_dir: &str) -> String {
    let path = std::path::Path::new(run_dir);
    path.ancestors()
        .nth(3)
        .map_or_else(|| run_dir.to_string(), |p| p.display().to_string())
}

fn how_to_read(out: &mut String, chapter: &Chapter, comparisons: usize) {
    let grid = chapter.grid;
    let baseline = &grid.settings[grid.baseline].label;
    let _ = writeln!(
        out,
        "\n**How to read it.** A run's score is its final evaluation: the deterministic policy \
         (the Gaussian mean) its last iteration trained, normalizer statistics frozen, {} \
         episodes on the run's evaluation seed stream, the mean return. Per setting over its \
         seeds: the interquartile mean (IQM) and the mean, each with its 95% percentile \
         bootstrap interval ({RESAMPLES} resamples, seeded, one stream per cell), and the median \
         with its percentile interval (coarse with few seeds: it can only take the seeds' own \
         values). \
         **P(> baseline)**: the probability that a run of the setting scores above a run of the \
         baseline ({baseline}), with its 95% interval. **MW p (Holm)**: the two-sided \
         Mann–Whitney U test of the setting's scores against the baseline's, and its p \
         Holm-adjusted over all {comparisons} comparisons of this chapter; the chapter calls a \
         setting different from the baseline only where the adjusted p is below {ALPHA}. \
         **Solved**: the runs whose {SOLVED_WINDOW}-evaluation moving mean of the evaluation \
         return reached the environment's threshold (or of the training return, for runs that \
         did not evaluate), and the median env steps and wall seconds (start-up included) to \
         it with the runs that never reached it counted as never (+∞): \"—\" where half or more \
         never did; a run that evaluates every E env steps cannot be solved before its \
         {SOLVED_WINDOW}th evaluation, at {SOLVED_WINDOW}·E steps, so a median at that floor \
         says the runs were solved by then, not when. Train last-{LAST_ITERATIONS}: the IQM over seeds, with its interval, of each run's mean \
         training (stochastic) return over its last {LAST_ITERATIONS} iterations in which \
         episodes ended. Steps/s: env steps per \
         wall second of the whole run, the mean over seeds.",
        chapter.eval_episodes
    );
}

fn env_section(
    out: &mut String,
    chapter: &Chapter,
    env_index: usize,
    env: &GridEnv,
    comparisons: &[Comparison],
    boot: &Bootstrap,
) {
    let grid = chapter.grid;
    let id = env.name;
    let summaries = Summary::all(grid, id, chapter.results, boot);
    let results: Vec<&RunResult> = chapter.results.iter().filter(|r| r.env == id).collect();
    let seeds: Vec<String> = grid.seeds.iter().map(u64::to_string).collect();
    let _ = writeln!(
        out,
        "\n## {} ({} steps, {} {})\n",
        id.name(),
        steps(env.total_steps),
        if seeds.len() == 1 { "seed" } else { "seeds" },
        seed_list(&grid.seeds)
    );
    let threshold = stats::solved_threshold(id);
    let columns: Vec<String> = [
        "setting",
        "n",
        "IQM [95% CI]",
        "mean [95% CI]",
        "median [95% CI]",
        "P(> baseline) [95% CI]",
        "MW p (Holm)",
        &format!("train last-{LAST_ITERATIONS} IQM [95% CI]"),
        &format!("solved (≥ {})", value(threshold)),
        "median steps / wall to solved",
        "steps/s",
    ]
    .map(String::from)
    .into();
    table_head(out, &columns);
    for summary in &summaries {
        let mut row = vec![summary.setting.label.clone()];
        if summary.runs.is_empty() {
            row.push("0".into());
            row.resize(columns.len(), "—".into());
            table_row(out, &row);
            continue;
        }
        row.push(summary.runs.len().to_string());
        match &summary.score {
            Some(score) => {
                row.push(interval(&score.iqm, value));
                row.push(interval(&score.mean, value));
                row.push(summary.median.map_or("—".into(), |m| interval(&m, value)));
            }
            None => row.extend(["no evaluation".to_string(), "—".into(), "—".into()]),
        }
        let comparison = comparisons
            .iter()
            .find(|c| c.env == env_index && c.setting == summary.index);
        match comparison {
            Some(c) => {
                row.push(interval(&c.improvement, |v| format!("{v:.2}")));
                row.push(format!(
                    "{} ({})",
                    p_value(c.mann_whitney.p),
                    p_value(c.holm_p)
                ));
            }
            None if summary.index == grid.baseline => {
                row.extend(["baseline".to_string(), "—".into()]);
            }
            None => row.extend(["—".to_string(), "—".into()]),
        }
        row.push(
            summary
                .train_last
                .as_ref()
                .map_or("—".into(), |t| interval(&t.iqm, value)),
        );
        row.push(format!(
            "{} of {}",
            summary.steps_to_solved.runs - summary.steps_to_solved.censored,
            summary.steps_to_solved.runs
        ));
        row.push(solved_cell(
            &summary.steps_to_solved,
            &summary.wall_to_solved,
        ));
        row.push(summary.steps_per_s.map_or("—".into(), steps_per_s));
        table_row(out, &row);
    }
    differences(out, chapter, env_index, comparisons);
    if results.is_empty() {
        return;
    }
    let assets = chapter.assets;
    if let Some(caption) = chapter.captions.get(env_index) {
        let _ = writeln!(out, "\n{caption}");
    }
    let _ = writeln!(
        out,
        "\n![{} evaluation return over env steps]({})\n\n![{} evaluation return over wall seconds]({})\n\n![{} performance profile of the final scores]({})",
        id.name(),
        assets.link(&assets.curves(id)),
        id.name(),
        assets.link(&assets.wall_curves(id)),
        id.name(),
        assets.link(&assets.profile(id)),
    );
    if let Some(axes) = &grid.heatmap {
        let _ = writeln!(
            out,
            "\n![{} final score IQM over {} and {}]({})",
            id.name(),
            axes.x,
            axes.y,
            assets.link(&assets.heatmap(id))
        );
    }
}

/// The sentence the tests support: which settings differ from the baseline on this env.
fn differences(out: &mut String, chapter: &Chapter, env_index: usize, comparisons: &[Comparison]) {
    let grid = chapter.grid;
    let of_env: Vec<&Comparison> = comparisons.iter().filter(|c| c.env == env_index).collect();
    if of_env.is_empty() {
        return;
    }
    let baseline = &grid.settings[grid.baseline].label;
    let (mut higher, mut lower) = (Vec::new(), Vec::new());
    for c in of_env.iter().filter(|c| c.holm_p < ALPHA) {
        let label = grid.settings[c.setting].label.clone();
        let text = format!("{label} (Holm p {})", p_value(c.holm_p));
        if c.improvement.estimate > 0.5 {
            higher.push(text);
        } else {
            lower.push(text);
        }
    }
    let _ = write!(
        out,
        "\nAgainst the baseline ({baseline}), at a Holm-adjusted p below {ALPHA}: "
    );
    if higher.is_empty() && lower.is_empty() {
        let _ = writeln!(
            out,
            "no setting's scores differ from the baseline's; these seeds do not separate them."
        );
        return;
    }
    let list = |items: &[String]| items.join("; ");
    match (higher.is_empty(), lower.is_empty()) {
        (false, false) => {
            let _ = writeln!(
                out,
                "higher: {}. Lower: {}. No other setting differs from it.",
                list(&higher),
                list(&lower)
            );
        }
        (false, true) => {
            let _ = writeln!(
                out,
                "higher: {}. No other setting differs from it.",
                list(&higher)
            );
        }
        _ => {
            let _ = writeln!(
                out,
                "lower: {}. No other setting differs from it.",
                list(&lower)
            );
        }
    }
}

fn solved_cell(steps_to: &TimeToThreshold, wall_to: &TimeToThreshold) -> String {
    match (steps_to.median, wall_to.median) {
        (Some(s), Some(w)) => format!("{} / {}", steps(s.round() as u64), duration(w)),
        _ => "—".into(),
    }
}

/// Across the grid's environments: each setting's aggregate IQM of scores normalized to the
/// published PPO references, and its probability of improvement over the baseline.
fn aggregate_section(out: &mut String, chapter: &Chapter, boot: &Bootstrap) {
    let grid = chapter.grid;
    // Every row aggregates the same environments: those on which each setting that has
    // finished runs at all has some. One a grid gained after its runs began, or one still
    // training its first seeds, is left out (and named), so the aggregate over the others
    // stands meanwhile; a setting with no finished run anywhere shows "—".
    let has_run = |env: EnvId, setting: usize| {
        chapter
            .results
            .iter()
            .any(|r| r.env == env && r.setting == setting && r.score.is_some())
    };
    let started: Vec<usize> = (0..grid.settings.len())
        .filter(|&setting| grid.envs.iter().any(|e| has_run(e.name, setting)))
        .collect();
    let (trained, untrained): (Vec<&GridEnv>, Vec<&GridEnv>) = grid
        .envs
        .iter()
        .partition(|e| started.iter().all(|&setting| has_run(e.name, setting)));
    let untrained_names = untrained
        .iter()
        .map(|e| e.name.name())
        .collect::<Vec<_>>()
        .join(", ");
    if trained.is_empty() {
        // Settings that each finished runs on some environment, none on one they all share:
        // there is nothing to pool yet, and a table of dashes would look like a result.
        let _ = writeln!(
            out,
            "\n## Over the environments\n\nNot yet: no environment has finished runs of every \
             setting that has any (each of {untrained_names} still lacks one), so nothing is \
             aggregated."
        );
        return;
    }
    let references: Vec<String> = trained
        .iter()
        .map(|e| {
            format!(
                "{}: random {} → 0, {} {} → 1",
                e.name.name(),
                value(stats::random_return(e.name)),
                stats::published_reference(e.name).1,
                value(stats::published_reference(e.name).0)
            )
        })
        .collect();
    let heading = match (trained.len(), untrained.is_empty()) {
        (2, true) => "both environments".to_owned(),
        (n, true) => format!("the {n} environments"),
        (n, false) => format!(
            "the {} with finished runs of every setting (not yet {untrained_names})",
            match n {
                1 => "one environment".to_owned(),
                n => format!("{n} environments"),
            },
        ),
    };
    let _ = writeln!(
        out,
        "\n## Over {heading}\n\nEach run's score normalized per environment ({}), then \
         the IQM of all runs of the setting pooled over the environments, with its stratified \
         bootstrap interval (each environment's runs resampled on their own); and the \
         probability of improvement over the baseline, averaged over the environments, with \
         its interval. **p (Holm)**: the two-sided stratified permutation test of that average \
         (each environment's runs of the two settings relabelled at random within it, {} times, \
         seeded), Holm-adjusted over this table's comparisons, a family of its own: the claim \
         about the average over environments is the one this table tests. Only settings with \
         runs on every environment are aggregated.\n",
        references.join("; "),
        intervals::PERMUTATIONS
    );
    table_head(
        out,
        &[
            "setting".into(),
            "aggregate IQM [95% CI]".into(),
            "P(> baseline) [95% CI]".into(),
            "p (Holm)".into(),
        ],
    );
    let normalized = |index: usize| -> Option<Vec<Vec<f64>>> {
        trained
            .iter()
            .map(|e| {
                let (reference, _) = stats::published_reference(e.name);
                let scores: Vec<f64> = chapter
                    .results
                    .iter()
                    .filter(|r| r.env == e.name && r.setting == index)
                    .filter_map(|r| r.score)
                    .filter_map(|s| {
                        intervals::normalize(s, stats::random_return(e.name), reference)
                    })
                    .collect();
                (!scores.is_empty()).then_some(scores)
            })
            .collect()
    };
    let all: Vec<Option<Vec<Vec<f64>>>> = (0..grid.settings.len()).map(normalized).collect();
    let baseline = &all[grid.baseline];
    // The tests first, so that each p can be adjusted over all of the table's comparisons.
    let raw_p: Vec<Option<f64>> = (0..grid.settings.len())
        .map(|index| {
            let base = baseline.as_ref()?;
            let strata = all[index].as_ref().filter(|_| index != grid.baseline)?;
            let seed = boot.stream(2_500_000 + index as u64).seed;
            intervals::stratified_permutation_p(strata, base, intervals::PERMUTATIONS, seed)
        })
        .collect();
    let tested: Vec<f64> = raw_p.iter().flatten().copied().collect();
    let mut adjusted = intervals::holm(&tested).into_iter();
    let adjusted_p: Vec<Option<f64>> = raw_p
        .iter()
        .map(|p| p.map(|_| adjusted.next().expect("one adjusted p per test")))
        .collect();
    for (index, setting) in grid.settings.iter().enumerate() {
        let mut row = vec![setting.label.clone()];
        let Some(strata) = &all[index] else {
            row.extend(["—".to_string(), "—".into(), "—".into()]);
            table_row(out, &row);
            continue;
        };
        let stream = boot.stream(2_000_000 + index as u64);
        row.push(
            intervals::aggregate_iqm(strata, &stream)
                .map_or("—".into(), |i| interval(&i, |v| format!("{v:.2}"))),
        );
        row.push(match (baseline, index == grid.baseline) {
            (_, true) => "baseline".into(),
            (Some(base), false) => {
                intervals::probability_of_improvement(strata, base, &stream.stream(1))
                    .map_or("—".into(), |i| interval(&i, |v| format!("{v:.2}")))
            }
            (None, false) => "—".into(),
        });
        row.push(match (raw_p[index], adjusted_p[index]) {
            (Some(p), Some(adjusted)) => format!("{} ({})", p_value(p), p_value(adjusted)),
            _ => "—".into(),
        });
        table_row(out, &row);
    }
}

/// The PPO paper's Table 1 scoring: per environment, each setting's mean score on the scale
/// where a random policy is 0 and the grid's best setting (by mean) is 1, with the interval of
/// that normalized mean; averaged over environments, beside the paper's column.
fn normalized_section(out: &mut String, chapter: &Chapter, boot: &Bootstrap) {
    let grid = chapter.grid;
    let _ = writeln!(out, "\n## Normalized scores (the PPO paper's Table 1)\n");
    let randoms: Vec<String> = grid
        .envs
        .iter()
        .map(|e| format!("{} {}", e.name.name(), value(stats::random_return(e.name))))
        .collect();
    let _ = writeln!(
        out,
        "Per environment, the mean score of each setting on a scale where a uniformly random \
         policy is 0 (its return measured in PyBullet: {}) and the best setting's mean is 1, with \
         the 95% bootstrap interval of that normalized mean (the scale held at the observed best, \
         so the interval leaves out the best's own uncertainty); then averaged over the \
         environments, as the PPO paper's Table 1 does over seven MuJoCo tasks (1M steps, 3 seeds, \
         the last 100 training episodes scored). Compare within a column: the paper's scale is \
         its own tasks' best settings.\n",
        randoms.join(", ")
    );
    let mut columns = vec!["setting".to_string()];
    columns.extend(grid.envs.iter().map(|e| e.name.name().to_string()));
    if grid.envs.len() > 1 {
        columns.push("average".into());
    }
    columns.push("PPO paper (Table 1)".into());
    table_head(out, &columns);
    // scaled[setting][env]: the setting's scores on the env's scale, if it has any there.
    let mut scaled: Vec<Vec<Option<Vec<f64>>>> = vec![Vec::new(); grid.settings.len()];
    for env in &grid.envs {
        let summaries = Summary::all(grid, env.name, chapter.results, boot);
        let random = stats::random_return(env.name);
        let best = summaries
            .iter()
            .filter_map(|s| s.score.as_ref().map(|score| score.mean.estimate))
            .fold(f64::NEG_INFINITY, f64::max);
        for s in &summaries {
            let values = (best > random)
                .then(|| {
                    s.scores
                        .iter()
                        .map(|&v| intervals::normalize(v, random, best))
                        .collect::<Option<Vec<f64>>>()
                })
                .flatten()
                .filter(|v| !v.is_empty());
            scaled[s.index].push(values);
        }
    }
    let per_env: Vec<Vec<Option<Interval>>> = grid
        .envs
        .iter()
        .enumerate()
        .map(|(env_index, _)| {
            (0..grid.settings.len())
                .map(|index| {
                    let values = scaled[index][env_index].as_ref()?;
                    let stream = boot.stream(3_000_000 + env_index as u64 * 1000 + index as u64);
                    intervals::stratified_bootstrap(&[values], &stream, |r| intervals::mean(&r[0]))
                })
                .collect()
        })
        .collect();
    for (index, setting) in grid.settings.iter().enumerate() {
        let scores: Vec<Option<Interval>> = per_env.iter().map(|env| env[index]).collect();
        let mut row = vec![setting.label.clone()];
        row.extend(
            scores
                .iter()
                .map(|s| s.map_or("—".into(), |i| interval(&i, |v| format!("{v:.2}")))),
        );
        if grid.envs.len() > 1 {
            let strata: Option<Vec<Vec<f64>>> = scaled[index].iter().cloned().collect();
            let stream = boot.stream(3_500_000 + index as u64);
            let average = strata.and_then(|strata| {
                intervals::stratified_bootstrap(&strata, &stream, |r| {
                    intervals::mean(&r.iter().map(|env| intervals::mean(env)).collect::<Vec<_>>())
                })
            });
            row.push(average.map_or("—".into(), |i| interval(&i, |v| format!("{v:.2}"))));
        }
        row.push(
            setting
                .paper_score
                .map_or("—".into(), |v| format!("{v:.2}")),
        );
        table_row(out, &row);
    }
}

fn runs_section(out: &mut String, chapter: &Chapter) {
    let _ = writeln!(out, "\n## Runs\n");
    let columns: Vec<String> = [
        "env",
        "setting",
        "seed",
        "final eval (± std over episodes)",
        &format!("train last-{LAST_ITERATIONS}"),
        "solved at (steps / wall, on)",
        "env steps",
        "wall",
        "steps/s",
    ]
    .map(String::from)
    .into();
    table_head(out, &columns);
    for r in chapter.results {
        let solved = match r.solved {
            Some(s) => format!(
                "{} / {} ({})",
                steps(s.step),
                duration(s.wall_s),
                r.solved_on.name()
            ),
            None => "—".into(),
        };
        let final_eval = match (r.score, r.final_std()) {
            (Some(mean), Some(std)) => format!("{} ± {}", value(mean), value(std)),
            (Some(mean), None) => value(mean),
            (None, _) => "—".into(),
        };
        let row = vec![
            r.env.name().to_string(),
            chapter.grid.settings[r.setting].label.clone(),
            r.seed.to_string(),
            final_eval,
            r.train_last.map_or("—".into(), value),
            solved,
            steps(r.steps()),
            duration(r.wall_s()),
            r.steps_per_s().map_or("—".into(), steps_per_s),
        ];
        table_row(out, &row);
    }
}

/// "851.2 [820.3, 870.1]".
fn interval(i: &Interval, show: impl Fn(f64) -> String) -> String {
    format!("{} [{}, {}]", show(i.estimate), show(i.low), show(i.high))
}

/// A p-value with three decimals, "< 0.001" below.
fn p_value(p: f64) -> String {
    if p < 0.001 {
        "< 0.001".into()
    } else {
        format!("{p:.3}")
    }
}

/// "1–10" for a consecutive run of seeds, else "1, 2, 5".
fn seed_list(seeds: &[u64]) -> String {
    let consecutive = seeds.windows(2).all(|w| w[1] == w[0] + 1);
    match seeds {
        [first, .., last] if consecutive && seeds.len() > 2 => format!("{first}–{last}"),
        _ => seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// "1 run", "4 runs".
fn count(n: usize, noun: &str) -> String {
    match n {
        1 => format!("1 {noun}"),
        n => format!("{n} {noun}s"),
    }
}

/// A cell's text with the characters that would break a table row escaped.
fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', " ")
}

fn table_head(out: &mut String, columns: &[String]) {
    table_row(out, columns);
    let _ = writeln!(out, "|{}", "---|".repeat(columns.len()));
}

fn table_row(out: &mut String, cells: &[String]) {
    let cells: Vec<String> = cells.iter().map(|c| cell(c)).collect();
    let _ = writeln!(out, "| {} |", cells.join(" | "));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seeds read as a range when consecutive, else listed; p-values keep three decimals.
    #[test]
    fn seeds_and_p_values_read_short() {
        assert_eq!(seed_list(&[1, 2, 3, 4]), "1–4");
        assert_eq!(seed_list(&[1, 2]), "1, 2");
        assert_eq!(seed_list(&[1, 3, 4]), "1, 3, 4");
        assert_eq!(p_value(0.0004), "< 0.001");
        assert_eq!(p_value(0.04567), "0.046");
        assert_eq!(
            setting_dir("/r/table1/pendulum-swingup/clip/seed-1"),
            "/r/table1"
        );
    }
}
