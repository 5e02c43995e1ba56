//! Test support: the reference numbers the math, loss and optimizer tests match:
//! `testdata/ppo_golden.json` (computed with Stable-Baselines3 and PyTorch) and
//! `tools/reference/ppo_extra.json` (plain NumPy, from `tools/reference/ppo_extra.py`, for the
//! pieces SB3 has no counterpart of).

use serde_json::Value;

fn read(path: &str) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parse {path}: {e}"))
}

pub fn golden() -> Value {
    read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/testdata/ppo_golden.json"
    ))
}

pub fn extra() -> Value {
    read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tools/reference/ppo_extra.json"
    ))
}

pub fn f64s(value: &Value) -> Vec<f64> {
    value
        .as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

pub fn f32s(value: &Value) -> Vec<f32> {
    f64s(value).into_iter().map(|x| x as f32).collect()
}
