//! The figure through plotters: one chart, a colour per group (mean line, min–max band; eval
//! dashed), the references as grey dashed lines, a legend. PNG pixels go through the `png`
//! crate and text through ab_glyph with an embedded font ([`super::text`] lays it out), so
//! nothing of the system is needed.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use super::text::GlyphText;
use super::{Band, Figure, PlotError};

/// Pixels of the image (the SVG's view box too).
pub(super) const SIZE: (u32, u32) = (1200, 720);

/// DejaVu Sans 2.37, under the Bitstream Vera licence (free to copy, embed and redistribute;
/// the font may not be sold by itself or modified under its name): see
/// `learner/assets/fonts/LICENSE-DejaVu.txt`.
pub(super) const FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
pub(crate) const FONT_FAMILY: &str = "sans-serif";

/// Tableau's ten colours (matplotlib's default cycle), so the figures look like the field's.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
/// Solved threshold black, the published result grey, both unlike any group's colour.
const REFERENCE_COLOURS: [RGBColor; 2] = [RGBColor(0, 0, 0), RGBColor(110, 110, 110)];

pub fn png(figure: &Figure) -> Result<Vec<u8>, PlotError> {
    png_with(SIZE, |root| draw(root, figure).map_err(|e| e.to_string()))
}

/// A PNG of `size` pixels as `paint` draws it, its text through [`GlyphText`] with the
/// embedded font (registered as [`FONT_FAMILY`]); for the figures of other tools too.
pub(crate) fn png_with(
    size: (u32, u32),
    paint: impl FnOnce(&DrawingArea<GlyphText<BitMapBackend<'_>>, Shift>) -> Result<(), String>,
) -> Result<Vec<u8>, PlotError> {
    register()?;
    let font = ab_glyph::FontRef::try_from_slice(FONT).map_err(|_| font_error())?;
    let (width, height) = size;
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let bitmap = BitMapBackend::with_buffer(&mut rgb, size);
        let root = GlyphText::new(bitmap, font).into_drawing_area();
        paint(&root).map_err(PlotError::Draw)?;
        root.present().map_err(|e| PlotError::Draw(e.to_string()))?;
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let encoded = encoder
        .write_header()
        .and_then(|mut writer| writer.write_image_data(&rgb));
    encoded.map_err(|e| PlotError::Draw(format!("PNG encoding: {e}")))?;
    Ok(out)
}

pub fn svg(figure: &Figure) -> Result<String, PlotError> {
    register()?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, SIZE).into_drawing_area();
        draw(&root, figure).map_err(|e| PlotError::Draw(e.to_string()))?;
        root.present().map_err(|e| PlotError::Draw(e.to_string()))?;
    }
    Ok(text)
}

/// plotters measures (and for PNG rasterizes) text with the fonts registered by name.
fn register() -> Result<(), PlotError> {
    register_font(FONT_FAMILY, FontStyle::Normal, FONT).map_err(|_| font_error())
}

fn font_error() -> PlotError {
    PlotError::Draw("the embedded font does not parse".into())
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figure: &Figure,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (x_range, y_range) = ranges(figure);
    let mut chart = ChartBuilder::on(root)
        .caption(&figure.title, (FONT_FAMILY, 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x_range.clone(), y_range)?;
    chart
        .configure_mesh()
        .x_desc(figure.x_label)
        .y_desc(&figure.y_label)
        .x_label_formatter(&|x| short_number(*x))
        .y_label_formatter(&|y| short_number(*y))
        .label_style((FONT_FAMILY, 15))
        .axis_desc_style((FONT_FAMILY, 17))
        // Only the grid at the labelled ticks: a noisy return needs no finer one.
        .light_line_style(TRANSPARENT)
        .bold_line_style(RGBColor(225, 225, 225))
        .draw()?;

    for (index, group) in figure.groups.iter().enumerate() {
        let colour = PALETTE[index % PALETTE.len()];
        let seeds = if group.runs > 1 {
            format!(" (mean of {} seeds)", group.runs)
        } else {
            String::new()
        };
        let name = |curve: &str| match (figure.metric_name.as_str(), curve) {
            ("", _) => group.label.clone(),
            (_, curve) => format!("{} {curve}", group.label),
        };
        if group.runs > 1 {
            chart
                .draw_series(std::iter::once(band(&group.train, colour.mix(0.18))))?
                .label(format!("{}: min–max over seeds", name(&figure.metric_name)))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 20, y + 6)], colour.mix(0.18).filled())
                });
        }
        // NOTE: one pixel wide: plotters turns wider lines into polygons whose inner corner
        // at a near-reversal (every noisy return) shoots far out of the curve.
        chart
            .draw_series(LineSeries::new(
                points(&group.train.x, &group.train.mean),
                colour.stroke_width(1),
            ))?
            .label(format!("{}{seeds}", name(&figure.metric_name)))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
        if group.eval.is_empty() {
            continue;
        }
        if group.runs > 1 {
            chart.draw_series(std::iter::once(band(&group.eval, colour.mix(0.10))))?;
        }
        chart
            .draw_series(DashedLineSeries::new(
                points(&group.eval.x, &group.eval.mean),
                10,
                5,
                colour.stroke_width(3),
            ))?
            .label(format!("{}{seeds}", name("eval")))
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new([(0, 0), (8, 0)], colour.stroke_width(3))
                    + PathElement::new([(12, 0), (20, 0)], colour.stroke_width(3))
            });
    }

    for (reference, colour) in figure
        .references
        .iter()
        .zip(REFERENCE_COLOURS.iter().cycle())
    {
        let colour = *colour;
        let line = [
            (x_range.start, reference.value),
            (x_range.end, reference.value),
        ];
        chart
            .draw_series(DashedLineSeries::new(line, 6, 6, colour.stroke_width(1)))?
            .label(format!("{} ({})", reference.label, reference.value))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(1)));
    }

    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT_FAMILY, 15))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(180, 180, 180))
        .draw()?;
    Ok(())
}

/// The shaded area between a band's min and max.
fn band(band: &Band, style: RGBAColor) -> Polygon<(f64, f64)> {
    let upper = band.x.iter().copied().zip(band.max.iter().copied());
    let lower = band.x.iter().copied().zip(band.min.iter().copied()).rev();
    Polygon::new(upper.chain(lower).collect::<Vec<_>>(), style.filled())
}

fn points<'a>(x: &'a [f64], y: &'a [f64]) -> impl Iterator<Item = (f64, f64)> + Clone + 'a {
    x.iter().copied().zip(y.iter().copied())
}

/// x from 0 (or below, if a value is) to the last x; y over every band and reference, with a
/// margin so nothing touches the frame.
fn ranges(figure: &Figure) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let bands = figure
        .groups
        .iter()
        .flat_map(|g| [&g.train, &g.eval])
        .filter(|b| !b.is_empty());
    let (mut x_lo, mut x_hi) = (0.0f64, f64::NEG_INFINITY);
    let (mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for band in bands {
        x_lo = x_lo.min(band.x[0]);
        x_hi = x_hi.max(band.x[band.x.len() - 1]);
        y_lo = band.min.iter().copied().fold(y_lo, f64::min);
        y_hi = band.max.iter().copied().fold(y_hi, f64::max);
    }
    for reference in &figure.references {
        y_lo = y_lo.min(reference.value);
        y_hi = y_hi.max(reference.value);
    }
    if x_hi <= x_lo {
        x_hi = x_lo + 1.0;
    }
    let margin = match y_hi - y_lo {
        span if span > 0.0 => span * 0.05,
        _ => y_hi.abs().max(1.0) * 0.05,
    };
    (x_lo..x_hi, y_lo - margin..y_hi + margin)
}

/// 2000000 as "2M", 1500 as "1.5k", 0.25 as "0.25": tick labels that stay short.
fn short_number(value: f64) -> String {
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    let magnitude = value.abs();
    if magnitude >= 1e6 {
        format!("{}M", trim(format!("{:.2}", value / 1e6)))
    } else if magnitude >= 1e4 {
        format!("{}k", trim(format!("{:.1}", value / 1e3)))
    } else if magnitude >= 10.0 || value == 0.0 {
        format!("{value:.0}")
    } else {
        trim(format!("{value:.3}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tick labels: millions and thousands abbreviated, small numbers with their decimals.
    #[test]
    fn tick_labels_stay_short() {
        assert_eq!(short_number(2_000_000.0), "2M");
        assert_eq!(short_number(1_250_000.0), "1.25M");
        assert_eq!(short_number(500_000.0), "500k");
        assert_eq!(short_number(-900.0), "-900");
        assert_eq!(short_number(0.0), "0");
        assert_eq!(short_number(0.25), "0.25");
    }
}
