//! A grid file: which environments, seeds and settings a study trains, read and checked in full
//! before anything trains.
//!
//! ```toml
//! name = "surrogates"
//! description = "…"                  # optional, the chapter's first paragraph
//! seeds = [1, 2, 3]
//! kind = "table"                     # or "heatmap", with [heatmap] x = "ppo.learning_rate", y = "ppo.clip"
//!
//! [config.ppo]                       # optional: overrides of every setting, over the study preset
//! epochs = 10
//!
//! [[env]]
//! name = "pendulum-swingup"
//! total_steps = 2_000_000
//!
//! [[setting]]
//! name = "clip"                      # its run directories' name
//! label = "PPO-clip, ε = 0.2"        # its name in tables and legends
//! paper_score = 0.82                 # optional: the PPO paper's Table 1 score
//! preset = "zoo"                     # optional: the preset it starts from on each env (study)
//! config.ppo = { objective = "clip" }
//! ```
//!
//! A setting's `config` is the config file's own `[run]`/`[ppo]`/`[system]` tables
//! ([`Overrides`]), so every config field, also one added after this module, is a grid field,
//! and an unknown key or value (an objective this build does not know) is refused by the
//! config's own parser, with the file, line and allowed values named.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

use learner::config::{Config, ConfigError, LogFormat, Overrides, Preset, Progress, ValidConfig};
use protocol::EnvId;

/// Why a grid file was refused; every message starts with the file.
#[derive(Debug, Error)]
pub enum GridError {
    /// The file could not be read.
    #[error("cannot read grid file {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Not TOML, a missing or unknown key, or a value of the wrong type or not allowed (the
    /// toml crate's message gives line, column and the allowed values).
    #[error("{}: {source}", path.display())]
    Parse {
        path: PathBuf,
        source: toml::de::Error,
    },
    /// A value that parses but makes no grid.
    #[error("{}: {key}: {why}", path.display())]
    Invalid {
        path: PathBuf,
        key: String,
        why: String,
    },
    /// A setting's config is refused by the config's validation.
    #[error("{}: setting `{setting}` on {env}, seed {seed}: {source}", path.display())]
    Config {
        path: PathBuf,
        setting: String,
        env: &'static str,
        seed: u64,
        source: Box<ConfigError>,
    },
}

/// What the chapter shows besides the tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// Tables and learning curves only.
    #[default]
    Table,
    /// Also a heat map of the final evaluation return over two config fields.
    Heatmap,
}

/// The two config fields of a heat map, as `table.key`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeatmapAxes {
    /// The field along the columns.
    pub x: String,
    /// The field along the rows.
    pub y: String,
}

/// The file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    name: String,
    description: Option<String>,
    seeds: Vec<u64>,
    #[serde(default)]
    kind: Kind,
    heatmap: Option<HeatmapAxes>,
    #[serde(default)]
    config: Overrides,
    /// The setting every other is compared with; the first when not given.
    baseline: Option<String>,
    env: Vec<GridEnv>,
    setting: Vec<SettingFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SettingFile {
    name: String,
    label: String,
    paper_score: Option<f64>,
    /// `"<grid>/<setting>"`: this setting's runs are that grid's setting's, in its runs
    /// directory beside this grid's (the configs must be the same).
    runs_of: Option<String>,
    preset: Option<Preset>,
    #[serde(default)]
    config: Overrides,
}

/// One environment of the grid and its step budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridEnv {
    /// The environment, as `--env` spells it.
    pub name: EnvId,
    /// `run.total_steps` of every run on it.
    pub total_steps: u64,
    /// `system.eval_every` of every run on it (a setting may still change it): the evaluation
    /// curves, "solved" and the final evaluation are measured on these evaluations.
    pub eval_every: Option<u64>,
}

/// One setting: a name, a label and the config it changes.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    /// Its run directories' name, and the key the grid file refers to it by.
    pub name: String,
    /// Its name in tables and legends.
    pub label: String,
    /// The PPO paper's Table 1 normalized score, shown beside ours.
    pub paper_score: Option<f64>,
    /// Another grid's setting whose runs this setting shares: (grid, setting).
    pub runs_of: Option<(String, String)>,
    /// The preset its runs start from on their environment, under the grid's common overrides.
    pub preset: Preset,
    /// Layered over the grid's common overrides.
    overrides: Overrides,
}

/// A checked grid.
#[derive(Debug, Clone)]
pub struct Grid {
    /// The file as given on the command line (the chapter names it in its command).
    pub path: PathBuf,
    /// The grid's name: the chapter's file name and the default runs directory.
    pub name: String,
    pub description: Option<String>,
    pub seeds: Vec<u64>,
    pub envs: Vec<GridEnv>,
    pub settings: Vec<Setting>,
    /// Set when `kind = "heatmap"`.
    pub heatmap: Option<HeatmapAxes>,
    /// Index of the setting every other is compared with.
    pub baseline: usize,
    /// Overrides of every setting, under the setting's own.
    common: Overrides,
}

/// Whether `name` can name a directory and a file on its own: letters, digits, `.`, `_`, `-`,
/// not starting with a dot.
fn usable_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

const NAME_RULE: &str =
    "must be 1 to 64 letters, digits, '.', '_' or '-', not starting with '.' (it names directories)";

impl Grid {
    /// Reads and checks the grid file at `path`.
    pub fn load(path: &Path) -> Result<Self, GridError> {
        let text = std::fs::read_to_string(path).map_err(|source| GridError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and checks `text`; `path` names the file in errors and in the chapter.
    pub fn parse(text: &str, path: &Path) -> Result<Self, GridError> {
        let file: GridFile = toml::from_str(text).map_err(|source| GridError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        let invalid = |key: &str, why: String| GridError::Invalid {
            path: path.to_path_buf(),
            key: key.to_string(),
            why,
        };
        if !usable_name(&file.name) {
            return Err(invalid("name", format!("{:?} {NAME_RULE}", file.name)));
        }
        if file.seeds.is_empty() {
            return Err(invalid("seeds", "give at least one seed".into()));
        }
        if let Some(seed) = first_repeat(file.seeds.iter()) {
            return Err(invalid("seeds", format!("seed {seed} is given twice")));
        }
        if file.env.is_empty() {
            return Err(invalid("env", "give at least one [[env]]".into()));
        }
        if let Some(env) = first_repeat(file.env.iter().map(|e| e.name.name())) {
            return Err(invalid("env", format!("{env} is given twice")));
        }
        if file.setting.is_empty() {
            return Err(invalid("setting", "give at least one [[setting]]".into()));
        }
        let mut settings = Vec::new();
        for (index, s) in file.setting.into_iter().enumerate() {
            let key = format!("setting[{index}]");
            if !usable_name(&s.name) {
                return Err(invalid(
                    &format!("{key}.name"),
                    format!("{:?} {NAME_RULE}", s.name),
                ));
            }
            let key = format!("setting `{}`", s.name);
            if s.label.trim().is_empty() {
                return Err(invalid(&format!("{key}.label"), "must not be empty".into()));
            }
            if s.paper_score.is_some_and(|score| !score.is_finite()) {
                return Err(invalid(
                    &format!("{key}.paper_score"),
                    "must be a finite number".into(),
                ));
            }
            check_run_keys(&s.config).map_err(|field| {
                invalid(&format!("{key}.config.run.{field}"), grid_owned(field))
            })?;
            let runs_of = match &s.runs_of {
                None => None,
                Some(text) => match text.split_once('/') {
                    Some((grid, setting)) if usable_name(grid) && usable_name(setting) => {
                        Some((grid.to_string(), setting.to_string()))
                    }
                    _ => {
                        return Err(invalid(
                            &format!("{key}.runs_of"),
                            format!(
                                "{text:?} must be \"<grid>/<setting>\", each of which {NAME_RULE}"
                            ),
                        ))
                    }
                },
            };
            settings.push(Setting {
                name: s.name,
                label: s.label,
                paper_score: s.paper_score,
                runs_of,
                preset: s.preset.unwrap_or(Preset::Study),
                overrides: s.config,
            });
        }
        check_run_keys(&file.config)
            .map_err(|field| invalid(&format!("config.run.{field}"), grid_owned(field)))?;
        if let Some(name) = first_repeat(settings.iter().map(|s| &s.name)) {
            return Err(invalid(
                "setting",
                format!("two settings are named `{name}`"),
            ));
        }
        let heatmap = match (file.kind, file.heatmap) {
            (Kind::Heatmap, Some(axes)) => Some(axes),
            (Kind::Heatmap, None) => {
                return Err(invalid(
                    "heatmap",
                    "kind = \"heatmap\" needs [heatmap] with x and y, the config fields of its axes (\"ppo.clip\")".into(),
                ))
            }
            (Kind::Table, Some(_)) => {
                return Err(invalid(
                    "heatmap",
                    "given without kind = \"heatmap\": add it, or remove [heatmap]".into(),
                ))
            }
            (Kind::Table, None) => None,
        };
        let baseline = match &file.baseline {
            None => 0,
            Some(name) => settings
                .iter()
                .position(|s| &s.name == name)
                .ok_or_else(|| {
                    invalid(
                        "baseline",
                        format!(
                            "names no setting of the grid: {name:?} (the settings are {})",
                            settings
                                .iter()
                                .map(|s| s.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    )
                })?,
        };
        let grid = Self {
            baseline,
            path: path.to_path_buf(),
            name: file.name,
            description: file.description,
            seeds: file.seeds,
            envs: file.env,
            settings,
            heatmap,
            common: file.config,
        };
        grid.check_configs()?;
        if let Some(axes) = &grid.heatmap {
            grid.check_heatmap(axes)?;
        }
        Ok(grid)
    }

    /// The config of one run: the setting's preset (the study's unless it names one) on the
    /// grid's environment, its seed and budget, the grid's common overrides, the setting's, then
    /// what the study needs of every child (no progress bar, text logs into the run's log
    /// file). `run_dir` is where it trains.
    pub fn config(
        &self,
        env: &GridEnv,
        setting: &Setting,
        seed: u64,
        run_dir: Option<PathBuf>,
    ) -> Result<ValidConfig, ConfigError> {
        let mut config = Config::preset_on(setting.preset, env.name);
        config.run.seed = seed;
        config.run.total_steps = env.total_steps;
        if env.eval_every.is_some() {
            config.system.eval_every = env.eval_every;
        }
        config.apply(&self.common);
        config.apply(&setting.overrides);
        config.run.run_dir = run_dir;
        config.system.progress = Progress::Never;
        config.system.log_format = LogFormat::Text;
        config.validate()
    }

    /// [`Grid::config`], refused with the file, setting, environment and seed named.
    pub fn run_config(
        &self,
        env: &GridEnv,
        setting: &Setting,
        seed: u64,
        run_dir: Option<PathBuf>,
    ) -> Result<ValidConfig, GridError> {
        self.config(env, setting, seed, run_dir)
            .map_err(|source| GridError::Config {
                path: self.path.clone(),
                setting: setting.name.clone(),
                env: env.name.name(),
                seed,
                source: Box::new(source),
            })
    }

    /// Every run's config is valid, and no two settings train the same thing.
    fn check_configs(&self) -> Result<(), GridError> {
        for env in &self.envs {
            let mut seen: Vec<(Config, &str)> = Vec::new();
            for setting in &self.settings {
                for &seed in &self.seeds {
                    self.run_config(env, setting, seed, None)?;
                }
                let config = self.config(env, setting, self.seeds[0], None);
                let Ok(config) = config else { continue };
                let what = what_it_trains(config.into_config());
                if let Some((_, other)) = seen.iter().find(|(c, _)| *c == what) {
                    return Err(GridError::Invalid {
                        path: self.path.clone(),
                        key: format!("setting `{}`", setting.name),
                        why: format!(
                            "trains the same config as setting `{other}` on {}: give it another value",
                            env.name.name()
                        ),
                    });
                }
                seen.push((what, &setting.name));
            }
        }
        Ok(())
    }

    /// Both axes are config fields, different ones, and the settings fill their grid of values
    /// exactly once each.
    fn check_heatmap(&self, axes: &HeatmapAxes) -> Result<(), GridError> {
        let invalid = |key: &str, why: String| GridError::Invalid {
            path: self.path.clone(),
            key: key.to_string(),
            why,
        };
        if axes.x == axes.y {
            return Err(invalid(
                "heatmap",
                format!("x and y are both {}: give two fields", axes.x),
            ));
        }
        let env = &self.envs[0];
        let mut cells = Vec::new();
        for setting in &self.settings {
            let config = self
                .config(env, setting, self.seeds[0], None)
                .expect("checked by check_configs");
            let x = field_value(&config, &axes.x)
                .ok_or_else(|| invalid("heatmap.x", unknown_field(&axes.x)))?;
            let y = field_value(&config, &axes.y)
                .ok_or_else(|| invalid("heatmap.y", unknown_field(&axes.y)))?;
            cells.push((x, y, &setting.name));
        }
        let xs = axis_values(cells.iter().map(|c| c.0.clone()));
        let ys = axis_values(cells.iter().map(|c| c.1.clone()));
        for y in &ys {
            for x in &xs {
                let named: Vec<&str> = cells
                    .iter()
                    .filter(|c| c.0 == *x && c.1 == *y)
                    .map(|c| c.2.as_str())
                    .collect();
                match named.as_slice() {
                    [_] => {}
                    [] => {
                        return Err(invalid(
                            "heatmap",
                            format!(
                                "no setting has {} = {} and {} = {}: every pair of the axes' values needs one",
                                axes.x, x, axes.y, y
                            ),
                        ))
                    }
                    several => {
                        return Err(invalid(
                            "heatmap",
                            format!(
                                "settings {} all have {} = {} and {} = {}: one per cell",
                                several.join(", "),
                                axes.x,
                                x,
                                axes.y,
                                y
                            ),
                        ))
                    }
                }
            }
        }
        Ok(())
    }

    /// The heat map's column and row values, in order, as TOML writes them.
    pub fn heatmap_values(&self, axes: &HeatmapAxes) -> (Vec<AxisValue>, Vec<AxisValue>) {
        let values = |field: &str| {
            axis_values(self.settings.iter().filter_map(|setting| {
                let config = self
                    .config(&self.envs[0], setting, self.seeds[0], None)
                    .ok()?;
                field_value(&config, field)
            }))
        };
        (values(&axes.x), values(&axes.y))
    }

    /// A setting's value of a heat map axis.
    pub fn setting_value(&self, setting: &Setting, field: &str) -> Option<AxisValue> {
        let config = self
            .config(&self.envs[0], setting, self.seeds[0], None)
            .ok()?;
        field_value(&config, field)
    }
}

/// The `[run]` keys the grid itself sets; a setting that gives one is refused.
fn check_run_keys(overrides: &Overrides) -> Result<(), &'static str> {
    let run = &overrides.run;
    let owned = [
        ("env", run.env.is_some()),
        ("seed", run.seed.is_some()),
        ("total_steps", run.total_steps.is_some()),
        ("run_id", run.run_id.is_some()),
        ("run_dir", run.run_dir.is_some()),
    ];
    match owned.into_iter().find(|(_, given)| *given) {
        Some((field, _)) => Err(field),
        None => Ok(()),
    }
}

fn grid_owned(field: &str) -> String {
    let instead = match field {
        "env" => "[[env]] name",
        "seed" => "seeds",
        "total_steps" => "[[env]] total_steps",
        _ => "--runs",
    };
    format!("the grid sets run.{field} for every run (through {instead}); remove it here")
}

fn unknown_field(field: &str) -> String {
    format!("{field:?} is not a config field: give it as table.key, e.g. \"ppo.clip\" (`learner names` lists them)")
}

/// The config with what does not change training taken out: the seed and the run's names, and
/// how it reports (as `learner plot` groups runs, so that each setting is one curve).
fn what_it_trains(mut config: Config) -> Config {
    let reference = Config::default();
    config.run.seed = reference.run.seed;
    config.run.run_id = None;
    config.run.run_dir = None;
    config.system.log_format = reference.system.log_format;
    config.system.progress = reference.system.progress;
    config.system.tensorboard = reference.system.tensorboard;
    config
}

/// One value of a heat map axis: as TOML writes it, and as a number for ordering.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisValue {
    pub text: String,
    pub number: Option<f64>,
}

/// `table.key` of a resolved config; `None` when it has no such field.
fn field_value(config: &ValidConfig, field: &str) -> Option<AxisValue> {
    let (section, key) = field.split_once('.')?;
    let table = toml::Table::try_from(config.config()).ok()?;
    let value = table.get(section)?.get(key)?;
    let number = match value {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(f) => Some(*f),
        _ => None,
    };
    let text = match value {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    Some(AxisValue { text, number })
}

/// The distinct values, numbers ascending, others in the order given.
fn axis_values(values: impl IntoIterator<Item = AxisValue>) -> Vec<AxisValue> {
    let mut distinct: Vec<AxisValue> = Vec::new();
    for value in values {
        if !distinct.contains(&value) {
            distinct.push(value);
        }
    }
    if distinct.iter().all(|v| v.number.is_some()) {
        distinct.sort_by(|a, b| a.number.unwrap_or(0.0).total_cmp(&b.number.unwrap_or(0.0)));
    }
    distinct
}

impl std::fmt::Display for AxisValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

fn first_repeat<T: Ord>(items: impl Iterator<Item = T>) -> Option<T> {
    let mut seen = BTreeSet::new();
    for item in items {
        if seen.contains(&item) {
            return Some(item);
        }
        seen.insert(item);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use learner::config::Objective;

    const GOOD: &str = r#"
name = "g"
seeds = [1, 2]
[[env]]
name = "pendulum-swingup"
total_steps = 8192
[[setting]]
name = "clip"
label = "PPO-clip"
paper_score = 0.82
[[setting]]
name = "cpi"
label = "L_CPI"
config.ppo = { objective = "cpi" }
"#;

    fn parse(text: &str) -> Result<Grid, GridError> {
        Grid::parse(text, Path::new("studies/g.toml"))
    }

    fn error(text: &str) -> String {
        let message = parse(text).unwrap_err().to_string();
        assert!(message.starts_with("studies/g.toml: "), "{message}");
        message
    }

    /// Invariant: every grid shipped in `studies/` loads, each run's config valid, so a user's
    /// `learner study` never meets a broken one first.
    #[test]
    fn the_shipped_grids_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies");
        let mut loaded = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Grid::load(&path).unwrap_or_else(|e| panic!("{e}"));
                loaded += 1;
            }
        }
        assert!(loaded >= 5, "{loaded} grids in {}", dir.display());
    }

    /// A good grid parses; each run's config is the study preset with the grid's env, seed,
    /// budget and the setting's overrides, and no progress bar.
    #[test]
    fn a_grid_gives_each_run_its_config() {
        let grid = parse(GOOD).unwrap();
        assert_eq!(grid.name, "g");
        assert_eq!(grid.seeds, [1, 2]);
        assert_eq!(grid.settings.len(), 2);
        assert_eq!(grid.settings[0].paper_score, Some(0.82));
        let config = grid
            .config(&grid.envs[0], &grid.settings[1], 2, Some("r".into()))
            .unwrap();
        assert_eq!(config.ppo().objective, Objective::Cpi);
        assert_eq!(config.ppo().learning_rate, 2e-4, "the study preset");
        assert_eq!((config.run().seed, config.run().total_steps), (2, 8192));
        assert_eq!(config.run().run_dir, Some(PathBuf::from("r")));
        assert_eq!(config.system().progress, Progress::Never);
        assert_eq!(
            grid.config(&grid.envs[0], &grid.settings[0], 1, None)
                .unwrap()
                .ppo()
                .objective,
            Objective::Clip
        );
    }

    /// A setting that names a preset starts from it on each of the grid's envs (the zoo's
    /// differ by env), under the setting's own overrides; an unknown preset is refused.
    #[test]
    fn a_setting_starts_from_its_preset_on_each_env() {
        let text = GOOD
            .replace(
                "total_steps = 8192\n",
                "total_steps = 8192\n[[env]]\nname = \"hopper\"\ntotal_steps = 16384\n",
            )
            .replace(
                "config.ppo = { objective = \"cpi\" }",
                "preset = \"zoo\"\nconfig.ppo = { epochs = 5 }",
            );
        let grid = parse(&text).unwrap();
        let zoo = &grid.settings[1];
        let swingup = grid.config(&grid.envs[0], zoo, 1, None).unwrap();
        let hopper = grid.config(&grid.envs[1], zoo, 1, None).unwrap();
        assert_eq!(swingup.ppo().learning_rate, 2.5e-4);
        assert!(!swingup.ppo().state_dependent_noise);
        assert_eq!(hopper.ppo().learning_rate, 3e-5);
        assert!(hopper.ppo().state_dependent_noise && hopper.ppo().anneal_clip);
        assert_eq!(hopper.system().envs_per_actor, 8);
        assert_eq!(hopper.ppo().epochs, 5, "the setting's override");
        let study = grid
            .config(&grid.envs[1], &grid.settings[0], 1, None)
            .unwrap();
        assert_eq!(study.ppo().learning_rate, 2e-4);
        let message = error(&text.replace("preset = \"zoo\"", "preset = \"tuned\""));
        assert!(message.contains("tuned"), "{message}");
    }

    /// The grid's common overrides apply under each setting's own.
    #[test]
    fn common_overrides_sit_under_the_settings() {
        let text = GOOD.replace(
            "[[env]]",
            "[config.ppo]\nlearning_rate = 3e-4\nobjective = \"kl-penalty\"\n[[env]]",
        );
        let grid = parse(&text).unwrap();
        let clip = grid
            .config(&grid.envs[0], &grid.settings[0], 1, None)
            .unwrap();
        let cpi = grid
            .config(&grid.envs[0], &grid.settings[1], 1, None)
            .unwrap();
        assert_eq!(clip.ppo().learning_rate, 3e-4);
        assert_eq!(clip.ppo().objective, Objective::KlPenalty);
        assert_eq!(cpi.ppo().objective, Objective::Cpi);
    }

    /// An objective this build does not know (TRPO before it is merged) is refused at load,
    /// naming the file, the line and the allowed values.
    #[test]
    fn an_unknown_objective_is_refused_at_load() {
        let message = error(&GOOD.replace("\"cpi\" }", "\"natural-gradient\" }"));
        assert!(
            message.contains("unknown variant `natural-gradient`"),
            "{message}"
        );
        assert!(message.contains("kl-penalty-fixed"), "{message}");
        assert!(message.contains("line 14"), "{message}");
    }

    /// Unknown keys anywhere are refused with the key named.
    #[test]
    fn unknown_keys_are_refused() {
        for (text, key) in [
            (GOOD.replace("seeds", "seed = 1\nseeds"), "seed"),
            (
                GOOD.replace("total_steps = 8192", "total_steps = 8192\nsteps = 1"),
                "steps",
            ),
            (
                GOOD.replace("paper_score", "score = 1\npaper_score"),
                "score",
            ),
            (
                GOOD.replace("objective = \"cpi\"", "objectiv = \"cpi\""),
                "objectiv",
            ),
            (GOOD.replace("config.ppo", "config.pp"), "pp"),
        ] {
            let message = error(&text);
            assert!(
                message.contains(&format!("unknown field `{key}`")),
                "{key}: {message}"
            );
        }
    }

    /// Missing keys, bad names, repeats and bad values are refused, each naming its key.
    #[test]
    fn bad_values_name_their_key() {
        let cases = [
            (GOOD.replace("name = \"g\"\n", ""), "missing field `name`"),
            (
                GOOD.replace("name = \"g\"", "name = \"a/b\""),
                "name: \"a/b\" must be",
            ),
            (
                GOOD.replace("[1, 2]", "[]"),
                "seeds: give at least one seed",
            ),
            (
                GOOD.replace("[1, 2]", "[1, 1]"),
                "seeds: seed 1 is given twice",
            ),
            (GOOD.replace("[1, 2]", "[-1]"), "seeds"),
            (
                GOOD.replace("pendulum-swingup", "cartpole"),
                "unknown variant `cartpole`",
            ),
            (
                GOOD.replace("8192", "0"),
                "run.total_steps = 0 is out of range",
            ),
            (
                GOOD.replace("name = \"cpi\"", "name = \"clip\""),
                "two settings are named `clip`",
            ),
            (
                GOOD.replace("name = \"cpi\"", "name = \"\""),
                "setting[1].name",
            ),
            (
                GOOD.replace("label = \"L_CPI\"", "label = \" \""),
                "setting `cpi`.label",
            ),
            (GOOD.replace("0.82", "nan"), "setting `clip`.paper_score"),
            (
                GOOD.replace("objective = \"cpi\"", "clip = 2.0"),
                "setting `cpi` on pendulum-swingup, seed 1: ppo.clip = 2 is out of range",
            ),
            (
                GOOD.replace("{ objective = \"cpi\" }", "{ objective = \"clip\" }"),
                "setting `cpi`: trains the same config as setting `clip`",
            ),
            (
                format!("{GOOD}config.run = {{ seed = 4 }}\n"),
                "setting `cpi`.config.run.seed: the grid sets run.seed",
            ),
            (
                GOOD.replace("[[env]]", "[config.run]\ntotal_steps = 5\n[[env]]"),
                "config.run.total_steps: the grid sets",
            ),
            (
                GOOD.replace("name = \"g\"", "name = \"g\"\nkind = \"heatmap\""),
                "heatmap: kind = \"heatmap\" needs [heatmap]",
            ),
            (
                GOOD.replace("name = \"g\"", "name = \"g\"\nkind = \"bars\""),
                "unknown variant `bars`",
            ),
            (
                format!("{GOOD}[heatmap]\nx = \"ppo.clip\"\ny = \"ppo.epochs\"\n"),
                "heatmap: given without kind",
            ),
            (
                format!("{GOOD}[[env]]\nname = \"pendulum-swingup\"\ntotal_steps = 1\n"),
                "env: pendulum-swingup is given twice",
            ),
        ];
        for (text, expected) in cases {
            let message = error(&text);
            assert!(
                message.contains(expected),
                "expected {expected:?} in: {message}"
            );
        }
    }

    fn heatmap(cells: &[(f64, f64)], axes: &str) -> String {
        let mut text = format!(
            "name = \"h\"\nseeds = [1]\nkind = \"heatmap\"\n{axes}\n[[env]]\nname = \"pendulum-swingup\"\ntotal_steps = 8192\n"
        );
        for (i, (clip, lr)) in cells.iter().enumerate() {
            text += &format!(
                "[[setting]]\nname = \"s{i}\"\nlabel = \"s{i}\"\nconfig.ppo = {{ clip = {clip}, learning_rate = {lr} }}\n"
            );
        }
        text
    }

    const AXES: &str = "[heatmap]\nx = \"ppo.learning_rate\"\ny = \"ppo.clip\"";

    /// A full heat map parses, its axes' values ascending; a missing or repeated cell, an
    /// unknown field or one field twice is refused.
    #[test]
    fn heatmaps_need_every_cell_once() {
        let full = [(0.2, 1e-4), (0.1, 1e-4), (0.2, 2e-4), (0.1, 2e-4)];
        let grid = parse(&heatmap(&full, AXES)).unwrap();
        let (xs, ys) = grid.heatmap_values(grid.heatmap.as_ref().unwrap());
        let text = |values: &[AxisValue]| values.iter().map(|v| v.text.clone()).collect::<Vec<_>>();
        assert_eq!(text(&xs), ["0.0001", "0.0002"]);
        assert_eq!(text(&ys), ["0.1", "0.2"]);
        for (text, expected) in [
            (
                heatmap(&full[..3], AXES),
                "heatmap: no setting has ppo.learning_rate = 0.0002 and ppo.clip = 0.1",
            ),
            (
                heatmap(&full, &AXES.replace("ppo.clip", "ppo.clipp")),
                "heatmap.y: \"ppo.clipp\" is not a config field",
            ),
            (
                heatmap(&full, &AXES.replace("ppo.clip", "ppo.learning_rate")),
                "heatmap: x and y are both",
            ),
        ] {
            let message = Grid::parse(&text, Path::new("h.toml"))
                .unwrap_err()
                .to_string();
            assert!(
                message.contains(expected),
                "expected {expected:?} in: {message}"
            );
        }
        let repeated = heatmap(
            &full,
            "[heatmap]\nx = \"ppo.learning_rate\"\ny = \"ppo.epochs\"",
        );
        let message = Grid::parse(&repeated, Path::new("h.toml"))
            .unwrap_err()
            .to_string();
        assert!(message.contains("settings s0, s1 all have"), "{message}");
    }
}
