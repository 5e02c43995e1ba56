//! Global gradient-norm clipping and Adam over the flat parameter buffer, with the arithmetic of
//! [`crate::ppo::optim`] element by element (the same f32 operations in the same order).
//!
//! Both are split so that disjoint parts of the buffer can be stepped on different threads with
//! the same result: the norm over the whole buffer ([`grad_norm`]), the factor it gives
//! ([`clip_scale`]), and one step's coefficients ([`AdamStep`]) applied to any slice.

use crate::ppo::optim::AdamConfig;
use std::ops::Range;

/// The L2 norm of `grad` over `trained` (summed in f64, as `clip_grad_norm`); when finite and
/// above `max_norm`, those gradients are scaled by `max_norm / (norm + 1e-6)`. Returns the norm
/// before clipping; a non-finite one leaves the gradients as they are.
pub fn clip_grad_norm(grad: &mut [f32], trained: &[Range<usize>], max_norm: f64) -> f64 {
    let total_norm = grad_norm(grad, trained);
    if let Some(scale) = clip_scale(total_norm, max_norm) {
        for range in trained {
            scale_gradients(&mut grad[range.clone()], scale);
        }
    }
    total_norm
}

/// The L2 norm of `grad` over `trained`, summed in f64.
pub fn grad_norm(grad: &[f32], trained: &[Range<usize>]) -> f64 {
    let squared_sum: f64 = trained
        .iter()
        .map(|range| squared_norm(&grad[range.clone()]))
        .sum();
    squared_sum.sqrt()
}

/// The factor that clips gradients of norm `total_norm` to `max_norm`, if they need clipping.
pub fn clip_scale(total_norm: f64, max_norm: f64) -> Option<f32> {
    let scale = max_norm / (total_norm + 1e-6);
    (total_norm.is_finite() && scale < 1.0).then_some(scale as f32)
}

/// Multiplies every gradient by the clipping factor `scale`.
pub fn scale_gradients(grad: &mut [f32], scale: f32) {
    grad.iter_mut().for_each(|g| *g *= scale);
}

/// Σ g² in f64, in eight independent lanes so the loop vectorizes (a single running sum is
/// one long chain of dependent additions).
fn squared_norm(values: &[f32]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let chunks = values.chunks_exact(8);
    let tail: f64 = chunks
        .remainder()
        .iter()
        .map(|&g| f64::from(g) * f64::from(g))
        .sum();
    for chunk in chunks {
        for (lane, &g) in lanes.iter_mut().zip(chunk) {
            *lane += f64::from(g) * f64::from(g);
        }
    }
    lanes.iter().sum::<f64>() + tail
}

/// Adam's moments and step count over the flat buffer (f32, as the reference keeps them).
#[derive(Debug, Clone, PartialEq)]
pub struct FlatAdam {
    pub config: AdamConfig,
    pub first_moments: Vec<f32>,
    pub second_moments: Vec<f32>,
    pub step: u64,
}

impl FlatAdam {
    /// One step with learning rate `lr` over the `trained` ranges; the others (a fixed
    /// log-std) keep their parameters and moments, while the step count is shared.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32], trained: &[Range<usize>], lr: f64) {
        let step = self.next_step(lr);
        for range in trained {
            step.apply(
                &mut params[range.clone()],
                &mut self.first_moments[range.clone()],
                &mut self.second_moments[range.clone()],
                &grad[range.clone()],
            );
        }
    }

    /// Counts a step and returns its coefficients, for the caller to apply to each part.
    pub fn next_step(&mut self, lr: f64) -> AdamStep {
        self.step += 1;
        AdamStep::new(self.config, self.step, lr)
    }
}

/// The coefficients of Adam's step number `t`, in f32 as the reference computes them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamStep {
    step_size: f32,
    inverse_correction: f32,
    beta1: f32,
    rest1: f32,
    beta2: f32,
    rest2: f32,
    eps: f32,
}

impl AdamStep {
    pub fn new(config: AdamConfig, t: u64, lr: f64) -> Self {
        let AdamConfig { beta1, beta2, eps } = config;
        let t = i32::try_from(t).unwrap_or(i32::MAX);
        Self {
            step_size: (lr / (1.0 - beta1.powi(t))) as f32,
            inverse_correction: (1.0 / (1.0 - beta2.powi(t)).sqrt()) as f32,
            beta1: beta1 as f32,
            rest1: (1.0 - beta1) as f32,
            beta2: beta2 as f32,
            rest2: (1.0 - beta2) as f32,
            eps: eps as f32,
        }
    }

    /// The step on parameters `params` with moments `m`, `v` and gradients `grad`, all of one
    /// length and at the same positions of the flat buffer.
    pub fn apply(&self, params: &mut [f32], m: &mut [f32], v: &mut [f32], grad: &[f32]) {
        for (((p, m), v), &g) in params.iter_mut().zip(m).zip(v).zip(grad) {
            *m = *m * self.beta1 + g * self.rest1;
            *v = *v * self.beta2 + g * g * self.rest2;
            let denominator = v.sqrt() * self.inverse_correction + self.eps;
            *p -= *m / denominator * self.step_size;
        }
    }
}
