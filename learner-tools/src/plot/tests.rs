//! `learner plot` end to end on run directories written here: grouping, the curves, the files
//! written and every refusal.

use std::path::{Path, PathBuf};

use super::*;

/// A run directory with a config.toml of `env`, `seed` and `epochs`, and one metrics line per
/// `(global_step, train return, eval return)`.
fn run_dir(
    root: &Path,
    name: &str,
    env: &str,
    seed: u64,
    epochs: u64,
    lines: &[(u64, Option<f64>, Option<f64>)],
) -> PathBuf {
    let dir = root.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("config.toml"),
        format!(
            "[run]\nenv = \"{env}\"\nseed = {seed}\nrun_id = \"{name}\"\nrun_dir = \"{}\"\n\
             [ppo]\nepochs = {epochs}\n[system]\nactors = 2\n",
            dir.display()
        ),
    )
    .unwrap();
    let text: String = lines
        .iter()
        .map(|&(step, train, eval)| {
            let mut line = serde_json::json!({
                "global_step": step,
                "system/wall_s": step as f64 / 100.0,
                "charts/episodic_return": train,
            });
            if let Some(eval) = eval {
                line["eval/episodic_return"] = eval.into();
            }
            format!("{line}\n")
        })
        .collect();
    std::fs::write(dir.join("metrics.jsonl"), text).unwrap();
    dir
}

/// Two seeds of one setting and one run of another, swing-up.
fn three_runs(root: &Path) -> Vec<PathBuf> {
    vec![
        run_dir(
            root,
            "a-s1",
            "pendulum-swingup",
            1,
            10,
            &[
                (100, Some(0.0), None),
                (200, None, Some(5.0)),
                (300, Some(40.0), Some(50.0)),
            ],
        ),
        run_dir(
            root,
            "a-s2",
            "pendulum-swingup",
            2,
            10,
            &[
                (100, Some(10.0), None),
                (200, Some(20.0), Some(7.0)),
                (300, Some(20.0), Some(30.0)),
            ],
        ),
        run_dir(
            root,
            "b-s1",
            "pendulum-swingup",
            1,
            4,
            &[(100, Some(-5.0), None), (200, Some(5.0), None)],
        ),
    ]
}

fn args(runs: Vec<PathBuf>, output: PathBuf) -> PlotArgs {
    PlotArgs {
        runs,
        output,
        x: XAxis::Steps,
        metric: TRAIN_RETURN.into(),
    }
}

/// The two seeds are one group with their mean and min–max (a null interpolated across), the
/// other setting a second group; the legend names them by epochs; eval is drawn where logged;
/// swing-up's references are there.
#[test]
fn seeds_are_one_curve_with_a_band() {
    let root = tempfile::tempdir().unwrap();
    let figure = figure(&three_runs(root.path()), XAxis::Steps, TRAIN_RETURN).unwrap();
    assert_eq!(figure.groups.len(), 2);
    let (a, b) = (&figure.groups[0], &figure.groups[1]);
    assert_eq!((a.label.as_str(), a.runs), ("epochs=10", 2));
    assert_eq!((b.label.as_str(), b.runs), ("epochs=4", 1));
    assert_eq!(a.train.x, [100.0, 200.0, 300.0]);
    // a-s1 at 200 is interpolated: 20.
    assert_eq!(a.train.mean, [5.0, 20.0, 30.0]);
    assert_eq!(a.train.min, [0.0, 20.0, 20.0]);
    assert_eq!(a.train.max, [10.0, 20.0, 40.0]);
    assert_eq!(a.eval.x, [200.0, 300.0]);
    assert_eq!(a.eval.mean, [6.0, 40.0]);
    assert!(b.eval.is_empty());
    assert_eq!(b.train.mean, [-5.0, 5.0]);
    assert_eq!(figure.metric_name, "train");
    let references: Vec<f64> = figure.references.iter().map(|r| r.value).collect();
    assert_eq!(references, [800.0, 867.0]);
    let wall = super::figure(&three_runs(root.path()), XAxis::Wall, TRAIN_RETURN).unwrap();
    assert_eq!(wall.groups[0].train.x, [1.0, 2.0, 3.0]);
    assert_eq!(wall.x_label, "wall seconds");
}

/// Another metric is drawn alone: no eval curve, no return references.
#[test]
fn another_metric_has_no_references() {
    let root = tempfile::tempdir().unwrap();
    let dir = run_dir(root.path(), "r", "ant", 1, 10, &[(1, Some(1.0), Some(2.0))]);
    let figure = figure(&[dir], XAxis::Steps, "global_step").unwrap();
    assert!(figure.references.is_empty());
    assert!(figure.groups[0].eval.is_empty());
    assert_eq!(figure.groups[0].label, "r");
    let dir = root.path().join("r");
    let ant = super::figure(&[dir], XAxis::Steps, TRAIN_RETURN).unwrap();
    let references: Vec<f64> = ant.references.iter().map(|r| r.value).collect();
    assert_eq!(references, [2500.0, 2866.0]);
}

/// A PNG and an SVG are written, each a real file of its format.
#[test]
fn png_and_svg_are_written() {
    let root = tempfile::tempdir().unwrap();
    let runs = three_runs(root.path());
    let png_path = root.path().join("curves.png");
    let summary = run(&args(runs.clone(), png_path.clone())).unwrap();
    assert!(summary.contains("3 runs in 2 groups"), "{summary}");
    let png = std::fs::read(&png_path).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
    let decoder = png::Decoder::new(std::io::Cursor::new(png));
    let info = decoder.read_info().unwrap().info().clone();
    assert_eq!((info.width, info.height), draw::SIZE);
    let svg_path = root.path().join("curves.SVG");
    run(&args(runs, svg_path.clone())).unwrap();
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(80)]);
    assert!(svg.contains("min–max over seeds"));
    assert!(svg.contains("PyBullet solved (800)"));
}

/// Each refusal is an error naming what is wrong, and nothing is written.
#[test]
fn bad_inputs_are_refused_with_a_message() {
    let root = tempfile::tempdir().unwrap();
    let good = run_dir(root.path(), "good", "ant", 1, 10, &[(1, Some(1.0), None)]);
    let output = root.path().join("out.png");
    let error =
        |runs: Vec<PathBuf>, output: &Path| run(&args(runs, output.to_path_buf())).unwrap_err();

    let missing = root.path().join("missing");
    std::fs::create_dir_all(&missing).unwrap();
    std::fs::copy(good.join("config.toml"), missing.join("config.toml")).unwrap();
    let e = error(vec![missing.clone()], &output);
    assert!(matches!(e, PlotError::Read { .. }), "{e}");
    assert!(e.to_string().contains("missing/metrics.jsonl"), "{e}");

    let empty = root.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::copy(good.join("config.toml"), empty.join("config.toml")).unwrap();
    std::fs::write(empty.join("metrics.jsonl"), "\n").unwrap();
    let e = error(vec![empty], &output);
    assert!(matches!(e, PlotError::EmptyMetrics(_)), "{e}");

    let e = error(vec![good.clone()], &root.path().join("out.jpg"));
    assert!(matches!(e, PlotError::UnknownExtension(_)), "{e}");
    assert!(e.to_string().contains(".png or .svg"), "{e}");
    let e = error(vec![good.clone()], &root.path().join("out"));
    assert!(matches!(e, PlotError::UnknownExtension(_)), "{e}");

    let swingup = run_dir(
        root.path(),
        "swingup",
        "pendulum-swingup",
        1,
        10,
        &[(1, Some(1.0), None)],
    );
    let e = error(vec![good.clone(), swingup], &output);
    assert!(matches!(e, PlotError::MixedEnvs { .. }), "{e}");
    assert!(
        e.to_string().contains("ant") && e.to_string().contains("pendulum-swingup"),
        "{e}"
    );

    let no_returns = run_dir(root.path(), "none", "ant", 1, 10, &[(1, None, None)]);
    let e = error(vec![no_returns], &output);
    assert!(matches!(e, PlotError::NoValues { .. }), "{e}");

    let no_config = root.path().join("no-config");
    std::fs::create_dir_all(&no_config).unwrap();
    let e = error(vec![no_config], &output);
    assert!(e.to_string().contains("config.toml"), "{e}");

    assert!(!output.exists());
}
