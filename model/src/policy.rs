//! The one model definition shared by actor and learner, so both agree on the weight layout
//! ([`protocol::ParamLayout`]) by construction.
//!
//! Policy: an MLP with Tanh after every hidden layer and, when `tanh_mean` is set (the study's
//! Fig. 2.2), after the output too; its output is the mean of a diagonal Gaussian whose log-std
//! is a state-independent parameter. Value: the same shape with a linear scalar output.

use candle_core::{DType, Device, Result, Tensor};
use protocol::ParamLayout;

/// ln(2π)/2, the constant of the Gaussian log-density.
const HALF_LN_TWO_PI: f32 = 0.918_938_5;

/// A stack of linear layers; weights are `[out, in]`.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<(Tensor, Tensor)>,
}

impl Mlp {
    /// `tanh_output`: apply Tanh after the last layer as well as after the hidden ones.
    pub fn forward(&self, input: &Tensor, tanh_output: bool) -> Result<Tensor> {
        let mut h = input.clone();
        let last = self.layers.len() - 1;
        for (i, (weight, bias)) in self.layers.iter().enumerate() {
            h = h.matmul(&weight.t()?)?.broadcast_add(bias)?;
            if i < last || tanh_output {
                h = h.tanh()?;
            }
        }
        Ok(h)
    }
}

/// Policy and value networks with their parameters as tensors (on the learner, the tensors of
/// its `Var`s, so gradients flow through this same code).
#[derive(Debug, Clone)]
pub struct ActorCritic {
    pub policy: Mlp,
    pub log_std: Tensor,
    pub value: Mlp,
    pub tanh_mean: bool,
}

impl ActorCritic {
    /// Assemble from tensors in [`ParamLayout::specs`] order.
    pub fn from_tensors(layout: &ParamLayout, tensors: &[Tensor], tanh_mean: bool) -> Result<Self> {
        let specs = layout.specs();
        if tensors.len() != specs.len() {
            candle_core::bail!(
                "expected {} parameter tensors, got {}",
                specs.len(),
                tensors.len()
            );
        }
        for (spec, tensor) in specs.iter().zip(tensors) {
            if tensor.dims() != spec.shape.as_slice() {
                candle_core::bail!(
                    "{} has shape {:?}, expected {:?}",
                    spec.name,
                    tensor.dims(),
                    spec.shape
                );
            }
        }
        let n_policy_layers = layout.hidden.len() + 1;
        let pairs = |ts: &[Tensor]| ts.chunks(2).map(|c| (c[0].clone(), c[1].clone())).collect();
        let policy_end = 2 * n_policy_layers;
        Ok(Self {
            policy: Mlp {
                layers: pairs(&tensors[..policy_end]),
            },
            log_std: tensors[policy_end].clone(),
            value: Mlp {
                layers: pairs(&tensors[policy_end + 1..]),
            },
            tanh_mean,
        })
    }

    /// Assemble from a flat parameter vector (the weights payload).
    pub fn from_flat(
        layout: &ParamLayout,
        flat: &[f32],
        tanh_mean: bool,
        device: &Device,
    ) -> Result<Self> {
        let tensors = split_flat(layout, flat, device)?;
        Self::from_tensors(layout, &tensors, tanh_mean)
    }

    /// Mean of the action distribution, `[B, act_dim]`.
    pub fn mean(&self, obs: &Tensor) -> Result<Tensor> {
        self.policy.forward(obs, self.tanh_mean)
    }

    /// V(s), `[B]`.
    pub fn value(&self, obs: &Tensor) -> Result<Tensor> {
        self.value.forward(obs, false)?.squeeze(1)
    }
}

/// Cut a flat parameter vector into tensors in [`ParamLayout::specs`] order.
pub fn split_flat(layout: &ParamLayout, flat: &[f32], device: &Device) -> Result<Vec<Tensor>> {
    let specs = layout.specs();
    if flat.len() != layout.total_len() {
        candle_core::bail!(
            "expected {} parameters, got {}",
            layout.total_len(),
            flat.len()
        );
    }
    let mut offset = 0;
    specs
        .iter()
        .map(|spec| {
            let part = &flat[offset..offset + spec.len()];
            offset += spec.len();
            Tensor::from_slice(part, spec.shape.as_slice(), device)
        })
        .collect()
}

/// Flatten tensors (in [`ParamLayout::specs`] order) into one vector.
pub fn flatten(tensors: &[Tensor]) -> Result<Vec<f32>> {
    let mut flat = Vec::new();
    for t in tensors {
        flat.extend(t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(flat)
}

/// Log-density of a diagonal Gaussian at `action`, summed over dimensions (plain f32, for the
/// actor's per-step path).
pub fn gaussian_log_prob(mean: &[f32], log_std: &[f32], action: &[f32]) -> f32 {
    mean.iter()
        .zip(log_std)
        .zip(action)
        .map(|((m, ls), a)| {
            let z = (a - m) / ls.exp();
            -0.5 * z * z - ls - HALF_LN_TWO_PI
        })
        .sum()
}

/// The actor's view of one policy version: runs batch-1 forwards on the CPU.
#[derive(Debug)]
pub struct PolicyRunner {
    model: ActorCritic,
    log_std: Vec<f32>,
    obs_dim: usize,
    device: Device,
}

impl PolicyRunner {
    pub fn new(model: ActorCritic, obs_dim: usize) -> Result<Self> {
        let log_std = model.log_std.to_vec1::<f32>()?;
        Ok(Self {
            model,
            log_std,
            obs_dim,
            device: Device::Cpu,
        })
    }

    /// The policy means `[rows, act_dim]` and values `[rows]` of `rows` normalized
    /// observations (`[rows, obs_dim]`, row-major), in one batched forward per network.
    pub fn forward(&self, obs: &[f32], rows: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        let input = Tensor::from_slice(obs, (rows, self.obs_dim), &self.device)?;
        let means = self.model.mean(&input)?.flatten_all()?.to_vec1::<f32>()?;
        let values = self.model.value(&input)?.to_vec1::<f32>()?;
        Ok((means, values))
    }

    /// Sample an action around `mean` with `rng`'s normal draws, one per dimension, into
    /// `action`; returns its log-probability.
    pub fn sample(&self, mean: &[f32], rng: &mut rng::Rng, action: &mut [f32]) -> f32 {
        for ((a, m), ls) in action.iter_mut().zip(mean).zip(&self.log_std) {
            *a = m + ls.exp() * rng.normal() as f32;
        }
        gaussian_log_prob(mean, &self.log_std, action)
    }

    /// The deterministic action (the mean), for evaluation.
    pub fn mean_action(&self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        let input = Tensor::from_slice(obs, (1, self.obs_dim), &self.device)?;
        let mean = self.model.mean(&input)?.squeeze(0)?.to_vec1::<f32>()?;
        action.copy_from_slice(&mean);
        Ok(())
    }

    /// V(s) of one normalized observation.
    pub fn value(&self, obs: &[f32]) -> Result<f32> {
        let input = Tensor::from_slice(obs, (1, self.obs_dim), &self.device)?;
        Ok(self.model.value(&input)?.to_vec1::<f32>()?[0])
    }
}
