//! A run's metrics.jsonl as the study reads it: per iteration the env steps, the wall seconds
//! since the run started (added up over resumed sessions), the training return and, where the
//! run evaluated, the evaluation return and each evaluated episode's return. The chapter's raw
//! data is this series as CSV ([`Series::csv`], read back by [`Series::from_csv`]), so that a
//! chapter can be written again from the repository alone.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::plot::runs::METRICS_FILE;
use crate::plot::{EVAL_RETURN, TRAIN_RETURN};
use learner::train::metric_names::{EVAL_RETURNS, GLOBAL_STEP as STEP, ITERATION, WALL_S as WALL};

/// The header of a run's raw CSV: the columns [`Series::csv`] writes and [`Series::from_csv`]
/// reads. `eval_returns` holds the evaluated episodes' returns separated by spaces.
pub const CSV_HEADER: &str = "iteration,global_step,wall_s,train_return,eval_return,eval_returns";

/// The header of the raw CSVs written before the `eval_returns` column existed.
const FIVE_COLUMN_HEADER: &str = "iteration,global_step,wall_s,train_return,eval_return";

/// Why a metrics file could not be read.
#[derive(Debug, Error)]
pub enum SeriesError {
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}, line {line}: {why}", path.display())]
    BadLine {
        path: PathBuf,
        line: usize,
        why: String,
    },
}

/// One iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    pub iteration: u64,
    pub global_step: u64,
    /// Seconds since the run's first session started, the sessions' times added up.
    pub wall_s: f64,
    /// Mean return of the training episodes that ended in the iteration.
    pub train: Option<f64>,
    /// The deterministic evaluation logged at this iteration, if one was: its mean return.
    pub eval: Option<f64>,
    /// That evaluation's episode returns, in episode order (empty for runs that logged none).
    pub eval_returns: Vec<f64>,
}

/// The iterations of one run, steps strictly increasing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    pub points: Vec<Point>,
}

impl Series {
    /// `dir`'s metrics.jsonl; an empty series when the run has none yet.
    pub fn read(dir: &Path) -> Result<Self, SeriesError> {
        let path = dir.join(METRICS_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => Self::parse(&text, &path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::default()),
            Err(source) => Err(SeriesError::Read { path, source }),
        }
    }

    /// The lines of a metrics.jsonl; `path` names it in errors.
    ///
    /// As `learner plot` reads it: a resumed run appends, so the iterations after its last
    /// checkpoint appear twice and `system/wall_s` restarts with each session. A step that does
    /// not advance drops the points it repeats (the run continued from the later ones); each
    /// session's last wall time is added to the ones after. A line cut off by a crash (the last,
    /// without its newline) is skipped, as the resume redoes that iteration.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SeriesError> {
        let mut points: Vec<Point> = Vec::new();
        let (mut offset, mut last_wall) = (0.0, None::<f64>);
        let complete = text.rfind('\n').map_or("", |end| &text[..=end]);
        for (index, line) in complete.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let bad = |why: String| SeriesError::BadLine {
                path: path.to_path_buf(),
                line: index + 1,
                why,
            };
            let object: serde_json::Map<String, serde_json::Value> =
                serde_json::from_str(line).map_err(|e| bad(e.to_string()))?;
            let integer = |key: &str| {
                object
                    .get(key)
                    .and_then(serde_json::Value::as_u64)
                    .ok_or_else(|| bad(format!("no integer `{key}`")))
            };
            let step = integer(STEP)?;
            // Only the step is required: a line of another kind (an evaluation written on its
            // own) keeps the iteration and wall time of the one before.
            let last = points.last();
            let iteration = object.get(ITERATION).and_then(serde_json::Value::as_u64);
            let iteration = iteration.unwrap_or(last.map_or(0, |p| p.iteration));
            let wall = object.get(WALL).and_then(serde_json::Value::as_f64);
            let wall = wall.unwrap_or(last_wall.unwrap_or(0.0));
            if last_wall.is_some_and(|last| wall < last) {
                offset += last_wall.unwrap_or(0.0);
            }
            last_wall = Some(wall);
            while points.last().is_some_and(|p| p.global_step >= step) {
                points.pop();
            }
            let number = |key: &str| object.get(key).and_then(serde_json::Value::as_f64);
            let eval_returns = match object.get(EVAL_RETURNS) {
                None => Vec::new(),
                Some(values) => values
                    .as_array()
                    .and_then(|values| {
                        values
                            .iter()
                            // A return that was not finite is written as null.
                            .map(|v| {
                                if v.is_null() {
                                    Some(f64::NAN)
                                } else {
                                    v.as_f64()
                                }
                            })
                            .collect::<Option<Vec<f64>>>()
                    })
                    .ok_or_else(|| bad(format!("`{EVAL_RETURNS}` is not an array of numbers")))?,
            };
            points.push(Point {
                iteration,
                global_step: step,
                wall_s: offset + wall,
                train: number(TRAIN_RETURN),
                eval: number(EVAL_RETURN),
                eval_returns,
            });
        }
        Ok(Self { points })
    }

    /// Env steps of the last iteration (0 before the first).
    pub fn steps(&self) -> u64 {
        self.points.last().map_or(0, |p| p.global_step)
    }

    /// Wall seconds of the run, all sessions (0 before the first iteration).
    pub fn wall_s(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.wall_s)
    }

    /// Whether any iteration logged an evaluation.
    pub fn evaluated(&self) -> bool {
        self.points.iter().any(|p| p.eval.is_some())
    }

    /// The series as CSV: what the chapter's numbers are computed from, in a compact form
    /// (returns and seconds to 3 decimals). [`Series::from_csv`] reads it back, and the chapter is
    /// always computed from what that reads, so a chapter written from the run directories and
    /// one written from the committed CSVs are the same.
    pub fn csv(&self) -> String {
        let mut out = format!("{CSV_HEADER}\n");
        let cell = |value: Option<f64>| value.map_or(String::new(), |v| format!("{v:.3}"));
        for p in &self.points {
            let episodes: Vec<String> = p.eval_returns.iter().map(|v| format!("{v:.3}")).collect();
            let _ = writeln!(
                out,
                "{},{},{:.3},{},{},{}",
                p.iteration,
                p.global_step,
                p.wall_s,
                cell(p.train),
                cell(p.eval),
                episodes.join(" ")
            );
        }
        out
    }

    /// A raw CSV written by [`Series::csv`]; `path` names it in errors. Files written before
    /// the `eval_returns` column existed (five columns) read with no episode returns.
    pub fn from_csv(text: &str, path: &Path) -> Result<Self, SeriesError> {
        let bad = |line: usize, why: String| SeriesError::BadLine {
            path: path.to_path_buf(),
            line,
            why,
        };
        let mut lines = text.lines();
        let header = lines.next().unwrap_or_default();
        if header != CSV_HEADER && header != FIVE_COLUMN_HEADER {
            return Err(bad(1, format!("the header is not `{CSV_HEADER}`")));
        }
        let columns = header.split(',').count();
        let mut points: Vec<Point> = Vec::new();
        for (index, line) in lines.enumerate() {
            let number = index + 2;
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != columns {
                return Err(bad(number, format!("{} cells, not {columns}", cells.len())));
            }
            let float = |text: &str, name: &str| -> Result<f64, SeriesError> {
                text.parse::<f64>()
                    .map_err(|_| bad(number, format!("`{name}` is not a number: {text:?}")))
            };
            let optional = |text: &str, name: &str| -> Result<Option<f64>, SeriesError> {
                (!text.is_empty()).then(|| float(text, name)).transpose()
            };
            let integer = |text: &str, name: &str| -> Result<u64, SeriesError> {
                text.parse::<u64>()
                    .map_err(|_| bad(number, format!("`{name}` is not an integer: {text:?}")))
            };
            let eval_returns = match cells.get(5) {
                Some(episodes) if !episodes.is_empty() => episodes
                    .split(' ')
                    .map(|v| float(v, "eval_returns"))
                    .collect::<Result<Vec<f64>, _>>()?,
                _ => Vec::new(),
            };
            let point = Point {
                iteration: integer(cells[0], "iteration")?,
                global_step: integer(cells[1], "global_step")?,
                wall_s: float(cells[2], "wall_s")?,
                train: optional(cells[3], "train_return")?,
                eval: optional(cells[4], "eval_return")?,
                eval_returns,
            };
            if points
                .last()
                .is_some_and(|last| last.global_step >= point.global_step)
            {
                return Err(bad(number, "global_step does not increase".into()));
            }
            points.push(point);
        }
        Ok(Self { points })
    }

    /// The last evaluation of the run, if its last iteration was evaluated (a run that
    /// evaluates always evaluates its last iteration's policy): its mean and episode returns.
    pub fn final_eval(&self) -> Option<(f64, &[f64])> {
        let last = self.points.last()?;
        Some((last.eval?, &last.eval_returns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Series {
        Series::parse(text, Path::new("m.jsonl")).unwrap()
    }

    /// Invariant: a resumed run's repeated iterations keep the later session's values, wall
    /// seconds add up over sessions, and a line cut off by a crash is left out.
    #[test]
    fn a_resume_is_followed() {
        let text = r#"{"iteration":0,"global_step":10,"system/wall_s":1.0,"charts/episodic_return":-5}
{"iteration":1,"global_step":20,"system/wall_s":2.0,"charts/episodic_return":null}
{"iteration":2,"global_step":30,"system/wall_s":3.0,"charts/episodic_return":7}
{"iteration":1,"global_step":20,"system/wall_s":0.5,"charts/episodic_return":1,"eval/episodic_return":9,"eval/episodic_returns":[8.5,9.5]}
{"iteration":2,"global_step":30,"system/wall_s":1.5,"charts/episodic_return":2}
{"iteration":3,"global_step":40,"system/wa"#;
        let series = parse(text);
        let steps: Vec<u64> = series.points.iter().map(|p| p.global_step).collect();
        assert_eq!(steps, [10, 20, 30]);
        let walls: Vec<f64> = series.points.iter().map(|p| p.wall_s).collect();
        assert_eq!(walls, [1.0, 3.5, 4.5]);
        assert_eq!(series.points[1].train, Some(1.0));
        assert_eq!(series.points[1].eval, Some(9.0));
        assert_eq!((series.steps(), series.wall_s()), (30, 4.5));
        assert!(series.evaluated());
        assert_eq!(series.points[1].eval_returns, [8.5, 9.5]);
        assert_eq!(
            series.csv(),
            "iteration,global_step,wall_s,train_return,eval_return,eval_returns\n\
             0,10,1.000,-5.000,,\n1,20,3.500,1.000,9.000,8.500 9.500\n2,30,4.500,2.000,,\n"
        );
        let read = Series::from_csv(&series.csv(), Path::new("seed-1.csv")).unwrap();
        assert_eq!(read, series, "the CSV holds every value to 3 decimals");
        assert_eq!(
            read.final_eval(),
            None,
            "the last iteration was not evaluated"
        );
    }

    /// The CSV round-trips at its precision; the final evaluation is the last iteration's;
    /// a CSV of the five columns written before episode returns were kept reads without them.
    #[test]
    fn raw_csv_round_trips() {
        let text = "{\"iteration\":0,\"global_step\":10,\"system/wall_s\":1.0,\"charts/episodic_return\":-5,\"eval/episodic_return\":-2,\"eval/episodic_returns\":[-1.0,-3.0]}\n\
                    {\"iteration\":1,\"global_step\":20,\"system/wall_s\":2.0,\"charts/episodic_return\":null,\"eval/episodic_return\":4.1234,\"eval/episodic_returns\":[4.0,null]}\n";
        let series = parse(text);
        let csv = series.csv();
        assert!(csv.ends_with("\n1,20,2.000,,4.123,4.000 NaN\n"), "{csv}");
        let read = Series::from_csv(&csv, Path::new("r.csv")).unwrap();
        let (mean, episodes) = read.final_eval().unwrap();
        assert_eq!(mean, 4.123);
        assert_eq!(episodes[0], 4.0);
        assert!(episodes[1].is_nan());
        assert_eq!(read.csv(), csv, "written again, the same bytes");
        let old = "iteration,global_step,wall_s,train_return,eval_return\n0,10,1.000,-5.000,\n";
        let old = Series::from_csv(old, Path::new("old.csv")).unwrap();
        assert_eq!(old.points[0].train, Some(-5.0));
        assert!(old.points[0].eval_returns.is_empty());
    }

    /// A raw CSV with a wrong header, a short row, a cell that is not a number or steps that do
    /// not increase is refused with the line named.
    #[test]
    fn bad_csv_is_named() {
        let error = |text: &str| {
            Series::from_csv(text, Path::new("r.csv"))
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            error("step,return\n"),
            format!("r.csv, line 1: the header is not `{CSV_HEADER}`")
        );
        let head = format!("{CSV_HEADER}\n");
        // Regression (found by `fuzz_tests::raw_csv_is_refused_or_reads_back_the_same`): a
        // header cut off within its fifth name was taken for the five-column one.
        assert_eq!(
            error("iteration,global_step,wall_s,train_return,eval_ret\n0,10,1.000,,\n"),
            format!("r.csv, line 1: the header is not `{CSV_HEADER}`")
        );
        assert_eq!(
            error(&format!("{head}0,10,1.0\n")),
            "r.csv, line 2: 3 cells, not 6"
        );
        assert_eq!(
            error(&format!("{head}0,10,x,,,\n")),
            "r.csv, line 2: `wall_s` is not a number: \"x\""
        );
        assert_eq!(
            error(&format!("{head}0,10,1.0,,,\n1,10,2.0,,,\n")),
            "r.csv, line 3: global_step does not increase"
        );
    }

    /// A complete line without a step or not JSON is refused with its number.
    #[test]
    fn bad_lines_are_named() {
        let error = Series::parse(
            "{\"iteration\":0,\"global_step\":1,\"system/wall_s\":1}\n{\"iteration\":1,\"system/wall_s\":2}\n",
            Path::new("m.jsonl"),
        )
        .unwrap_err();
        assert_eq!(
            error.to_string(),
            "m.jsonl, line 2: no integer `global_step`"
        );
        let error = Series::parse("[1]\n", Path::new("m.jsonl")).unwrap_err();
        assert!(
            error.to_string().starts_with("m.jsonl, line 1: "),
            "{error}"
        );
    }

    /// A run without metrics is an empty series, not an error.
    #[test]
    fn no_metrics_is_empty() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(Series::read(dir.path()).unwrap(), Series::default());
    }
}
