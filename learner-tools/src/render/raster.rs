//! The raster: an RGB [`Image`], the few primitives the scenes are drawn with (antialiased
//! capsules and lines, blended rectangles, copies) and its PNG encoding.

use std::io;

/// An 8-bit sRGB colour.
pub type Rgb = [u8; 3];

/// `a` moved towards `b` by the fraction `t` (clamped to [0, 1]).
pub fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    [0, 1, 2].map(|i| (a[i] as f32 + (b[i] as f32 - a[i] as f32) * t).round() as u8)
}

/// `c` with its brightness scaled by `k`.
pub fn shade(c: Rgb, k: f32) -> Rgb {
    c.map(|v| (v as f32 * k).round().clamp(0.0, 255.0) as u8)
}

/// An RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pixels: Vec<Rgb>,
}

impl Image {
    pub fn new(width: usize, height: usize, color: Rgb) -> Self {
        Self {
            width,
            height,
            pixels: vec![color; width * height],
        }
    }

    pub fn pixel(&self, x: usize, y: usize) -> Rgb {
        self.pixels[y * self.width + x]
    }

    pub(super) fn set(&mut self, x: usize, y: usize, color: Rgb) {
        self.pixels[y * self.width + x] = color;
    }

    /// Mixes `color` into pixel (x, y) with opacity `alpha`; outside the image, nothing.
    pub(super) fn blend(&mut self, x: i64, y: i64, color: Rgb, alpha: f32) {
        if alpha <= 0.0 || x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let (x, y) = (x as usize, y as usize);
        let old = self.pixel(x, y);
        self.set(x, y, mix(old, color, alpha));
    }

    pub(super) fn fill_rect(&mut self, x0: i64, y0: i64, w: i64, h: i64, color: Rgb, alpha: f32) {
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                self.blend(x, y, color, alpha);
            }
        }
    }

    /// Copies `src` with its top-left corner at (x0, y0).
    pub(super) fn blit(&mut self, src: &Image, x0: usize, y0: usize) {
        for y in 0..src.height.min(self.height.saturating_sub(y0)) {
            for x in 0..src.width.min(self.width.saturating_sub(x0)) {
                self.set(x0 + x, y0 + y, src.pixel(x, y));
            }
        }
    }

    /// A stroke from `a` to `b` whose radius goes from `ra` to `rb` (pixels, so a perspective
    /// capsule keeps its taper), antialiased over one pixel. `shaded` darkens it towards its
    /// rim like a lit cylinder and outlines it, so overlapping limbs stay apart.
    pub fn draw_capsule(
        &mut self,
        a: [f32; 2],
        b: [f32; 2],
        ra: f32,
        rb: f32,
        color: Rgb,
        shaded: bool,
    ) {
        let reach = ra.max(rb) + 1.0;
        let x0 = (a[0].min(b[0]) - reach).floor() as i64;
        let x1 = (a[0].max(b[0]) + reach).ceil() as i64;
        let y0 = (a[1].min(b[1]) - reach).floor() as i64;
        let y1 = (a[1].max(b[1]) + reach).ceil() as i64;
        let (x0, x1) = (x0.max(0), x1.min(self.width as i64 - 1));
        let (y0, y1) = (y0.max(0), y1.min(self.height as i64 - 1));
        let ab = [b[0] - a[0], b[1] - a[1]];
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        for y in y0..=y1 {
            for x in x0..=x1 {
                let p = [x as f32 + 0.5 - a[0], y as f32 + 0.5 - a[1]];
                let t = if len2 > 0.0 {
                    ((p[0] * ab[0] + p[1] * ab[1]) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (dx, dy) = (p[0] - t * ab[0], p[1] - t * ab[1]);
                let dist = (dx * dx + dy * dy).sqrt();
                let r = ra + t * (rb - ra);
                let coverage = (r - dist + 0.5).clamp(0.0, 1.0);
                if coverage <= 0.0 {
                    continue;
                }
                let c = if shaded {
                    let u = (dist / r.max(0.5)).min(1.0);
                    let lit = shade(color, 0.62 + 0.38 * (1.0 - u * u).sqrt());
                    let rim = (dist - (r - 1.2)).clamp(0.0, 1.0);
                    mix(lit, shade(color, 0.35), if r > 2.5 { rim } else { 0.0 })
                } else {
                    color
                };
                self.blend(x, y, c, coverage);
            }
        }
    }

    /// A line of constant `width` pixels.
    pub fn draw_line(&mut self, a: [f32; 2], b: [f32; 2], width: f32, color: Rgb) {
        self.draw_capsule(a, b, width / 2.0, width / 2.0, color, false);
    }

    /// The image as a PNG file: 8-bit RGB, zlib at its best level (the docs' strips are
    /// committed). Rows go unfiltered: on flat colour with antialiased edges a filter only turns
    /// exact repeats into noise; the docs' Ant strip is 176 KB so, 203 to 248 KB with each of
    /// the png crate's filters, adaptive ones included.
    pub fn encode_png(&self) -> io::Result<Vec<u8>> {
        let mut png = Vec::new();
        let mut encoder = png::Encoder::new(&mut png, self.width as u32, self.height as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::High);
        // After the compression, which picks a filter of its own.
        encoder.set_filter(png::Filter::NoFilter);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(self.pixels.as_flattened())?;
        writer.finish()?;
        Ok(png)
    }
}

/// Reads a PNG as the png crate's decoder sees it, so tests compare what a viewer shows; panics
/// on anything but 8-bit RGB.
#[cfg(test)]
pub fn decode_png(png: &[u8]) -> Image {
    let mut reader = png::Decoder::new(io::Cursor::new(png))
        .read_info()
        .expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("PNG size")];
    let info = reader.next_frame(&mut buf).expect("PNG image data");
    assert_eq!(
        (info.color_type, info.bit_depth),
        (png::ColorType::Rgb, png::BitDepth::Eight)
    );
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    Image {
        width: info.width as usize,
        height: info.height as usize,
        pixels,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The encoded PNG decodes to the same size and pixels.
    #[test]
    fn png_round_trips() {
        let (w, h) = (131, 190); // odd width, rows of 394 bytes
        let mut image = Image::new(w, h, [0, 0, 0]);
        for y in 0..h {
            for x in 0..w {
                image.set(x, y, [x as u8, y as u8, (x * y) as u8]);
            }
        }
        let decoded = decode_png(&image.encode_png().unwrap());
        assert_eq!((decoded.width, decoded.height), (w, h));
        assert_eq!(decoded, image);
    }

    /// Flat colour with a few strokes, as in a rendered frame, shrinks by far more than 10×.
    #[test]
    fn flat_image_compresses() {
        let mut image = Image::new(400, 300, [222, 228, 236]);
        image.draw_line([10.0, 20.0], [390.0, 280.0], 2.0, [40, 90, 200]);
        image.draw_capsule(
            [200.0, 50.0],
            [120.0, 150.0],
            9.0,
            6.0,
            [235, 120, 30],
            true,
        );
        let png = image.encode_png().unwrap();
        assert!(png.len() * 30 < 3 * 400 * 300, "{} bytes", png.len());
        assert_eq!(decode_png(&png), image);
    }

    /// A capsule covers the pixels within its radius of its axis and nothing beyond.
    #[test]
    fn capsule_covers_its_pixels() {
        let white = [255, 255, 255];
        let mut image = Image::new(40, 30, [0, 0, 0]);
        image.draw_capsule([10.0, 10.0], [30.0, 10.0], 3.0, 3.0, white, false);
        for (x, y) in [
            (10, 9),
            (20, 9),
            (29, 9),
            (20, 7),
            (20, 11),
            (8, 9),
            (31, 10),
        ] {
            assert_eq!(image.pixel(x, y), white, "({x}, {y}) inside");
        }
        for (x, y) in [(20, 14), (20, 4), (5, 10), (35, 10), (0, 0)] {
            assert_eq!(image.pixel(x, y), [0, 0, 0], "({x}, {y}) outside");
        }
        let lit = (0..40).flat_map(|x| (0..30).map(move |y| (x, y)));
        let count = lit.filter(|&(x, y)| image.pixel(x, y) != [0, 0, 0]).count() as f32;
        let area = 20.0 * 6.0 + std::f32::consts::PI * 9.0;
        assert!(
            (count - area).abs() < 0.15 * area,
            "{count} pixels vs area {area}"
        );
    }

    /// A sphere-shaped segment (a == b) draws as a disc centred on its point.
    #[test]
    fn zero_length_capsule_is_a_disc() {
        let mut image = Image::new(20, 20, [0, 0, 0]);
        image.draw_capsule([10.0, 10.0], [10.0, 10.0], 4.0, 4.0, [9, 9, 9], false);
        assert_eq!(image.pixel(10, 10), [9, 9, 9]);
        assert_eq!(image.pixel(13, 10), [9, 9, 9]);
        assert_eq!(image.pixel(15, 10), [0, 0, 0]);
    }
}
