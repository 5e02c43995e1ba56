//! Helpers the tests of the config and of the CLI share.

use super::*;

/// A preset's config as TOML tables, with run_id and run_dir set so that every key of it appears.
pub fn preset_table(preset: Preset) -> toml::Table {
    let mut config = Config::preset(preset);
    config.run.run_id = Some("base".into());
    config.run.run_dir = Some("runs/base".into());
    toml::from_str(&toml::to_string(&config).unwrap()).unwrap()
}

/// `(table, key, value)` of every field in a config table.
pub fn entries(table: &toml::Table) -> Vec<(String, String, toml::Value)> {
    let mut entries = Vec::new();
    for (section, fields) in table {
        for (key, value) in fields.as_table().unwrap() {
            entries.push((section.clone(), key.clone(), value.clone()));
        }
    }
    entries
}

/// Another valid spelling for each enum value, so a changed table still deserializes.
const OTHER_VARIANT: &[(&str, &str)] = &[
    ("pendulum-swingup", "ant"),
    ("gae", "rewards-to-go"),
    ("clip", "kl-penalty"),
    ("huber", "mse"),
    ("mse", "huber"),
    ("minibatch", "batch"),
    ("sample", "population"),
    ("sb3", "cleanrl"),
    ("cleanrl", "sb3"),
    ("learned", "fixed"),
    ("text", "json"),
    ("auto", "never"),
    ("fused", "candle"),
    ("tanh", "relu"),
    ("relu", "tanh"),
];

/// A copy of `value` that differs from it and still has a type its field accepts.
fn changed(key: &str, value: &toml::Value) -> toml::Value {
    use toml::Value;
    match value {
        Value::Integer(i) => Value::Integer(i + 1),
        Value::Float(x) => Value::Float(x + 0.25),
        Value::Boolean(b) => Value::Boolean(!b),
        Value::Array(items) => Value::Array(items.iter().map(|item| changed(key, item)).collect()),
        Value::String(s) if s == "off" => Value::Float(0.25),
        Value::String(s) if key == "run_id" || key == "run_dir" => {
            Value::String(format!("{s}-changed"))
        }
        Value::String(s) => match OTHER_VARIANT.iter().find(|(from, _)| from == s) {
            Some((_, to)) => Value::String(to.to_string()),
            None => panic!("{key} = {s:?}: add another spelling of this enum to OTHER_VARIANT"),
        },
        other => panic!("{key} = {other}: a value of this type is not expected in a config"),
    }
}

/// The preset's table with every value changed.
pub fn changed_table(preset: Preset) -> toml::Table {
    let mut table = preset_table(preset);
    for (_, fields) in table.iter_mut() {
        for (key, value) in fields.as_table_mut().unwrap().iter_mut() {
            *value = changed(key, value);
        }
    }
    table
}

/// The config's fields as a TOML table, the shape [`preset_table`] gives.
pub fn config_table(config: &Config) -> toml::Table {
    toml::from_str(&toml::to_string(config).unwrap()).unwrap()
}

/// A preset whose pairs (T, M, initial spread) are given by other members than `preset`'s.
pub fn other_preset(preset: Preset) -> Preset {
    match preset {
        Preset::Study => Preset::Sb3,
        Preset::Sb3 => Preset::CleanRl,
        Preset::CleanRl => Preset::Zoo,
        Preset::Zoo => Preset::Study,
    }
}
