//! Runs that differ only by seed form one group; a group is named by the settings that set it
//! apart from the others.

use std::collections::BTreeMap;

use super::runs::Run;

/// Keys of config.toml that do not make runs different settings: the seed and the run's names,
/// and how a run reports (its log lines, progress bar, TensorBoard files), which does not change
/// what it learns.
const IGNORED: &[(&str, &str)] = &[
    ("run", "seed"),
    ("run", "run_id"),
    ("run", "run_dir"),
    ("system", "log_format"),
    ("system", "progress"),
    ("system", "tensorboard"),
];

/// Runs of one setting, in the order given.
#[derive(Debug, Clone)]
pub struct Group<'a> {
    pub runs: Vec<&'a Run>,
    /// The config with the ignored keys taken out, which all its runs share.
    settings: toml::Table,
}

impl Group<'_> {
    /// The seeds of the runs, as their configs give them (`?` where one is missing).
    pub fn seeds(&self) -> Vec<String> {
        self.runs
            .iter()
            .map(|run| {
                run.config
                    .get("run")
                    .and_then(|r| r.get("seed"))
                    .map_or("?".into(), toml::Value::to_string)
            })
            .collect()
    }
}

/// `runs` grouped by their configs less the ignored keys, groups in the order of their first run.
pub fn group(runs: &[Run]) -> Vec<Group<'_>> {
    let mut groups: Vec<Group<'_>> = Vec::new();
    for run in runs {
        let settings = without_ignored(&run.config);
        match groups.iter_mut().find(|g| g.settings == settings) {
            Some(group) => group.runs.push(run),
            None => groups.push(Group {
                runs: vec![run],
                settings,
            }),
        }
    }
    groups
}

/// One legend name per group: the settings whose values differ between the groups
/// (`policy_lag=1, epochs=4`); with one group, the names of its run directories.
pub fn labels(groups: &[Group<'_>]) -> Vec<String> {
    if let [group] = groups {
        let names: Vec<String> = group.runs.iter().map(|run| run.name()).collect();
        return vec![match names.as_slice() {
            [a, b, c, _, ..] => format!("{a}, {b}, {c}, … ({} runs)", names.len()),
            _ => names.join(", "),
        }];
    }
    let flat: Vec<BTreeMap<String, String>> = groups.iter().map(|g| flatten(&g.settings)).collect();
    let keys: std::collections::BTreeSet<&String> = flat.iter().flat_map(|f| f.keys()).collect();
    let differing: Vec<&String> = keys
        .into_iter()
        .filter(|key| flat.iter().any(|f| f.get(*key) != flat[0].get(*key)))
        .collect();
    flat.iter()
        .map(|settings| {
            differing
                .iter()
                .map(|key| {
                    let short = key.rsplit('.').next().unwrap_or(key);
                    let value = settings.get(*key).map_or("unset", String::as_str);
                    format!("{short}={value}")
                })
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect()
}

fn without_ignored(config: &toml::Table) -> toml::Table {
    let mut settings = config.clone();
    for (section, key) in IGNORED {
        if let Some(toml::Value::Table(table)) = settings.get_mut(*section) {
            table.remove(*key);
        }
    }
    settings
}

/// `section.key` → the value as TOML writes it (strings without quotes).
fn flatten(table: &toml::Table) -> BTreeMap<String, String> {
    let mut flat = BTreeMap::new();
    for (key, value) in table {
        match value {
            toml::Value::Table(inner) => {
                for (inner_key, inner_value) in flatten(inner) {
                    flat.insert(format!("{key}.{inner_key}"), inner_value);
                }
            }
            toml::Value::String(s) => {
                flat.insert(key.clone(), s.clone());
            }
            other => {
                flat.insert(key.clone(), other.to_string());
            }
        }
    }
    flat
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::runs::Curve;
    use std::path::PathBuf;

    fn run(dir: &str, config: &str) -> Run {
        let config: toml::Table = config.parse().unwrap();
        Run {
            dir: PathBuf::from("/runs").join(dir),
            env: config["run"]["env"].as_str().unwrap().into(),
            config,
            curve: Curve::default(),
            eval: Curve::default(),
        }
    }

    fn config(seed: u64, run_id: &str, lag: u64, progress: &str) -> String {
        format!(
            "[run]\nenv = \"ant\"\nseed = {seed}\nrun_id = \"{run_id}\"\nrun_dir = \"/runs/{run_id}\"\n\
             [ppo]\nepochs = 10\n[system]\npolicy_lag = {lag}\nprogress = \"{progress}\"\n"
        )
    }

    /// Two runs that differ only in seed, names and progress bar are one group; a third with
    /// another policy lag is a second; the legend names each by the lag alone.
    #[test]
    fn seeds_group_and_settings_name_the_groups() {
        let runs = [
            run("a", &config(1, "a", 0, "never")),
            run("b", &config(2, "b", 0, "auto")),
            run("c", &config(1, "c", 1, "never")),
        ];
        let groups = group(&runs);
        assert_eq!(groups.len(), 2);
        let dirs = |g: &Group| g.runs.iter().map(|r| r.name()).collect::<Vec<_>>();
        assert_eq!(dirs(&groups[0]), ["a", "b"]);
        assert_eq!(dirs(&groups[1]), ["c"]);
        assert_eq!(groups[0].seeds(), ["1", "2"]);
        assert_eq!(labels(&groups), ["policy_lag=0", "policy_lag=1"]);
    }

    /// One group is named by its run directories; a setting one group lacks reads `unset`.
    #[test]
    fn one_group_is_named_by_its_runs_and_missing_keys_read_unset() {
        let runs = [
            run("s1", &config(1, "s1", 0, "never")),
            run("s2", &config(2, "s2", 0, "never")),
        ];
        assert_eq!(labels(&group(&runs)), ["s1, s2"]);
        let many: Vec<Run> = (1..=5)
            .map(|seed| run(&format!("s{seed}"), &config(seed, "x", 0, "never")))
            .collect();
        assert_eq!(labels(&group(&many)), ["s1, s2, s3, … (5 runs)"]);
        let older = run(
            "old",
            "[run]\nenv = \"ant\"\nseed = 1\n[ppo]\nepochs = 10\n[system]\n",
        );
        let newer = run("new", &config(1, "new", 0, "never"));
        let pair = [older, newer];
        assert_eq!(labels(&group(&pair)), ["policy_lag=unset", "policy_lag=0"]);
    }
}
