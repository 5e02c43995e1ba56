//! One run directory as the plot sees it: its config.toml as a table, its environment, and the
//! curves of one metric read from its metrics.jsonl.

use std::path::{Path, PathBuf};

use super::{PlotError, XAxis};
use learner::config::CONFIG_FILE_NAME;
use learner::train::metric_names;
pub use learner::train::METRICS_FILE;

/// The line keys of the two x axes.
const STEP_KEY: &str = metric_names::GLOBAL_STEP;
const WALL_KEY: &str = metric_names::WALL_S;

/// A line of metrics.jsonl: its 1-based number and its object.
type Line = (usize, serde_json::Map<String, serde_json::Value>);

/// Points of one metric of one run, x strictly increasing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Curve {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// A run directory, read.
#[derive(Debug, Clone)]
pub struct Run {
    pub dir: PathBuf,
    /// The resolved config, as written by the learner.
    pub config: toml::Table,
    /// `[run] env`, as spelled in config.toml.
    pub env: String,
    /// The metric asked for.
    pub curve: Curve,
    /// `eval/episodic_return`, when the metric is the train return and the run evaluated.
    pub eval: Curve,
}

impl Run {
    /// Reads `dir`'s config.toml and the `metric` (and `eval`, if given) curves of its
    /// metrics.jsonl over `x`.
    pub fn read(dir: &Path, x: XAxis, metric: &str, eval: Option<&str>) -> Result<Self, PlotError> {
        let config_path = dir.join(CONFIG_FILE_NAME);
        let text = std::fs::read_to_string(&config_path).map_err(|source| PlotError::Read {
            path: config_path.clone(),
            source,
        })?;
        let config: toml::Table = text.parse().map_err(|source| PlotError::Config {
            path: config_path.clone(),
            source,
        })?;
        let env = config
            .get("run")
            .and_then(|run| run.get("env"))
            .and_then(toml::Value::as_str)
            .ok_or_else(|| PlotError::NoEnv(config_path.clone()))?
            .to_string();
        let metrics_path = dir.join(METRICS_FILE);
        let text = std::fs::read_to_string(&metrics_path).map_err(|source| PlotError::Read {
            path: metrics_path.clone(),
            source,
        })?;
        let lines = parse_lines(&text, &metrics_path)?;
        let curve = curve_of(&lines, x, metric, &metrics_path)?;
        if curve.x.is_empty() {
            return Err(PlotError::NoValues {
                path: metrics_path,
                metric: metric.to_string(),
            });
        }
        let eval = match eval {
            Some(eval) => curve_of(&lines, x, eval, &metrics_path)?,
            None => Curve::default(),
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            config,
            env,
            curve,
            eval,
        })
    }

    /// The directory's last component, to name the run in a legend.
    pub fn name(&self) -> String {
        self.dir
            .file_name()
            .unwrap_or(self.dir.as_os_str())
            .to_string_lossy()
            .into_owned()
    }
}

/// The lines of a metrics.jsonl; blank lines are skipped.
fn parse_lines(text: &str, path: &Path) -> Result<Vec<Line>, PlotError> {
    let mut lines = Vec::new();
    for (index, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |why: String| PlotError::BadLine {
            path: path.to_path_buf(),
            line: index + 1,
            why,
        };
        match serde_json::from_str(line) {
            Ok(serde_json::Value::Object(object)) => lines.push((index + 1, object)),
            Ok(_) => return Err(bad("not a JSON object".into())),
            Err(error) => return Err(bad(error.to_string())),
        }
    }
    if lines.is_empty() {
        return Err(PlotError::EmptyMetrics(path.to_path_buf()));
    }
    Ok(lines)
}

/// The `metric` of every line that has a number for it (a null, as written for an iteration
/// where no episode ended or a value was not finite, is skipped), over `x`.
///
/// A resumed run appends to the file: the iterations after its last checkpoint are written
/// twice, and `system/wall_s` restarts at the resume. So a step that does not advance drops the
/// points it repeats (the later session's values are the ones the run continued from), and wall
/// seconds add up over the sessions (each session's last wall time is added to the ones after).
fn curve_of(lines: &[Line], x: XAxis, metric: &str, path: &Path) -> Result<Curve, PlotError> {
    let mut points: Vec<(f64, f64, Option<f64>)> = Vec::new();
    let mut wall_offset = 0.0;
    let mut last_wall: Option<f64> = None;
    for (number, line) in lines {
        let number_of = |key: &str| {
            line.get(key)
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| PlotError::BadLine {
                    path: path.to_path_buf(),
                    line: *number,
                    why: format!("no number for `{key}`"),
                })
        };
        let step = number_of(STEP_KEY)?;
        let wall = match x {
            XAxis::Wall => {
                let wall = number_of(WALL_KEY)?;
                if last_wall.is_some_and(|last| wall < last) {
                    wall_offset += last_wall.unwrap_or(0.0);
                }
                last_wall = Some(wall);
                Some(wall + wall_offset)
            }
            XAxis::Steps => None,
        };
        while points.last().is_some_and(|&(last, _, _)| last >= step) {
            points.pop();
        }
        if let Some(y) = line.get(metric).and_then(serde_json::Value::as_f64) {
            points.push((step, y, wall));
        }
    }
    let mut curve = Curve::default();
    for (step, y, wall) in points {
        let x = wall.unwrap_or(step);
        // Wall time is stamped at the end of an iteration, so two points never share it; a
        // repeat would only come from a clock that did not advance, and is dropped.
        if curve.x.last().is_some_and(|&last| last >= x) {
            continue;
        }
        curve.x.push(x);
        curve.y.push(y);
    }
    Ok(curve)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(text: &str) -> Vec<Line> {
        parse_lines(text, Path::new("m.jsonl")).unwrap()
    }

    /// Invariant: nulls are skipped; a resumed run's repeated iterations keep the later values;
    /// wall seconds add up over sessions.
    #[test]
    fn curves_skip_nulls_and_follow_a_resume() {
        let text = r#"{"global_step":1,"system/wall_s":1.0,"r":10}
{"global_step":2,"system/wall_s":2.0,"r":null}
{"global_step":3,"system/wall_s":3.0,"r":30}
{"global_step":4,"system/wall_s":4.0,"r":40}
{"global_step":3,"system/wall_s":0.5,"r":31}
{"global_step":4,"system/wall_s":1.5,"r":41}
"#;
        let steps = curve_of(&lines(text), XAxis::Steps, "r", Path::new("m")).unwrap();
        assert_eq!(steps.x, [1.0, 3.0, 4.0]);
        assert_eq!(steps.y, [10.0, 31.0, 41.0]);
        let wall = curve_of(&lines(text), XAxis::Wall, "r", Path::new("m")).unwrap();
        assert_eq!(wall.x, [1.0, 4.5, 5.5]);
        assert_eq!(wall.y, [10.0, 31.0, 41.0]);
    }

    /// A line without its x value, or that is not an object, is refused with its number.
    #[test]
    fn bad_lines_are_named() {
        let missing = curve_of(
            &lines("{\"global_step\":1,\"r\":1}\n{\"r\":2}\n"),
            XAxis::Steps,
            "r",
            Path::new("m"),
        )
        .unwrap_err();
        assert!(
            matches!(missing, PlotError::BadLine { line: 2, .. }),
            "{missing}"
        );
        assert!(missing.to_string().contains("global_step"), "{missing}");
        let not_object = parse_lines("{}\n[1]\n", Path::new("m")).unwrap_err();
        assert!(
            matches!(not_object, PlotError::BadLine { line: 2, .. }),
            "{not_object}"
        );
    }
}
