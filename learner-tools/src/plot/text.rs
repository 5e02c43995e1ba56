//! Text for the bitmap backend, laid out correctly.
//!
//! NOTE: plotters 0.3.7 rasterizes ab_glyph text without each glyph's left side bearing, so
//! letters sit up to two pixels off their place ("en v steps", "Py Bullet"). [`GlyphText`] wraps
//! a backend and draws text itself with the same font, advances, kerning, baseline and anchors
//! as plotters measures it (so layouts do not move), bearings included; every other call is
//! passed on. The SVG backend writes `<text>` and needs none of this.

use ab_glyph::{point, Font, FontRef, ScaleFont};
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
};

/// `inner` with text drawn from `font`.
pub struct GlyphText<B> {
    inner: B,
    font: FontRef<'static>,
}

impl<B> GlyphText<B> {
    pub fn new(inner: B, font: FontRef<'static>) -> Self {
        Self { inner, font }
    }

    /// Each pixel of `text` at `size` px: its position in plotters' layout box (baseline at half
    /// the size, as plotters places it) and its coverage.
    fn pixels(&self, text: &str, size: f32) -> Vec<(i32, i32, f32)> {
        let scaled = self.font.as_scaled(size);
        let mut pixels = Vec::new();
        let mut caret = 0.0f32;
        let mut previous = None;
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(previous) = previous {
                caret += scaled.kern(previous, id);
            }
            let glyph = id.with_scale_and_position(scaled.scale(), point(caret, size / 2.0));
            if let Some(outline) = self.font.outline_glyph(glyph) {
                let bounds = outline.px_bounds();
                let (left, top) = (bounds.min.x as i32, bounds.min.y as i32);
                outline.draw(|x, y, coverage| {
                    pixels.push((left + x as i32, top + y as i32, coverage));
                });
            }
            caret += scaled.h_advance(id);
            previous = Some(id);
        }
        pixels
    }
}

impl<B: DrawingBackend> DrawingBackend for GlyphText<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, size, src)
    }

    /// As plotters' own `draw_text` (anchor, rotation, clipping), with [`GlyphText::pixels`]
    /// for the glyphs.
    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let transform = style.transform();
        let (w, h) = self.get_size();
        for (x, y, coverage) in self.pixels(text, style.size() as f32) {
            let (x, y) = transform.transform(x + dx - min_x, y + dy - min_y);
            let (x, y) = (pos.0 + x, pos.1 + y);
            if (0..w as i32).contains(&x) && (0..h as i32).contains(&y) {
                let alpha = color.alpha * f64::from(coverage.clamp(0.0, 1.0));
                self.inner
                    .draw_pixel((x, y), BackendColor { alpha, ..color })?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: a glyph's first column is its caret plus its left side bearing, for the first
    /// glyph and the one after it (plotters drops the bearing: "l" would start at 0).
    #[test]
    fn glyphs_keep_their_left_bearing() {
        let font = FontRef::try_from_slice(super::super::draw::FONT).unwrap();
        let size = 40.0;
        let text = GlyphText::new((), font.clone());
        let left = |pixels: &[(i32, i32, f32)]| pixels.iter().map(|p| p.0).min().unwrap();
        let one = text.pixels("l", size);
        let scaled = font.as_scaled(size);
        let bearing = scaled.h_side_bearing(scaled.glyph_id('l'));
        assert!(
            bearing >= 2.0,
            "the test needs a visible bearing: {bearing}"
        );
        assert_eq!(left(&one), bearing.floor() as i32);
        let advance = scaled.h_advance(scaled.glyph_id('l'));
        let second: Vec<_> = text
            .pixels("ll", size)
            .into_iter()
            .filter(|p| f64::from(p.0) >= f64::from(advance))
            .collect();
        assert_eq!(left(&second), (advance + bearing).floor() as i32);
    }
}
