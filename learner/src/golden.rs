//! Test support: the reference numbers of `testdata/ppo_golden.json` (computed with
//! Stable-Baselines3 and PyTorch), which the math, loss and optimizer tests match.

use serde_json::Value;

pub fn golden() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/ppo_golden.json");
    let text = std::fs::read_to_string(path).expect("read golden file");
    serde_json::from_str(&text).expect("parse golden file")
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
