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
        false,
    )
}

/// A run directory with `config`'s config.toml (named as the learner names a run), one metrics
/// line per return (2048 steps and 0.5 s each), with `evaluated` an evaluation in each line
/// (mean the return, two episodes at the return ∓ 10) and, if given, a checkpoint at step
/// `checkpoint`.
fn fabricate(
    dir: &Path,
    config: &ValidConfig,
    checkpoint: Option<u64>,
    returns: &[Option<f64>],
    evaluated: bool,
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
            let mut line = serde_json::json!({
                "iteration": i,
                "global_step": 2048 * (i + 1),
                "system/wall_s": 0.5 * (i + 1) as f64,
                "charts/episodic_return": r,
            });
            if let (true, Some(r)) = (evaluated, r) {
                line["eval/episodic_return"] = serde_json::json!(r);
                line["eval/episodic_returns"] = serde_json::json!([r - 10.0, r + 10.0]);
            }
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
                Tensor::full(0.05f32, s.shape.as_slice(), &Device::Cpu)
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
baseline = "clip-0.2"
[[env]]
name = "pendulum-swingup"
total_steps = 40960
eval_every = 2048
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

/// The grid's runs fabricated finished, evaluated at every iteration: ε = 0.2 at -900 for 5
/// iterations, then 850 (seed 1) or 870 (seed 2) for 15; ε = 0.1 at -900 throughout; all with
/// sessions.
fn finished_grid(root: &Path) -> (PathBuf, Vec<RunSpec>) {
    let path = root.join("tiny.toml");
    std::fs::write(&path, GRID).unwrap();
    let grid = Grid::load(&path).unwrap();
    let runs = plan(&grid, &root.join("runs")).unwrap();
    for run in &runs {
        fabricate_finished(run);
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

/// `run` fabricated finished, evaluated at every iteration: the first setting at -900 for 5
/// iterations, then 850 (seed 1) or 870 (other seeds) for 15; any other setting at -900.
fn fabricate_finished(run: &RunSpec) {
    let returns: Vec<Option<f64>> = (0..20)
        .map(|i| match (run.setting, run.seed) {
            (0, seed) if i >= 5 => Some(if seed == 1 { 850.0 } else { 870.0 }),
            _ => Some(-900.0),
        })
        .collect();
    fabricate(&run.dir, &run.config, Some(40960), &returns, true);
}

fn study_args(grid: &Path, root: &Path) -> StudyArgs {
    StudyArgs {
        grid: grid.to_path_buf(),
        runs: Some(root.join("runs")),
        out: root.join("out"),
        aggregate_only: true,
        envs: Vec::new(),
        settings: Vec::new(),
    }
}

fn run_study(args: &StudyArgs) -> Result<StudySummary, StudyError> {
    run_study_saying(args, false).0
}

/// The study `args` asks for, with a stop already requested if `stopped`, and its progress lines.
fn run_study_saying(args: &StudyArgs, stopped: bool) -> (Result<StudySummary, StudyError>, String) {
    let (_stop, stop_rx) = watch::channel(stopped);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let mut said = Vec::new();
    let result = runtime.block_on(run(args, stop_rx, &mut said));
    (result, String::from_utf8(said).unwrap())
}

fn aggregate_only(grid: &Path, root: &Path) -> StudySummary {
    run_study(&study_args(grid, root)).unwrap()
}

fn contents(summary: &StudySummary) -> Vec<Vec<u8>> {
    summary
        .written
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect()
}

/// The chapter of a finished grid: every file written, the numbers as computed from the
/// metrics, the header from the sessions; a second aggregation rewrites every file with the
/// same bytes, and so does one with the run directories gone, from the raw data alone.
#[test]
fn re_aggregation_is_byte_identical_from_the_raw_data_alone() {
    let root = tempfile::tempdir().unwrap();
    let (grid, _) = finished_grid(root.path());
    let first = aggregate_only(&grid, root.path());
    let out = root.path().join("out");
    let names: Vec<String> = first
        .written
        .iter()
        .map(|p| p.strip_prefix(&out).unwrap().display().to_string())
        .collect();
    let mut expected = vec!["tiny.md".to_string()];
    for seed in [1, 2] {
        for setting in ["clip-0.2", "clip-0.1"] {
            let stem = format!("tiny/raw/pendulum-swingup/{setting}/seed-{seed}");
            expected.push(format!("{stem}.csv"));
            expected.push(format!("{stem}.run.json"));
        }
    }
    for figure in ["curves", "curves-wall", "profile", "heatmap"] {
        expected.push(format!("tiny/pendulum-swingup-{figure}.png"));
    }
    assert_eq!(names, expected);
    let bytes = contents(&first);
    let second = aggregate_only(&grid, root.path());
    assert_eq!(second.written, first.written);
    assert_eq!(
        contents(&second),
        bytes,
        "a second aggregation changed a file"
    );

    std::fs::remove_dir_all(root.path().join("runs")).unwrap();
    let from_raw = aggregate_only(&grid, root.path());
    let not_raw: Vec<PathBuf> = first
        .written
        .iter()
        .filter(|p| !p.starts_with(out.join("tiny/raw")))
        .cloned()
        .collect();
    assert_eq!(
        from_raw.written, not_raw,
        "with no run directory, no raw file is rewritten"
    );
    for (path, before) in first.written.iter().zip(&bytes) {
        assert_eq!(
            &std::fs::read(path).unwrap(),
            before,
            "{} changed without the run directories",
            path.display()
        );
    }

    let chapter = String::from_utf8(bytes[0].clone()).unwrap();
    let runs = root.path().join("runs");
    for expected in [
        "# Results: tiny\n\nTwo clip ranges.\n",
        &format!("- Command: `learner study {}`", grid.display()),
        "- Commit: `abc123` (when the runs trained)",
        "- Machine: 2 cores, Test CPU",
        "- Trained: 2025-12-31 (UTC, sessions' start), 4 runs, 40.0 s of training wall time in all",
        &format!("- Trained in: `{}` (`<env>/<setting>/seed-<seed>`)", runs.display()),
        "## pendulum-swingup (41.0k steps, seeds 1, 2)",
        // Scores 850 and 870: IQM = mean = median = 860; a resample of two is both 850, both
        // 870 (each a quarter of the time) or one of each, so the 95% interval is [850, 870].
        "| PPO-clip, ε = 0.2 | 2 | 860.0 [850.0, 870.0] | 860.0 [850.0, 870.0] | 860.0 [850.0, 870.0] | baseline | — |",
        // Both ε = 0.1 runs score -900, below both baseline runs: P = 0 whatever the resample.
        // The tie makes the test the normal approximation: U = 0 against its mean 2, variance
        // 4/12 · (5 − 6/12) = 1.5, z = (2 − ½)/√1.5, p = 2(1 − Φ(z)) = 0.2207 (scipy's too).
        "| PPO-clip, ε = 0.1 | 2 | -900.0 [-900.0, -900.0] | -900.0 [-900.0, -900.0] | -900.0 [-900.0, -900.0] | 0.00 [0.00, 0.00] | 0.221 (0.221) |",
        // Last 20: (5 × -900 + 15 × 850) / 20 = 412.5 and with 870, 427.5.
        "| 420.0 [412.5, 427.5] | 2 of 2 |",
        // Solved when the window holds ten 850s (or 870s), at iteration 14: 30720 steps, 7.5 s.
        "| 2 of 2 | 30.7k / 7.5 s |",
        "| 0 of 2 | — |",
        "no setting's scores differ from the baseline's",
        "![pendulum-swingup evaluation return over env steps](tiny/pendulum-swingup-curves.png)",
        "(tiny/pendulum-swingup-profile.png)",
        "(tiny/pendulum-swingup-heatmap.png)",
        "| setting | pendulum-swingup | PPO paper (Table 1) |",
        "| PPO-clip, ε = 0.2 | 1.00 [0.99, 1.01] | 0.82 |",
        "| PPO-clip, ε = 0.1 | 0.00 [0.00, 0.00] | 0.76 |",
        "| pendulum-swingup | PPO-clip, ε = 0.1 | 2 | -900.0 ± 10.0 | -900.0 | — |",
    ] {
        assert!(
            chapter.contains(expected),
            "{expected:?} is missing from:\n{chapter}"
        );
    }
    let csv = std::fs::read_to_string(&first.written[1]).unwrap();
    assert!(
        csv.starts_with(
            "iteration,global_step,wall_s,train_return,eval_return,eval_returns\n0,2048,0.500,-900.000,-900.000,-910.000 -890.000\n"
        ),
        "{csv}"
    );
}

/// A checkout without the run directories continues a study from the raw data committed
/// beside its chapter: every run the raw data holds is finished (skipped, and no learner binary
/// is looked for) and the chapter comes out the same; a run whose raw data is gone is the one
/// left to train.
#[test]
fn committed_raw_data_is_finished_without_the_run_directories() {
    let root = tempfile::tempdir().unwrap();
    let (grid, _) = finished_grid(root.path());
    let first = aggregate_only(&grid, root.path());
    let chapter = std::fs::read(&first.written[0]).unwrap();
    std::fs::remove_dir_all(root.path().join("runs")).unwrap();
    let mut args = study_args(&grid, root.path());
    args.aggregate_only = false;

    let (summary, said) = run_study_saying(&args, false);
    assert_eq!(summary.unwrap().outcome, Outcome::Complete);
    let skipped = "steps by its raw data beside the chapter (no run directory), skipped";
    let expected: Vec<String> = [
        "clip-0.2 seed 1",
        "clip-0.1 seed 1",
        "clip-0.2 seed 2",
        "clip-0.1 seed 2",
    ]
    .iter()
    .enumerate()
    .map(|(k, run)| {
        format!(
            "[{}/4] pendulum-swingup {run}: finished at 41.0k {skipped}",
            k + 1
        )
    })
    .collect();
    assert_eq!(said.lines().collect::<Vec<_>>(), expected);
    assert_eq!(std::fs::read(&first.written[0]).unwrap(), chapter);

    let raw = root.path().join("out/tiny/raw/pendulum-swingup/clip-0.1");
    std::fs::remove_file(raw.join("seed-2.csv")).unwrap();
    let (summary, said) = run_study_saying(&args, true);
    assert_eq!(
        summary.unwrap().outcome,
        Outcome::Stopped {
            finished: 3,
            total: 4
        }
    );
    assert_eq!(said.lines().count(), 3, "{said}");
    assert!(!root.path().join("runs").exists(), "nothing was started");
}

/// The tests' grid over the swing-up and the Ant, written to `root`.
fn swing_up_and_ant_grid(root: &Path) -> (PathBuf, Grid) {
    let two = GRID.replace(
        "[[setting]]\nname = \"clip-0.2\"",
        "[[env]]\nname = \"ant\"\ntotal_steps = 40960\neval_every = 2048\n\n[[setting]]\nname = \"clip-0.2\"",
    );
    let path = root.join("tiny.toml");
    std::fs::write(&path, &two).unwrap();
    let grid = Grid::load(&path).unwrap();
    (path, grid)
}

/// Over two environments: each run's score normalized to the published references (swing-up
/// random −904 → 0, 867 → 1; Ant 382 → 0, 2866 → 1), the setting's runs pooled for the IQM; and
/// the Table 1 average over the environments with its interval.
#[test]
fn two_environments_are_aggregated_on_the_references_scale() {
    let root = tempfile::tempdir().unwrap();
    let (path, grid) = swing_up_and_ant_grid(root.path());
    for run in plan(&grid, &root.path().join("runs")).unwrap() {
        fabricate_finished(&run);
    }
    let summary = aggregate_only(&path, root.path());
    let chapter = std::fs::read_to_string(&summary.written[0]).unwrap();
    // Pooled normalized scores of ε = 0.2: swing-up (850 + 904)/1771 = 0.9904 and 1.0017, Ant
    // (850 − 382)/2484 = 0.1884 and 0.1965; the IQM of four drops one at each end: 0.5934.
    assert!(chapter.contains("## Over both environments"), "{chapter}");
    assert!(
        chapter.contains("| PPO-clip, ε = 0.2 | 0.59 ["),
        "{chapter}"
    );
    // ε = 0.1 scores -900 on both: (−900 + 904)/1771 = 0.0023 twice and (−900 − 382)/2484 =
    // −0.5161 twice, the IQM the mean of one of each, −0.257, in every resample that keeps two
    // runs per env; below every ε = 0.2 run on each env, P = 0 (the row the helper finds).
    // Its test: on each env the 2 v 2 labelling it has is 1 of C(4, 2) = 6, and both envs as
    // extreme in the same direction is 2/36 = 0.056 (the one comparison: Holm leaves it).
    let (test, p) = two_env_aggregate_test(&chapter);
    assert!((p - 2.0 / 36.0).abs() < 0.01, "{test}");
    assert_eq!(test, format!("{p:.3} ({p:.3})"));
    // Table 1: ε = 0.2 is the best on both (1.00 each); ε = 0.1 is 0 on the swing-up, and on
    // the Ant (−900 − 382)/(860 − 382) = −2.68: the average −1.34, the same in every resample.
    assert!(chapter.contains("| PPO-clip, ε = 0.1 | 0.00 [0.00, 0.00] | -2.68 [-2.68, -2.68] | -1.34 [-1.34, -1.34] | 0.76 |"), "{chapter}");
}

/// An environment the grid gained after its runs began is left out of the aggregate and named
/// while a setting has no finished run on it (here ε = 0.1 has none on the Hopper, ε = 0.2 one),
/// and the aggregate over the others is what it was without it.
#[test]
fn an_environment_without_finished_runs_is_left_out_of_the_aggregate() {
    let root = tempfile::tempdir().unwrap();
    let three = GRID.replace(
        "[[setting]]\nname = \"clip-0.2\"",
        "[[env]]\nname = \"ant\"\ntotal_steps = 40960\neval_every = 2048\n\n\
         [[env]]\nname = \"hopper\"\ntotal_steps = 40960\neval_every = 2048\n\n\
         [[setting]]\nname = \"clip-0.2\"",
    );
    let path = root.path().join("tiny.toml");
    std::fs::write(&path, &three).unwrap();
    let grid = Grid::load(&path).unwrap();
    for run in plan(&grid, &root.path().join("runs")).unwrap() {
        if run.env != EnvId::Hopper || (run.setting == 0 && run.seed == 1) {
            fabricate_finished(&run);
        }
    }
    let summary = aggregate_only(&path, root.path());
    let chapter = std::fs::read_to_string(&summary.written[0]).unwrap();
    assert!(
        chapter.contains(
            "## Over the 2 environments with finished runs of every setting (not yet hopper)"
        ),
        "{chapter}"
    );
    // The references named are the aggregated environments' only.
    let section = chapter.split("## Over the 2").nth(1).unwrap();
    let references = section.lines().nth(2).unwrap();
    assert!(references.contains("ant: random 382.0"), "{references}");
    assert!(!references.contains("hopper"), "{references}");
    // The two-environment test's figures (it derives them), the test's p among them.
    assert!(
        section.contains("| PPO-clip, ε = 0.2 | 0.59 ["),
        "{section}"
    );
    let (test, p) = two_env_aggregate_test(section);
    assert!((p - 2.0 / 36.0).abs() < 0.01, "{test}");
}

/// Settings that finished runs on different environments only share none to pool: the section
/// says so instead of a table over "the 0 environments".
#[test]
fn settings_that_share_no_environment_are_not_aggregated() {
    let root = tempfile::tempdir().unwrap();
    let (path, grid) = swing_up_and_ant_grid(root.path());
    for run in plan(&grid, &root.path().join("runs")).unwrap() {
        let setting_0_on_the_swing_up = run.setting == 0 && run.env == EnvId::PendulumSwingup;
        let setting_1_on_the_ant = run.setting == 1 && run.env == EnvId::Ant;
        if setting_0_on_the_swing_up || setting_1_on_the_ant {
            fabricate_finished(&run);
        }
    }
    let summary = aggregate_only(&path, root.path());
    let chapter = std::fs::read_to_string(&summary.written[0]).unwrap();
    let section = chapter
        .split("## Over the environments")
        .nth(1)
        .unwrap_or_else(|| panic!("{chapter}"));
    assert!(
        section.contains("no environment has finished runs of every setting that has any (each of pendulum-swingup, ant still lacks one)"),
        "{section}"
    );
    assert!(!chapter.contains("0 environments"), "{chapter}");
    assert!(!section.contains("aggregate IQM"), "{section}");
}

/// The aggregate row of ε = 0.1 in the two-environment chapter these tests fabricate (IQM and P
/// as derived in `two_environments_are_aggregated_on_the_references_scale`): its test's cell
/// and raw p.
fn two_env_aggregate_test(chapter: &str) -> (String, f64) {
    let row = chapter
        .lines()
        .find(|l| l.starts_with("| PPO-clip, ε = 0.1 | -0.26 [-0.26, -0.26] | 0.00 [0.00, 0.00] |"))
        .unwrap_or_else(|| panic!("{chapter}"));
    let test = row.split('|').nth(4).unwrap().trim();
    let p = test.split(' ').next().unwrap().parse().unwrap();
    (test.to_owned(), p)
}

/// Raw data of a setting whose config has since changed is refused with the file named, not
/// reported under the new setting.
#[test]
fn raw_data_of_a_changed_setting_is_refused() {
    let root = tempfile::tempdir().unwrap();
    let (grid, _) = finished_grid(root.path());
    aggregate_only(&grid, root.path());
    std::fs::remove_dir_all(root.path().join("runs")).unwrap();
    std::fs::write(&grid, GRID.replace("clip = 0.1", "clip = 0.15")).unwrap();
    let error = run_study(&study_args(&grid, root.path())).unwrap_err();
    let message = error.to_string();
    assert!(matches!(error, StudyError::RawData { .. }), "{message}");
    assert!(
        message.contains("clip-0.1/seed-1.run.json: trained with another config"),
        "{message}"
    );
}

/// `--env` and `--setting` must name the grid's; what they name is what trains.
#[test]
fn filters_name_the_grid_s_envs_and_settings() {
    let root = tempfile::tempdir().unwrap();
    let (grid_path, runs) = finished_grid(root.path());
    let grid = Grid::load(&grid_path).unwrap();
    let mut args = study_args(&grid_path, root.path());
    args.settings = vec!["clip-0.3".into()];
    let error = selected(&grid, &runs, &args).unwrap_err().to_string();
    assert!(
        error.ends_with("has no such setting (it has clip-0.2, clip-0.1)"),
        "{error}"
    );
    args.settings = vec!["clip-0.1".into()];
    let chosen: Vec<String> = selected(&grid, &runs, &args)
        .unwrap()
        .iter()
        .map(|r| r.name())
        .collect();
    assert_eq!(
        chosen,
        [
            "pendulum-swingup clip-0.1 seed 1",
            "pendulum-swingup clip-0.1 seed 2"
        ]
    );
    args.envs = vec!["ant".into()];
    let error = selected(&grid, &runs, &args).unwrap_err().to_string();
    assert!(error.starts_with("--env ant: the grid "), "{error}");
}

/// A setting with `runs_of` trains in, and reads from, the other grid's run directories.
#[test]
fn a_shared_setting_uses_the_other_grid_s_runs() {
    let grid = Grid::parse(
        &GRID.replace(
            "paper_score = 0.76\n",
            "paper_score = 0.76\nruns_of = \"surrogates/clip\"\n",
        ),
        Path::new("tiny.toml"),
    )
    .unwrap();
    let runs = plan(&grid, Path::new("/r/tiny")).unwrap();
    let dirs: Vec<String> = runs.iter().map(|r| r.dir.display().to_string()).collect();
    assert_eq!(dirs[0], "/r/tiny/pendulum-swingup/clip-0.2/seed-1");
    assert_eq!(dirs[1], "/r/surrogates/pendulum-swingup/clip/seed-1");
    let error = Grid::parse(
        &GRID.replace(
            "paper_score = 0.76\n",
            "paper_score = 0.76\nruns_of = \"surrogates\"\n",
        ),
        Path::new("t.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("must be \"<grid>/<setting>\""), "{error}");
}

/// Runs not finished are left out and named; with none finished there is no chapter.
#[test]
fn unfinished_runs_are_named_and_none_is_an_error() {
    let root = tempfile::tempdir().unwrap();
    let (grid_path, runs) = finished_grid(root.path());
    let grid = Grid::load(&grid_path).unwrap();
    std::fs::remove_file(runs[3].dir.join(CHECKPOINT_FILE)).unwrap();
    let assets = Assets::new(&root.path().join("out"), "tiny");
    let written = write_chapter(&grid, &runs, "c", &assets).unwrap();
    let chapter = std::fs::read_to_string(&written[0]).unwrap();
    assert!(
        chapter.contains("- Not finished, left out: pendulum-swingup clip-0.1 seed 2"),
        "{chapter}"
    );
    for run in &runs {
        std::fs::remove_file(run.dir.join(CHECKPOINT_FILE)).ok();
    }
    let empty = Assets::new(&root.path().join("elsewhere"), "tiny");
    let error = write_chapter(&grid, &runs, "c", &empty).unwrap_err();
    assert!(matches!(error, StudyError::NothingFinished), "{error}");
}
