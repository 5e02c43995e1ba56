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
/// `learner-tools/assets/fonts/LICENSE-DejaVu.txt`.
pub(super) const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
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
        .build_cartesian_2d(x_range.clone(), y_range.clone())?;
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
        .position(legend_corner(figure, &x_range, &y_range))
        .label_font((FONT_FAMILY, 15))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(180, 180, 180))
        .draw()?;
    Ok(())
}

/// The legend's entries: per group its band (several runs), its mean and its eval curve; the
/// references.
fn legend_entries(figure: &Figure) -> usize {
    let groups: usize = figure
        .groups
        .iter()
        .map(|g| 1 + usize::from(g.runs > 1) + usize::from(!g.eval.is_empty()))
        .sum();
    groups + figure.references.len()
}

/// The corner where the legend hides the least of the curves: each corner's box (the legend's
/// approximate size, as fractions of the plot) is scored by the mean-curve points inside it
/// (weight 3: a hidden mean line is the worst), the band samples whose min–max crosses it
/// (weight 1) and the reference lines through it; the lowest score wins, lower right on a tie.
fn legend_corner(
    figure: &Figure,
    x_range: &std::ops::Range<f64>,
    y_range: &std::ops::Range<f64>,
) -> SeriesLabelPosition {
    // The legend box: ~40% of the plot's width; 19 px per entry and a frame, of ~560 px.
    let width = 0.42;
    let height = ((legend_entries(figure) as f64 * 19.0 + 16.0) / 560.0).min(1.0);
    let fx = |x: f64| (x - x_range.start) / (x_range.end - x_range.start);
    let fy = |y: f64| (y - y_range.start) / (y_range.end - y_range.start);
    let corners = [
        (
            SeriesLabelPosition::LowerRight,
            1.0 - width..1.0,
            0.0..height,
        ),
        (
            SeriesLabelPosition::UpperLeft,
            0.0..width,
            1.0 - height..1.0,
        ),
        (SeriesLabelPosition::LowerLeft, 0.0..width, 0.0..height),
        (
            SeriesLabelPosition::UpperRight,
            1.0 - width..1.0,
            1.0 - height..1.0,
        ),
    ];
    let score = |xs: &std::ops::Range<f64>, ys: &std::ops::Range<f64>| {
        let mut total = 0.0;
        for band in figure
            .groups
            .iter()
            .flat_map(|g| [&g.train, &g.eval])
            .filter(|b| !b.is_empty())
        {
            for i in 0..band.x.len() {
                if !xs.contains(&fx(band.x[i])) {
                    continue;
                }
                if ys.contains(&fy(band.mean[i])) {
                    total += 3.0;
                }
                if fy(band.min[i]) < ys.end && fy(band.max[i]) >= ys.start {
                    total += 1.0;
                }
            }
        }
        for reference in &figure.references {
            if ys.contains(&fy(reference.value)) {
                total += 1.0;
            }
        }
        total
    };
    let mut best = (f64::INFINITY, SeriesLabelPosition::LowerRight);
    for (corner, xs, ys) in corners {
        let s = score(&xs, &ys);
        if s < best.0 {
            best = (s, corner);
        }
    }
    best.1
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
pub(crate) fn short_number(value: f64) -> String {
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

    fn group(label: &str, mean: impl Fn(f64) -> f64) -> super::super::GroupCurves {
        let x: Vec<f64> = (0..=100).map(|i| f64::from(i) * 1e4).collect();
        let mean: Vec<f64> = x.iter().map(|&x| mean(x / 1e6)).collect();
        super::super::GroupCurves {
            label: label.into(),
            runs: 3,
            train: Band {
                min: mean.iter().map(|m| m - 50.0).collect(),
                max: mean.iter().map(|m| m + 50.0).collect(),
                x,
                mean,
            },
            eval: Band::default(),
        }
    }

    fn legend_for(groups: Vec<super::super::GroupCurves>) -> SeriesLabelPosition {
        let figure = Figure {
            title: "t".into(),
            x_label: "env steps",
            y_label: "return".into(),
            metric_name: String::new(),
            groups,
            references: vec![],
        };
        let (x, y) = ranges(&figure);
        legend_corner(&figure, &x, &y)
    }

    /// Invariant: the legend goes where it hides the least: lower right above rising curves
    /// (empty there), elsewhere when a flat low curve runs along the bottom (the Ant's L^CPI
    /// under the lower-right legend before), and never over a curve's points when a free corner
    /// exists.
    #[test]
    fn legend_avoids_the_curves() {
        let rising = |x: f64| 3000.0 * x;
        assert_eq!(
            legend_for(vec![group("a", rising), group("b", |x| 2500.0 * x)]),
            SeriesLabelPosition::LowerRight
        );
        let chosen = legend_for(vec![group("a", rising), group("flat", |_| 400.0)]);
        assert_eq!(chosen, SeriesLabelPosition::UpperLeft);
        let falling = |x: f64| 3000.0 * (1.0 - x);
        assert_eq!(
            legend_for(vec![group("a", falling), group("flat", |_| 0.0)]),
            SeriesLabelPosition::UpperRight
        );
    }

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
