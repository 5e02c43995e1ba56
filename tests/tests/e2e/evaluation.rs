//! Evaluation during training: when it runs, what it reports, that it leaves training alone,
//! the best checkpoint, and a resume.

use e2e::*;
use learner::train::checkpoint::{self, CheckpointStats};
use learner::train::evaluation::eval_seed;
use learner::train::{BEST_CHECKPOINT_FILE, CHECKPOINT_FILE};
use learner_tools::eval::{CheckpointChoice, EvalArgs};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

const SEED: u64 = 1;
/// 21 iterations of N·T = 2048.
const STEPS: &str = "43008";
const EVAL_EVERY: &str = "10000";
/// The iterations after which the step count first reaches 10000, 20000, 30000 and 40000
/// (10240, 20480, 30720, 40960), and the last.
const EVALUATED: [u64; 5] = [4, 9, 14, 19, 20];

/// Metrics that measure time or name processes, which differ between any two runs.
const UNTIMED: [&str; 5] = [
    "charts/sps",
    "system/collect_s",
    "system/update_s",
    "system/wall_s",
    "system/actor_pids",
];
const EVAL_FIELDS: [&str; 3] = [
    "eval/episodic_return",
    "eval/episodic_return_std",
    "eval/episodic_returns",
];

fn args<'a>(run_id: &'a str, run_dir: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "--actors",
        "2",
        "--env",
        "pendulum-swingup",
        "--seed",
        "1",
        "--total-steps",
        STEPS,
        "--run-id",
        run_id,
        "--run-dir",
        run_dir,
        "--progress",
        "never",
    ];
    args.extend(extra);
    args
}

/// Train a fresh run with `extra` flags to the end in `run_dir`; returns `run_dir`.
fn train(name: &str, run_dir: PathBuf, extra: &[&str]) -> PathBuf {
    let run_id = run_id(name);
    let finished = run_learner(
        &args(&run_id, run_dir.to_str().unwrap(), extra),
        Duration::from_secs(180),
    );
    assert!(
        finished.status.success(),
        "{name} failed:\n{}",
        finished.stderr
    );
    assert_no_leftovers(&run_id);
    run_dir
}

/// The run with evaluations, trained straight through once per test binary.
fn evaluated_run() -> &'static Path {
    static RUN_DIR: OnceLock<PathBuf> = OnceLock::new();
    RUN_DIR.get_or_init(|| {
        let run_dir = shared_dir(Path::new(env!("CARGO_TARGET_TMPDIR")), "evaluated-run");
        train("evaluated", run_dir, &["--eval-every", EVAL_EVERY])
    })
}

/// Each line without the fields that measure time.
fn untimed(metrics: &[serde_json::Value]) -> Vec<serde_json::Value> {
    metrics
        .iter()
        .map(|line| {
            let mut line = line.clone();
            let object = line.as_object_mut().unwrap();
            for key in UNTIMED {
                object.remove(key);
            }
            line
        })
        .collect()
}

fn load(path: &Path) -> (Vec<Vec<u32>>, CheckpointStats) {
    let env = protocol::EnvId::PendulumSwingup;
    let layout = protocol::ParamLayout::new(env.obs_dim(), env.act_dim(), &[64, 64]);
    let (params, stats) = checkpoint::load(path, &layout).unwrap_or_else(|e| panic!("{e}"));
    let bits = params
        .iter()
        .map(|t| {
            let values: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            values.iter().map(|v| v.to_bits()).collect()
        })
        .collect();
    (bits, stats)
}

/// (iteration, mean, std) of every evaluated line.
fn evaluations(metrics: &[serde_json::Value]) -> Vec<(u64, f64, f64)> {
    metrics
        .iter()
        .filter(|line| line.get(EVAL_FIELDS[0]).is_some())
        .map(|line| {
            (
                line["iteration"].as_u64().unwrap(),
                line[EVAL_FIELDS[0]].as_f64().unwrap(),
                line[EVAL_FIELDS[1]].as_f64().unwrap(),
            )
        })
        .collect()
}

/// With `--eval-every 10000` the run evaluates after the iterations that reach each multiple
/// and after the last, and trains exactly as without: every other metric and every trained
/// tensor of the final checkpoint is the same.
#[test]
fn evaluations_are_due_on_schedule_and_leave_training_alone() {
    let scratch = scratch_dir();
    let plain = train("plain", scratch.join("run"), &[]);
    let evaluated = evaluated_run();
    let with = read_metrics(evaluated);
    let without = read_metrics(&plain);
    let iterations: Vec<u64> = evaluations(&with).iter().map(|e| e.0).collect();
    assert_eq!(iterations, EVALUATED);
    assert!(evaluations(&without).is_empty());
    // Each evaluated line holds its episodes' returns, whose mean is the line's return.
    for line in with
        .iter()
        .filter(|line| line.get(EVAL_FIELDS[0]).is_some())
    {
        let returns: Vec<f64> = line[EVAL_FIELDS[2]]
            .as_array()
            .expect("the episode returns are an array")
            .iter()
            .map(|r| r.as_f64().unwrap())
            .collect();
        assert!(!returns.is_empty(), "{line}");
        let mean = returns.iter().sum::<f64>() / returns.len() as f64;
        let logged = line[EVAL_FIELDS[0]].as_f64().unwrap();
        assert!(
            (mean - logged).abs() <= 1e-9 * logged.abs().max(1.0),
            "{mean} vs {logged}"
        );
    }
    let mut stripped = untimed(&with);
    for line in &mut stripped {
        for key in EVAL_FIELDS {
            line.as_object_mut().unwrap().remove(key);
        }
    }
    assert_eq!(stripped, untimed(&without));
    let (params, stats) = load(&evaluated.join(CHECKPOINT_FILE));
    let (plain_params, plain_stats) = load(&plain.join(CHECKPOINT_FILE));
    assert!(params == plain_params, "the trained weights differ");
    assert_eq!(stats.obs, plain_stats.obs);
    assert_eq!(stats.actor_snapshots, plain_stats.actor_snapshots);
    assert_eq!(plain_stats.eval, None);
    assert!(!plain.join(BEST_CHECKPOINT_FILE).exists());
}

/// The best checkpoint holds the version of the first evaluation with the highest mean, and
/// `learner eval --checkpoint best` with the run's evaluation seed gives exactly the numbers
/// its line reports.
#[test]
fn the_best_checkpoint_repeats_its_evaluation() {
    let run_dir = evaluated_run();
    let metrics = read_metrics(run_dir);
    let evaluations = evaluations(&metrics);
    let best = evaluations
        .iter()
        .copied()
        .reduce(|best, e| if e.1 > best.1 { e } else { best })
        .unwrap();
    let best_line = &metrics[best.0 as usize];
    let (_, stats) = load(&run_dir.join(BEST_CHECKPOINT_FILE));
    assert_eq!(
        stats.global_step,
        best_line["global_step"].as_u64().unwrap()
    );
    assert_eq!(
        stats.policy_version,
        best_line["policy_version"].as_u64().unwrap()
    );
    let recorded = stats.eval.and_then(|eval| eval.best).unwrap();
    assert_eq!(
        (
            recorded.iteration,
            recorded.summary.mean,
            recorded.summary.std
        ),
        best
    );
    let (_, latest) = load(&run_dir.join(CHECKPOINT_FILE));
    assert_eq!(latest.eval.and_then(|eval| eval.best), Some(recorded));

    let report = learner_tools::eval::run(&EvalArgs {
        run_dir: run_dir.to_owned(),
        checkpoint: CheckpointChoice::Best,
        episodes: 10,
        seed: eval_seed(SEED),
        render: None,
        frames: 8,
    })
    .unwrap();
    assert_eq!(report.global_step, stats.global_step);
    assert_eq!(
        (report.mean_return(), report.std_return()),
        (best.1, best.2)
    );
}

/// Stopped and resumed, the run evaluates at the same steps with the same results and keeps the
/// same best as the run trained straight through. It stops after 10 iterations (the 10th is
/// evaluated and checkpointed), and again right after the straight run's best evaluation when
/// that comes later, so that a resume that forgot the best would take a worse one.
#[test]
fn a_resumed_run_keeps_the_schedule_and_the_best() {
    let straight = evaluated_run();
    let iterations = read_metrics(straight).len() as u64;
    let best = evaluations(&read_metrics(straight))
        .into_iter()
        .reduce(|best, e| if e.1 > best.1 { e } else { best })
        .unwrap();
    let mut stops = vec![10];
    if (11..iterations).contains(&(best.0 + 1)) {
        stops.push(best.0 + 1);
    }
    let run_id = run_id("eval-resume");
    let scratch = scratch_dir();
    let run_dir = scratch.join("run");
    let run_dir_s = run_dir.to_str().unwrap().to_owned();
    let mut done = 0;
    for stop in stops.iter().copied().chain([iterations]) {
        let session = (stop - done).to_string();
        let mut session_args = match done {
            0 => args(&run_id, &run_dir_s, &["--eval-every", EVAL_EVERY]),
            _ => vec!["--resume", &run_dir_s, "--progress", "never"],
        };
        session_args.extend(["--stop-after-iterations", &session]);
        let finished = run_learner(&session_args, Duration::from_secs(120));
        assert!(
            finished.status.success(),
            "the session up to iteration {stop} failed:\n{}",
            finished.stderr
        );
        assert_eq!(read_metrics(&run_dir).len() as u64, stop);
        done = stop;
    }
    assert_eq!(
        untimed(&read_metrics(&run_dir)),
        untimed(&read_metrics(straight))
    );
    for file in [CHECKPOINT_FILE, BEST_CHECKPOINT_FILE] {
        let (params, stats) = load(&run_dir.join(file));
        let (straight_params, straight_stats) = load(&straight.join(file));
        assert!(params == straight_params, "{file}: the weights differ");
        assert_eq!(
            (stats.global_step, stats.eval),
            (straight_stats.global_step, straight_stats.eval),
            "{file}"
        );
    }
    assert_no_leftovers(&run_id);
}
