//! The heat map of a `kind = "heatmap"` grid: the final evaluation return (mean over seeds) of
//! each setting in the cell of its two axis values, as a PNG with the value written in each cell.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::draw::{png_with, FONT_FAMILY};
use crate::plot::PlotError;

/// Pixels of the image.
const SIZE: (u32, u32) = (900, 720);

/// What a heat map shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    pub title: String,
    /// The config fields of the axes (`ppo.learning_rate`).
    pub x_label: String,
    pub y_label: String,
    /// The axes' values, as TOML writes them, left to right and bottom to top.
    pub x_values: Vec<String>,
    pub y_values: Vec<String>,
    /// `cells[row][column]`: row along y, column along x; none where no run finished.
    pub cells: Vec<Vec<Option<f64>>>,
}

/// The heat map as PNG bytes.
pub fn png(map: &Heatmap) -> Result<Vec<u8>, PlotError> {
    png_with(SIZE, |root| draw(root, map).map_err(|e| e.to_string()))
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &Heatmap,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (width, height) = (SIZE.0 as i32, SIZE.1 as i32);
    let (left, right, top, bottom) = (150, 40, 70, 110);
    let columns = map.x_values.len().max(1) as i32;
    let rows = map.y_values.len().max(1) as i32;
    let cell_w = (width - left - right) / columns;
    let cell_h = (height - top - bottom) / rows;
    let centred = Pos::new(HPos::Center, VPos::Center);
    let text = |size: u32, colour: RGBColor| TextStyle {
        font: (FONT_FAMILY, size).into_font(),
        color: colour.to_backend_color(),
        pos: centred,
    };
    root.draw(&Text::new(
        map.title.clone(),
        (width / 2, top / 2),
        text(22, BLACK),
    ))?;
    let values: Vec<f64> = map.cells.iter().flatten().flatten().copied().collect();
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    for (row, cells) in map.cells.iter().enumerate() {
        // Row 0 is the smallest y value, drawn at the bottom as on a plot's y axis.
        let y0 = top + (rows - 1 - row as i32) * cell_h;
        for (column, cell) in cells.iter().enumerate() {
            let x0 = left + column as i32 * cell_w;
            let (fill, label, ink) = match cell {
                Some(v) => {
                    let t = if hi > lo { (v - lo) / (hi - lo) } else { 0.5 };
                    let fill = viridis(t);
                    let ink = if t > 0.6 { BLACK } else { WHITE };
                    (fill, format!("{v:.1}"), ink)
                }
                None => (RGBColor(220, 220, 220), "—".to_string(), BLACK),
            };
            root.draw(&Rectangle::new(
                [(x0, y0), (x0 + cell_w, y0 + cell_h)],
                fill.filled(),
            ))?;
            root.draw(&Rectangle::new(
                [(x0, y0), (x0 + cell_w, y0 + cell_h)],
                WHITE.stroke_width(2),
            ))?;
            root.draw(&Text::new(
                label,
                (x0 + cell_w / 2, y0 + cell_h / 2),
                text(20, ink),
            ))?;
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

    /// The colour map's ends are viridis' ends, and a heat map with a missing cell draws.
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
            cells: vec![vec![Some(-100.0), None]],
        };
        let bytes = png(&map).unwrap();
        assert_eq!(bytes[1..4], *b"PNG");
        assert_eq!(png(&map).unwrap(), bytes, "drawing is deterministic");
    }
}
