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
//! - Reacher: the arena from above, the arm, the target and the fingertip's recent path; below
//!   the frames the fingertip's distance to the target over the whole episode.
//!
//! The files, each using only those listed after it:
//! - this one: the strip's layout ([`film_strip`]) and [`write_png`];
//! - `scenes`: each env's frame and whole-episode view, and the [`Snapshot`] they are drawn from;
//! - `camera`: projection of world points, and bodies and paths drawn through it;
//! - `font`: the 3×5 pixel font of the labels;
//! - `raster`: the RGB [`Image`], antialiased capsules and lines, and its PNG encoding.
//!
//! [`Segment`]: envs::Segment

mod camera;
mod font;
mod raster;
mod scenes;

pub use raster::Image;
pub use scenes::Snapshot;

use camera::{on_floor, V3};
use protocol::EnvId;
use raster::Rgb;
use scenes::{
    ant_side_view, pendulum_plot, pendulum_view, reacher_plot, reacher_view, torso, TopView,
    MAP_HEIGHT, PLOT_HEIGHT,
};
use std::io;
use std::path::Path;

/// Most frames a strip holds; more would be too narrow to read.
pub const MAX_FRAMES: usize = 16;
/// The strip's width limit (pixels); panels shrink to fit it.
pub const MAX_WIDTH: usize = 1600;
/// Widest panel (pixels).
const PANEL: usize = 200;
/// Pixels between panels.
const GAP: usize = 2;

/// Between the panels.
const BACKGROUND: Rgb = [40, 40, 46];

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
        EnvId::HalfCheetah | EnvId::Hopper | EnvId::Walker2d => {
            // Planar: the Ant's camera shows them from the side; no map (they walk a line).
            let trail: Vec<V3> = episode.iter().map(|s| on_floor(torso(s))).collect();
            let panels = picks
                .iter()
                .map(|&i| ant_side_view(&episode[i], &trail[..=i], w, w))
                .collect();
            (panels, None)
        }
        EnvId::Ant => {
            let trail: Vec<V3> = episode.iter().map(|s| on_floor(torso(s))).collect();
            let panels = picks
                .iter()
                .map(|&i| ant_side_view(&episode[i], &trail[..=i], w, w))
                .collect();
            let map = TopView::fit(&trail, width, MAP_HEIGHT).draw(episode, &picks, &trail);
            (panels, Some(map))
        }
        EnvId::PendulumSwingup | EnvId::InvertedPendulum | EnvId::InvertedDoublePendulum => {
            // The double pendulum stands twice as tall: a square panel, the rail lower in it.
            let (h, rail_at) = if env == EnvId::InvertedDoublePendulum {
                (w, 0.68)
            } else {
                (w * 3 / 4, 0.55)
            };
            let panels = picks
                .iter()
                .map(|&i| pendulum_view(episode, i, w, h, rail_at))
                .collect();
            let plot = pendulum_plot(episode, &picks, width, PLOT_HEIGHT);
            (panels, Some(plot))
        }
        EnvId::Reacher => {
            let panels = picks.iter().map(|&i| reacher_view(episode, i, w)).collect();
            let plot = reacher_plot(episode, &picks, width, PLOT_HEIGHT);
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

/// Writes `image` as a PNG file.
pub fn write_png(path: &Path, image: &Image) -> io::Result<()> {
    std::fs::write(path, image.encode_png()?)
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// An episode of both envs driven by a fixed bang-bang action, from the same seed each time.
    fn scripted_episode(env_id: EnvId, steps: u32) -> Vec<Snapshot> {
        let mut env = envs::make(env_id);
        let mut obs = vec![0.0; env_id.obs_dim()];
        env.reset(&mut rng::Rng::new(7), &mut obs);
        let mut episode_return = 0.0;
        let mut episode = Vec::new();
        for step in 0..=steps {
            episode.push(Snapshot {
                step,
                episode_return,
                segments: env.segments(),
            });
            let sign = if (step / 12) % 2 == 0 { 1.0 } else { -1.0 };
            let action: Vec<f32> = (0..env_id.act_dim())
                .map(|k| if k % 2 == 0 { 0.8 * sign } else { -0.6 * sign })
                .collect();
            let result = env.step(&action, &mut obs);
            episode_return += f64::from(result.reward);
            if result.terminated || result.truncated {
                break;
            }
        }
        episode
    }

    /// The strips draw exactly the pixels of the PNGs in testdata/, which the renderer wrote
    /// before it was split into files and its encoder replaced, so neither changed a pixel. A
    /// deliberate change of the look, or of an environment's physics, is recorded by writing
    /// these strips over them: `UPDATE_FIXTURES=1 cargo test --release -p learner --lib render`.
    #[test]
    fn strips_match_the_reference_images() {
        for env_id in EnvId::ALL {
            let strip = film_strip(env_id, &scripted_episode(env_id, 150), 4);
            let path = format!(
                "{}/testdata/render-{}.png",
                env!("CARGO_MANIFEST_DIR"),
                env_id.name()
            );
            if std::env::var_os("UPDATE_FIXTURES").is_some() {
                std::fs::write(&path, strip.encode_png().unwrap()).unwrap();
            }
            let reference = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
            assert!(
                raster::decode_png(&reference) == strip,
                "{env_id:?} differs from {path}"
            );
            assert!(raster::decode_png(&strip.encode_png().unwrap()) == strip);
        }
    }
}
