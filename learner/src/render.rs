//! Film strips of an evaluated episode, so a person can see what a policy does: K frames evenly
//! spaced over the episode, side by side, drawn from the env's [`Segment`]s, each labelled with
//! its step and the return so far.
//!
//! - Ant: a perspective view from the side-rear that follows the torso, over a floor with a 1 m
//!   grid, the start line x = 0 (red) and the torso's ground trail; below the frames one top view
//!   of the whole episode, as wide as the strip, with the start, the trail and the ant at each
//!   frame's pose at true scale, so the distance walked reads left to right.
//! - Pendulum: a fixed side view of the rail, the cart and the pole, with the tip's recent path;
//!   below the frames the reward cos θ and the cart's x over the whole episode.
//!
//! Everything is drawn here: capsules as thick, shaded, antialiased strokes in painter's order, a
//! 3×5 pixel font for the labels, and a PNG encoder (with [`crate::deflate`]), so no image crate
//! is needed.

use envs::Segment;
use protocol::EnvId;
use std::io;
use std::path::Path;

/// One recorded moment of an episode: the state after `step` steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub step: u32,
    /// The undiscounted return of the steps so far.
    pub episode_return: f64,
    pub segments: Vec<Segment>,
}

/// Most frames a strip holds; more would be too narrow to read.
pub const MAX_FRAMES: usize = 16;
/// The strip's width limit (pixels); panels shrink to fit it.
pub const MAX_WIDTH: usize = 1600;
/// Widest panel (pixels).
const PANEL: usize = 200;
/// Pixels between panels.
const GAP: usize = 2;

type Rgb = [u8; 3];

const BACKGROUND: Rgb = [40, 40, 46];
const SKY_TOP: Rgb = [150, 180, 220];
const HAZE: Rgb = [222, 228, 236];
const FLOOR: Rgb = [206, 204, 192];
const GRID: Rgb = [140, 138, 128];
const START_LINE: Rgb = [210, 40, 40];
const TRAIL: Rgb = [40, 90, 200];
const SHADOW: Rgb = [150, 148, 138];
const INK: Rgb = [20, 20, 24];
const TORSO: Rgb = [214, 178, 92];
/// Leg colours in action order: warm front legs, cool back legs.
const LEG_COLORS: [Rgb; 4] = [
    [235, 120, 30],
    [200, 50, 60],
    [50, 110, 220],
    [30, 160, 120],
];
/// Rail, cart, pole.
const PENDULUM_COLORS: [Rgb; 3] = [[110, 110, 122], [50, 90, 170], [225, 125, 40]];

// ---------------------------------------------------------------------------------------------
// Vectors

type V3 = [f32; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn add_scaled(a: V3, b: V3, s: f32) -> V3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: V3) -> V3 {
    let n = dot(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

fn on_floor(p: V3) -> V3 {
    [p[0], p[1], 0.0]
}

fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    [0, 1, 2].map(|i| (a[i] as f32 + (b[i] as f32 - a[i] as f32) * t).round() as u8)
}

fn shade(c: Rgb, k: f32) -> Rgb {
    c.map(|v| (v as f32 * k).round().clamp(0.0, 255.0) as u8)
}

// ---------------------------------------------------------------------------------------------
// Image and rasterizer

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

    fn set(&mut self, x: usize, y: usize, color: Rgb) {
        self.pixels[y * self.width + x] = color;
    }

    /// Mixes `color` into pixel (x, y) with opacity `alpha`; outside the image, nothing.
    fn blend(&mut self, x: i64, y: i64, color: Rgb, alpha: f32) {
        if alpha <= 0.0 || x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let (x, y) = (x as usize, y as usize);
        let old = self.pixel(x, y);
        self.set(x, y, mix(old, color, alpha));
    }

    fn fill_rect(&mut self, x0: i64, y0: i64, w: i64, h: i64, color: Rgb, alpha: f32) {
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                self.blend(x, y, color, alpha);
            }
        }
    }

    /// Copies `src` with its top-left corner at (x0, y0).
    fn blit(&mut self, src: &Image, x0: usize, y0: usize) {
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

    /// `text` in the 3×5 font scaled by `scale`, top-left at (x, y); unknown characters are
    /// left blank. Returns the width drawn.
    fn draw_text(&mut self, x: i64, y: i64, text: &str, scale: i64, color: Rgb) -> i64 {
        let mut cx = x;
        for c in text.chars() {
            for (row, bits) in glyph(c).iter().enumerate() {
                for col in 0..3 {
                    if bits & (0b100 >> col) != 0 {
                        let px = cx + col * scale;
                        let py = y + row as i64 * scale;
                        self.fill_rect(px, py, scale, scale, color, 1.0);
                    }
                }
            }
            cx += 4 * scale;
        }
        cx - x
    }

    /// Text lines on a light backdrop in the top-left corner.
    fn draw_label(&mut self, lines: &[String]) {
        const SCALE: i64 = 2;
        let width = lines
            .iter()
            .map(|l| l.chars().count() as i64)
            .max()
            .unwrap_or(0)
            * 4
            * SCALE;
        let height = lines.len() as i64 * 6 * SCALE;
        self.fill_rect(0, 0, width + 6, height + 4, [255, 255, 255], 0.7);
        for (i, line) in lines.iter().enumerate() {
            self.draw_text(4, 3 + i as i64 * 6 * SCALE, line, SCALE, INK);
        }
    }

    /// The image as a PNG file: 8-bit RGB, no filtering, zlib-compressed.
    pub fn encode_png(&self) -> Vec<u8> {
        let mut raw = Vec::with_capacity(self.height * (1 + 3 * self.width));
        for row in self.pixels.chunks(self.width) {
            raw.push(0); // filter type None
            raw.extend(row.iter().flatten());
        }
        let mut ihdr = Vec::with_capacity(13);
        ihdr.extend((self.width as u32).to_be_bytes());
        ihdr.extend((self.height as u32).to_be_bytes());
        // Bit depth 8, colour type 2 (RGB), deflate, no filter method variants, no interlace.
        ihdr.extend([8, 2, 0, 0, 0]);
        let mut png = PNG_SIGNATURE.to_vec();
        write_chunk(&mut png, b"IHDR", &ihdr);
        write_chunk(&mut png, b"IDAT", &crate::deflate::zlib(&raw));
        write_chunk(&mut png, b"IEND", &[]);
        png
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

// ---------------------------------------------------------------------------------------------
// PNG

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// The CRC-32 (ISO 3309, reflected 0xEDB88320) lookup table, built at compile time.
const CRC_TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut n = 0;
    while n < 256 {
        let mut c = n as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[n] = c;
        n += 1;
    }
    table
};

/// CRC-32 as PNG chunks carry it.
pub fn crc32(bytes: &[u8]) -> u32 {
    !bytes.iter().fold(!0u32, |c, &b| {
        CRC_TABLE[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8)
    })
}

/// Adler-32 as a zlib stream ends with.
pub fn adler32(bytes: &[u8]) -> u32 {
    const MOD: u32 = 65_521;
    // 5552 bytes is the most that can be summed before `b` could overflow a u32.
    let (mut a, mut b) = (1u32, 0u32);
    for chunk in bytes.chunks(5552) {
        for &x in chunk {
            a += x as u32;
            b += a;
        }
        a %= MOD;
        b %= MOD;
    }
    (b << 16) | a
}

fn write_chunk(png: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    png.extend((data.len() as u32).to_be_bytes());
    let start = png.len();
    png.extend_from_slice(kind);
    png.extend_from_slice(data);
    let crc = crc32(&png[start..]);
    png.extend(crc.to_be_bytes());
}

/// Writes `image` as a PNG file.
pub fn write_png(path: &Path, image: &Image) -> io::Result<()> {
    std::fs::write(path, image.encode_png())
}

// ---------------------------------------------------------------------------------------------
// Cameras

/// A view: an orthonormal basis at `eye`. Perspective: `scale` is the focal length in pixels;
/// orthographic: pixels per metre.
#[derive(Debug, Clone, Copy)]
struct Camera {
    eye: V3,
    right: V3,
    up: V3,
    forward: V3,
    scale: f32,
    center: [f32; 2],
    perspective: bool,
}

/// What the camera sees of a point: pixel position and distance along the view axis.
#[derive(Debug, Clone, Copy)]
struct Projected {
    xy: [f32; 2],
    depth: f32,
}

impl Camera {
    /// A perspective camera at `eye` looking at `target`, world z up.
    fn looking_at(eye: V3, target: V3, focal: f32, center: [f32; 2]) -> Self {
        let forward = normalize(sub(target, eye));
        let right = normalize(cross(forward, [0.0, 0.0, 1.0]));
        Self {
            eye,
            right,
            up: cross(right, forward),
            forward,
            scale: focal,
            center,
            perspective: true,
        }
    }

    /// An orthographic camera with `look_at` at the image centre, `right` and `up` the image axes.
    fn orthographic(
        look_at: V3,
        right: V3,
        up: V3,
        pixels_per_metre: f32,
        center: [f32; 2],
    ) -> Self {
        Self {
            eye: look_at,
            right,
            up,
            forward: cross(up, right),
            scale: pixels_per_metre,
            center,
            perspective: false,
        }
    }

    /// `None` when the point is too close to (or behind) a perspective camera.
    fn project(&self, p: V3) -> Option<Projected> {
        let rel = sub(p, self.eye);
        let (x, y, depth) = (
            dot(rel, self.right),
            dot(rel, self.up),
            dot(rel, self.forward),
        );
        let k = if self.perspective {
            if depth < 0.05 {
                return None;
            }
            self.scale / depth
        } else {
            self.scale
        };
        Some(Projected {
            xy: [self.center[0] + k * x, self.center[1] - k * y],
            depth,
        })
    }

    fn pixels_per_metre(&self, depth: f32) -> f32 {
        if self.perspective {
            self.scale / depth
        } else {
            self.scale
        }
    }

    /// The (unnormalized) direction of the ray through pixel (x, y) of a perspective camera.
    fn ray(&self, x: f32, y: f32) -> V3 {
        let u = (x - self.center[0]) / self.scale;
        let v = (self.center[1] - y) / self.scale;
        add_scaled(add_scaled(self.forward, self.right, u), self.up, v)
    }

    /// A world segment of world radius `radius`; skipped when an end is not in view.
    fn draw_segment(&self, image: &mut Image, a: V3, b: V3, radius: f32, color: Rgb, shaded: bool) {
        if let (Some(pa), Some(pb)) = (self.project(a), self.project(b)) {
            let ra = radius * self.pixels_per_metre(pa.depth);
            let rb = radius * self.pixels_per_metre(pb.depth);
            image.draw_capsule(pa.xy, pb.xy, ra, rb, color, shaded);
        }
    }

    /// A polyline of constant pixel width.
    fn draw_path(&self, image: &mut Image, points: &[V3], width: f32, color: Rgb) {
        for pair in points.windows(2) {
            if let (Some(a), Some(b)) = (self.project(pair[0]), self.project(pair[1])) {
                image.draw_line(a.xy, b.xy, width, color);
            }
        }
    }

    /// Draws `segments` far to near, coloured by `color_of(index)`.
    fn draw_bodies(
        &self,
        image: &mut Image,
        segments: &[Segment],
        color_of: impl Fn(usize) -> Rgb,
    ) {
        let mut order: Vec<(f32, usize)> = segments
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                let (a, b) = (self.project(s.a)?, self.project(s.b)?);
                Some((0.5 * (a.depth + b.depth), i))
            })
            .collect();
        order.sort_by(|x, y| y.0.total_cmp(&x.0));
        for (_, i) in order {
            let s = segments[i];
            self.draw_segment(image, s.a, s.b, s.radius, color_of(i), true);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Film strips

/// The states `frames` frames show: evenly spaced from the first to the last.
fn frame_indices(states: usize, frames: usize) -> Vec<usize> {
    if states == 0 {
        return Vec::new();
    }
    let last = states - 1;
    match frames {
        0 => Vec::new(),
        1 => vec![last],
        k => (0..k).map(|j| (j * last + (k - 1) / 2) / (k - 1)).collect(),
    }
}

/// Panel width for `frames` side by side within [`MAX_WIDTH`].
fn panel_width(frames: usize) -> usize {
    let frames = frames.max(1);
    PANEL.min((MAX_WIDTH - GAP * (frames - 1)) / frames)
}

/// The film strip of `episode` (its states in step order, the reset state first) with `frames`
/// frames (at most [`MAX_FRAMES`]).
pub fn film_strip(env: EnvId, episode: &[Snapshot], frames: usize) -> Image {
    let picks = frame_indices(episode.len(), frames.min(MAX_FRAMES));
    let w = panel_width(picks.len());
    let width = (picks.len() * w + GAP * picks.len().saturating_sub(1)).max(1);
    let (panels, below): (Vec<Image>, Option<Image>) = match env {
        EnvId::Ant => {
            let trail: Vec<V3> = episode.iter().map(|s| on_floor(torso(s))).collect();
            let panels = picks
                .iter()
                .map(|&i| ant_side_view(&episode[i], &trail[..=i], w, w))
                .collect();
            let map = TopView::fit(&trail, width, MAP_HEIGHT).draw(episode, &picks, &trail);
            (panels, Some(map))
        }
        EnvId::PendulumSwingup => {
            let panels = picks
                .iter()
                .map(|&i| pendulum_view(episode, i, w, w * 3 / 4))
                .collect();
            let plot = pendulum_plot(episode, &picks, width, PLOT_HEIGHT);
            (panels, Some(plot))
        }
    };
    let panel_height = panels.first().map_or(0, |p| p.height);
    let height = panel_height + below.as_ref().map_or(0, |b| GAP + b.height);
    let mut strip = Image::new(width, height.max(1), BACKGROUND);
    for (j, panel) in panels.iter().enumerate() {
        strip.blit(panel, j * (w + GAP), 0);
    }
    if let Some(below) = &below {
        strip.blit(below, 0, panel_height + GAP);
    }
    strip
}

/// The Ant's torso centre: its first segment (see `Ant::segments`).
fn torso(s: &Snapshot) -> V3 {
    s.segments.first().map_or([0.0; 3], |t| t.a)
}

/// Torso first, then three segments per leg in action order.
fn ant_color(index: usize) -> Rgb {
    match index {
        0 => TORSO,
        i => LEG_COLORS[((i - 1) / 3) % LEG_COLORS.len()],
    }
}

fn step_label(s: &Snapshot) -> Vec<String> {
    vec![
        format!("STEP {}", s.step),
        format!("R {:.0}", s.episode_return),
    ]
}

/// The side-rear view following the torso; the camera height and target height stay fixed so
/// the horizon does not bob.
fn ant_side_view(s: &Snapshot, trail: &[V3], w: usize, h: usize) -> Image {
    const EYE_OFFSET: V3 = [-1.6, -3.6, 1.7];
    const TARGET_HEIGHT: f32 = 0.35;
    let t = torso(s);
    let target = [t[0], t[1], TARGET_HEIGHT];
    let camera = Camera::looking_at(
        add_scaled(target, EYE_OFFSET, 1.0),
        target,
        1.35 * w as f32,
        [w as f32 / 2.0, h as f32 * 0.55],
    );
    let mut image = Image::new(w, h, HAZE);
    draw_floor(&mut image, &camera);
    camera.draw_path(&mut image, trail, 2.0, TRAIL);
    // Shadows straight below (a sun overhead) show how high each limb is above the floor.
    for seg in &s.segments {
        camera.draw_segment(
            &mut image,
            on_floor(seg.a),
            on_floor(seg.b),
            seg.radius,
            SHADOW,
            false,
        );
    }
    camera.draw_bodies(&mut image, &s.segments, ant_color);
    let mut label = step_label(s);
    label.push(format!("X {:.1}", t[0]));
    image.draw_label(&label);
    image
}

/// Sky, and the floor z = 0 ray-cast per pixel: a 1 m grid and the start line, fading into haze
/// with distance so the far grid does not alias.
fn draw_floor(image: &mut Image, camera: &Camera) {
    for y in 0..image.height {
        for x in 0..image.width {
            let d = camera.ray(x as f32 + 0.5, y as f32 + 0.5);
            let color = if d[2] >= -1e-4 {
                let altitude = (d[2] / dot(d, d).sqrt()).clamp(0.0, 1.0);
                mix(HAZE, SKY_TOP, (altitude * 3.0).sqrt())
            } else {
                let t = -camera.eye[2] / d[2];
                let p = add_scaled(camera.eye, d, t);
                // The floor length one pixel spans there, at least.
                let footprint = t * dot(d, d).sqrt() / camera.scale;
                let line = |v: f32, half_width: f32| {
                    let off = (v - v.round()).abs();
                    (1.0 - (off - half_width) / footprint).clamp(0.0, 1.0)
                };
                let grid = line(p[0], 0.01).max(line(p[1], 0.01));
                let start = if p[0].abs() < 0.5 {
                    line(p[0], 0.025)
                } else {
                    0.0
                };
                let distance = dot(sub(p, camera.eye), sub(p, camera.eye)).sqrt();
                let fade = (-(distance - 3.0).max(0.0) / 12.0).exp();
                let ground = mix(FLOOR, GRID, grid * fade);
                mix(mix(ground, START_LINE, start), HAZE, 1.0 - fade)
            };
            image.set(x, y, color);
        }
    }
}

/// A top view of the whole episode as wide as the strip: the grid, the start line x = 0, the
/// torso's trail, and the ant at each frame's pose labelled with its step, so the distance
/// walked between frames is seen at true scale.
struct TopView {
    camera: Camera,
    /// Grid spacing (m), at least [`MIN_GRID_PIXELS`] apart.
    spacing: f32,
    /// Floor extent in view, `[x_min, x_max, y_min, y_max]`.
    bounds: [f32; 4],
    w: usize,
    h: usize,
}

/// Height of the Ant's top view (pixels).
const MAP_HEIGHT: usize = 250;
/// Largest top-view scale (pixels per metre), so an ant that barely moves is not blown up.
const MAP_MAX_SCALE: f32 = 70.0;
const MIN_GRID_PIXELS: f32 = 24.0;

impl TopView {
    fn fit(trail: &[V3], w: usize, h: usize) -> Self {
        // Room for the legs (1.13 m from the torso) and the step labels.
        const MARGIN: f32 = 1.6;
        let (mut lo, mut hi) = ([0.0f32; 2], [0.0f32; 2]);
        for p in trail {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let span = [hi[0] - lo[0] + 2.0 * MARGIN, hi[1] - lo[1] + 2.0 * MARGIN];
        let scale = (w as f32 / span[0])
            .min(h as f32 / span[1])
            .min(MAP_MAX_SCALE);
        let half = [w as f32 / 2.0 / scale, h as f32 / 2.0 / scale];
        // Left-aligned: where the ant walked less far than the width allows, the room is on
        // the right, ahead of it.
        let mid_x = lo[0] - MARGIN + half[0];
        let mid = [mid_x, (lo[1] + hi[1]) / 2.0];
        let spacing = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0]
            .into_iter()
            .find(|s| s * scale >= MIN_GRID_PIXELS)
            .unwrap_or(200.0);
        Self {
            camera: Camera::orthographic(
                [mid[0], mid[1], 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                scale,
                [w as f32 / 2.0, h as f32 / 2.0],
            ),
            spacing,
            bounds: [
                mid[0] - half[0],
                mid[0] + half[0],
                mid[1] - half[1],
                mid[1] + half[1],
            ],
            w,
            h,
        }
    }

    fn draw(&self, episode: &[Snapshot], picks: &[usize], trail: &[V3]) -> Image {
        let mut image = Image::new(self.w, self.h, FLOOR);
        let [x0, x1, y0, y1] = self.bounds;
        let mut v = (x0 / self.spacing).ceil() * self.spacing;
        while v <= x1 {
            let (color, width) = if v == 0.0 {
                (START_LINE, 2.0)
            } else {
                (GRID, 1.0)
            };
            self.camera
                .draw_path(&mut image, &[[v, y0, 0.0], [v, y1, 0.0]], width, color);
            v += self.spacing;
        }
        let mut v = (y0 / self.spacing).ceil() * self.spacing;
        while v <= y1 {
            self.camera
                .draw_path(&mut image, &[[x0, v, 0.0], [x1, v, 0.0]], 1.0, GRID);
            v += self.spacing;
        }
        if let Some(start) = trail.first().and_then(|p| self.camera.project(*p)) {
            image.draw_capsule(start.xy, start.xy, 6.0, 6.0, START_LINE, false);
            image.draw_capsule(start.xy, start.xy, 3.5, 3.5, FLOOR, false);
        }
        self.camera.draw_path(&mut image, trail, 2.0, TRAIL);
        for &i in picks {
            let s = &episode[i];
            // Seen from above, the lowest parts are the farthest.
            let mut lifted = s.segments.clone();
            for seg in &mut lifted {
                seg.a[2] = -seg.a[2];
                seg.b[2] = -seg.b[2];
            }
            self.camera.draw_bodies(&mut image, &lifted, ant_color);
            if let Some(at) = self.camera.project(torso(s)) {
                const TEXT_SCALE: i64 = 2;
                let text = s.step.to_string();
                let width = text.len() as i64 * 4 * TEXT_SCALE;
                let above = at.xy[1] - 1.25 * self.camera.scale - 5.0 * TEXT_SCALE as f32;
                let x = at.xy[0] as i64 - width / 2;
                let y = above.max(2.0) as i64;
                image.fill_rect(
                    x - 2,
                    y - 2,
                    width + 3,
                    5 * TEXT_SCALE + 4,
                    [255, 255, 255],
                    0.7,
                );
                image.draw_text(x, y, &text, TEXT_SCALE, INK);
            }
        }
        let last = episode.last().map_or(0.0, |s| torso(s)[0]);
        image.draw_label(&[
            format!("TOP. GRID {} M", self.spacing),
            format!(
                "X {last:.1} M AT STEP {}",
                episode.last().map_or(0, |s| s.step)
            ),
        ]);
        image
    }
}

/// The pendulum from the side (looking along +y), the rail's travel limits marked, the pole
/// tip's path over the last steps fading in.
fn pendulum_view(episode: &[Snapshot], index: usize, w: usize, h: usize) -> Image {
    const TIP_PATH_STEPS: usize = 30;
    const VIEW_WIDTH: f32 = 2.9;
    let camera = Camera::orthographic(
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        w as f32 / VIEW_WIDTH,
        [w as f32 / 2.0, h as f32 * 0.55],
    );
    let mut image = Image::new(w, h, HAZE);
    for limit in [-1.0, 1.0] {
        camera.draw_path(
            &mut image,
            &[[limit, 0.0, -0.08], [limit, 0.0, 0.08]],
            2.0,
            GRID,
        );
    }
    let s = &episode[index];
    let tips: Vec<V3> = episode[index.saturating_sub(TIP_PATH_STEPS)..=index]
        .iter()
        .filter_map(|s| s.segments.get(2).map(|pole| pole.b))
        .collect();
    for (k, pair) in tips.windows(2).enumerate() {
        let color = mix(HAZE, TRAIL, (k + 1) as f32 / tips.len() as f32);
        camera.draw_path(&mut image, pair, 2.0, color);
    }
    camera.draw_bodies(&mut image, &s.segments, |i| {
        PENDULUM_COLORS[i % PENDULUM_COLORS.len()]
    });
    image.draw_label(&step_label(s));
    image
}

/// Height of the pendulum's plot (pixels).
const PLOT_HEIGHT: usize = 110;

/// The pendulum's whole episode as curves over time: the reward cos θ (1 = upright) and the
/// cart's x, with the frames' steps marked, so when the swing-up happened and where the cart
/// stayed read at a glance.
fn pendulum_plot(episode: &[Snapshot], picks: &[usize], w: usize, h: usize) -> Image {
    const LEFT: f32 = 8.0;
    const TOP_VALUE: f32 = 1.15;
    let mut image = Image::new(w, h, HAZE);
    let last_step = episode.last().map_or(1, |s| s.step.max(1)) as f32;
    let to_x = |step: u32| LEFT + (w as f32 - 2.0 * LEFT) * step as f32 / last_step;
    let to_y = |v: f32| h as f32 / 2.0 * (1.0 - v / TOP_VALUE);
    let right = w as f32 - LEFT;
    for (value, color) in [(0.0, GRID), (1.0, FLOOR), (-1.0, FLOOR)] {
        image.draw_line([LEFT, to_y(value)], [right, to_y(value)], 1.0, color);
    }
    for &i in picks {
        let x = to_x(episode[i].step);
        image.draw_line([x, 0.0], [x, h as f32], 1.0, FLOOR);
    }
    let curve = |s: &Snapshot| -> Option<(f32, f32)> {
        let (cart, pole) = (s.segments.get(1)?, s.segments.get(2)?);
        let up = dot(sub(pole.b, pole.a), [0.0, 0.0, 1.0])
            / dot(sub(pole.b, pole.a), sub(pole.b, pole.a)).sqrt();
        Some((up, (cart.a[0] + cart.b[0]) / 2.0))
    };
    let points: Vec<(u32, f32, f32)> = episode
        .iter()
        .filter_map(|s| curve(s).map(|(up, x)| (s.step, up, x)))
        .collect();
    for pair in points.windows(2) {
        let (x0, x1) = (to_x(pair[0].0), to_x(pair[1].0));
        image.draw_line(
            [x0, to_y(pair[0].2)],
            [x1, to_y(pair[1].2)],
            1.5,
            PENDULUM_COLORS[1],
        );
        image.draw_line(
            [x0, to_y(pair[0].1)],
            [x1, to_y(pair[1].1)],
            1.5,
            PENDULUM_COLORS[2],
        );
    }
    // The legend in the bottom-right corner, on a backdrop over whatever curve is there.
    let legend = [
        ("REWARD ", PENDULUM_COLORS[2]),
        ("  CART X ", PENDULUM_COLORS[1]),
    ];
    let chars: usize = legend.iter().map(|(t, _)| t.len()).sum();
    let width = chars as i64 * 8 + 2 * 18;
    let (mut x, y) = (w as i64 - width - 6, h as i64 - 15);
    image.fill_rect(x - 4, y - 3, width + 8, 16, [255, 255, 255], 0.8);
    for (text, color) in legend {
        x += image.draw_text(x, y, text, 2, INK);
        image.fill_rect(x, y + 4, 14, 3, color, 1.0);
        x += 18;
    }
    image
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decoded PNG: its size and RGB pixels.
    struct Decoded {
        width: usize,
        height: usize,
        rgb: Vec<u8>,
    }

    /// Decodes what [`Image::encode_png`] writes, checking every chunk CRC, the zlib header, the
    /// deflate stream and the Adler-32 on the way; panics on anything else.
    fn decode(png: &[u8]) -> Decoded {
        assert_eq!(png[..8], PNG_SIGNATURE, "signature");
        let mut at = 8;
        let (mut width, mut height, mut idat) = (0, 0, Vec::new());
        let mut kinds = Vec::new();
        while at < png.len() {
            let len = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
            let kind = &png[at + 4..at + 8];
            let data = &png[at + 8..at + 8 + len];
            let crc = u32::from_be_bytes(png[at + 8 + len..at + 12 + len].try_into().unwrap());
            assert_eq!(crc, crc32(&png[at + 4..at + 8 + len]), "CRC of {kind:?}");
            match kind {
                b"IHDR" => {
                    width = u32::from_be_bytes(data[0..4].try_into().unwrap()) as usize;
                    height = u32::from_be_bytes(data[4..8].try_into().unwrap()) as usize;
                    assert_eq!(data[8..], [8, 2, 0, 0, 0]);
                }
                b"IDAT" => idat.extend_from_slice(data),
                _ => {}
            }
            kinds.push(kind.to_vec());
            at += 12 + len;
        }
        assert_eq!(kinds.first().unwrap(), b"IHDR");
        assert_eq!(kinds.last().unwrap(), b"IEND");
        assert_eq!(
            (idat[0] as u32 * 256 + idat[1] as u32) % 31,
            0,
            "zlib header check"
        );
        assert_eq!(idat[0] & 0x0f, 8, "deflate");
        let raw = crate::deflate::inflate(&idat[2..idat.len() - 4]);
        let adler = u32::from_be_bytes(idat[idat.len() - 4..].try_into().unwrap());
        assert_eq!(adler, adler32(&raw), "Adler-32");
        let stride = 1 + 3 * width;
        assert_eq!(raw.len(), height * stride);
        let mut rgb = Vec::new();
        for row in raw.chunks(stride) {
            assert_eq!(row[0], 0, "filter None");
            rgb.extend_from_slice(&row[1..]);
        }
        Decoded { width, height, rgb }
    }

    /// CRC-32 and Adler-32 give the standard check values.
    #[test]
    fn checksums_match_known_values() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b"IEND"), 0xAE42_6082);
        assert_eq!(adler32(b"Wikipedia"), 0x11E6_0398);
        assert_eq!(adler32(&[]), 1);
        // Past the 5552-byte reduction interval.
        let long = vec![255u8; 100_000];
        let (a, b) = long.iter().fold((1u64, 0u64), |(a, b), &x| {
            let a = (a + x as u64) % 65_521;
            (a, (b + a) % 65_521)
        });
        assert_eq!(adler32(&long), ((b << 16) | a) as u32);
    }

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
        let decoded = decode(&image.encode_png());
        assert_eq!((decoded.width, decoded.height), (w, h));
        let expected: Vec<u8> = image.pixels.iter().flatten().copied().collect();
        assert_eq!(decoded.rgb, expected);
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

    /// After reset the Ant has a torso sphere at z = 0.75 and 12 leg capsules, each foot ending
    /// 0.8·|d| = 1.13 m from the torso centre in the plane, none below the floor.
    #[test]
    fn ant_segments_after_reset() {
        let mut env = envs::make(EnvId::Ant);
        let mut obs = vec![0.0; EnvId::Ant.obs_dim()];
        env.reset(&mut rng::Rng::new(3), &mut obs);
        let segments = env.segments();
        assert_eq!(segments.len(), 13);
        let torso = segments[0];
        assert_eq!(torso.a, torso.b);
        assert!(
            (torso.a[2] - 0.75).abs() < 1e-3 && torso.radius == 0.25,
            "{torso:?}"
        );
        for leg in 0..4 {
            let [upper, thigh, foot] = [1, 2, 3].map(|k| segments[3 * leg + k]);
            assert!(
                upper.a == torso.a && dist(upper.b, thigh.a) < 1e-4 && dist(thigh.b, foot.a) < 1e-4
            );
            let reach = dist([foot.b[0], foot.b[1], 0.0], [torso.a[0], torso.a[1], 0.0]);
            assert!(
                (reach - 0.8 * 2f32.sqrt()).abs() < 0.1,
                "leg {leg}: reach {reach}"
            );
            assert!(foot.b[2] > 0.0 && upper.radius == 0.08);
        }
    }

    /// After reset the pendulum has the rail, the cart at x = 0 and a hanging pole whose tip is
    /// 0.6 m from the hinge at the cart's centre.
    #[test]
    fn pendulum_segments_after_reset() {
        let mut env = envs::make(EnvId::PendulumSwingup);
        let mut obs = vec![0.0; EnvId::PendulumSwingup.obs_dim()];
        env.reset(&mut rng::Rng::new(3), &mut obs);
        let [rail, cart, pole] = env.segments().try_into().expect("three segments");
        assert_eq!((rail.a[0], rail.b[0]), (-1.0, 1.0));
        assert!(((cart.a[0] + cart.b[0]) / 2.0).abs() < 1e-6);
        assert!(dist(pole.a, [0.0; 3]) < 1e-6);
        assert!((dist(pole.a, pole.b) - 0.6).abs() < 1e-3);
        assert!(pole.b[2] < -0.55, "hanging down: {pole:?}");
    }

    fn dist(a: V3, b: V3) -> f32 {
        let d = sub(a, b);
        dot(d, d).sqrt()
    }

    /// Frames are spaced evenly from the first state to the last.
    #[test]
    fn frames_span_the_episode() {
        assert_eq!(
            frame_indices(1001, 8),
            [0, 143, 286, 429, 571, 714, 857, 1000]
        );
        assert_eq!(frame_indices(1001, 2), [0, 1000]);
        assert_eq!(frame_indices(3, 4), [0, 1, 1, 2]);
        assert_eq!(frame_indices(0, 8), Vec::<usize>::new());
    }

    /// A strip of K frames is K panels wide and stays within the size limit, for both envs.
    #[test]
    fn strip_has_one_panel_per_frame() {
        for env_id in EnvId::ALL {
            let mut env = envs::make(env_id);
            let mut obs = vec![0.0; env_id.obs_dim()];
            env.reset(&mut rng::Rng::new(1), &mut obs);
            let action = vec![0.5; env_id.act_dim()];
            let mut episode = Vec::new();
            for step in 0..40 {
                episode.push(Snapshot {
                    step,
                    episode_return: step as f64,
                    segments: env.segments(),
                });
                env.step(&action, &mut obs);
            }
            for frames in [2, 8, MAX_FRAMES] {
                let strip = film_strip(env_id, &episode, frames);
                let w = panel_width(frames);
                assert_eq!(strip.width, frames * w + (frames - 1) * GAP, "{env_id:?}");
                assert!(
                    strip.width <= MAX_WIDTH && strip.height <= 500,
                    "{env_id:?}"
                );
            }
        }
    }
}
