//! The study's aggregation on run directories fabricated here (a config.toml, metrics and a
//! checkpoint, as the learner leaves them): the chapter's numbers, and that writing it again
//! gives the same bytes.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use model::normalize::RunningMeanStd;
use protocol::ParamLayout;

use super::provenance::Session;
use super::*;
use learner::config::{Config, Preset, CONFIG_FILE_NAME};
use learner::train::checkpoint::{self, CheckpointStats};
use learner::train::CHECKPOINT_FILE;

/// The study preset on the swing-up with `total_steps` and `seed`.
pub(crate) fn pendulum_config(total_steps: u64, seed: u64) -> ValidConfig {
    let mut config = Config::preset(Preset::Study);
    config.run.total_steps = total_steps;
    config.run.seed = seed;
    config.validate().unwrap()
}

/// A run directory as the learner leaves it after `iterations` iterations of 2048 steps (every
/// one with a training return of -900), with a checkpoint at step `checkpoint` if given.
pub(crate) fn fabricate_run(
    dir: &Path,
    config: &ValidConfig,
    checkpoint: Option<u64>,
    iterations: usize,
) -> PathBuf {
    fabricate(
        dir,
        config,
        checkpoint,
        &vec![Some(-900.0); iterations],
        0.0,
    )
}

/// A run directory with `config`'s config.toml (named as the learner names a run), one metrics
/// line per return (2048 steps and 0.5 s each) and, if given, a checkpoint at step `checkpoint`
/// whose parameters are all `weight`.
fn fabricate(
    dir: &Path,
    config: &ValidConfig,
    checkpoint: Option<u64>,
    returns: &[Option<f64>],
    weight: f64,
) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let mut named = config.clone().into_config();
    named.run.run_id = Some("pendulum-swingup-1-2".into());
    named.run.run_dir = Some(dir.to_path_buf());
    let named = named.validate().unwrap();
    std::fs::write(dir.join(CONFIG_FILE_NAME), named.to_toml_string().unwrap()).unwrap();
    let lines: String = returns
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let line = serde_json::json!({
                "iteration": i,
                "global_step": 2048 * (i + 1),
                "system/wall_s": 0.5 * (i + 1) as f64,
                "charts/episodic_return": r,
            });
            format!("{line}\n")
        })
        .collect();
    std::fs::write(dir.join("metrics.jsonl"), lines).unwrap();
    if let Some(step) = checkpoint {
        let env = config.run().env;
        let layout = ParamLayout::new(env.obs_dim(), env.act_dim(), &config.ppo().hidden_sizes);
        let params: Vec<Tensor> = layout
            .specs()
            .iter()
            .map(|s| {
                Tensor::full(weight as f32, s.shape.as_slice(), &Device::Cpu)
                    .unwrap()
                    .to_dtype(DType::F32)
                    .unwrap()
            })
            .collect();
        let stats = CheckpointStats {
            obs: RunningMeanStd::new(env.obs_dim()),
            reward_var: 1.0,
            policy_version: returns.len() as u64,
            global_step: step,
            resume_state: Vec::new(),
            actor_snapshots: Vec::new(),
            eval: None,
        };
        checkpoint::save(&dir.join(CHECKPOINT_FILE), &layout, &params, &stats).unwrap();
    }
    dir.to_path_buf()
}

const GRID: &str = r#"
name = "tiny"
description = "Two clip ranges."
seeds = [1, 2]
kind = "heatmap"
heatmap = { x = "ppo.clip", y = "ppo.learning_rate" }
[[env]]
name = "pendulum-swingup"
total_steps = 40960
[[setting]]
name = "clip-0.2"
label = "PPO-clip, ε = 0.2"
paper_score = 0.82
[[setting]]
name = "clip-0.1"
label = "PPO-clip, ε = 0.1"
paper_score = 0.76
config.ppo = { clip = 0.1 }
"#;

/// The grid's runs fabricated finished: ε = 0.2 at -900 for 5 iterations, then 850 (seed 1)
/// or 870 (seed 2) for 15; ε = 0.1 at -900 throughout; all with sessions.
fn finished_grid(root: &Path) -> (PathBuf, Vec<RunSpec>) {
    let path = root.join("tiny.toml");
    std::fs::write(&path, GRID).unwrap();
    let grid = Grid::load(&path).unwrap();
    let runs = plan(&grid, &root.join("runs")).unwrap();
    for run in &runs {
        let returns: Vec<Option<f64>> = (0..20)
            .map(|i| match (run.setting, run.seed) {
                (0, seed) if i >= 5 => Some(if seed == 1 { 850.0 } else { 870.0 }),
                _ => Some(-900.0),
            })
            .collect();
        let weight = 0.05 * (run.setting + 1) as f64;
        fabricate(&run.dir, &run.config, Some(40960), &returns, weight);
        Session {
            started: 1_767_225_599,
            commit: "abc123".into(),
            cores: 2,
            cpu: "Test CPU".into(),
        }
        .append(&run.dir)
        .unwrap();
    }
    (path, runs)
}

fn aggregate_only(grid: &Path, root: &Path) -> StudySummary {
    let args = StudyArgs {
        grid: grid.to_path_buf(),
        runs: Some(root.join("runs")),
        out: root.join("out"),
        aggregate_only: true,
    };
    let (_stop, stop_rx) = watch::channel(false);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime
        .block_on(run(&args, stop_rx, &mut std::io::sink()))
        .unwrap()
}

/// The chapter of a finished grid: every file written, the numbers as computed from the
/// metrics, the header from the sessions; and a second aggregation rewrites every file with
/// the same bytes.
#[test]
fn re_aggregation_is_byte_identical() {
    let root = tempfile::tempdir().unwrap();
    let (grid, _) = finished_grid(root.path());
    let first = aggregate_only(&grid, root.path());
    let out = root.path().join("out");
    let names: Vec<String> = first
        .written
        .iter()
        .map(|p| p.strip_prefix(&out).unwrap().display().to_string())
        .collect();
    assert_eq!(
        names,
        [
            "tiny.md",
            "tiny/raw/pendulum-swingup/clip-0.2/seed-1.csv",
            "tiny/raw/pendulum-swingup/clip-0.1/seed-1.csv",
            "tiny/raw/pendulum-swingup/clip-0.2/seed-2.csv",
            "tiny/raw/pendulum-swingup/clip-0.1/seed-2.csv",
            "tiny/pendulum-swingup-curves.png",
            "tiny/pendulum-swingup-curves-wall.png",
            "tiny/pendulum-swingup-heatmap.png",
        ]
    );
    let bytes: Vec<Vec<u8>> = first
        .written
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let second = aggregate_only(&grid, root.path());
    assert_eq!(second.written, first.written);
    for (path, before) in first.written.iter().zip(&bytes) {
        assert_eq!(
            &std::fs::read(path).unwrap(),
            before,
            "{} changed",
            path.display()
        );
    }

    let chapter = String::from_utf8(bytes[0].clone()).unwrap();
    let runs = root.path().join("runs");
    for expected in [
        "# Results: tiny\n\nTwo clip ranges.\n",
        &format!(
            "- Command: `learner study {} --runs {} --out {}`",
            grid.display(),
            runs.display(),
            out.display()
        ),
        "- Commit: `abc123` (when the runs trained)",
        "- Machine: 2 cores, Test CPU",
        "- Trained: 2025-12-31 (UTC, sessions' start), 4 runs, 40.0 s of training wall time in all",
        "## pendulum-swingup (41.0k steps, seeds 1, 2)",
        "steps / wall to solved (train return ≥ 800)",
        // Last 20: (5 × -900 + 15 × 850) / 20 = 412.5 and with 870, 427.5; solved when the
        // window holds ten 850s, at iteration 14 (30720 steps, 7.5 s).
        " | 420.0 ± 10.6 | 30.7k / 7.5 s | 4.1k steps/s |",
        " | -900.0 ± 0.0 | — | 4.1k steps/s |",
        "![pendulum-swingup training return over env steps](tiny/pendulum-swingup-curves.png)",
        "(tiny/pendulum-swingup-heatmap.png)",
        "| setting | pendulum-swingup | average | PPO paper (Table 1) |",
        "| pendulum-swingup | PPO-clip, ε = 0.1 | 2 | ",
    ] {
        assert!(
            chapter.contains(expected),
            "{expected:?} is missing from:\n{chapter}"
        );
    }
    // The normalized scores themselves are `stats`' to test: these checkpoints score below
    // a random policy, so here both read "—", beside the paper's column.
    for paper in ["0.82", "0.76"] {
        assert!(
            chapter
                .lines()
                .any(|l| l.starts_with("| PPO-clip") && l.ends_with(&format!("| {paper} |"))),
            "no normalized row with the paper's {paper}:\n{chapter}"
        );
    }
    let csv = std::fs::read_to_string(&first.written[1]).unwrap();
    assert!(
        csv.starts_with(
            "iteration,global_step,wall_s,train_return,eval_return\n0,2048,0.500,-900.000,\n"
        ),
        "{csv}"
    );
}

/// Runs not finished are left out and named; with none finished there is no chapter.
#[test]
fn unfinished_runs_are_named_and_none_is_an_error() {
    let root = tempfile::tempdir().unwrap();
    let (grid_path, runs) = finished_grid(root.path());
    let grid = Grid::load(&grid_path).unwrap();
    std::fs::remove_file(runs[3].dir.join(CHECKPOINT_FILE)).unwrap();
    let assets = Assets::new(&root.path().join("out"), "tiny");
    let written = write_chapter(&grid, &runs, "c", &root.path().join("runs"), &assets).unwrap();
    let chapter = std::fs::read_to_string(&written[0]).unwrap();
    assert!(
        chapter.contains("- Not finished, left out: pendulum-swingup clip-0.1 seed 2"),
        "{chapter}"
    );
    for run in &runs {
        std::fs::remove_file(run.dir.join(CHECKPOINT_FILE)).ok();
    }
    let error = write_chapter(&grid, &runs, "c", &root.path().join("runs"), &assets).unwrap_err();
    assert!(matches!(error, StudyError::NothingFinished), "{error}");
}
