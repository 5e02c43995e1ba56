//! The heat map of a `kind = "heatmap"` grid: one value per setting (the final evaluation
//! return over its seeds) in the cell of its two axis values, with its interval written under
//! it, and a colour bar with its scale, as a PNG.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::draw::{png_with, FONT_FAMILY};
use crate::plot::PlotError;

/// Pixels of the image.
const SIZE: (u32, u32) = (1000, 720);

/// One cell: the value its colour shows and the interval around it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatCell {
    pub value: f64,
    /// The interval's ends; equal to `value` when there is no interval (then none is written).
    pub low: f64,
    pub high: f64,
}

/// What a heat map shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    /// Says what the value and the interval are ("final eval return: IQM over 10 seeds, 95%
    /// bootstrap CI").
    pub title: String,
    /// The config fields of the axes (`ppo.learning_rate`).
    pub x_label: String,
    pub y_label: String,
    /// The axes' values, as TOML writes them, left to right and bottom to top.
    pub x_values: Vec<String>,
    pub y_values: Vec<String>,
    /// `cells[row][column]`: row along y, column along x; none where no run finished.
    pub cells: Vec<Vec<Option<HeatCell>>>,
}

/// The heat map as PNG bytes.
pub fn png(map: &Heatmap) -> Result<Vec<u8>, PlotError> {
    png_with(SIZE, |root| draw(root, map).map_err(|e| e.to_string()))
}

/// Decimals for the numbers of cells whose largest magnitude is `largest`: three significant
/// digits for returns (851, 85.1, 8.51), so cells of one map read alike.
fn decimals(largest: f64) -> usize {
    match largest {
        m if m >= 100.0 => 0,
        m if m >= 10.0 => 1,
        _ => 2,
    }
}

/// Round numbers from `lo` to `hi`, at most 7 of them (1, 2 or 5 times a power of ten apart),
/// and the decimals that write their step; just `lo` when the range is empty.
fn ticks(lo: f64, hi: f64) -> (Vec<f64>, usize) {
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return (vec![lo], decimals(lo.abs()));
    }
    let rough = (hi - lo) / 5.0;
    let power = 10f64.powf(rough.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * power)
        .find(|s| (hi - lo) / s <= 6.0)
        .unwrap_or(10.0 * power);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    // Rounded to the decimals written, so 3 × 0.2 is 0.6 and not 0.6000000000000001.
    let unit = 10f64.powi(decimals as i32);
    let values = (first..=last)
        .map(|k| (k as f64 * step * unit).round() / unit)
        .collect();
    (values, decimals)
}

/// Black on light cells, white on dark ones, by the fill's luma.
fn ink(fill: RGBColor) -> RGBColor {
    let luma = 0.2126 * f64::from(fill.0) + 0.7152 * f64::from(fill.1) + 0.0722 * f64::from(fill.2);
    if luma > 0.5 * 255.0 {
        BLACK
    } else {
        WHITE
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &Heatmap,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (width, height) = (SIZE.0 as i32, SIZE.1 as i32);
    // The right margin holds the colour bar and its numbers.
    let (left, right, top, bottom) = (150, 170, 70, 110);
    let columns = map.x_values.len().max(1) as i32;
    let rows = map.y_values.len().max(1) as i32;
    let cell_w = (width - left - right) / columns;
    let cell_h = (height - top - bottom) / rows;
    let anchored = |size: u32, colour: RGBColor, h: HPos| TextStyle {
        font: (FONT_FAMILY, size).into_font(),
        color: colour.to_backend_color(),
        pos: Pos::new(h, VPos::Center),
    };
    let text = |size: u32, colour: RGBColor| anchored(size, colour, HPos::Center);
    root.draw(&Text::new(
        map.title.clone(),
        (width / 2, top / 2),
        text(22, BLACK),
    ))?;
    let cells: Vec<HeatCell> = map.cells.iter().flatten().flatten().copied().collect();
    let lo = cells.iter().map(|c| c.value).fold(f64::INFINITY, f64::min);
    let hi = cells
        .iter()
        .map(|c| c.value)
        .fold(f64::NEG_INFINITY, f64::max);
    let largest = cells
        .iter()
        .flat_map(|c| [c.value, c.low, c.high])
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let places = decimals(largest);
    let number = |v: f64| format!("{v:.places$}");
    let scale = |v: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
    for (row, cells) in map.cells.iter().enumerate() {
        // Row 0 is the smallest y value, drawn at the bottom as on a plot's y axis.
        let y0 = top + (rows - 1 - row as i32) * cell_h;
        for (column, cell) in cells.iter().enumerate() {
            let x0 = left + column as i32 * cell_w;
            let (fill, lines) = match cell {
                Some(c) => {
                    let mut lines = vec![(number(c.value), 20)];
                    if c.low != c.value || c.high != c.value {
                        lines.push((format!("[{}, {}]", number(c.low), number(c.high)), 14));
                    }
                    (viridis(scale(c.value)), lines)
                }
                None => (RGBColor(220, 220, 220), vec![("—".to_string(), 20)]),
            };
            root.draw(&Rectangle::new(
                [(x0, y0), (x0 + cell_w, y0 + cell_h)],
                fill.filled(),
            ))?;
            root.draw(&Rectangle::new(
                [(x0, y0), (x0 + cell_w, y0 + cell_h)],
                WHITE.stroke_width(2),
            ))?;
            let centre = y0 + cell_h / 2;
            let offsets: &[i32] = if lines.len() == 2 { &[-11, 13] } else { &[0] };
            for ((line, size), dy) in lines.into_iter().zip(offsets) {
                root.draw(&Text::new(
                    line,
                    (x0 + cell_w / 2, centre + dy),
                    text(size, ink(fill)),
                ))?;
            }
        }
    }
    for (column, value) in map.x_values.iter().enumerate() {
        let x = left + column as i32 * cell_w + cell_w / 2;
        root.draw(&Text::new(
            value.clone(),
            (x, top + rows * cell_h + 20),
            text(16, BLACK),
        ))?;
    }
    for (row, value) in map.y_values.iter().enumerate() {
        let y = top + (rows - 1 - row as i32) * cell_h + cell_h / 2;
        root.draw(&Text::new(value.clone(), (left - 45, y), text(16, BLACK)))?;
    }
    root.draw(&Text::new(
        map.x_label.clone(),
        (left + columns * cell_w / 2, top + rows * cell_h + 60),
        text(18, BLACK),
    ))?;
    root.draw(&Text::new(
        map.y_label.clone(),
        (left - 45, top - 20),
        text(18, BLACK),
    ))?;
    if cells.is_empty() {
        return Ok(());
    }
    // The colour bar: lo at the bottom, hi at the top, as tall as the cells.
    let bar_x = left + columns * cell_w + 40;
    let (bar_top, bar_bottom) = (top, top + rows * cell_h);
    let span = (bar_bottom - bar_top).max(1);
    for y in bar_top..bar_bottom {
        let t = f64::from(bar_bottom - 1 - y) / f64::from((span - 1).max(1));
        root.draw(&Rectangle::new(
            [(bar_x, y), (bar_x + 24, y + 1)],
            viridis(t).filled(),
        ))?;
    }
    root.draw(&Rectangle::new(
        [(bar_x, bar_top), (bar_x + 24, bar_bottom)],
        RGBColor(120, 120, 120).stroke_width(1),
    ))?;
    let (values, tick_places) = ticks(lo, hi);
    let at = |v: f64| bar_bottom - (scale(v) * f64::from(span)).round() as i32;
    let mut labels: Vec<(i32, String)> = values
        .iter()
        .map(|&v| (at(v), format!("{v:.tick_places$}")))
        .collect();
    // The scale's ends too, in the cells' digits, where no round number sits near them.
    for end in [lo, hi] {
        let y = at(end);
        if labels.iter().all(|(other, _)| (other - y).abs() >= 18) {
            labels.push((y, number(end)));
        }
    }
    for (y, label) in labels {
        root.draw(&PathElement::new(
            [(bar_x + 24, y), (bar_x + 30, y)],
            BLACK.stroke_width(1),
        ))?;
        root.draw(&Text::new(
            label,
            (bar_x + 34, y),
            anchored(14, BLACK, HPos::Left),
        ))?;
    }
    Ok(())
}

/// Matplotlib's viridis at `t` in [0, 1], linear between nine of its stops: dark blue for the
/// lowest return, yellow for the highest, readable in grey and by the colour-blind.
fn viridis(t: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + f * (f64::from(b) - f64::from(a))).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(value: f64, low: f64, high: f64) -> Option<HeatCell> {
        Some(HeatCell { value, low, high })
    }

    /// The colour map's ends are viridis' ends, and a heat map with a missing cell draws the
    /// same bytes twice.
    #[test]
    fn heatmap_draws() {
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        let map = Heatmap {
            title: "t".into(),
            x_label: "ppo.learning_rate".into(),
            y_label: "ppo.clip".into(),
            x_values: vec!["0.0001".into(), "0.0002".into()],
            y_values: vec!["0.1".into()],
            cells: vec![vec![cell(-100.0, -120.0, -80.0), None]],
        };
        let bytes = png(&map).unwrap();
        assert_eq!(bytes[1..4], *b"PNG");
        assert_eq!(png(&map).unwrap(), bytes, "drawing is deterministic");
    }

    /// The colour bar's numbers are round, inside the range, and written with the step's
    /// decimals; cells get three significant digits.
    #[test]
    fn scale_numbers() {
        assert_eq!(
            ticks(812.0, 871.0),
            (vec![820.0, 830.0, 840.0, 850.0, 860.0, 870.0], 0)
        );
        assert_eq!(ticks(0.0, 1.0), (vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0], 1));
        assert_eq!(
            ticks(-250.0, 900.0).0,
            [-200.0, 0.0, 200.0, 400.0, 600.0, 800.0]
        );
        assert_eq!(ticks(5.0, 5.0), (vec![5.0], 2));
        assert_eq!(decimals(851.0), 0);
        assert_eq!(decimals(85.1), 1);
        assert_eq!(decimals(0.5), 2);
        assert_eq!(ink(viridis(0.0)), WHITE);
        assert_eq!(ink(viridis(1.0)), BLACK);
    }

    /// Writes a sample heat map to `/tmp/figures-samples/` for a look (`-- --ignored`).
    #[test]
    #[ignore = "writes a file for a person to look at"]
    fn write_sample() {
        let xs = ["0.0001", "0.0003", "0.001", "0.003"];
        let ys = ["0.1", "0.2", "0.3"];
        let cells = (0..ys.len())
            .map(|r| {
                (0..xs.len())
                    .map(|c| {
                        let v = 500.0 + 110.0 * c as f64 + 40.0 * r as f64;
                        (r + c != 5).then_some(HeatCell {
                            value: v,
                            low: v - 35.0,
                            high: v + 20.0,
                        })
                    })
                    .collect()
            })
            .collect();
        let map = Heatmap {
            title: "pendulum-swingup: final eval return, IQM over 10 seeds [95% bootstrap CI]"
                .into(),
            x_label: "ppo.learning_rate".into(),
            y_label: "ppo.clip".into(),
            x_values: xs.iter().map(|s| s.to_string()).collect(),
            y_values: ys.iter().map(|s| s.to_string()).collect(),
            cells,
        };
        std::fs::create_dir_all("/tmp/figures-samples").unwrap();
        std::fs::write("/tmp/figures-samples/heatmap.png", png(&map).unwrap()).unwrap();
    }
}
