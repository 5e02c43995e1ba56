//! The one model definition shared by actor and learner, so both agree on the weight layout
//! ([`protocol::ParamLayout`]) by construction.
//!
//! Policy: an MLP with the layout's activation (Tanh in the study's Fig. 2.2) after every hidden
//! layer and, when `tanh_mean` is set (the study's), a Tanh after the output too; its output is the mean of a diagonal Gaussian whose log-std
//! is a state-independent parameter. Value: the same shape with a linear scalar output.

use candle_core::{DType, Device, Result, Tensor};
use protocol::{Activation, ParamLayout};

/// ln(2π)/2, the constant of the Gaussian log-density.
const HALF_LN_TWO_PI: f32 = 0.918_938_5;

/// Added to gSDE's variance Σ_i z_i² σ_ij² before its square root, as SB3's
/// `StateDependentNoiseDistribution` (its `epsilon`), so a state with all-zero features keeps a
/// finite log-density.
pub const GSDE_EPSILON: f32 = 1e-6;

/// A stack of linear layers with `activation` after each but the last; weights are `[out, in]`.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<(Tensor, Tensor)>,
    activation: Activation,
}

impl Mlp {
    /// `tanh_output`: apply Tanh after the last layer too.
    pub fn forward(&self, input: &Tensor, tanh_output: bool) -> Result<Tensor> {
        Ok(self.forward_with_features(input, tanh_output)?.1)
    }

    /// The last hidden layer's output (the input if there is none) and the network's output.
    pub fn forward_with_features(
        &self,
        input: &Tensor,
        tanh_output: bool,
    ) -> Result<(Tensor, Tensor)> {
        let mut h = input.clone();
        let last = self.layers.len() - 1;
        let mut features = input.clone();
        for (i, (weight, bias)) in self.layers.iter().enumerate() {
            if i == last {
                features = h.clone();
            }
            h = h.matmul(&weight.t()?)?.broadcast_add(bias)?;
            if i < last {
                h = match self.activation {
                    Activation::Tanh => h.tanh()?,
                    Activation::Relu => h.relu()?,
                };
            } else if tanh_output {
                h = h.tanh()?;
            }
        }
        Ok((features, h))
    }
}

/// Policy and value networks with their parameters as tensors (on the learner, the tensors of
/// its `Var`s, so gradients flow through this same code).
#[derive(Debug, Clone)]
pub struct ActorCritic {
    pub policy: Mlp,
    /// `[act_dim]`, or gSDE's `[features, act_dim]`.
    pub log_std: Tensor,
    pub value: Mlp,
    pub tanh_mean: bool,
    pub state_dependent_noise: bool,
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
        let activation = layout.activation;
        Ok(Self {
            policy: Mlp {
                layers: pairs(&tensors[..policy_end]),
                activation,
            },
            log_std: tensors[policy_end].clone(),
            value: Mlp {
                layers: pairs(&tensors[policy_end + 1..]),
                activation,
            },
            tanh_mean,
            state_dependent_noise: layout.state_dependent_noise,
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

    /// The action distribution's mean `[B, act_dim]` and log-std: the state-independent
    /// `[act_dim]` parameter itself, or gSDE's `[B, act_dim]`, ½ ln(z²·σ² + ε) with the features
    /// z detached (SB3's `learn_features = False`: the std trains σ, not the network).
    pub fn distribution(&self, obs: &Tensor) -> Result<(Tensor, Tensor)> {
        if !self.state_dependent_noise {
            return Ok((self.mean(obs)?, self.log_std.clone()));
        }
        let (features, mean) = self.policy.forward_with_features(obs, self.tanh_mean)?;
        let variance = features
            .detach()
            .sqr()?
            .matmul(&self.log_std.affine(2.0, 0.0)?.exp()?)?
            .affine(1.0, f64::from(GSDE_EPSILON))?;
        Ok((mean, variance.log()?.affine(0.5, 0.0)?))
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

/// One network's layers as plain f32 vectors, run the way candle runs [`Mlp::forward`] on the
/// CPU but without its tensors: per layer the same `gemm::gemm` call candle's matmul makes (the
/// same shapes, strides, factors and threading), the bias added to each product as
/// `broadcast_add` does, and `f32::tanh`, candle's Tanh. So it gives candle's bits (test
/// `plain_forward_gives_candles_bits`) at a fraction of its per-op cost, which dominates a
/// batch-1 forward.
#[derive(Debug, Clone)]
struct PlainMlp {
    /// `(weight [out, in] row-major, bias [out])` per layer.
    layers: Vec<(Vec<f32>, Vec<f32>)>,
    activation: Activation,
    tanh_output: bool,
}

impl PlainMlp {
    fn new(mlp: &Mlp, tanh_output: bool) -> Result<Self> {
        let layers = mlp
            .layers
            .iter()
            .map(|(weight, bias)| {
                Ok((
                    weight.flatten_all()?.to_vec1::<f32>()?,
                    bias.to_vec1::<f32>()?,
                ))
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            layers,
            activation: mlp.activation,
            tanh_output,
        })
    }

    /// The output `[rows, out]` of `input` (`[rows, in]`, row-major).
    fn forward(&self, input: &[f32], rows: usize) -> Vec<f32> {
        self.forward_with_features(input, rows).1
    }

    /// The last hidden layer's output `[rows, features]` (empty without hidden layers) and the
    /// output `[rows, out]` of `input`.
    fn forward_with_features(&self, input: &[f32], rows: usize) -> (Vec<f32>, Vec<f32>) {
        let last = self.layers.len() - 1;
        let parallelism = candle_parallelism();
        let mut h = Vec::new();
        let mut features = Vec::new();
        for (i, (weight, bias)) in self.layers.iter().enumerate() {
            let (fan_out, fan_in) = (bias.len(), weight.len() / bias.len().max(1));
            let x = if i == 0 { input } else { &h };
            let mut out = product_as_candle(x, rows, fan_in, weight, fan_out, parallelism);
            for row in out.chunks_exact_mut(fan_out) {
                for (y, &b) in row.iter_mut().zip(bias) {
                    *y += b;
                }
            }
            if i < last {
                match self.activation {
                    Activation::Tanh => out.iter_mut().for_each(|y| *y = y.tanh()),
                    Activation::Relu => out.iter_mut().for_each(|y| *y = y.max(0.0)),
                }
            } else if self.tanh_output {
                out.iter_mut().for_each(|y| *y = y.tanh());
            }
            if i == last {
                features = std::mem::replace(&mut h, out);
            } else {
                h = out;
            }
        }
        (features, h)
    }
}

/// The threading candle's CPU matmul would use now (it reads `RAYON_NUM_THREADS`, which a
/// process sets before its first forward).
fn candle_parallelism() -> gemm::Parallelism {
    match candle_core::utils::get_num_threads() {
        threads if threads > 1 => gemm::Parallelism::Rayon(threads),
        _ => gemm::Parallelism::None,
    }
}

/// `x · Wᵀ` for `x` `[rows, fan_in]` and `W` `[fan_out, fan_in]`, both contiguous, with the
/// arguments candle-core 0.11.1's CPU matmul passes to `gemm` for `x.matmul(&w.t())`: a
/// contiguous `[rows, fan_out]` destination not read (factor 0), the product's factor 1, `Wᵀ`
/// as `W` with its strides swapped, and candle's `parallelism`.
fn product_as_candle(
    x: &[f32],
    rows: usize,
    fan_in: usize,
    weight: &[f32],
    fan_out: usize,
    parallelism: gemm::Parallelism,
) -> Vec<f32> {
    assert!(x.len() == rows * fan_in && weight.len() == fan_in * fan_out);
    let mut out = vec![0.0f32; rows * fan_out];
    if out.is_empty() || fan_in == 0 {
        return out;
    }
    // SAFETY: the assert above sizes `x` and `weight` for the strides given, `out` holds
    // `rows × fan_out` elements, and `out` (borrowed mutably) aliases neither.
    unsafe {
        gemm::gemm(
            rows,
            fan_out,
            fan_in,
            out.as_mut_ptr(),
            1,
            fan_out as isize,
            false,
            x.as_ptr(),
            1,
            fan_in as isize,
            weight.as_ptr(),
            fan_in as isize,
            1,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
    out
}

/// The actor's view of one policy version: runs batch-1 (or batch-E) forwards on the CPU.
#[derive(Debug)]
pub struct PolicyRunner {
    policy: PlainMlp,
    value: PlainMlp,
    /// `[act_dim]`, or gSDE's `[features, act_dim]` row-major.
    log_std: Vec<f32>,
    /// gSDE: σ² = exp(2 log σ) per (feature, action), computed once per policy version rather
    /// than at every step; empty without gSDE.
    sde_variance: Vec<f32>,
    /// gSDE's: the noise is the features times a matrix from [`PolicyRunner::draw_noise`].
    state_dependent_noise: bool,
    /// gSDE: steps between noise draws per environment; 0, once per batch.
    sde_sample_freq: u32,
    obs_dim: usize,
}

impl PolicyRunner {
    pub fn new(model: ActorCritic, obs_dim: usize) -> Result<Self> {
        let log_std = model.log_std.flatten_all()?.to_vec1::<f32>()?;
        let sde_variance = if model.state_dependent_noise {
            log_std.iter().map(|ls| (2.0 * ls).exp()).collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            policy: PlainMlp::new(&model.policy, model.tanh_mean)?,
            value: PlainMlp::new(&model.value, false)?,
            log_std,
            sde_variance,
            state_dependent_noise: model.state_dependent_noise,
            sde_sample_freq: 0,
            obs_dim,
        })
    }

    /// The same runner drawing gSDE's noise every `steps` steps per environment (0: once per
    /// batch); a policy without gSDE ignores it.
    pub fn with_sde_sample_freq(self, steps: u32) -> Self {
        Self {
            sde_sample_freq: steps,
            ..self
        }
    }

    /// Whether the policy explores with gSDE's state-dependent noise.
    pub fn state_dependent_noise(&self) -> bool {
        self.state_dependent_noise
    }

    /// Whether an environment draws a new gSDE noise matrix before its step `step` of a batch.
    pub fn draws_noise_at(&self, step: usize) -> bool {
        // A frequency of 0 divides only step 0: one draw per batch.
        self.state_dependent_noise && step.is_multiple_of(self.sde_sample_freq as usize)
    }

    /// The policy means `[rows, act_dim]` and values `[rows]` of `rows` normalized
    /// observations (`[rows, obs_dim]`, row-major), in one batched forward per network.
    pub fn forward(&self, obs: &[f32], rows: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        self.check_input(obs, rows)?;
        Ok((
            self.policy.forward(obs, rows),
            self.value.forward(obs, rows),
        ))
    }

    /// [`PolicyRunner::forward`] with the policy's last hidden features `[rows, features]`,
    /// which gSDE's noise is built from.
    pub fn forward_with_features(
        &self,
        obs: &[f32],
        rows: usize,
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        self.check_input(obs, rows)?;
        let (features, means) = self.policy.forward_with_features(obs, rows);
        Ok((means, self.value.forward(obs, rows), features))
    }

    /// Sample an action around `mean` with `rng`'s normal draws, one per dimension, into
    /// `action`; returns its log-probability. For a policy without gSDE.
    pub fn sample(&self, mean: &[f32], rng: &mut rng::Rng, action: &mut [f32]) -> f32 {
        for ((a, m), ls) in action.iter_mut().zip(mean).zip(&self.log_std) {
            *a = m + ls.exp() * rng.normal() as f32;
        }
        gaussian_log_prob(mean, &self.log_std, action)
    }

    /// gSDE's noise matrix θ `[features, act_dim]`, θ_ij ~ N(0, σ_ij²), drawn from `rng` into
    /// `noise` (resized to fit).
    pub fn draw_noise(&self, rng: &mut rng::Rng, noise: &mut Vec<f32>) {
        noise.clear();
        noise.extend(self.log_std.iter().map(|ls| ls.exp() * rng.normal() as f32));
    }

    /// gSDE's action `mean + z·θ` for the features `z` of its state and the noise matrix `θ`,
    /// into `action`; returns its log-probability under N(mean, z²·σ² + ε), the distribution
    /// the learner trains.
    pub fn sample_state_dependent(
        &self,
        mean: &[f32],
        features: &[f32],
        noise: &[f32],
        action: &mut [f32],
    ) -> f32 {
        let act_dim = action.len();
        let mut log_prob = 0.0;
        for (j, (a, &m)) in action.iter_mut().zip(mean).enumerate() {
            let (mut offset, mut variance) = (0.0f32, 0.0f32);
            for (i, &z) in features.iter().enumerate() {
                offset += z * noise[i * act_dim + j];
                variance += z * z * self.sde_variance[i * act_dim + j];
            }
            *a = m + offset;
            let std = (variance + GSDE_EPSILON).sqrt();
            let standardized = offset / std;
            log_prob += -0.5 * standardized * standardized - std.ln() - HALF_LN_TWO_PI;
        }
        log_prob
    }

    /// The deterministic action (the mean), for evaluation.
    pub fn mean_action(&self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        self.check_input(obs, 1)?;
        let mean = self.policy.forward(obs, 1);
        if mean.len() != action.len() {
            candle_core::bail!(
                "the policy has {} action dimensions, the buffer {}",
                mean.len(),
                action.len()
            );
        }
        action.copy_from_slice(&mean);
        Ok(())
    }

    /// V(s) of one normalized observation.
    pub fn value(&self, obs: &[f32]) -> Result<f32> {
        self.check_input(obs, 1)?;
        Ok(self.value.forward(obs, 1)[0])
    }

    fn check_input(&self, obs: &[f32], rows: usize) -> Result<()> {
        if obs.len() != rows * self.obs_dim {
            candle_core::bail!(
                "{} observation values for {rows} rows of {}",
                obs.len(),
                self.obs_dim
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rng::Rng;

    /// The plain forward gives candle's bits: means, values, mean actions and single values of
    /// [`PolicyRunner`] against [`ActorCritic`]'s tensors, for both environments' shapes and odd
    /// ones, batch sizes 1 to 64, Tanh or ReLU between layers, Tanh on the mean or not, weights of both initializations
    /// perturbed off their structure, inputs up to the observation clip.
    #[test]
    fn plain_forward_gives_candles_bits() {
        let device = Device::Cpu;
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
        for (case, layout) in [
            ParamLayout::new(5, 1, &[64, 64]),
            ParamLayout::new(28, 8, &[64, 64]),
            ParamLayout::new(3, 2, &[7]),
            ParamLayout::new(11, 3, &[33, 17, 9]),
            ParamLayout::new(28, 8, &[256, 256]).with_activation(Activation::Relu),
            ParamLayout::new(11, 3, &[33, 17, 9]).with_activation(Activation::Relu),
        ]
        .into_iter()
        .enumerate()
        {
            for tanh_mean in [true, false] {
                let mut rng = Rng::new(case as u64 * 2 + u64::from(tanh_mean));
                let mut flat = crate::init::initial_params(&layout, tanh_mean, -0.5, &mut rng);
                for p in &mut flat {
                    *p += 0.05 * rng.normal() as f32;
                }
                let model = ActorCritic::from_flat(&layout, &flat, tanh_mean, &device).unwrap();
                let runner = PolicyRunner::new(model.clone(), layout.obs_dim).unwrap();
                for rows in [1, 2, 3, 4, 7, 16, 64] {
                    let obs: Vec<f32> = (0..rows * layout.obs_dim)
                        .map(|_| (3.0 * rng.normal()).clamp(-10.0, 10.0) as f32)
                        .collect();
                    let input = Tensor::from_slice(&obs, (rows, layout.obs_dim), &device).unwrap();
                    let mean_of = |input: &Tensor| {
                        let mean = model.mean(input).unwrap();
                        mean.flatten_all().unwrap().to_vec1::<f32>().unwrap()
                    };
                    let means = mean_of(&input);
                    let values = model.value(&input).unwrap().to_vec1::<f32>().unwrap();
                    let (plain_means, plain_values) = runner.forward(&obs, rows).unwrap();
                    let what = format!("{layout:?} tanh_mean {tanh_mean} rows {rows}");
                    assert_eq!(bits(&plain_means), bits(&means), "means, {what}");
                    assert_eq!(bits(&plain_values), bits(&values), "values, {what}");
                    // One row alone: candle's kernel for one row sums in its own order.
                    let first = &obs[..layout.obs_dim];
                    let one = Tensor::from_slice(first, (1, layout.obs_dim), &device).unwrap();
                    let one_mean = mean_of(&one);
                    let one_value = model.value(&one).unwrap().to_vec1::<f32>().unwrap()[0];
                    let mut action = vec![0.0; layout.act_dim];
                    runner.mean_action(first, &mut action).unwrap();
                    assert_eq!(bits(&action), bits(&one_mean), "mean action, {what}");
                    assert_eq!(
                        runner.value(first).unwrap().to_bits(),
                        one_value.to_bits(),
                        "value, {what}"
                    );
                }
            }
        }
    }

    /// An observation buffer of the wrong length is refused, naming both sizes.
    #[test]
    fn a_wrong_observation_length_is_refused() {
        let layout = ParamLayout::new(5, 1, &[8]);
        let flat = crate::init::initial_params(&layout, false, 0.0, &mut Rng::new(1));
        let model = ActorCritic::from_flat(&layout, &flat, true, &Device::Cpu).unwrap();
        let runner = PolicyRunner::new(model, 5).unwrap();
        let e = runner.forward(&[0.0; 9], 2).unwrap_err().to_string();
        assert!(e.contains("9 observation values for 2 rows of 5"), "{e}");
        assert!(runner.value(&[0.0; 4]).is_err());
    }
}
