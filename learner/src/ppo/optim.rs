//! Adam with torch's update rule and global gradient-norm clipping.
//!
//! candle-nn's AdamW keeps its moments private, so a checkpoint could not resume it exactly;
//! this one exposes them. Training step:
//!
//! ```ignore
//! let mut grads = loss.backward()?;
//! let grad_norm = clip_grad_norm(&mut grads, adam.vars(), max_grad_norm)?;
//! adam.step(&grads, lr)?;
//! ```

use candle_core::backprop::GradStore;
use candle_core::{bail, DType, Result, Tensor, Var};
use serde::{Deserialize, Serialize};

/// Adam's hyper-parameters other than the learning rate, which is given at each step so it can
/// be annealed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    pub beta1: f64,
    pub beta2: f64,
    /// Added to `sqrt(v̂)`, the bias-corrected second moment's root (torch's placement).
    /// torch defaults to 1e-8, CleanRL uses 1e-5.
    pub eps: f64,
}

impl Default for AdamConfig {
    /// torch's defaults.
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Everything Adam carries between steps, in the order of [`Adam::vars`]: restoring it into an
/// optimizer over the same parameters makes the following steps identical to an uninterrupted
/// run. Stored as f64 so it is lossless whatever the parameters' float type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdamState {
    /// Steps taken so far (t in the bias corrections).
    pub step: u64,
    /// Exponential average of the gradients, m, flattened per parameter.
    pub first_moments: Vec<Vec<f64>>,
    /// Exponential average of the squared gradients, v, flattened per parameter.
    pub second_moments: Vec<Vec<f64>>,
}

/// Adam (Kingma & Ba) exactly as `torch.optim.Adam` computes it, without weight decay or
/// amsgrad:
///
/// ```text
/// m ← β1·m + (1 − β1)·g        v ← β2·v + (1 − β2)·g²
/// p ← p − (lr / (1 − β1^t)) · m / (sqrt(v) / sqrt(1 − β2^t) + eps)
/// ```
///
/// The moments live in each parameter's own dtype and device.
pub struct Adam {
    vars: Vec<Var>,
    config: AdamConfig,
    first_moments: Vec<Tensor>,
    second_moments: Vec<Tensor>,
    step: u64,
}

impl Adam {
    /// An optimizer over `vars` with zeroed moments.
    pub fn new(vars: Vec<Var>, config: AdamConfig) -> Result<Self> {
        let zeros = |vars: &[Var]| -> Result<Vec<Tensor>> {
            vars.iter().map(|v| v.as_tensor().zeros_like()).collect()
        };
        Ok(Self {
            first_moments: zeros(&vars)?,
            second_moments: zeros(&vars)?,
            vars,
            config,
            step: 0,
        })
    }

    /// The parameters, in the order the state lists them.
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    pub fn config(&self) -> AdamConfig {
        self.config
    }

    /// Steps taken so far.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// m, one tensor per parameter.
    pub fn first_moments(&self) -> &[Tensor] {
        &self.first_moments
    }

    /// v, one tensor per parameter.
    pub fn second_moments(&self) -> &[Tensor] {
        &self.second_moments
    }

    /// One update with learning rate `lr`. A parameter without a gradient in `grads` (it took no
    /// part in the loss) is left alone, moments included, as torch skips a `None` grad; the step
    /// count is shared, so its next bias correction uses the global count.
    pub fn step(&mut self, grads: &GradStore, lr: f64) -> Result<()> {
        self.step += 1;
        let AdamConfig { beta1, beta2, eps } = self.config;
        let t = i32::try_from(self.step).unwrap_or(i32::MAX);
        let step_size = lr / (1.0 - beta1.powi(t));
        let second_correction_root = (1.0 - beta2.powi(t)).sqrt();

        for ((var, m), v) in self
            .vars
            .iter()
            .zip(self.first_moments.iter_mut())
            .zip(self.second_moments.iter_mut())
        {
            let Some(grad) = grads.get(var.as_tensor()) else {
                continue;
            };
            let grad = grad.detach();
            *m = m.affine(beta1, 0.0)?.add(&grad.affine(1.0 - beta1, 0.0)?)?;
            *v = v
                .affine(beta2, 0.0)?
                .add(&grad.sqr()?.affine(1.0 - beta2, 0.0)?)?;
            let denominator = v.sqrt()?.affine(1.0 / second_correction_root, eps)?;
            let update = m.div(&denominator)?.affine(step_size, 0.0)?;
            var.set(&var.as_detached_tensor().sub(&update)?)?;
        }
        Ok(())
    }

    /// A copy of the moments and step count, for a checkpoint.
    pub fn state(&self) -> Result<AdamState> {
        let flatten = |moments: &[Tensor]| -> Result<Vec<Vec<f64>>> {
            moments
                .iter()
                .map(|t| t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>())
                .collect()
        };
        Ok(AdamState {
            step: self.step,
            first_moments: flatten(&self.first_moments)?,
            second_moments: flatten(&self.second_moments)?,
        })
    }

    /// Restores a state saved by [`Adam::state`] from an optimizer over parameters of the same
    /// shapes, in the same order. Fails without changing anything if they do not match.
    pub fn load_state(&mut self, state: &AdamState) -> Result<()> {
        let restore = |saved: &[Vec<f64>], which: &str| -> Result<Vec<Tensor>> {
            if saved.len() != self.vars.len() {
                bail!(
                    "Adam state has {} {which} moments, the optimizer {} parameters",
                    saved.len(),
                    self.vars.len()
                );
            }
            saved
                .iter()
                .zip(&self.vars)
                .enumerate()
                .map(|(i, (values, var))| {
                    let param = var.as_tensor();
                    if values.len() != param.elem_count() {
                        bail!(
                            "Adam {which} moment {i} has {} values, parameter {:?}",
                            values.len(),
                            param.shape()
                        );
                    }
                    // A damaged file of a version without checksums: the first step would
                    // poison every parameter it touches.
                    if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                        bail!("Adam {which} moment {i} holds a non-finite value at index {index}");
                    }
                    Tensor::from_slice(values, param.shape(), param.device())?
                        .to_dtype(param.dtype())
                })
                .collect()
        };
        let first = restore(&state.first_moments, "first")?;
        let second = restore(&state.second_moments, "second")?;
        self.first_moments = first;
        self.second_moments = second;
        self.step = state.step;
        Ok(())
    }
}

/// Global gradient-norm clipping as `torch.nn.utils.clip_grad_norm_`: the L2 norm over all of
/// `vars`' gradients together; when it exceeds `max_norm`, every gradient is scaled by
/// `max_norm / (norm + 1e-6)` (torch scales whenever that factor is below 1).
///
/// Returns the norm before clipping (the `losses/grad_norm` diagnostic). A non-finite norm
/// leaves the gradients as they are (torch would turn them into NaN); the caller should skip
/// that step. Parameters without a gradient are ignored.
pub fn clip_grad_norm(grads: &mut GradStore, vars: &[Var], max_norm: f64) -> Result<f64> {
    let mut squared_sum: Option<Tensor> = None;
    for var in vars {
        if let Some(grad) = grads.get(var.as_tensor()) {
            let part = grad.to_dtype(DType::F64)?.sqr()?.sum_all()?;
            squared_sum = Some(match squared_sum {
                Some(sum) => sum.add(&part)?,
                None => part,
            });
        }
    }
    let Some(squared_sum) = squared_sum else {
        return Ok(0.0);
    };
    let total_norm = squared_sum.to_scalar::<f64>()?.sqrt();
    let scale = max_norm / (total_norm + 1e-6);
    if total_norm.is_finite() && scale < 1.0 {
        for var in vars {
            if let Some(grad) = grads.remove(var.as_tensor()) {
                grads.insert(var.as_tensor(), grad.affine(scale, 0.0)?);
            }
        }
    }
    Ok(total_norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::golden::{f64s, golden};
    use candle_core::Device;

    fn var(values: &[f64], dtype: DType) -> Var {
        let t = Tensor::from_slice(values, values.len(), &Device::Cpu).unwrap();
        Var::from_tensor(&t.to_dtype(dtype).unwrap()).unwrap()
    }

    fn values(t: &Tensor) -> Vec<f64> {
        t.to_dtype(DType::F64).unwrap().to_vec1::<f64>().unwrap()
    }

    fn grad_store(vars: &[Var], grads: &[Vec<f64>]) -> GradStore {
        let mut store = GradStore::default();
        for (var, grad) in vars.iter().zip(grads) {
            let t = Tensor::from_slice(grad, grad.len(), &Device::Cpu).unwrap();
            store.insert(var.as_tensor(), t.to_dtype(var.dtype()).unwrap());
        }
        store
    }

    /// Three Adam steps match torch for both eps values. In f64 the tolerance (1e-12) is far
    /// below the two eps runs' difference (~1e-9), which pins eps to torch's place: after the
    /// root of the bias-corrected second moment. In f32 they match to f32 rounding.
    #[test]
    fn adam_matches_golden_for_both_eps() {
        let golden = golden();
        let block = &golden["adam"];
        let lr = block["lr"].as_f64().unwrap();
        let betas = f64s(&block["betas"]);
        let params0 = f64s(&block["params0"]);
        let grads: Vec<Vec<f64>> = block["grads"]
            .as_array()
            .unwrap()
            .iter()
            .map(f64s)
            .collect();
        let runs = block["params_after_each_step"].as_object().unwrap();
        assert_eq!(runs.len(), 2);

        for (key, expected_steps) in runs {
            let eps: f64 = key.strip_prefix("eps=").unwrap().parse().unwrap();
            for (dtype, tol) in [(DType::F64, 1e-12), (DType::F32, 1e-6)] {
                let param = var(&params0, dtype);
                let config = AdamConfig {
                    beta1: betas[0],
                    beta2: betas[1],
                    eps,
                };
                let mut adam = Adam::new(vec![param.clone()], config).unwrap();
                for (step, (grad, expected)) in grads
                    .iter()
                    .zip(expected_steps.as_array().unwrap())
                    .enumerate()
                {
                    adam.step(
                        &grad_store(std::slice::from_ref(&param), std::slice::from_ref(grad)),
                        lr,
                    )
                    .unwrap();
                    for (i, (got, want)) in values(param.as_tensor())
                        .into_iter()
                        .zip(f64s(expected))
                        .enumerate()
                    {
                        let err = (got - want).abs();
                        assert!(
                            err <= tol * want.abs(),
                            "{key} {dtype:?} step {step} param {i}: {got} vs {want} ({err:e})"
                        );
                    }
                }
                assert_eq!(adam.step_count(), 3);
            }
        }
    }

    /// Global clipping matches torch: the norm over both tensors together, and each gradient
    /// scaled by max_norm / (norm + 1e-6).
    #[test]
    fn clip_grad_norm_matches_golden() {
        let golden = golden();
        let block = &golden["clip_grad_norm"];
        let max_norm = block["max_norm"].as_f64().unwrap();
        let grads: Vec<Vec<f64>> = block["grads"]
            .as_array()
            .unwrap()
            .iter()
            .map(f64s)
            .collect();
        let expected: Vec<Vec<f64>> = block["grads_after"]
            .as_array()
            .unwrap()
            .iter()
            .map(f64s)
            .collect();
        for (dtype, tol) in [(DType::F64, 1e-12), (DType::F32, 1e-6)] {
            let vars: Vec<Var> = grads
                .iter()
                .map(|g| var(&vec![0.0; g.len()], dtype))
                .collect();
            let mut store = grad_store(&vars, &grads);
            let norm = clip_grad_norm(&mut store, &vars, max_norm).unwrap();
            let want_norm = block["total_norm_before"].as_f64().unwrap();
            assert!(
                (norm - want_norm).abs() <= tol * want_norm,
                "{norm} vs {want_norm}"
            );
            for (var, want) in vars.iter().zip(&expected) {
                let got = values(store.get(var.as_tensor()).unwrap());
                for (g, w) in got.iter().zip(want) {
                    assert!((g - w).abs() <= tol * w.abs().max(1e-3), "{g} vs {w}");
                }
            }
        }
    }

    /// Gradients whose global norm is within the limit are left untouched.
    #[test]
    fn clip_grad_norm_leaves_small_gradients() {
        let vars = [var(&[0.0, 0.0], DType::F32)];
        let mut store = grad_store(&vars, &[vec![0.3, 0.4]]);
        let norm = clip_grad_norm(&mut store, &vars, 0.5 + 1e-3).unwrap();
        assert!((norm - 0.5).abs() < 1e-7);
        let got = values(store.get(vars[0].as_tensor()).unwrap());
        assert_eq!(got, vec![0.3f32 as f64, 0.4f32 as f64]);
    }

    /// The documented training-step flow works on real autograd gradients: backward, clip,
    /// step; a parameter outside the loss is not moved.
    #[test]
    fn backward_clip_step_flow() {
        let used = var(&[1.0, -2.0, 3.0], DType::F32);
        let unused = var(&[5.0], DType::F32);
        let mut adam =
            Adam::new(vec![used.clone(), unused.clone()], AdamConfig::default()).unwrap();
        let loss = used.as_tensor().sqr().unwrap().sum_all().unwrap();
        let mut grads = loss.backward().unwrap();
        let norm = clip_grad_norm(&mut grads, adam.vars(), 0.5).unwrap();
        assert!((norm - (4.0f64 + 16.0 + 36.0).sqrt()).abs() < 1e-5);
        adam.step(&grads, 0.1).unwrap();
        // Adam's first step moves each parameter by lr against its gradient's sign.
        let moved = values(used.as_tensor());
        for (got, want) in moved.iter().zip([0.9, -1.9, 2.9]) {
            assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        }
        assert_eq!(values(unused.as_tensor()), vec![5.0]);
        assert_eq!(values(&adam.second_moments()[1]), vec![0.0]);
    }

    fn gradient_sequence(step: usize) -> Vec<Vec<f64>> {
        let s = step as f64;
        vec![
            vec![0.3 * s - 1.0, (s * 0.7).sin(), 2.0 - s],
            vec![(s * 1.3).cos() * 0.01],
        ]
    }

    /// Saving the state mid-run and loading it into a fresh optimizer over the saved parameters
    /// gives bit-identical parameters and state after the following steps.
    #[test]
    fn state_round_trip_continues_identically() {
        let make_vars = || vec![var(&[0.5, -0.25, 1.0], DType::F32), var(&[2.0], DType::F32)];
        let config = AdamConfig {
            eps: 1e-5,
            ..AdamConfig::default()
        };
        let vars = make_vars();
        let mut adam = Adam::new(vars.clone(), config).unwrap();
        let lr_at = |step: usize| 3e-4 * (1.0 - step as f64 / 10.0);
        for step in 0..3 {
            adam.step(&grad_store(&vars, &gradient_sequence(step)), lr_at(step))
                .unwrap();
        }
        let saved_state = adam.state().unwrap();
        let saved_params: Vec<Vec<f64>> = vars.iter().map(|v| values(v.as_tensor())).collect();

        let resumed_vars: Vec<Var> = saved_params.iter().map(|p| var(p, DType::F32)).collect();
        let mut resumed = Adam::new(resumed_vars.clone(), config).unwrap();
        resumed.load_state(&saved_state).unwrap();
        assert_eq!(resumed.state().unwrap(), saved_state);

        for step in 3..6 {
            adam.step(&grad_store(&vars, &gradient_sequence(step)), lr_at(step))
                .unwrap();
            resumed
                .step(
                    &grad_store(&resumed_vars, &gradient_sequence(step)),
                    lr_at(step),
                )
                .unwrap();
        }
        for (a, b) in vars.iter().zip(&resumed_vars) {
            assert_eq!(values(a.as_tensor()), values(b.as_tensor()));
        }
        assert_eq!(adam.state().unwrap(), resumed.state().unwrap());
        assert_eq!(resumed.step_count(), 6);
    }

    /// A state for differently shaped parameters, or with a non-finite moment, is refused and
    /// changes nothing.
    #[test]
    fn load_state_rejects_mismatched_shapes() {
        let mut adam =
            Adam::new(vec![var(&[0.0, 0.0], DType::F32)], AdamConfig::default()).unwrap();
        let wrong = AdamState {
            step: 4,
            first_moments: vec![vec![1.0; 3]],
            second_moments: vec![vec![1.0; 3]],
        };
        assert!(adam.load_state(&wrong).is_err());
        assert_eq!(adam.step_count(), 0);
        let missing = AdamState {
            step: 4,
            first_moments: vec![],
            second_moments: vec![],
        };
        assert!(adam.load_state(&missing).is_err());
        let poisoned = AdamState {
            step: 4,
            first_moments: vec![vec![1.0, 1.0]],
            second_moments: vec![vec![1.0, f64::NAN]],
        };
        let message = adam.load_state(&poisoned).unwrap_err().to_string();
        assert!(message.contains("non-finite value at index 1"), "{message}");
        assert_eq!(adam.step_count(), 0);
    }
}
