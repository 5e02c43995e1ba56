//! Global gradient-norm clipping and Adam over the flat parameter buffer, with the arithmetic of
//! [`crate::ppo::optim`] element by element (the same f32 operations in the same order).

use crate::ppo::optim::AdamConfig;
use std::ops::Range;

/// The L2 norm of `grad` over `trained` (summed in f64, as `clip_grad_norm`); when finite and
/// above `max_norm`, those gradients are scaled by `max_norm / (norm + 1e-6)`. Returns the norm
/// before clipping; a non-finite one leaves the gradients as they are.
pub fn clip_grad_norm(grad: &mut [f32], trained: &[Range<usize>], max_norm: f64) -> f64 {
    let squared_sum: f64 = trained
        .iter()
        .map(|range| squared_norm(&grad[range.clone()]))
        .sum();
    let total_norm = squared_sum.sqrt();
    let scale = max_norm / (total_norm + 1e-6);
    if total_norm.is_finite() && scale < 1.0 {
        let scale = scale as f32;
        for range in trained {
            grad[range.clone()].iter_mut().for_each(|g| *g *= scale);
        }
    }
    total_norm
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
        self.step += 1;
        let AdamConfig { beta1, beta2, eps } = self.config;
        let t = i32::try_from(self.step).unwrap_or(i32::MAX);
        let step_size = (lr / (1.0 - beta1.powi(t))) as f32;
        let inverse_correction = (1.0 / (1.0 - beta2.powi(t)).sqrt()) as f32;
        let (beta1_f, rest1) = (beta1 as f32, (1.0 - beta1) as f32);
        let (beta2_f, rest2) = (beta2 as f32, (1.0 - beta2) as f32);
        let eps = eps as f32;
        for range in trained {
            let m = &mut self.first_moments[range.clone()];
            let v = &mut self.second_moments[range.clone()];
            let p = &mut params[range.clone()];
            let g = &grad[range.clone()];
            for (((p, m), v), &g) in p.iter_mut().zip(m).zip(v).zip(g) {
                *m = *m * beta1_f + g * rest1;
                *v = *v * beta2_f + g * g * rest2;
                let denominator = v.sqrt() * inverse_correction + eps;
                *p -= *m / denominator * step_size;
            }
        }
    }
}
