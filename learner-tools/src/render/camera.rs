//! Cameras: world points to pixels, perspective or orthographic, and drawing the env's bodies
//! and paths through them; the small vector algebra they need.

use super::raster::{Image, Rgb};
use envs::Segment;

/// A point or direction in world coordinates (metres, z up).
pub type V3 = [f32; 3];

pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn add_scaled(a: V3, b: V3, s: f32) -> V3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}

pub fn dot(a: V3, b: V3) -> f32 {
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

pub fn on_floor(p: V3) -> V3 {
    [p[0], p[1], 0.0]
}

/// A view: an orthonormal basis at `eye`. Perspective: `scale` is the focal length in pixels;
/// orthographic: pixels per metre.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub eye: V3,
    right: V3,
    up: V3,
    forward: V3,
    pub scale: f32,
    center: [f32; 2],
    perspective: bool,
}

/// What the camera sees of a point: pixel position and distance along the view axis.
#[derive(Debug, Clone, Copy)]
pub struct Projected {
    pub xy: [f32; 2],
    pub depth: f32,
}

impl Camera {
    /// A perspective camera at `eye` looking at `target`, world z up.
    pub fn looking_at(eye: V3, target: V3, focal: f32, center: [f32; 2]) -> Self {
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
    pub fn orthographic(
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
    pub fn project(&self, p: V3) -> Option<Projected> {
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
    pub fn ray(&self, x: f32, y: f32) -> V3 {
        let u = (x - self.center[0]) / self.scale;
        let v = (self.center[1] - y) / self.scale;
        add_scaled(add_scaled(self.forward, self.right, u), self.up, v)
    }

    /// A world segment of world radius `radius`; skipped when an end is not in view.
    pub fn draw_segment(
        &self,
        image: &mut Image,
        a: V3,
        b: V3,
        radius: f32,
        color: Rgb,
        shaded: bool,
    ) {
        if let (Some(pa), Some(pb)) = (self.project(a), self.project(b)) {
            let ra = radius * self.pixels_per_metre(pa.depth);
            let rb = radius * self.pixels_per_metre(pb.depth);
            image.draw_capsule(pa.xy, pb.xy, ra, rb, color, shaded);
        }
    }

    /// A polyline of constant pixel width.
    pub fn draw_path(&self, image: &mut Image, points: &[V3], width: f32, color: Rgb) {
        for pair in points.windows(2) {
            if let (Some(a), Some(b)) = (self.project(pair[0]), self.project(pair[1])) {
                image.draw_line(a.xy, b.xy, width, color);
            }
        }
    }

    /// Draws `segments` far to near, coloured by `color_of(index)`.
    pub fn draw_bodies(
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
