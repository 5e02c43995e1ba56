//! The chapter, as Markdown: a header naming what produced it, a table and the learning curves
//! per environment, the heat map or the normalized scores beside the PPO paper's, and every
//! run's own numbers. Only what the runs hold goes in, so writing it again gives the same bytes.

use std::collections::BTreeSet;
use std::fmt::Write as _;

use super::aggregate::{RunResult, Summary, EVAL_EPISODES, EVAL_SEED_BASE};
use super::format::{duration, mean_std, steps, steps_per_s, value};
use super::grid::{Grid, GridEnv};
use super::provenance::utc_date;
use super::stats::{self, LAST_ITERATIONS, SOLVED_WINDOW};
use super::Assets;

/// What the chapter is written from.
pub struct Chapter<'a> {
    pub grid: &'a Grid,
    /// The command that trains and aggregates this grid, as the chapter names it.
    pub command: String,
    /// The runs directory, as given.
    pub runs_dir: String,
    pub results: &'a [RunResult],
    /// The runs not finished, by name.
    pub missing: Vec<String>,
    pub assets: &'a Assets,
}

/// The chapter's Markdown.
pub fn markdown(chapter: &Chapter) -> String {
    let mut out = String::new();
    let grid = chapter.grid;
    let _ = writeln!(out, "# Results: {}\n", grid.name);
    if let Some(description) = &grid.description {
        let _ = writeln!(out, "{}\n", description.trim());
    }
    header(&mut out, chapter);
    let _ = writeln!(
        out,
        "\nFinal eval: the deterministic policy (the Gaussian mean) of each run's final checkpoint, \
         normalizer statistics frozen, {EVAL_EPISODES} episodes with eval seed {EVAL_SEED_BASE} + seed; \
         mean ± sample std over seeds of each run's mean. Train last-{LAST_ITERATIONS}: the mean \
         training return of the last {LAST_ITERATIONS} iterations in which episodes ended. To solved: \
         the env steps and wall seconds (start-up included) until the {SOLVED_WINDOW}-iteration moving \
         mean of the training return (or the {SOLVED_WINDOW}-evaluation moving mean of the eval \
         return, for runs that evaluated while training) first reaches the environment's solved \
         threshold; the mean over the seeds that reached it, \"—\" if none did. Steps/s: env steps \
         per wall second of the whole run. Curves: the mean over seeds, the band min–max."
    );
    for env in &grid.envs {
        env_section(&mut out, chapter, env);
    }
    if grid.settings.iter().any(|s| s.paper_score.is_some()) {
        normalized_section(&mut out, chapter);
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
    let _ = writeln!(
        out,
        "- Runs: `{}/<env>/<setting>/seed-<seed>`; the data of this chapter: `{}` (iteration, \
         global_step, wall_s, train_return, eval_return)",
        chapter.runs_dir,
        chapter.assets.raw_pattern()
    );
    if !chapter.missing.is_empty() {
        let _ = writeln!(
            out,
            "- Not finished, left out: {} (run the command to train them)",
            chapter.missing.join(", ")
        );
    }
}

/// The solved column's header: what the moving mean was taken of, for all runs of the env.
fn solved_header(results: &[&RunResult], threshold: f64) -> String {
    let sources: BTreeSet<&str> = results.iter().map(|r| r.solved_on.name()).collect();
    let on = match sources.into_iter().collect::<Vec<_>>().as_slice() {
        [one] => format!("{one} return"),
        [] => "train return".into(),
        _ => "train or eval return, see Runs".into(),
    };
    format!("steps / wall to solved ({on} ≥ {threshold})")
}

fn env_section(out: &mut String, chapter: &Chapter, env: &GridEnv) {
    let grid = chapter.grid;
    let id = env.name;
    let summaries = Summary::all(grid, id, chapter.results);
    let results: Vec<&RunResult> = chapter.results.iter().filter(|r| r.env == id).collect();
    let seeds: Vec<String> = grid.seeds.iter().map(u64::to_string).collect();
    let _ = writeln!(
        out,
        "\n## {} ({} steps, {} {})\n",
        id.name(),
        steps(env.total_steps),
        if seeds.len() == 1 { "seed" } else { "seeds" },
        seeds.join(", ")
    );
    let evaluated = results.iter().any(|r| r.last_eval.is_some());
    let threshold = stats::solved_threshold(id);
    let mut columns = vec!["setting".to_string(), "final eval".into()];
    if evaluated {
        columns.push("last logged eval".into());
    }
    columns.push(format!("train last-{LAST_ITERATIONS}"));
    columns.push(solved_header(&results, threshold));
    columns.push("steps/s".into());
    table_head(out, &columns);
    for summary in &summaries {
        if summary.runs.is_empty() {
            let mut row = vec![summary.setting.label.clone(), "not run".into()];
            row.resize(columns.len(), "—".into());
            table_row(out, &row);
            continue;
        }
        let mut row = vec![
            summary.setting.label.clone(),
            mean_std(summary.eval.0, summary.eval.1),
        ];
        if evaluated {
            row.push(mean_std(summary.last_eval.0, summary.last_eval.1));
        }
        row.push(mean_std(summary.train_last.0, summary.train_last.1));
        row.push(solved_cell(summary));
        row.push(summary.steps_per_s.map_or("—".into(), steps_per_s));
        table_row(out, &row);
    }
    if results.is_empty() {
        return;
    }
    let assets = chapter.assets;
    let _ = writeln!(
        out,
        "\n![{} training return over env steps]({})\n\n![{} training return over wall seconds]({})",
        id.name(),
        assets.link(&assets.curves(id)),
        id.name(),
        assets.link(&assets.wall_curves(id))
    );
    if let Some(axes) = &grid.heatmap {
        let _ = writeln!(
            out,
            "\n![{} final eval over {} and {}]({})",
            id.name(),
            axes.x,
            axes.y,
            assets.link(&assets.heatmap(id))
        );
    }
}

fn solved_cell(summary: &Summary) -> String {
    match summary.solved {
        (0, _, _) | (_, None, _) | (_, _, None) => "—".into(),
        (count, Some(step), Some(wall)) => {
            let mut cell = format!("{} / {}", steps(step.round() as u64), duration(wall));
            if count < summary.runs.len() {
                let _ = write!(cell, " ({count} of {} seeds)", summary.runs.len());
            }
            cell
        }
    }
}

fn normalized_section(out: &mut String, chapter: &Chapter) {
    let grid = chapter.grid;
    let _ = writeln!(out, "\n## Normalized scores\n");
    let randoms: Vec<String> = grid
        .envs
        .iter()
        .map(|e| format!("{} {}", e.name.name(), value(stats::random_return(e.name))))
        .collect();
    let _ = writeln!(
        out,
        "Per environment, the final eval's mean over seeds on a scale where a uniformly random \
         policy is 0 (its return measured in PyBullet: {}) and the best setting of this grid is 1; \
         then averaged over the environments, as the PPO paper's Table 1 (which averages seven \
         MuJoCo tasks, 1M steps, 3 seeds, and scores the last 100 training episodes).\n",
        randoms.join(", ")
    );
    let mut columns = vec!["setting".to_string()];
    columns.extend(grid.envs.iter().map(|e| e.name.name().to_string()));
    columns.push("average".into());
    columns.push("PPO paper (Table 1)".into());
    table_head(out, &columns);
    let per_env: Vec<Vec<Option<f64>>> = grid
        .envs
        .iter()
        .map(|env| {
            let means: Vec<Option<f64>> = Summary::all(grid, env.name, chapter.results)
                .iter()
                .map(|s| s.eval.0)
                .collect();
            stats::normalized(&means, stats::random_return(env.name))
        })
        .collect();
    let score = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.2}"));
    for (index, setting) in grid.settings.iter().enumerate() {
        let scores: Vec<Option<f64>> = per_env.iter().map(|env| env[index]).collect();
        let average = scores
            .iter()
            .copied()
            .collect::<Option<Vec<f64>>>()
            .and_then(|all| stats::mean(&all));
        let mut row = vec![setting.label.clone()];
        row.extend(scores.into_iter().map(score));
        row.push(score(average));
        row.push(score(setting.paper_score));
        table_row(out, &row);
    }
}

fn runs_section(out: &mut String, chapter: &Chapter) {
    let _ = writeln!(out, "\n## Runs\n");
    let evaluated = chapter.results.iter().any(|r| r.last_eval.is_some());
    let mut columns: Vec<String> = ["env", "setting", "seed", "final eval (± std over episodes)"]
        .map(String::from)
        .into();
    if evaluated {
        columns.push("last logged eval".into());
    }
    columns.extend(
        [
            &format!("train last-{LAST_ITERATIONS}"),
            "solved at (steps / wall, on)",
            "env steps",
            "wall",
            "steps/s",
        ]
        .map(String::from),
    );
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
        let mut row = vec![
            r.env.name().to_string(),
            chapter.grid.settings[r.setting].label.clone(),
            r.seed.to_string(),
            format!("{} ± {}", value(r.eval_mean), value(r.eval_std)),
        ];
        if evaluated {
            row.push(r.last_eval.map_or("—".into(), value));
        }
        row.extend([
            r.train_last.map_or("—".into(), value),
            solved,
            steps(r.steps()),
            duration(r.wall_s()),
            r.steps_per_s().map_or("—".into(), steps_per_s),
        ]);
        table_row(out, &row);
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
