//! Seeded property tests of the study's readers of a run's metrics.jsonl ([`Series::parse`]) and
//! of its raw CSV ([`Series::from_csv`]): from valid files (a resumed run's metrics with a line
//! cut off, the CSV written from them) and thousands of edits of them, each reader gives an
//! error or a series whose steps increase and whose CSV reads back into the same CSV; never a
//! panic.

use std::path::Path;

use super::series::{Series, CSV_HEADER};
use crate::plot::{EVAL_RETURN, TRAIN_RETURN};
use learner::train::metric_names::{EVAL_RETURNS, GLOBAL_STEP, ITERATION, WALL_S};
use rng::fuzz::{hex, rounds, Mutator};
use serde_json::{json, Value};

/// A return as the metrics write it: a number, or null where it was not finite.
fn a_return(m: &mut Mutator) -> Value {
    match m.below(6) {
        0 => Value::Null,
        _ => json!(m.rng().uniform_range(-2000.0, 2000.0)),
    }
}

/// A run's metrics.jsonl: iterations in sessions, each after the first resuming a few
/// iterations back with its wall clock restarted, evaluation lines of their own, and a last
/// line cut off by a crash.
fn metrics(m: &mut Mutator) -> String {
    let mut lines = Vec::new();
    let mut iteration = 0u64;
    for _ in 0..1 + m.below(3) {
        iteration = iteration.saturating_sub(m.below(3) as u64);
        let mut wall = 0.0;
        for _ in 0..1 + m.below(6) {
            wall += m.rng().uniform_range(0.1, 30.0);
            let step = (iteration + 1) * 2048;
            let mut line = json!({
                ITERATION: iteration,
                GLOBAL_STEP: step,
                WALL_S: wall,
                TRAIN_RETURN: a_return(m),
            });
            if m.below(3) == 0 {
                let returns: Vec<Value> = (0..m.below(4)).map(|_| a_return(m)).collect();
                line[EVAL_RETURN] = a_return(m);
                line[EVAL_RETURNS] = Value::Array(returns);
            }
            lines.push(line.to_string());
            iteration += 1;
        }
    }
    let cut = lines.last().map_or(0, |last| m.below(last.len()));
    let mut text = lines.join("\n");
    text.truncate(text.len() - lines.last().map_or(0, |last| last.len() - cut));
    text
}

/// JSON's punctuation and edge values, and the metrics' keys.
const JSON_TOKENS: &[&str] = &[
    "{",
    "}",
    "[",
    "]",
    "\"",
    ":",
    ",",
    "\n",
    "null",
    "true",
    "1e999",
    "-1",
    "-0",
    "0.5",
    "1e-400",
    "18446744073709551615",
    "18446744073709551616",
    "\"global_step\"",
    "\"iteration\"",
    "\"system/wall_s\"",
    "\"eval/episodic_returns\"",
    "\"charts/episodic_return\"",
    "\\u0000",
];

/// The CSV's separators, float spellings Rust reads (and some it does not), and its header.
const CSV_TOKENS: &[&str] = &[
    ",",
    "\n",
    "\r\n",
    " ",
    "NaN",
    "inf",
    "-inf",
    "infinity",
    "-",
    "+",
    ".",
    "e",
    "1e999",
    "0x1",
    "18446744073709551616",
    "iteration",
    "eval_returns",
    "eval_return",
    CSV_HEADER,
];

/// `series`, read from `input` (`what` and its hex name it in a failure): its steps increase,
/// and its CSV reads back into the same CSV.
fn check_series(series: &Series, input: &str, what: &str) {
    let steps: Vec<u64> = series.points.iter().map(|p| p.global_step).collect();
    assert!(
        steps.windows(2).all(|w| w[0] < w[1]),
        "{what}: steps {steps:?} from {}",
        hex(input.as_bytes())
    );
    let csv = series.csv();
    let again = Series::from_csv(&csv, Path::new("again.csv")).map(|s| s.csv());
    assert!(
        matches!(&again, Ok(again) if *again == csv),
        "{what}: the CSV {csv:?} reads back as {again:?}; input {}",
        hex(input.as_bytes())
    );
}

/// Invariant: edited metrics files are refused or read into a series as [`check_series`] says.
/// 40 files × (every cut of the first 300 bytes, 800 edits) + 3000 random texts.
#[test]
fn metrics_are_refused_or_read_consistently() {
    let mut m = Mutator::new(0xF4A3_0401);
    let path = Path::new("metrics.jsonl");
    let check = |text: &str, what: &str| {
        if let Ok(series) = Series::parse(text, path) {
            check_series(&series, text, what);
        }
    };
    for case in 0..40 {
        let valid = metrics(&mut m);
        let series = Series::parse(&valid, path).unwrap_or_else(|e| panic!("case {case}: {e}"));
        check_series(&series, &valid, &format!("case {case}"));
        for len in (0..valid.len().min(300)).filter(|&len| valid.is_char_boundary(len)) {
            check(&valid[..len], &format!("case {case}, cut at {len}"));
        }
        for i in 0..rounds(800) {
            let edited = m.mutate_with(valid.as_bytes(), JSON_TOKENS);
            check(
                &String::from_utf8_lossy(&edited),
                &format!("case {case}, edit {i}"),
            );
        }
    }
    for i in 0..rounds(3000) {
        let random = m.random(200);
        check(&String::from_utf8_lossy(&random), &format!("random {i}"));
    }
}

/// Invariant: edited raw CSVs are refused, or read into a series as [`check_series`] says and
/// only under one of the two headers the CSV has had. 40 CSVs × (every cut, 1000 edits), and
/// 3000 random texts behind a valid header.
#[test]
fn raw_csv_is_refused_or_reads_back_the_same() {
    let mut m = Mutator::new(0xF4A3_0402);
    let path = Path::new("seed-1.csv");
    let five_columns = CSV_HEADER.rsplit_once(',').expect("six columns").0;
    let check = |text: &str, what: &str| {
        if let Ok(series) = Series::from_csv(text, path) {
            let header = text.lines().next().unwrap_or_default();
            assert!(
                header == CSV_HEADER || header == five_columns,
                "{what}: read under the header {header:?}: {}",
                hex(text.as_bytes())
            );
            check_series(&series, text, what);
        }
    };
    for case in 0..40 {
        let series = Series::parse(&metrics(&mut m), Path::new("metrics.jsonl")).unwrap();
        let valid = series.csv();
        check(&valid, &format!("case {case}"));
        for len in (0..valid.len()).filter(|&len| valid.is_char_boundary(len)) {
            check(&valid[..len], &format!("case {case}, cut at {len}"));
        }
        for i in 0..rounds(1000) {
            let edited = m.mutate_with(valid.as_bytes(), CSV_TOKENS);
            check(
                &String::from_utf8_lossy(&edited),
                &format!("case {case}, edit {i}"),
            );
        }
    }
    for i in 0..rounds(3000) {
        let random = String::from_utf8_lossy(&m.random(120)).into_owned();
        check(&format!("{CSV_HEADER}\n{random}"), &format!("random {i}"));
    }
}
