//! `learner study` end to end: a tiny grid trained by real child learners, skipped when
//! finished, continued after a stop, refused when the grid is bad.

use e2e::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A grid of one setting and one seed on the swing-up, with `steps` env steps.
fn grid(dir: &Path, name: &str, steps: u64) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let text = format!(
        "name = \"{name}\"\nseeds = [1]\n[[env]]\nname = \"pendulum-swingup\"\ntotal_steps = {steps}\n\
         [[setting]]\nname = \"clip\"\nlabel = \"PPO-clip\"\npaper_score = 0.82\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn study_args<'a>(grid: &'a Path, dir: &'a Path) -> Vec<String> {
    vec![
        "study".into(),
        grid.display().to_string(),
        "--runs".into(),
        dir.join("runs").display().to_string(),
        "--out".into(),
        dir.join("out").display().to_string(),
    ]
}

fn study(args: &[String]) -> Finished {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    run_learner(&args, Duration::from_secs(300))
}

/// The run's own id (the child learner generated it), from its config.toml.
fn child_run_id(run_dir: &Path) -> String {
    let text = std::fs::read_to_string(run_dir.join("config.toml")).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("run_id = "))
        .expect("config.toml names its run id");
    line["run_id = ".len()..].trim_matches('"').to_string()
}

/// A tiny study trains its one run as a child learner, writes the chapter, its raw data and
/// its curves; run again, it trains nothing and rewrites the same bytes; nothing of the child's
/// run is left behind.
#[test]
fn study_trains_then_skips_and_writes_the_chapter() {
    let dir = tempfile::tempdir().unwrap();
    let grid = grid(dir.path(), "tiny", 8192);
    let args = study_args(&grid, dir.path());
    let first = study(&args);
    assert!(
        first.status.success(),
        "study failed:\n{}{}",
        first.stdout,
        first.stderr
    );
    assert!(
        first
            .stdout
            .contains("[1/1] pendulum-swingup clip seed 1: training from scratch"),
        "{}",
        first.stdout
    );
    assert!(
        first
            .stdout
            .contains("[1/1] pendulum-swingup clip seed 1: done at 8192 steps"),
        "{}",
        first.stdout
    );
    let out = dir.path().join("out");
    let files = [
        out.join("tiny.md"),
        out.join("tiny/raw/pendulum-swingup/clip/seed-1.csv"),
        out.join("tiny/pendulum-swingup-curves.png"),
        out.join("tiny/pendulum-swingup-curves-wall.png"),
    ];
    let bytes: Vec<Vec<u8>> = files
        .iter()
        .map(|f| std::fs::read(f).unwrap_or_else(|e| panic!("{}: {e}", f.display())))
        .collect();
    let chapter = String::from_utf8(bytes[0].clone()).unwrap();
    assert!(chapter.contains("| PPO-clip | "), "{chapter}");
    assert!(chapter.contains("| 8192 |"), "{chapter}");
    let run_dir = dir.path().join("runs/pendulum-swingup/clip/seed-1");
    assert!(run_dir.join("checkpoint.safetensors").exists());
    assert_no_leftovers(&child_run_id(&run_dir));

    let second = study(&args);
    assert!(
        second.status.success(),
        "second study failed:\n{}",
        second.stderr
    );
    assert!(
        second
            .stdout
            .contains("[1/1] pendulum-swingup clip seed 1: finished at 8192 steps, skipped"),
        "{}",
        second.stdout
    );
    for (file, before) in files.iter().zip(&bytes) {
        assert_eq!(
            &std::fs::read(file).unwrap(),
            before,
            "{} changed",
            file.display()
        );
    }
}

/// SIGINT on a study passes to the child learner, which checkpoints; the study exits 130
/// without a chapter, and the same command resumes the run and finishes it, every iteration
/// once in its metrics.
#[test]
fn a_stopped_study_resumes() {
    let dir = scratch_dir();
    let grid = grid(&dir, "stop", 204_800);
    let args = study_args(&grid, &dir);
    let args_str: Vec<&str> = args.iter().map(String::as_str).collect();
    let (child, out, err) = spawn_logged(&learner_bin(), &args_str, &dir, "study");
    let run_dir = dir.join("runs/pendulum-swingup/clip/seed-1");
    // The log appears once the child starts; its third iteration means training is under way.
    let log = run_dir.join("learner.log");
    let start = std::time::Instant::now();
    while !log.exists() {
        assert!(start.elapsed() < Duration::from_secs(60), "no child log");
        std::thread::sleep(Duration::from_millis(20));
    }
    wait_for_line(&log, "iteration=3 ", Duration::from_secs(60));
    signal(child.id(), Signal::SIGINT);
    let stopped = wait_with_timeout(child, Duration::from_secs(60), &out, &err);
    assert_eq!(
        stopped.status.code(),
        Some(130),
        "{}{}",
        stopped.stdout,
        stopped.stderr
    );
    assert!(stopped.stdout.contains("stopped at"), "{}", stopped.stdout);
    assert!(!dir.join("out/stop.md").exists());
    assert!(run_dir.join("checkpoint.safetensors").exists());

    let resumed = study(&args);
    assert!(
        resumed.status.success(),
        "resumed study failed:\n{}",
        resumed.stderr
    );
    assert!(
        resumed.stdout.contains(": resuming at "),
        "{}",
        resumed.stdout
    );
    assert!(
        resumed.stdout.contains(": done at 205k steps"),
        "{}",
        resumed.stdout
    );
    let steps: Vec<u64> = read_metrics(&run_dir)
        .iter()
        .map(|m| m["global_step"].as_u64().unwrap())
        .collect();
    // The stop checkpointed after the last iteration logged, so the resume repeats none.
    assert_eq!(steps.len(), 100, "{steps:?}");
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "{steps:?}");
    assert!(dir.join("out/stop.md").exists());
    assert_no_leftovers(&child_run_id(&run_dir));
}

/// A grid the build cannot run (an objective it does not know) is refused before anything
/// trains: exit 2, the file and the value named, no run directory made.
#[test]
fn a_bad_grid_is_refused_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let path = grid(dir.path(), "bad", 8192);
    let text = std::fs::read_to_string(&path).unwrap()
        + "config.ppo = { objective = \"natural-gradient\" }\n";
    std::fs::write(&path, text).unwrap();
    let output = study(&study_args(&path, dir.path()));
    assert_eq!(output.status.code(), Some(2), "{}", output.stderr);
    assert!(
        output.stderr.contains(&path.display().to_string()),
        "{}",
        output.stderr
    );
    assert!(
        output.stderr.contains("unknown variant `natural-gradient`"),
        "{}",
        output.stderr
    );
    assert!(!dir.path().join("runs").exists());
}

/// An `--out` that names a file is refused before any run trains (the chapter would otherwise
/// fail to be written after the whole grid had trained).
#[test]
fn an_out_that_is_a_file_is_refused_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let path = grid(dir.path(), "g", 8192);
    std::fs::write(dir.path().join("out"), "not a directory").unwrap();
    let output = study(&study_args(&path, dir.path()));
    assert_eq!(output.status.code(), Some(1), "{}", output.stderr);
    assert!(
        output.stderr.contains("--out must name a directory"),
        "{}",
        output.stderr
    );
    assert!(!dir.path().join("runs").exists());
}
