//! The scenes: what each env's frames and its whole-episode view below them show, drawn from the
//! env's [`Segment`]s through a [`Camera`].

use super::camera::{add_scaled, dot, on_floor, sub, Camera, V3};
use super::font::{draw_label, draw_text, INK};
use super::raster::{mix, Image, Rgb};
use envs::Segment;

/// One recorded moment of an episode: the state after `step` steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub step: u32,
    /// The undiscounted return of the steps so far.
    pub episode_return: f64,
    pub segments: Vec<Segment>,
}

const SKY_TOP: Rgb = [150, 180, 220];
const HAZE: Rgb = [222, 228, 236];
const FLOOR: Rgb = [206, 204, 192];
const GRID: Rgb = [140, 138, 128];
const START_LINE: Rgb = [210, 40, 40];
const TRAIL: Rgb = [40, 90, 200];
const SHADOW: Rgb = [150, 148, 138];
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
/// Reacher's first link, second link, fingertip, target.
const REACHER_COLORS: [Rgb; 4] = [[50, 90, 170], [225, 125, 40], [60, 60, 70], START_LINE];
/// Half the side of Reacher's arena (its MJCF's walls), m.
const REACHER_ARENA: f32 = 0.3;

/// The torso centre: the middle of the first segment (see `Env::segments`).
pub fn torso(s: &Snapshot) -> V3 {
    // The Ant's torso is a sphere (a == b), a planar walker's a capsule.
    s.segments
        .first()
        .map_or([0.0; 3], |t| [0, 1, 2].map(|i| 0.5 * (t.a[i] + t.b[i])))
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
pub fn ant_side_view(s: &Snapshot, trail: &[V3], w: usize, h: usize) -> Image {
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
    draw_label(&mut image, &label);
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
pub struct TopView {
    camera: Camera,
    /// Grid spacing (m), at least [`MIN_GRID_PIXELS`] apart.
    spacing: f32,
    /// Floor extent in view, `[x_min, x_max, y_min, y_max]`.
    bounds: [f32; 4],
    w: usize,
    h: usize,
}

/// Height of the Ant's top view (pixels).
pub const MAP_HEIGHT: usize = 250;
/// Largest top-view scale (pixels per metre), so an ant that barely moves is not blown up.
const MAP_MAX_SCALE: f32 = 70.0;
const MIN_GRID_PIXELS: f32 = 24.0;

impl TopView {
    pub fn fit(trail: &[V3], w: usize, h: usize) -> Self {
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

    pub fn draw(&self, episode: &[Snapshot], picks: &[usize], trail: &[V3]) -> Image {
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
                draw_text(&mut image, x, y, &text, TEXT_SCALE, INK);
            }
        }
        let last = episode.last().map_or(0.0, |s| torso(s)[0]);
        draw_label(
            &mut image,
            &[
                format!("TOP. GRID {} M", self.spacing),
                format!(
                    "X {last:.1} M AT STEP {}",
                    episode.last().map_or(0, |s| s.step)
                ),
            ],
        );
        image
    }
}

/// The pendulum from the side (looking along +y), the rail's travel limits marked, the top
/// pole's tip path over the last steps fading in; the rail `rail_at` of the height down.
pub fn pendulum_view(
    episode: &[Snapshot],
    index: usize,
    w: usize,
    h: usize,
    rail_at: f32,
) -> Image {
    const TIP_PATH_STEPS: usize = 30;
    const VIEW_WIDTH: f32 = 2.9;
    let camera = Camera::orthographic(
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        w as f32 / VIEW_WIDTH,
        [w as f32 / 2.0, h as f32 * rail_at],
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
        .filter_map(|s| s.segments.last().map(|pole| pole.b))
        .collect();
    for (k, pair) in tips.windows(2).enumerate() {
        let color = mix(HAZE, TRAIL, (k + 1) as f32 / tips.len() as f32);
        camera.draw_path(&mut image, pair, 2.0, color);
    }
    camera.draw_bodies(&mut image, &s.segments, |i| {
        PENDULUM_COLORS[i % PENDULUM_COLORS.len()]
    });
    draw_label(&mut image, &step_label(s));
    image
}

/// Height of the pendulum's plot (pixels).
pub const PLOT_HEIGHT: usize = 110;

/// The pendulum's whole episode as curves over time: the reward cos θ (1 = upright) and the
/// cart's x, with the frames' steps marked, so when the swing-up happened and where the cart
/// stayed read at a glance.
pub fn pendulum_plot(episode: &[Snapshot], picks: &[usize], w: usize, h: usize) -> Image {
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
        let (cart, pole) = (s.segments.get(1)?, s.segments.last()?);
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
        x += draw_text(&mut image, x, y, text, 2, INK);
        image.fill_rect(x, y + 4, 14, 3, color, 1.0);
        x += 18;
    }
    image
}

/// Reacher from above: the arena's walls, the fingertip's path over the last steps fading in,
/// the arm and the target (red), labelled with the fingertip's distance to it.
pub fn reacher_view(episode: &[Snapshot], index: usize, w: usize) -> Image {
    const TIP_PATH_STEPS: usize = 30;
    let camera = Camera::orthographic(
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        w as f32 / (2.4 * REACHER_ARENA),
        [w as f32 / 2.0, w as f32 / 2.0],
    );
    let mut image = Image::new(w, w, HAZE);
    let r = REACHER_ARENA;
    let walls = [
        [-r, -r, 0.0],
        [r, -r, 0.0],
        [r, r, 0.0],
        [-r, r, 0.0],
        [-r, -r, 0.0],
    ];
    camera.draw_path(&mut image, &walls, 2.0, GRID);
    let s = &episode[index];
    let tips: Vec<V3> = episode[index.saturating_sub(TIP_PATH_STEPS)..=index]
        .iter()
        .filter_map(|s| s.segments.get(2).map(|tip| tip.a))
        .collect();
    for (k, pair) in tips.windows(2).enumerate() {
        let color = mix(HAZE, TRAIL, (k + 1) as f32 / tips.len() as f32);
        camera.draw_path(&mut image, pair, 2.0, color);
    }
    camera.draw_bodies(&mut image, &s.segments, |i| {
        REACHER_COLORS[i % REACHER_COLORS.len()]
    });
    let mut label = step_label(s);
    if let Some(d) = reacher_distance(s) {
        label.push(format!("D {:.3}", d));
    }
    draw_label(&mut image, &label);
    image
}

/// The fingertip's distance to the target (m), from the snapshot's last two segments.
fn reacher_distance(s: &Snapshot) -> Option<f32> {
    let (tip, target) = (s.segments.get(2)?, s.segments.get(3)?);
    let d = sub(tip.a, target.a);
    Some(dot(d, d).sqrt())
}

/// Reacher's whole episode as one curve: the fingertip's distance to the target over time, the
/// frames' steps marked, so how fast it reached and whether it stayed read at a glance.
pub fn reacher_plot(episode: &[Snapshot], picks: &[usize], w: usize, h: usize) -> Image {
    const LEFT: f32 = 8.0;
    let mut image = Image::new(w, h, HAZE);
    let last_step = episode.last().map_or(1, |s| s.step.max(1)) as f32;
    let to_x = |step: u32| LEFT + (w as f32 - 2.0 * LEFT) * step as f32 / last_step;
    let top = episode
        .iter()
        .filter_map(reacher_distance)
        .fold(0.05_f32, f32::max);
    let to_y = |d: f32| (h as f32 - 6.0) * (1.0 - d / top) + 3.0;
    let right = w as f32 - LEFT;
    image.draw_line([LEFT, to_y(0.0)], [right, to_y(0.0)], 1.0, GRID);
    for &i in picks {
        let x = to_x(episode[i].step);
        image.draw_line([x, 0.0], [x, h as f32], 1.0, FLOOR);
    }
    let points: Vec<(u32, f32)> = episode
        .iter()
        .filter_map(|s| reacher_distance(s).map(|d| (s.step, d)))
        .collect();
    for pair in points.windows(2) {
        image.draw_line(
            [to_x(pair[0].0), to_y(pair[0].1)],
            [to_x(pair[1].0), to_y(pair[1].1)],
            1.5,
            REACHER_COLORS[1],
        );
    }
    let text = format!("DIST TO TARGET  TOP {:.2} M", top);
    let width = text.len() as i64 * 8;
    let (x, y) = (w as i64 - width - 6, 6);
    image.fill_rect(x - 4, y - 3, width + 8, 16, [255, 255, 255], 0.8);
    draw_text(&mut image, x, y, &text, 2, INK);
    image
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::EnvId;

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

    /// After reset Reacher has its two 0.1 m links end to end from the origin, the fingertip
    /// 0.11 m out along the second, and the target within the reset range, all in one plane.
    #[test]
    fn reacher_segments_after_reset() {
        let mut env = envs::make(EnvId::Reacher);
        let mut obs = vec![0.0; EnvId::Reacher.obs_dim()];
        env.reset(&mut rng::Rng::new(3), &mut obs);
        let [link0, link1, tip, target] = env.segments().try_into().expect("four segments");
        assert!(dist([link0.a[0], link0.a[1], 0.0], [0.0; 3]) < 1e-6);
        assert!((dist(link0.a, link0.b) - 0.1).abs() < 1e-5);
        assert!(dist(link0.b, link1.a) < 1e-5);
        assert!((dist(link1.a, tip.a) - 0.11).abs() < 1e-5);
        assert!(target.a[0].abs() <= 0.27 && target.a[1].abs() <= 0.27);
        let d = reacher_distance(&Snapshot {
            step: 0,
            episode_return: 0.0,
            segments: env.segments(),
        })
        .unwrap();
        let reported = (obs[2] * obs[2] + obs[3] * obs[3]).sqrt();
        assert!(
            (d - reported).abs() < 1e-5,
            "{d} against the observation's {reported}"
        );
    }

    fn dist(a: V3, b: V3) -> f32 {
        let d = sub(a, b);
        dot(d, d).sqrt()
    }
}
