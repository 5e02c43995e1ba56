//! A 3×5 pixel font for the frames' labels: digits, the letters the labels use, `-` and `.`.

use super::raster::{Image, Rgb};

/// The labels' text colour.
pub const INK: Rgb = [20, 20, 24];

/// `text` in the 3×5 font scaled by `scale`, top-left at (x, y); unknown characters are
/// left blank. Returns the width drawn.
pub fn draw_text(image: &mut Image, x: i64, y: i64, text: &str, scale: i64, color: Rgb) -> i64 {
    let mut cx = x;
    for c in text.chars() {
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..3 {
                if bits & (0b100 >> col) != 0 {
                    let px = cx + col * scale;
                    let py = y + row as i64 * scale;
                    image.fill_rect(px, py, scale, scale, color, 1.0);
                }
            }
        }
        cx += 4 * scale;
    }
    cx - x
}

/// Text lines on a light backdrop in the top-left corner.
pub fn draw_label(image: &mut Image, lines: &[String]) {
    const SCALE: i64 = 2;
    let width = lines
        .iter()
        .map(|l| l.chars().count() as i64)
        .max()
        .unwrap_or(0)
        * 4
        * SCALE;
    let height = lines.len() as i64 * 6 * SCALE;
    image.fill_rect(0, 0, width + 6, height + 4, [255, 255, 255], 0.7);
    for (i, line) in lines.iter().enumerate() {
        draw_text(image, 4, 3 + i as i64 * 6 * SCALE, line, SCALE, INK);
    }
}

/// Rows of a 3×5 glyph, most significant of the three bits on the left.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [0b111, 0b101, 0b101, 0b101, 0b111],
        '1' => [0b010, 0b110, 0b010, 0b010, 0b111],
        '2' => [0b111, 0b001, 0b111, 0b100, 0b111],
        '3' => [0b111, 0b001, 0b111, 0b001, 0b111],
        '4' => [0b101, 0b101, 0b111, 0b001, 0b001],
        '5' => [0b111, 0b100, 0b111, 0b001, 0b111],
        '6' => [0b111, 0b100, 0b111, 0b101, 0b111],
        '7' => [0b111, 0b001, 0b001, 0b010, 0b010],
        '8' => [0b111, 0b101, 0b111, 0b101, 0b111],
        '9' => [0b111, 0b101, 0b111, 0b001, 0b111],
        '-' => [0b000, 0b000, 0b111, 0b000, 0b000],
        '.' => [0b000, 0b000, 0b000, 0b000, 0b010],
        'A' => [0b010, 0b101, 0b111, 0b101, 0b101],
        'C' => [0b011, 0b100, 0b100, 0b100, 0b011],
        'D' => [0b110, 0b101, 0b101, 0b101, 0b110],
        'E' => [0b111, 0b100, 0b110, 0b100, 0b111],
        'G' => [0b011, 0b100, 0b101, 0b101, 0b011],
        'I' => [0b111, 0b010, 0b010, 0b010, 0b111],
        'M' => [0b101, 0b111, 0b111, 0b101, 0b101],
        'O' => [0b010, 0b101, 0b101, 0b101, 0b010],
        'P' => [0b110, 0b101, 0b110, 0b100, 0b100],
        'R' => [0b110, 0b101, 0b110, 0b101, 0b101],
        'S' => [0b011, 0b100, 0b010, 0b001, 0b110],
        'T' => [0b111, 0b010, 0b010, 0b010, 0b010],
        'W' => [0b101, 0b101, 0b111, 0b111, 0b101],
        'X' => [0b101, 0b101, 0b010, 0b101, 0b101],
        _ => [0; 5],
    }
}
