//! The chapter's figures from its runs' numbers: per environment the evaluation curves over env
//! steps and over wall seconds, the performance profile of the final scores, and the heat map
//! of a heat-map grid; drawn by [`figures`] and [`heatmap`], every band seeded.

use std::path::PathBuf;

use super::aggregate::{RunResult, Summary};
use super::figures::{self, CurvesFigure, ProfileCurve, RunCurve, SettingCurves, XKind};
use super::grid::Grid;
use super::heatmap::{self, HeatCell};
use super::intervals::{self, Bootstrap};
use super::report::BOOTSTRAP_SEED;
use super::stats;
use super::{write_file, Assets, StudyError};
use protocol::EnvId;

/// Evaluations each curve's trailing moving mean averages.
pub const SMOOTHING: usize = 5;
/// Thresholds of a performance profile.
const PROFILE_POINTS: usize = 101;

/// The figures of one environment, drawn.
struct EnvFigures {
    env: EnvId,
    curves: Vec<u8>,
    wall_curves: Vec<u8>,
    profile: Option<Vec<u8>>,
    heatmap: Option<Vec<u8>>,
    caption: String,
}

/// Every figure of a chapter, drawn and waiting to be written.
pub struct Drawn {
    envs: Vec<EnvFigures>,
}

impl Drawn {
    /// Draws the figures of `grid`'s environments that have runs in `results`.
    pub fn of(grid: &Grid, results: &[RunResult]) -> Result<Self, StudyError> {
        let boot = Bootstrap::new(BOOTSTRAP_SEED);
        let mut envs = Vec::new();
        for (env_index, env) in grid.envs.iter().enumerate() {
            let of_env: Vec<&RunResult> = results.iter().filter(|r| r.env == env.name).collect();
            if of_env.is_empty() {
                continue;
            }
            let evaluated = of_env.iter().all(|r| r.series.evaluated());
            let curves_of = |kind: XKind| curves_figure(grid, env.name, &of_env, kind, evaluated);
            let by_steps = curves_of(XKind::Steps);
            let by_wall = curves_of(XKind::WallSeconds);
            let summaries = Summary::all(grid, env.name, results, &boot);
            envs.push(EnvFigures {
                env: env.name,
                curves: figures::curves_png(&by_steps)?,
                wall_curves: figures::curves_png(&by_wall)?,
                profile: profile(
                    grid,
                    env.name,
                    &summaries,
                    &boot.stream(4_000_000 + env_index as u64),
                )?,
                heatmap: match &grid.heatmap {
                    Some(axes) => {
                        Some(heatmap::png(&heatmap_of(grid, axes, env.name, &summaries))?)
                    }
                    None => None,
                },
                caption: format!(
                    "Curves: {} Over wall seconds: {}",
                    figures::caption(&by_steps),
                    figures::axis_note(XKind::WallSeconds)
                        .trim_end()
                        .to_lowercase()
                ),
            });
        }
        Ok(Self { envs })
    }

    /// The caption of each environment's figures, in the grid's order ("" for one without).
    pub fn captions(&self, grid: &Grid) -> Vec<String> {
        grid.envs
            .iter()
            .map(|env| {
                self.envs
                    .iter()
                    .find(|f| f.env == env.name)
                    .map_or(String::new(), |f| f.caption.clone())
            })
            .collect()
    }

    /// Writes every figure where `assets` puts it.
    pub fn write(
        self,
        grid: &Grid,
        assets: &Assets,
        written: &mut Vec<PathBuf>,
    ) -> Result<(), StudyError> {
        for figure in self.envs {
            write_file(&assets.curves(figure.env), &figure.curves, written)?;
            write_file(
                &assets.wall_curves(figure.env),
                &figure.wall_curves,
                written,
            )?;
            if let Some(profile) = &figure.profile {
                write_file(&assets.profile(figure.env), profile, written)?;
            }
            if let (Some(map), Some(_)) = (&figure.heatmap, &grid.heatmap) {
                write_file(&assets.heatmap(figure.env), map, written)?;
            }
        }
        Ok(())
    }
}

/// One environment's curves: per setting, each seed's evaluation return (or, where a run did
/// not evaluate, every run's training return) over env steps or wall seconds.
fn curves_figure(
    grid: &Grid,
    env: EnvId,
    runs: &[&RunResult],
    kind: XKind,
    evaluated: bool,
) -> CurvesFigure {
    let settings = grid
        .settings
        .iter()
        .enumerate()
        .filter_map(|(index, setting)| {
            let mut of_setting: Vec<&&RunResult> =
                runs.iter().filter(|r| r.setting == index).collect();
            of_setting.sort_by_key(|r| r.seed);
            let curves: Vec<RunCurve> = of_setting
                .iter()
                .map(|r| {
                    let points = r.series.points.iter().filter_map(|p| {
                        let y = if evaluated { p.eval } else { p.train }?;
                        let x = match kind {
                            XKind::Steps => p.global_step as f64,
                            XKind::WallSeconds => p.wall_s,
                        };
                        Some((x, y))
                    });
                    let (x, y) = points.unzip();
                    RunCurve { x, y }
                })
                .filter(|c| !c.x.is_empty())
                .collect();
            (!curves.is_empty()).then(|| SettingCurves {
                label: setting.label.clone(),
                runs: curves,
            })
        })
        .collect();
    let what = if evaluated {
        "evaluation return"
    } else {
        "training return (these runs did not evaluate)"
    };
    CurvesFigure {
        title: format!("{} ({}): {what}", env.name(), grid.name),
        x_label: match kind {
            XKind::Steps => "env steps".into(),
            XKind::WallSeconds => "wall seconds".into(),
        },
        y_label: "episodic return".into(),
        settings,
        references: figures::references(env),
        smoothing: SMOOTHING,
        x_kind: kind,
        bootstrap_seed: BOOTSTRAP_SEED,
    }
}

/// The performance profile of one environment's final scores: per setting, the fraction of its
/// runs scoring above τ, τ from the random policy's return (or the lowest score) to the highest
/// score; none when no run has a score.
fn profile(
    grid: &Grid,
    env: EnvId,
    summaries: &[Summary],
    boot: &Bootstrap,
) -> Result<Option<Vec<u8>>, StudyError> {
    let all: Vec<f64> = summaries
        .iter()
        .flat_map(|s| s.scores.iter().copied())
        .collect();
    if all.is_empty() {
        return Ok(None);
    }
    let low = all
        .iter()
        .copied()
        .fold(stats::random_return(env), f64::min);
    let high = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let taus: Vec<f64> = (0..PROFILE_POINTS)
        .map(|i| low + (high - low) * i as f64 / (PROFILE_POINTS - 1) as f64)
        .collect();
    let curves: Vec<ProfileCurve> = summaries
        .iter()
        .filter(|s| !s.scores.is_empty())
        .filter_map(|s| {
            let points =
                intervals::performance_profile(&[&s.scores], &taus, &boot.stream(s.index as u64))?;
            Some(ProfileCurve {
                label: format!("{} (n = {})", s.setting.label, s.scores.len()),
                points,
            })
        })
        .collect();
    let title = format!(
        "{} ({}): fraction of runs whose final score exceeds τ, 95% bootstrap band",
        env.name(),
        grid.name
    );
    Ok(Some(figures::profile_png(
        &title,
        "τ (final evaluation return)",
        &curves,
    )?))
}

/// The heat map of one environment: each cell the IQM of its setting's final scores and its
/// interval.
fn heatmap_of(
    grid: &Grid,
    axes: &super::grid::HeatmapAxes,
    env: EnvId,
    summaries: &[Summary],
) -> heatmap::Heatmap {
    let (xs, ys) = grid.heatmap_values(axes);
    let cells = ys
        .iter()
        .map(|y| {
            xs.iter()
                .map(|x| {
                    summaries
                        .iter()
                        .find(|s| {
                            grid.setting_value(s.setting, &axes.x).as_ref() == Some(x)
                                && grid.setting_value(s.setting, &axes.y).as_ref() == Some(y)
                        })
                        .and_then(|s| s.score.as_ref())
                        .map(|score| HeatCell {
                            value: score.iqm.estimate,
                            low: score.iqm.low,
                            high: score.iqm.high,
                        })
                })
                .collect()
        })
        .collect();
    let seeds = grid.seeds.len();
    heatmap::Heatmap {
        title: format!(
            "{} ({}): final score IQM over {seeds} seeds [95% CI]",
            env.name(),
            grid.name
        ),
        x_label: axes.x.clone(),
        y_label: axes.y.clone(),
        x_values: xs.iter().map(|v| v.text.clone()).collect(),
        y_values: ys.iter().map(|v| v.text.clone()).collect(),
        cells,
    }
}
