//! The chapter's figures from data the study already holds (never from run directories):
//! learning curves per setting ([`curves_png`]) and performance profiles ([`profile_png`]).
//!
//! A curve is the IQM across seeds with its 95% bootstrap band when a setting has at least
//! [`IQM_MIN_RUNS`] seeds, the mean with a min–max band below that (an IQM of 3 seeds is their
//! mean, and its bootstrap sits on a handful of atoms). The numbers a figure draws come from
//! [`setting_series`], so they are tested apart from the pixels. Colours come from Paul Tol's
//! colour-blind-safe schemes ([`palette`]); the legend sits in a column right of the data; the
//! published references are grey or black dashed lines named in the legend.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use protocol::EnvId;

use super::intervals::{self, Bootstrap, ProfilePoint, CONFIDENCE};
use crate::plot::draw::{png_with, short_number, FONT_FAMILY};
use crate::plot::PlotError;

/// Seeds from which a curve is the IQM with its bootstrap band rather than the mean with a
/// min–max band: with 4 the IQM trims one run from each end of 4 and the band is little more
/// than the spread of two runs.
pub const IQM_MIN_RUNS: usize = 5;

/// Resamples of a curve's pointwise band, fewer than the tables' [`intervals::RESAMPLES`]: a
/// curve has hundreds of points, and at 2,000 the band's ends move by well under a line width
/// between seeds (the 2.5% percentile's Monte-Carlo error is about ±0.35 percentage points).
pub const CURVE_RESAMPLES: usize = 2_000;

/// Points of the common grid on the wall-seconds axis at most: the runs' own points differ in
/// time, so the grid is uniform; a figure's data area is about 900 pixels wide.
const WALL_POINTS: usize = 500;

/// Pixels of a figure unless its legend needs more height.
const SIZE: (u32, u32) = (1200, 720);

/// One seed's curve: x strictly increasing, one y per x.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunCurve {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// One setting's runs, one per seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SettingCurves {
    pub label: String,
    pub runs: Vec<RunCurve>,
}

/// A horizontal line at a published number, named in the legend.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub value: f64,
    pub label: String,
}

/// What the curves are drawn against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum XKind {
    /// Env steps: seeds of one config log the same steps, so they are compared where they all
    /// logged.
    Steps,
    /// Wall-clock seconds: every seed logs at its own times, so they are interpolated.
    WallSeconds,
}

/// Everything a learning-curve figure shows.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvesFigure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub settings: Vec<SettingCurves>,
    pub references: Vec<Reference>,
    /// Points of the trailing moving mean each run is smoothed with; 0 and 1 leave it as is.
    pub smoothing: usize,
    pub x_kind: XKind,
    /// The seed of the bands' bootstrap; setting i resamples on its own stream i.
    pub bootstrap_seed: u64,
}

/// What a setting's line and band are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    /// The IQM across seeds, the band its pointwise percentile-bootstrap interval.
    Iqm,
    /// The mean across seeds, the band from the least to the greatest seed.
    Mean,
}

/// One setting's curve as drawn, on its common grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesBand {
    pub x: Vec<f64>,
    /// The line: the IQM or the mean across the seeds at each x.
    pub centre: Vec<f64>,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
    pub statistic: Statistic,
    /// The seeds it summarizes.
    pub runs: usize,
    /// Each seed's last x, in the order of the runs: where each seed ended.
    pub ends: Vec<f64>,
}

impl Statistic {
    /// The legend's words for a setting of `runs` seeds.
    fn legend(self, runs: usize) -> String {
        match (self, runs) {
            (Self::Iqm, _) => format!("IQM, {:.0}% CI", CONFIDENCE * 100.0),
            (Self::Mean, 1) => "one run, no band".into(),
            (Self::Mean, _) => format!("mean, min–max (n < {IQM_MIN_RUNS})"),
        }
    }
}

/// The published references of `env` (EXPERIMENTS, "How a result is measured"): PyBullet's
/// "solved" threshold, the zoo's PPO result, and the policy PyBullet ships with its spread.
pub fn references(env: EnvId) -> Vec<Reference> {
    let of = |value: f64, label: &str| Reference {
        value,
        label: label.into(),
    };
    match env {
        EnvId::Reacher => vec![
            of(18.0, "PyBullet solved"),
            of(
                17.09,
                "rl-zoo3 PPO at 1M steps (one agent's episode spread ±11.05)",
            ),
        ],
        EnvId::InvertedDoublePendulum => vec![
            of(9100.0, "PyBullet solved"),
            of(7703.0, "SB2-zoo PPO2 (one agent's episode spread ±2889)"),
        ],
        EnvId::InvertedPendulum => vec![
            of(950.0, "PyBullet solved"),
            of(1000.0, "the maximum (1000 steps balanced)"),
        ],
        EnvId::PendulumSwingup => vec![
            of(800.0, "PyBullet solved"),
            of(867.0, "SB2-zoo PPO2 (one agent's episode spread ±27)"),
            of(868.0, "PyBullet's shipped policy (868 ± 40)"),
        ],
        EnvId::Ant => vec![
            of(2500.0, "PyBullet solved"),
            of(2866.0, "rl-zoo3 PPO, 2M steps"),
            of(2111.0, "PyBullet's shipped policy (2111 ± 108)"),
        ],
        EnvId::HalfCheetah => vec![
            of(3000.0, "PyBullet solved"),
            of(2925.0, "rl-zoo3 PPO, 2M steps"),
        ],
        EnvId::Hopper => vec![
            of(2500.0, "PyBullet solved"),
            of(2575.0, "rl-zoo3 PPO, 2M steps"),
        ],
        EnvId::Walker2d => vec![
            of(2500.0, "PyBullet solved"),
            of(2110.0, "rl-zoo3 PPO, 2M steps"),
        ],
    }
}

/// Paul Tol's "muted" qualitative scheme (P. Tol, "Colour Schemes", SRON/EPS/TN/09-002, issue
/// 3.2, 2021, fig. 4), without its pale grey, which is for missing data and would read as a
/// reference line: nine colours distinct for the colour-blind and on white.
const TOL_MUTED: [RGBColor; 9] = [
    RGBColor(0xCC, 0x66, 0x77),
    RGBColor(0x33, 0x22, 0x88),
    RGBColor(0xDD, 0xCC, 0x77),
    RGBColor(0x11, 0x77, 0x33),
    RGBColor(0x88, 0xCC, 0xEE),
    RGBColor(0x88, 0x22, 0x55),
    RGBColor(0x44, 0xAA, 0x99),
    RGBColor(0x99, 0x99, 0x33),
    RGBColor(0xAA, 0x44, 0x99),
];

/// Tol's discrete rainbow (same note, fig. 22): for 10, 11 and 12 colours, the subsets of his
/// 29 that he chose to stay distinct for the colour-blind.
const TOL_RAINBOW_10: [u32; 10] = [
    0x882E72, 0x1965B0, 0x7BAFDE, 0x4EB265, 0xCAE0AB, 0xF7F056, 0xF4A736, 0xE8601C, 0xDC050C,
    0x72190E,
];
const TOL_RAINBOW_11: [u32; 11] = [
    0x882E72, 0x1965B0, 0x5289C7, 0x7BAFDE, 0x4EB265, 0xCAE0AB, 0xF7F056, 0xF4A736, 0xE8601C,
    0xDC050C, 0x72190E,
];
const TOL_RAINBOW_12: [u32; 12] = [
    0xD1BBD7, 0xAE76A3, 0x882E72, 0x1965B0, 0x5289C7, 0x7BAFDE, 0x4EB265, 0xCAE0AB, 0xF7F056,
    0xF4A736, 0xE8601C, 0xDC050C,
];

/// The most curves one figure can tell apart by colour.
pub const MAX_CURVES: usize = 12;

/// Black and greys for the references, none of them a setting's colour; with their dashes.
const REFERENCE_STYLES: [(RGBColor, u32, u32); 3] = [
    (RGBColor(0, 0, 0), 12, 6),
    (RGBColor(90, 90, 90), 6, 4),
    (RGBColor(140, 140, 140), 2, 4),
];

/// `n` colours, all different: Tol's muted scheme up to 9, his discrete rainbow for 10 to 12
/// (a qualitative scheme of 12 colour-blind-safe colours does not exist). Refused beyond, since
/// a repeated colour would make two settings one.
pub fn palette(n: usize) -> Result<Vec<RGBColor>, PlotError> {
    let rgb = |hex: &u32| RGBColor((hex >> 16) as u8, (hex >> 8) as u8, *hex as u8);
    match n {
        0..=9 => Ok(TOL_MUTED[..n].to_vec()),
        10 => Ok(TOL_RAINBOW_10.iter().map(rgb).collect()),
        11 => Ok(TOL_RAINBOW_11.iter().map(rgb).collect()),
        12 => Ok(TOL_RAINBOW_12.iter().map(rgb).collect()),
        _ => Err(PlotError::TooManyCurves {
            curves: n,
            colours: MAX_CURVES,
        }),
    }
}

/// `y` smoothed by a trailing moving mean over `window` points: each point is the mean of itself
/// and the `window − 1` before it, the first points the mean of what exists so far.
pub fn moving_mean(y: &[f64], window: usize) -> Vec<f64> {
    let window = window.max(1);
    (0..y.len())
        .map(|i| {
            let first = (i + 1).saturating_sub(window);
            let points = &y[first..=i];
            points.iter().sum::<f64>() / points.len() as f64
        })
        .collect()
}

/// The x at which a setting's runs are compared. Steps: the x every run logged (seeds of one
/// config log the same steps, so nothing is interpolated, and the curve ends with the shortest
/// run). Wall seconds: a uniform grid from the latest first point to the earliest last point, so
/// the curve ends where the shortest run ends and nothing is extrapolated. Empty when the runs
/// share no x.
fn common_grid(runs: &[RunCurve], x_kind: XKind) -> Vec<f64> {
    let Some((first, others)) = runs.split_first() else {
        return Vec::new();
    };
    match x_kind {
        XKind::Steps => first
            .x
            .iter()
            .copied()
            .filter(|x| {
                others
                    .iter()
                    .all(|r| r.x.binary_search_by(|p| p.total_cmp(x)).is_ok())
            })
            .collect(),
        XKind::WallSeconds => {
            let lo = runs
                .iter()
                .map(|r| r.x[0])
                .fold(f64::NEG_INFINITY, f64::max);
            let hi = runs
                .iter()
                .map(|r| r.x[r.x.len() - 1])
                .fold(f64::INFINITY, f64::min);
            if lo > hi {
                return Vec::new();
            }
            if lo == hi {
                return vec![lo];
            }
            // As fine as the densest run in the common range, so no run loses its detail.
            let points = runs
                .iter()
                .map(|r| r.x.iter().filter(|x| (lo..=hi).contains(*x)).count())
                .max()
                .unwrap_or(2)
                .clamp(2, WALL_POINTS);
            let step = (hi - lo) / (points - 1) as f64;
            // The last point is `hi` itself, not lo + (points − 1)·step, which may round past it.
            (0..points)
                .map(|i| {
                    if i + 1 == points {
                        hi
                    } else {
                        lo + step * i as f64
                    }
                })
                .collect()
        }
    }
}

/// `run` at `x` within its range, linear between its neighbouring points.
fn value_at(run: &RunCurve, x: f64) -> f64 {
    let right = run.x.partition_point(|&p| p < x);
    if right == run.x.len() {
        return run.y[right - 1];
    }
    if right == 0 || run.x[right] == x {
        return run.y[right];
    }
    let (x0, x1) = (run.x[right - 1], run.x[right]);
    let (y0, y1) = (run.y[right - 1], run.y[right]);
    y0 + (y1 - y0) * (x - x0) / (x1 - x0)
}

/// Refuses a run that is not a curve: no points, x and y of different lengths, a value that is
/// not finite, or x not strictly increasing.
fn check_run(label: &str, index: usize, run: &RunCurve) -> Result<(), PlotError> {
    let why = if run.x.is_empty() {
        Some("has no points".to_string())
    } else if run.x.len() != run.y.len() {
        Some(format!("has {} x but {} y", run.x.len(), run.y.len()))
    } else if let Some(i) = run.x.iter().chain(&run.y).position(|v| !v.is_finite()) {
        Some(format!("has a value that is not finite (item {i})"))
    } else {
        run.x
            .windows(2)
            .position(|w| w[0] >= w[1])
            .map(|i| format!("x does not increase after point {i}"))
    };
    match why {
        Some(why) => Err(PlotError::BadData(format!(
            "setting \"{label}\", run {index}: {why}"
        ))),
        None => Ok(()),
    }
}

/// The numbers one setting's curve is drawn from: each run smoothed ([`moving_mean`] over
/// `smoothing` points), put on the common grid, and at each x the IQM with its bootstrap band
/// (`boot`; at least [`IQM_MIN_RUNS`] runs) or the mean with the runs' min–max. Every x is
/// resampled from the same seed, so the same runs are drawn at every x and the band's ends are
/// curves rather than noise.
pub fn setting_series(
    setting: &SettingCurves,
    smoothing: usize,
    x_kind: XKind,
    boot: &Bootstrap,
) -> Result<SeriesBand, PlotError> {
    if setting.runs.is_empty() {
        return Err(PlotError::BadData(format!(
            "setting \"{}\": it has no runs",
            setting.label
        )));
    }
    for (index, run) in setting.runs.iter().enumerate() {
        check_run(&setting.label, index, run)?;
    }
    let smoothed: Vec<RunCurve> = setting
        .runs
        .iter()
        .map(|r| RunCurve {
            x: r.x.clone(),
            y: moving_mean(&r.y, smoothing),
        })
        .collect();
    let grid = common_grid(&smoothed, x_kind);
    if grid.is_empty() {
        return Err(PlotError::NoOverlap {
            runs: format!("of setting \"{}\"", setting.label),
        });
    }
    let statistic = if setting.runs.len() >= IQM_MIN_RUNS {
        Statistic::Iqm
    } else {
        Statistic::Mean
    };
    let mut series = SeriesBand {
        x: Vec::with_capacity(grid.len()),
        centre: Vec::with_capacity(grid.len()),
        low: Vec::with_capacity(grid.len()),
        high: Vec::with_capacity(grid.len()),
        statistic,
        runs: setting.runs.len(),
        ends: setting.runs.iter().map(|r| r.x[r.x.len() - 1]).collect(),
    };
    for x in grid {
        let values: Vec<f64> = smoothed.iter().map(|r| value_at(r, x)).collect();
        let (centre, low, high) = match statistic {
            Statistic::Iqm => {
                let interval =
                    intervals::stratified_bootstrap(&[&values], boot, |r| intervals::iqm(&r[0]))
                        .expect("a setting with runs has values at every x");
                (interval.estimate, interval.low, interval.high)
            }
            Statistic::Mean => (
                intervals::mean(&values),
                values.iter().copied().fold(f64::INFINITY, f64::min),
                values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ),
        };
        series.x.push(x);
        series.centre.push(centre);
        series.low.push(low);
        series.high.push(high);
    }
    Ok(series)
}

/// The bootstrap of setting `index` of a figure seeded `seed`.
fn curve_bootstrap(seed: u64, index: usize) -> Bootstrap {
    Bootstrap {
        resamples: CURVE_RESAMPLES,
        ..Bootstrap::new(seed)
    }
    .stream(index as u64)
}

/// How the seeds of a setting are put on one x axis of `kind`.
pub fn axis_note(kind: XKind) -> &'static str {
    match kind {
        XKind::Steps => "Seeds are compared at the env steps they all logged. ",
        XKind::WallSeconds => {
            "Each run is interpolated linearly onto a common wall-clock grid and each setting's \
             curve ends where its shortest run ends; the ticks on the x axis mark where each \
             seed ended. "
        }
    }
}

/// What the chapter says under a curves figure: how the curves were made.
pub fn caption(figure: &CurvesFigure) -> String {
    let mut text = String::new();
    if figure.smoothing > 1 {
        text += &format!(
            "Each run is smoothed by a trailing mean over {} points. ",
            figure.smoothing
        );
    }
    let counts = || figure.settings.iter().map(|s| s.runs.len());
    if counts().any(|n| n >= IQM_MIN_RUNS) {
        text += &format!(
            "Settings with at least {IQM_MIN_RUNS} seeds: the line is the interquartile mean (IQM) \
             across seeds, the band its pointwise {:.0}% percentile-bootstrap interval \
             ({CURVE_RESAMPLES} resamples). ",
            CONFIDENCE * 100.0
        );
    }
    if counts().any(|n| n < IQM_MIN_RUNS) {
        text += &format!(
            "Settings with fewer than {IQM_MIN_RUNS} seeds: the line is the mean across seeds, the \
             band spans the least to the greatest seed. "
        );
    }
    text += axis_note(figure.x_kind);
    if !figure.references.is_empty() {
        text += "Dashed black and grey lines: published references, named in the legend.";
    }
    text.trim_end().to_string()
}

/// The learning-curve figure as PNG bytes; the same figure gives the same bytes.
pub fn curves_png(figure: &CurvesFigure) -> Result<Vec<u8>, PlotError> {
    if figure.settings.is_empty() {
        return Err(PlotError::BadData(
            "a curves figure without settings".into(),
        ));
    }
    let colours = palette(figure.settings.len())?;
    let series = figure
        .settings
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let boot = curve_bootstrap(figure.bootstrap_seed, i);
            setting_series(s, figure.smoothing, figure.x_kind, &boot)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let entries: Vec<Entry> = figure
        .settings
        .iter()
        .zip(&series)
        .zip(&colours)
        .map(|((setting, s), &colour)| Entry {
            colour,
            label: setting.label.clone(),
            note: format!("n = {} · {}", s.runs, s.statistic.legend(s.runs)),
        })
        .collect();
    let mut notes = Vec::new();
    if figure.x_kind == XKind::WallSeconds {
        notes.push("ticks on the x axis: where each seed ended".to_string());
    }
    let legend = Legend {
        entries,
        references: &figure.references,
        notes,
    };
    let bands: Vec<Band> = series
        .iter()
        .zip(&colours)
        .map(|(s, &colour)| Band {
            x: &s.x,
            centre: &s.centre,
            low: &s.low,
            high: &s.high,
            colour,
            ends: match figure.x_kind {
                XKind::WallSeconds => s.ends.as_slice(),
                XKind::Steps => &[],
            },
        })
        .collect();
    let x_range = {
        let lo = bands.iter().map(|b| b.x[0]).fold(0.0f64, f64::min);
        let hi = bands
            .iter()
            .flat_map(|b| b.ends.iter().chain(b.x.last()))
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let hi = if hi > lo { hi } else { lo + 1.0 };
        // Room right of the last seed's tick, which would otherwise sit on the frame.
        let room = match figure.x_kind {
            XKind::WallSeconds => 0.015 * (hi - lo),
            XKind::Steps => 0.0,
        };
        lo..hi + room
    };
    let chart = Chart {
        title: &figure.title,
        x_label: &figure.x_label,
        y_label: &figure.y_label,
        x_range,
        y_range: None,
        bands,
        legend,
    };
    png_with(chart.size(), |root| {
        chart.draw(root).map_err(|e| e.to_string())
    })
}

/// One curve of a performance profile: the fraction of runs above each τ, with its band.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileCurve {
    pub label: String,
    pub points: Vec<ProfilePoint>,
}

/// The performance profiles as PNG bytes: for each curve, the fraction of runs whose score
/// exceeds τ over τ, the band shaded; the palette and legend as [`curves_png`]'s.
pub fn profile_png(
    title: &str,
    x_label: &str,
    curves: &[ProfileCurve],
) -> Result<Vec<u8>, PlotError> {
    if curves.is_empty() {
        return Err(PlotError::BadData("a profile without curves".into()));
    }
    let colours = palette(curves.len())?;
    let mut columns = Vec::new();
    for curve in curves {
        if curve.points.is_empty() {
            return Err(PlotError::BadData(format!(
                "profile \"{}\": it has no points",
                curve.label
            )));
        }
        let column = |f: fn(&ProfilePoint) -> f64| curve.points.iter().map(f).collect::<Vec<_>>();
        columns.push([
            column(|p| p.tau),
            column(|p| p.fraction.estimate),
            column(|p| p.fraction.low),
            column(|p| p.fraction.high),
        ]);
    }
    let bands: Vec<Band> = columns
        .iter()
        .zip(&colours)
        .map(|([x, centre, low, high], &colour)| Band {
            x,
            centre,
            low,
            high,
            colour,
            ends: &[],
        })
        .collect();
    let lo = bands.iter().map(|b| b.x[0]).fold(f64::INFINITY, f64::min);
    let hi = bands
        .iter()
        .map(|b| b.x[b.x.len() - 1])
        .fold(f64::NEG_INFINITY, f64::max);
    let entries = curves
        .iter()
        .zip(&colours)
        .map(|(c, &colour)| Entry {
            colour,
            label: c.label.clone(),
            note: String::new(),
        })
        .collect();
    let chart = Chart {
        title,
        x_label,
        y_label: "fraction of runs with score > τ",
        x_range: lo..if hi > lo { hi } else { lo + 1.0 },
        y_range: Some(-0.02..1.02),
        bands,
        legend: Legend {
            entries,
            references: &[],
            notes: vec!["band: pointwise bootstrap interval".into()],
        },
    };
    png_with(chart.size(), |root| {
        chart.draw(root).map_err(|e| e.to_string())
    })
}

/// A curve to draw: its line, its band, where its seeds ended (empty: no ticks).
struct Band<'a> {
    x: &'a [f64],
    centre: &'a [f64],
    low: &'a [f64],
    high: &'a [f64],
    colour: RGBColor,
    ends: &'a [f64],
}

/// A legend line of a curve, and the smaller line under it (none when empty).
struct Entry {
    colour: RGBColor,
    label: String,
    note: String,
}

/// The legend column: the curves, the references, and notes on how to read the figure.
struct Legend<'a> {
    entries: Vec<Entry>,
    references: &'a [Reference],
    notes: Vec<String>,
}

/// Pixels of the legend's parts.
const ENTRY_H: i32 = 20;
const NOTE_H: i32 = 17;
const GAP: i32 = 8;
const HEADER_H: i32 = 24;
const SWATCH_W: i32 = 30;
const LEGEND_MIN_W: i32 = 240;
const LEGEND_MAX_W: i32 = 430;

impl Legend<'_> {
    fn reference_text(reference: &Reference) -> String {
        format!("{}: {}", short_number(reference.value), reference.label)
    }

    /// Its height in pixels, from the top of the figure below the title.
    fn height(&self) -> i32 {
        let entries: i32 = self
            .entries
            .iter()
            .map(|e| ENTRY_H + if e.note.is_empty() { 0 } else { NOTE_H } + GAP)
            .sum();
        let references = if self.references.is_empty() {
            0
        } else {
            HEADER_H + self.references.len() as i32 * ENTRY_H + GAP
        };
        16 + entries + references + self.notes.len() as i32 * NOTE_H + 16
    }

    /// Every text, with its font size.
    fn texts(&self) -> impl Iterator<Item = (String, u32)> + '_ {
        let entries = self
            .entries
            .iter()
            .flat_map(|e| [(e.label.clone(), 15), (e.note.clone(), 13)]);
        let references = self
            .references
            .iter()
            .map(|r| (Self::reference_text(r), 13));
        entries
            .chain(references)
            .chain(self.notes.iter().map(|n| (n.clone(), 13)))
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let width = area.dim_in_pixel().0 as i32;
        let text_x = 8 + SWATCH_W + 8;
        let room = width - text_x - 8;
        let ink = RGBColor(20, 20, 20);
        let grey = RGBColor(90, 90, 90);
        let mut y = 16;
        for entry in &self.entries {
            let middle = y + ENTRY_H / 2;
            area.draw(&Rectangle::new(
                [(8, middle - 7), (8 + SWATCH_W, middle + 7)],
                entry.colour.mix(BAND_ALPHA).filled(),
            ))?;
            thick_line(area, &[(8, middle), (8 + SWATCH_W, middle)], entry.colour)?;
            let label = fit(area, &entry.label, 15, room)?;
            area.draw(&Text::new(label, (text_x, middle), left_text(15, ink)))?;
            y += ENTRY_H;
            if !entry.note.is_empty() {
                let note = fit(area, &entry.note, 13, room)?;
                area.draw(&Text::new(
                    note,
                    (text_x, y + NOTE_H / 2 - 2),
                    left_text(13, grey),
                ))?;
                y += NOTE_H;
            }
            y += GAP;
        }
        if !self.references.is_empty() {
            area.draw(&Text::new(
                "Reference lines",
                (8, y + HEADER_H / 2),
                left_text(14, ink),
            ))?;
            y += HEADER_H;
            for (reference, style) in self.references.iter().zip(REFERENCE_STYLES.iter().cycle()) {
                let middle = y + ENTRY_H / 2;
                dashes(area, (8, 8 + SWATCH_W), middle, *style)?;
                let text = fit(area, &Self::reference_text(reference), 13, room)?;
                area.draw(&Text::new(text, (text_x, middle), left_text(13, ink)))?;
                y += ENTRY_H;
            }
            y += GAP;
        }
        for note in &self.notes {
            let note = fit(area, note, 13, width - 16)?;
            area.draw(&Text::new(note, (8, y + NOTE_H / 2), left_text(13, grey)))?;
            y += NOTE_H;
        }
        Ok(())
    }
}

/// Opacity of a band: light enough that a dozen overlapping bands leave every line visible.
const BAND_ALPHA: f64 = 0.16;

/// A figure of curves with bands, references and a legend column at its right.
struct Chart<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    x_range: std::ops::Range<f64>,
    /// None: fitted to the bands and references.
    y_range: Option<std::ops::Range<f64>>,
    bands: Vec<Band<'a>>,
    legend: Legend<'a>,
}

/// Pixels of the title row.
const TITLE_H: i32 = 44;

impl Chart<'_> {
    /// [`SIZE`], taller when the legend needs it.
    fn size(&self) -> (u32, u32) {
        let height = (TITLE_H + self.legend.height()).max(SIZE.1 as i32);
        (SIZE.0, height as u32)
    }

    fn y_range(&self) -> std::ops::Range<f64> {
        if let Some(range) = &self.y_range {
            return range.clone();
        }
        let values = self
            .bands
            .iter()
            .flat_map(|b| b.low.iter().chain(b.high).chain(b.centre))
            .chain(self.legend.references.iter().map(|r| &r.value));
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
        let margin = match hi - lo {
            span if span > 0.0 => span * 0.05,
            _ => hi.abs().max(1.0) * 0.05,
        };
        lo - margin..hi + margin
    }

    fn legend_width<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<i32, DrawingAreaErrorKind<DB::ErrorType>> {
        let mut widest = 0;
        for (text, size) in self.legend.texts() {
            let (w, _) = root.estimate_text_size(&text, &left_text(size, BLACK))?;
            widest = widest.max(w as i32);
        }
        Ok((8 + SWATCH_W + 8 + widest + 12).clamp(LEGEND_MIN_W, LEGEND_MAX_W))
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let (width, _) = root.dim_in_pixel();
        let title = fit(root, self.title, 22, width as i32 - 32)?;
        root.draw(&Text::new(
            title,
            (width as i32 / 2, TITLE_H / 2 + 4),
            TextStyle::from((FONT_FAMILY, 22).into_font())
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))?;
        let body = root.margin(TITLE_H, 0, 0, 0);
        let legend_width = self.legend_width(&body)?;
        let (plot, legend) = body.split_horizontally(width as i32 - legend_width);
        // The data area keeps the default height even when the legend makes the image taller.
        let plot = plot.margin(
            0,
            plot.dim_in_pixel().1 as i32 - (SIZE.1 as i32 - TITLE_H),
            0,
            0,
        );
        let y_range = self.y_range();
        let x_range = self.x_range.clone();
        let mut chart = ChartBuilder::on(&plot)
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(x_range.clone(), y_range.clone())?;
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .x_label_formatter(&|x| short_number(*x))
            .y_label_formatter(&|y| short_number(*y))
            .label_style((FONT_FAMILY, 15))
            .axis_desc_style((FONT_FAMILY, 17))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()?;

        // Bands first, then the references, then every line: no band or dash covers a line.
        for band in &self.bands {
            let upper = band.x.iter().copied().zip(band.high.iter().copied());
            let lower = band.x.iter().copied().zip(band.low.iter().copied()).rev();
            chart.draw_series(std::iter::once(Polygon::new(
                upper.chain(lower).collect::<Vec<_>>(),
                band.colour.mix(BAND_ALPHA).filled(),
            )))?;
        }
        for (reference, &(colour, dash, space)) in self
            .legend
            .references
            .iter()
            .zip(REFERENCE_STYLES.iter().cycle())
        {
            let line = [
                (x_range.start, reference.value),
                (x_range.end, reference.value),
            ];
            chart.draw_series(DashedLineSeries::new(
                line,
                dash,
                space,
                colour.stroke_width(1),
            ))?;
        }
        // The chart maps to the backend's pixels, which are `root`'s own coordinates.
        let area = chart.plotting_area();
        for band in &self.bands {
            let pixels: Vec<(i32, i32)> = band
                .x
                .iter()
                .zip(band.centre)
                .map(|(&x, &y)| area.map_coordinate(&(x, y)))
                .collect();
            thick_line(root, &pixels, band.colour)?;
        }
        // Where each seed ended: a short tick up from the x axis, in its setting's colour.
        let bottom = area.map_coordinate(&(x_range.start, y_range.start)).1;
        for band in &self.bands {
            for &end in band.ends {
                let x = area.map_coordinate(&(end, y_range.start)).0;
                root.draw(&PathElement::new(
                    [(x, bottom), (x, bottom - 12)],
                    band.colour.stroke_width(2),
                ))?;
            }
        }
        self.legend.draw(&legend)
    }
}

/// `points` (pixels) as a line two pixels thick: the one-pixel line twice, one pixel apart.
/// plotters turns wider strokes into polygons whose inner corner at a near-reversal (every
/// noisy return) shoots far out of the curve.
fn thick_line<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: &[(i32, i32)],
    colour: RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for dy in [0, 1] {
        area.draw(&PathElement::new(
            points.iter().map(|&(x, y)| (x, y + dy)).collect::<Vec<_>>(),
            colour.stroke_width(1),
        ))?;
    }
    Ok(())
}

/// A dashed horizontal swatch from `xs.0` to `xs.1` at `y`, in a reference's style.
fn dashes<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    xs: (i32, i32),
    y: i32,
    (colour, dash, space): (RGBColor, u32, u32),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let mut x = xs.0;
    while x < xs.1 {
        let end = (x + dash as i32).min(xs.1);
        area.draw(&PathElement::new(
            [(x, y), (end, y)],
            colour.stroke_width(1),
        ))?;
        x = end + space as i32;
    }
    Ok(())
}

fn left_text(size: u32, colour: RGBColor) -> TextStyle<'static> {
    TextStyle {
        font: (FONT_FAMILY, size).into_font(),
        color: colour.to_backend_color(),
        pos: Pos::new(HPos::Left, VPos::Center),
    }
}

/// `text` at `size`, cut with an ellipsis to fit `room` pixels.
fn fit<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    size: u32,
    room: i32,
) -> Result<String, DrawingAreaErrorKind<DB::ErrorType>> {
    let style = left_text(size, BLACK);
    let wide = |s: &str| -> Result<bool, DrawingAreaErrorKind<DB::ErrorType>> {
        Ok(area.estimate_text_size(s, &style)?.0 as i32 > room)
    };
    if !wide(text)? {
        return Ok(text.to_string());
    }
    let mut chars: Vec<char> = text.chars().collect();
    while !chars.is_empty() {
        chars.pop();
        let cut = format!("{}…", chars.iter().collect::<String>().trim_end());
        if !wide(&cut)? {
            return Ok(cut);
        }
    }
    Ok("…".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(points: &[(f64, f64)]) -> RunCurve {
        RunCurve {
            x: points.iter().map(|p| p.0).collect(),
            y: points.iter().map(|p| p.1).collect(),
        }
    }

    /// Seed `seed` of a synthetic setting: a rising return with seeded noise, logged every 2048
    /// steps (`wall` false) or at its own wall-clock pace.
    fn synthetic(seed: u64, level: f64, points: usize, wall: bool) -> RunCurve {
        let mut rng = rng::Rng::new(seed);
        let pace = 1.0 + 0.05 * (seed % 7) as f64;
        let mut curve = RunCurve::default();
        for i in 0..points {
            let t = i as f64 / points as f64;
            let noise = (rng.next_u64() % 1000) as f64 / 1000.0 - 0.5;
            curve.x.push(if wall {
                pace * 2.0 * (i + 1) as f64
            } else {
                2048.0 * (i + 1) as f64
            });
            curve
                .y
                .push(level * (1.0 - (-4.0 * t).exp()) + 120.0 * noise + 5.0 * seed as f64);
        }
        curve
    }

    fn setting(label: &str, seeds: u64, level: f64, points: usize, wall: bool) -> SettingCurves {
        SettingCurves {
            label: label.into(),
            runs: (0..seeds)
                .map(|s| synthetic(s + 1, level, points, wall))
                .collect(),
        }
    }

    fn figure(settings: Vec<SettingCurves>, x_kind: XKind) -> CurvesFigure {
        CurvesFigure {
            title: "pendulum-swingup: training return".into(),
            x_label: match x_kind {
                XKind::Steps => "env steps".into(),
                XKind::WallSeconds => "wall seconds".into(),
            },
            y_label: "episodic return".into(),
            settings,
            references: references(EnvId::PendulumSwingup),
            smoothing: 5,
            x_kind,
            bootstrap_seed: 7,
        }
    }

    /// The trailing mean by hand: the first points average what exists, then `window` points.
    #[test]
    fn moving_mean_by_hand() {
        let y = [1.0, 2.0, 3.0, 4.0, 10.0];
        assert_eq!(moving_mean(&y, 3), [1.0, 1.5, 2.0, 3.0, 17.0 / 3.0]);
        assert_eq!(moving_mean(&y, 1), y);
        assert_eq!(moving_mean(&y, 0), y, "0 leaves the run as is");
        assert_eq!(moving_mean(&y, 10), [1.0, 1.5, 2.0, 2.5, 4.0]);
        assert!(moving_mean(&[], 4).is_empty());
    }

    /// Steps: the grid is the steps every run logged (a shorter run cuts it). Wall seconds: a
    /// uniform grid from the latest start to the earliest end, values interpolated.
    #[test]
    fn common_grid_and_cut() {
        let a = run(&[(1.0, 0.0), (2.0, 10.0), (3.0, 20.0), (4.0, 30.0)]);
        let b = run(&[(1.0, 5.0), (2.0, 5.0), (3.0, 5.0)]);
        assert_eq!(
            common_grid(&[a.clone(), b.clone()], XKind::Steps),
            [1.0, 2.0, 3.0]
        );
        let c = run(&[(0.5, 0.0), (2.5, 20.0), (6.0, 55.0)]);
        let grid = common_grid(&[a.clone(), c.clone()], XKind::WallSeconds);
        assert_eq!(grid[0], 1.0, "starts at the latest first point");
        assert_eq!(*grid.last().unwrap(), 4.0, "cut at the shortest run's end");
        assert!(grid.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(value_at(&c, 1.5), 10.0);
        assert_eq!(value_at(&a, 2.5), 15.0);
        let far = run(&[(10.0, 0.0), (11.0, 0.0)]);
        assert!(common_grid(&[a, far], XKind::WallSeconds).is_empty());

        let setting = SettingCurves {
            label: "s".into(),
            runs: vec![b, c],
        };
        let series = setting_series(&setting, 1, XKind::WallSeconds, &Bootstrap::new(1)).unwrap();
        // Cut at b's end (3); as fine as b, the densest run there.
        assert_eq!(series.x, [1.0, 2.0, 3.0]);
        assert_eq!(series.ends, [3.0, 6.0], "each seed's end, for the ticks");
        // b is 5 throughout; c is 5, 15 and 25 there.
        assert_eq!(series.centre, [5.0, 10.0, 15.0]);
        assert_eq!(series.low, [5.0, 5.0, 5.0]);
        assert_eq!(series.high, [5.0, 15.0, 25.0]);
    }

    /// n ≥ 5: the line is the IQM of the smoothed runs at each x and the band contains it; n < 5:
    /// the mean, the least and the greatest run.
    #[test]
    fn iqm_band_from_five_runs_and_mean_below() {
        let values = [
            [1.0, 2.0],
            [2.0, 4.0],
            [3.0, 6.0],
            [4.0, 8.0],
            [100.0, 200.0],
        ];
        let runs = |k: usize| SettingCurves {
            label: "s".into(),
            runs: values[..k]
                .iter()
                .map(|v| run(&[(1.0, v[0]), (2.0, v[1])]))
                .collect(),
        };
        let boot = curve_bootstrap(3, 0);
        let five = setting_series(&runs(5), 1, XKind::Steps, &boot).unwrap();
        assert_eq!(five.statistic, Statistic::Iqm);
        assert_eq!(five.x, [1.0, 2.0]);
        assert_eq!(
            five.centre,
            [intervals::iqm(&[1.0, 2.0, 3.0, 4.0, 100.0]), 4.0 * 1.5]
        );
        for i in 0..2 {
            assert!(five.low[i] <= five.centre[i] && five.centre[i] <= five.high[i]);
            assert!(five.low[i] < five.high[i], "a band, not a line");
        }
        let four = setting_series(&runs(4), 1, XKind::Steps, &boot).unwrap();
        assert_eq!(four.statistic, Statistic::Mean);
        assert_eq!(four.centre, [2.5, 5.0]);
        assert_eq!(four.low, [1.0, 2.0]);
        assert_eq!(four.high, [4.0, 8.0]);
        // Smoothed first: run 0 over 2 points is 1, 1.5.
        let smoothed = setting_series(&runs(1), 2, XKind::Steps, &boot).unwrap();
        assert_eq!(smoothed.centre, [1.0, 1.5]);
    }

    /// Bad input is refused with what is wrong, never drawn.
    #[test]
    fn bad_runs_are_refused() {
        let boot = Bootstrap::new(1);
        let of = |runs| SettingCurves {
            label: "lr=3e-4".into(),
            runs,
        };
        let e = setting_series(&of(vec![]), 1, XKind::Steps, &boot).unwrap_err();
        assert!(e.to_string().contains("no runs"), "{e}");
        let backwards = run(&[(2.0, 0.0), (1.0, 0.0)]);
        let e = setting_series(&of(vec![backwards]), 1, XKind::Steps, &boot).unwrap_err();
        assert!(e.to_string().contains("x does not increase"), "{e}");
        let disjoint = vec![run(&[(1.0, 0.0)]), run(&[(2.0, 0.0)])];
        let e = setting_series(&of(disjoint), 1, XKind::Steps, &boot).unwrap_err();
        assert!(matches!(e, PlotError::NoOverlap { .. }), "{e}");
    }

    /// The same figure gives the same bytes, and a valid PNG.
    #[test]
    fn curves_are_byte_reproducible() {
        let settings = vec![
            setting("a", 5, 800.0, 40, false),
            setting("b", 3, 600.0, 40, false),
        ];
        let steps = figure(settings, XKind::Steps);
        let bytes = curves_png(&steps).unwrap();
        assert_eq!(bytes[..8], *b"\x89PNG\r\n\x1a\n");
        assert_eq!(curves_png(&steps).unwrap(), bytes);
        let wall = figure(vec![setting("a", 6, 800.0, 40, true)], XKind::WallSeconds);
        assert_eq!(curves_png(&wall).unwrap(), curves_png(&wall).unwrap());
        assert!(caption(&wall).contains("where each seed ended"));
        assert!(caption(&steps).contains("fewer than 5 seeds"));
    }

    /// Up to 12 settings get as many colours, none of them a reference's; 13 are refused.
    #[test]
    fn twelve_colours_and_no_more() {
        for n in 1..=MAX_CURVES {
            let colours = palette(n).unwrap();
            assert_eq!(colours.len(), n);
            for (i, c) in colours.iter().enumerate() {
                assert!(!colours[..i].contains(c), "{n} colours repeat {c:?}");
                assert!(REFERENCE_STYLES.iter().all(|r| r.0 != *c));
            }
        }
        assert!(matches!(
            palette(13),
            Err(PlotError::TooManyCurves {
                curves: 13,
                colours: 12
            })
        ));
        let thirteen = (0..13)
            .map(|i| setting(&format!("s{i}"), 1, 100.0, 3, false))
            .collect();
        let e = curves_png(&figure(thirteen, XKind::Steps)).unwrap_err();
        assert!(e.to_string().contains("13 curves"), "{e}");
    }

    /// A profile draws as a PNG that decodes to the figure's size.
    #[test]
    fn profile_decodes() {
        let scores = [
            [710.0, 820.0, 845.0, 860.0, 870.0],
            [500.0, 640.0, 700.0, 800.0, 850.0],
        ];
        let taus: Vec<f64> = (0..=50).map(|i| 400.0 + 10.0 * f64::from(i)).collect();
        let curves: Vec<ProfileCurve> = scores
            .iter()
            .enumerate()
            .map(|(i, s)| ProfileCurve {
                label: format!("setting {i}"),
                points: intervals::performance_profile(&[s], &taus, &Bootstrap::new(1)).unwrap(),
            })
            .collect();
        let bytes = profile_png("profile", "final eval return τ", &curves).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut pixels).unwrap();
        assert_eq!((info.width, info.height), SIZE);
        assert!(pixels.iter().any(|&p| p != 255), "something is drawn");
    }

    /// The references as EXPERIMENTS gives them.
    #[test]
    fn references_of_each_env() {
        let values = |env| references(env).iter().map(|r| r.value).collect::<Vec<_>>();
        assert_eq!(values(EnvId::PendulumSwingup), [800.0, 867.0, 868.0]);
        assert_eq!(values(EnvId::Ant), [2500.0, 2866.0, 2111.0]);
    }

    /// Writes the sample figures to `/tmp/figures-samples/` for a look:
    /// `cargo test --release -p learner-tools --lib study::figures -- --ignored`.
    #[test]
    #[ignore = "writes files for a person to look at"]
    fn write_samples() {
        let dir = std::path::Path::new("/tmp/figures-samples");
        std::fs::create_dir_all(dir).unwrap();
        let eleven = (0..11)
            .map(|i| {
                setting(
                    &format!("ppo.learning_rate = {:.1e}", 1e-4 * f64::from(i + 1)),
                    10,
                    500.0 + 40.0 * f64::from(i),
                    300,
                    false,
                )
            })
            .collect();
        let steps = figure(eleven, XKind::Steps);
        std::fs::write(dir.join("curves-steps.png"), curves_png(&steps).unwrap()).unwrap();
        let wall = figure(
            vec![
                setting("actors = 2", 10, 850.0, 200, true),
                setting("actors = 4", 5, 700.0, 160, true),
                setting("actors = 8", 3, 600.0, 120, true),
            ],
            XKind::WallSeconds,
        );
        std::fs::write(dir.join("curves-wall.png"), curves_png(&wall).unwrap()).unwrap();
        println!("{}\n\n{}", caption(&steps), caption(&wall));
        let taus: Vec<f64> = (0..=60).map(|i| 300.0 + 10.0 * f64::from(i)).collect();
        let curves: Vec<ProfileCurve> = (0..4)
            .map(|i| {
                let scores: Vec<f64> = (0..10)
                    .map(|s| 500.0 + 80.0 * f64::from(i) + 25.0 * f64::from(s))
                    .collect();
                ProfileCurve {
                    label: format!("setting {i}"),
                    points: intervals::performance_profile(&[scores], &taus, &Bootstrap::new(2))
                        .unwrap(),
                }
            })
            .collect();
        let profile = profile_png(
            "pendulum-swingup: performance profile of the final eval return, 10 seeds each",
            "final eval return τ",
            &curves,
        )
        .unwrap();
        std::fs::write(dir.join("profile.png"), profile).unwrap();
    }
}
