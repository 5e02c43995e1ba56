//! Seeded property tests of the config file: each preset's complete file, edited as text (bytes
//! inserted, deleted, overwritten, TOML punctuation and values spliced in) and as a table (a
//! value set to an edge of its type or to another type, a key dropped, an unknown or alias key
//! added), is read by [`Config::resolve`] into an error or a config that writes itself back as a
//! file that reads into the same config; never a panic.

use std::path::Path;

use super::test_support::preset_table;
use super::*;
use rng::fuzz::{hex, rounds, Mutator};

const PRESETS: [Preset; 4] = [Preset::Study, Preset::Sb3, Preset::CleanRl, Preset::Zoo];

/// TOML's punctuation, its special numbers, the edges of its integers, and the config's tables.
const TOML_TOKENS: &[&str] = &[
    "=",
    "\"",
    "'",
    "[",
    "]",
    "{",
    "}",
    ".",
    ",",
    "#",
    "\n",
    "'''",
    "\"\"\"",
    "\\u0000",
    "true",
    "false",
    "nan",
    "inf",
    "-inf",
    "-0.0",
    "1e308",
    "5e-324",
    "0",
    "-1",
    "0x7f",
    "1_000",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775808",
    "\"off\"",
    "[run]",
    "[ppo]",
    "[system]",
    "preset = \"sb3\"",
    "1979-05-27",
];

/// Reads config files as `learner --config` does, each from a new file in one directory.
struct Files {
    dir: tempfile::TempDir,
}

impl Files {
    fn resolve(&self, bytes: &[u8]) -> Result<ValidConfig, ConfigError> {
        let path = self.dir.path().join(CONFIG_FILE_NAME);
        // A new file each time: ext4 flushes a file rewritten in place when it is closed.
        let _ = std::fs::remove_file(&path);
        std::fs::write(&path, bytes).unwrap();
        Config::resolve(None, Some(&path), &Overrides::default())
    }

    /// `bytes` as a config file: an error (which must also display), or a config whose
    /// complete file reads back into the same config.
    fn check(&self, bytes: &[u8], what: &str) {
        let valid = match self.resolve(bytes) {
            Err(error) => {
                let _ = error.to_string();
                return;
            }
            Ok(valid) => valid,
        };
        let again = valid
            .to_toml_string()
            .map(|text| self.resolve(text.as_bytes()));
        match again {
            Ok(Ok(again)) => assert_eq!(again, valid, "{what}: {}", hex(bytes)),
            other => panic!(
                "{what}: accepted, but its complete file does not read back ({other:?}): {}",
                hex(bytes)
            ),
        }
    }
}

/// A value for a config key whose value is `like`: mostly an edge of its own type (an integer
/// 0, 1, at a width's maximum or negative; a float NaN, infinite, subnormal or huge; another
/// string; a list of edge integers), sometimes one of another type.
fn edge_value(m: &mut Mutator, like: Option<&toml::Value>) -> toml::Value {
    use toml::Value;
    const FLOATS: [f64; 9] = [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        0.0,
        -0.0,
        5e-324,
        1e308,
        -1.0,
        0.5,
    ];
    const STRINGS: [&str; 8] = [
        "off",
        "",
        "ant",
        "sb3",
        "mse",
        "tcp/127.0.0.1:7447",
        "é/..",
        "x y",
    ];
    let integer = |m: &mut Mutator| {
        let value = m.integer() as i64;
        Value::Integer(if m.below(2) == 0 {
            value
        } else {
            value.wrapping_neg()
        })
    };
    let kind = match like {
        Some(Value::Integer(_)) if m.below(4) != 0 => 0,
        Some(Value::Float(_)) if m.below(4) != 0 => 1,
        Some(Value::String(_)) if m.below(4) != 0 => 2,
        Some(Value::Array(_)) if m.below(4) != 0 => 4,
        _ => m.below(5),
    };
    match kind {
        0 => integer(m),
        1 => Value::Float(FLOATS[m.below(FLOATS.len())]),
        2 => Value::String(STRINGS[m.below(STRINGS.len())].into()),
        3 => Value::Boolean(m.below(2) == 0),
        _ => Value::Array((0..m.below(6)).map(|_| integer(m)).collect()),
    }
}

/// One table edit of `table`: a value replaced, a key dropped, or a key added (an unknown one,
/// or an alias of a field, which conflicts with the field if that is there too).
fn edit_table(m: &mut Mutator, table: &mut toml::Table) {
    if m.below(4) == 0 {
        let row = &names()[m.below(names().len())];
        let (section, field) = row.field.split_once('.').expect("table.key");
        let key = match row.aliases {
            [] => format!("{field}_unknown"),
            aliases => aliases[m.below(aliases.len())].to_owned(),
        };
        let fields = table
            .entry(section)
            .or_insert_with(|| toml::Table::new().into());
        fields
            .as_table_mut()
            .expect("a table")
            .insert(key, edge_value(m, None));
        return;
    }
    let sections: Vec<String> = table.keys().cloned().collect();
    let fields = table[&sections[m.below(sections.len())]]
        .as_table_mut()
        .expect("a table");
    let keys: Vec<String> = fields.keys().cloned().collect();
    let key = keys[m.below(keys.len())].clone();
    if m.below(3) == 0 {
        fields.remove(&key);
    } else {
        let value = edge_value(m, fields.get(&key));
        fields.insert(key, value);
    }
}

/// Invariant: whatever a config file holds, it is refused or read into a config whose complete
/// file reads back the same (see the module docs). 3 presets × (1500 text edits of the resolved
/// file + 1500 of the preset's table, and 1500 tables with one to three edits).
#[test]
fn edited_config_files_are_refused_or_read_back_the_same() {
    let files = Files {
        dir: tempfile::tempdir().unwrap(),
    };
    let mut m = Mutator::new(0xF4A3_0301);
    for preset in PRESETS {
        let table = preset_table(preset);
        let as_text = toml::to_string(&table).unwrap();
        files.check(as_text.as_bytes(), &format!("{preset:?}"));
        let resolved = files
            .resolve(as_text.as_bytes())
            .unwrap()
            .to_toml_string()
            .unwrap();
        for (name, valid) in [("resolved", &resolved), ("table", &as_text)] {
            for i in 0..rounds(1500) {
                let edited = m.mutate_with(valid.as_bytes(), TOML_TOKENS);
                files.check(&edited, &format!("{preset:?} {name}, text edit {i}"));
            }
        }
        for i in 0..rounds(1500) {
            let mut edited = table.clone();
            for _ in 0..1 + m.below(3) {
                edit_table(&mut m, &mut edited);
            }
            let text = toml::to_string(&edited).unwrap();
            files.check(text.as_bytes(), &format!("{preset:?}, table edit {i}"));
        }
    }
}

/// The edits reach validation, not only the TOML parser: many edited tables parse and are
/// refused by a range or consistency check, and some are accepted.
#[test]
fn table_edits_reach_the_checks() {
    let mut m = Mutator::new(0xF4A3_0302);
    let (mut checked, mut accepted) = (0, 0);
    for i in 0..rounds(600) {
        let mut edited = preset_table(PRESETS[i % 3]);
        edit_table(&mut m, &mut edited);
        let text = toml::to_string(&edited).unwrap();
        match ConfigFile::parse(&text, Path::new("edited.toml")) {
            Err(_) => {}
            Ok(file) => {
                let (preset, overrides) = file.into_parts();
                let mut config = Config::preset(preset.unwrap_or_default());
                config.apply(&overrides);
                match config.validate() {
                    Ok(_) => accepted += 1,
                    Err(_) => checked += 1,
                }
            }
        }
    }
    assert!(
        checked > 50 && accepted > 50,
        "{checked} refused by the checks, {accepted} accepted"
    );
}
