//! Forward and backward of one MLP of the model family (`model::policy::Mlp`) over a slice
//! of the flat parameter buffer, with every intermediate kept in buffers allocated once, and its
//! forward-mode derivative along a parameter direction (TRPO's Fisher-vector products).

use protocol::{Activation, ParamLayout};

/// One linear layer `y = x·Wᵀ + b`: where its weight (`[out, in]`, row-major) and bias start in
/// the flat buffer.
#[derive(Debug, Clone, Copy)]
struct Dense {
    weight: usize,
    bias: usize,
    fan_in: usize,
    fan_out: usize,
}

/// An MLP `in → hidden… → out` with `activation` after every hidden layer and, if
/// `tanh_output`, a Tanh after the last one.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    activation: Activation,
    tanh_output: bool,
}

/// What follows one layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum After {
    Nothing,
    Tanh,
    Relu,
}

impl After {
    fn apply(self, y: &mut [f32]) {
        match self {
            After::Nothing => {}
            After::Tanh => y.iter_mut().for_each(|v| *v = tanh(*v)),
            After::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
        }
    }

    /// Multiplies `dz` by the derivative at the stored outputs `y`: 1 − y² after a Tanh; after a
    /// ReLU 1 where y > 0, else 0 (candle's ReLU gradient differs only at a pre-activation of
    /// exactly 0, where both are subgradients).
    fn chain(self, dz: &mut [f32], y: &[f32]) {
        match self {
            After::Nothing => {}
            After::Tanh => {
                for (d, &y) in dz.iter_mut().zip(y) {
                    *d *= 1.0 - y * y;
                }
            }
            After::Relu => {
                for (d, &y) in dz.iter_mut().zip(y) {
                    if y <= 0.0 {
                        *d = 0.0;
                    }
                }
            }
        }
    }
}

impl Mlp {
    /// The policy network of `layout` (its mean), whose parameters start at offset 0.
    pub fn policy(layout: &ParamLayout, tanh_mean: bool) -> Self {
        Self::new(layout, layout.act_dim, 0, tanh_mean)
    }

    /// The value network of `layout`: after the policy's layers and log-std.
    pub fn value(layout: &ParamLayout) -> Self {
        Self::new(layout, 1, layout.policy_len(), false)
    }

    /// The value network of `layout` over a buffer of its parameters alone.
    pub fn value_alone(layout: &ParamLayout) -> Self {
        Self::new(layout, 1, 0, false)
    }

    fn new(layout: &ParamLayout, out_dim: usize, start: usize, tanh_output: bool) -> Self {
        let mut sizes = vec![layout.obs_dim];
        sizes.extend(&layout.hidden);
        sizes.push(out_dim);
        let mut offset = start;
        let layers = sizes
            .windows(2)
            .map(|pair| {
                let (fan_in, fan_out) = (pair[0], pair[1]);
                let layer = Dense {
                    weight: offset,
                    bias: offset + fan_in * fan_out,
                    fan_in,
                    fan_out,
                };
                offset += fan_in * fan_out + fan_out;
                layer
            })
            .collect();
        Self {
            layers,
            activation: layout.activation,
            tanh_output,
        }
    }

    /// Width of the output.
    pub fn out_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.fan_out)
    }

    /// The output of the last [`Mlp::forward`] of `rows` samples, `[rows, out]`.
    pub fn output<'a>(&self, buffers: &'a MlpBuffers, rows: usize) -> &'a [f32] {
        buffers
            .outputs
            .last()
            .map_or(&[][..], |o| &o[..rows * self.out_dim()])
    }

    fn after(&self, layer: usize) -> After {
        match (layer + 1 < self.layers.len(), self.activation) {
            (true, Activation::Tanh) => After::Tanh,
            (true, Activation::Relu) => After::Relu,
            (false, _) if self.tanh_output => After::Tanh,
            (false, _) => After::Nothing,
        }
    }

    /// The last hidden layer's output of the last [`Mlp::forward`] of `rows` samples of `input`,
    /// `[rows, features]` (the input itself for a network without hidden layers).
    pub fn features<'a>(
        &self,
        buffers: &'a MlpBuffers,
        input: &'a [f32],
        rows: usize,
    ) -> &'a [f32] {
        match self.layers.len().checked_sub(2) {
            Some(hidden) => &buffers.outputs[hidden][..rows * self.layers[hidden].fan_out],
            None => &input[..rows * self.layers[0].fan_in],
        }
    }

    /// Buffers for batches of up to `rows` samples.
    pub fn buffers(&self, rows: usize) -> MlpBuffers {
        let widest = self.layers.iter().map(|l| l.fan_out).max().unwrap_or(0);
        MlpBuffers {
            outputs: self
                .layers
                .iter()
                .map(|l| vec![0.0; rows * l.fan_out])
                .collect(),
            grad_out: vec![0.0; rows * widest],
            grad_in: vec![0.0; rows * widest],
        }
    }

    /// Runs `input` (`[rows, in]`) through the network; the output is
    /// [`Mlp::output`], every layer's activations stay for [`Mlp::backward`].
    pub fn forward(&self, params: &[f32], input: &[f32], rows: usize, buffers: &mut MlpBuffers) {
        for (index, layer) in self.layers.iter().enumerate() {
            let (before, rest) = buffers.outputs.split_at_mut(index);
            let x = if index == 0 {
                input
            } else {
                &before[index - 1][..]
            };
            let y = &mut rest[0][..rows * layer.fan_out];
            let bias = &params[layer.bias..layer.bias + layer.fan_out];
            for row in y.chunks_exact_mut(layer.fan_out) {
                row.copy_from_slice(bias);
            }
            let weight = &params[layer.weight..layer.weight + layer.fan_in * layer.fan_out];
            // y += x · Wᵀ; Wᵀ is W read with its strides swapped.
            gemm(
                (rows, layer.fan_in, layer.fan_out),
                (&x[..rows * layer.fan_in], layer.fan_in, 1),
                (weight, 1, layer.fan_in),
                1.0,
                (y, layer.fan_out, 1),
            );
            self.after(index).apply(y);
        }
    }

    /// Back-propagates `grad_output` (∂L/∂output, `[rows, out]`) through the activations the
    /// last [`Mlp::forward`] on `input` left in `buffers`, writing ∂L/∂W and ∂L/∂b into this
    /// network's part of `grad` (overwritten, not accumulated).
    pub fn backward(
        &self,
        params: &[f32],
        input: &[f32],
        rows: usize,
        buffers: &mut MlpBuffers,
        grad_output: &[f32],
        grad: &mut [f32],
    ) {
        let out_dim = self.out_dim();
        buffers.grad_out[..rows * out_dim].copy_from_slice(&grad_output[..rows * out_dim]);
        for (index, layer) in self.layers.iter().enumerate().rev() {
            let (fan_in, fan_out) = (layer.fan_in, layer.fan_out);
            let dz = &mut buffers.grad_out[..rows * fan_out];
            self.after(index)
                .chain(dz, &buffers.outputs[index][..rows * fan_out]);
            let x = if index == 0 {
                &input[..rows * fan_in]
            } else {
                &buffers.outputs[index - 1][..rows * fan_in]
            };
            // ∂W = dZᵀ · X, ∂b = Σ_rows dZ.
            gemm(
                (fan_out, rows, fan_in),
                (dz, 1, fan_out),
                (x, fan_in, 1),
                0.0,
                (
                    &mut grad[layer.weight..layer.weight + fan_in * fan_out],
                    fan_in,
                    1,
                ),
            );
            let db = &mut grad[layer.bias..layer.bias + fan_out];
            db.fill(0.0);
            for row in dz.chunks_exact(fan_out) {
                for (sum, &d) in db.iter_mut().zip(row) {
                    *sum += d;
                }
            }
            if index > 0 {
                // ∂X = dZ · W, the previous layer's output gradient.
                let weight = &params[layer.weight..layer.weight + fan_in * fan_out];
                gemm(
                    (rows, fan_out, fan_in),
                    (dz, fan_out, 1),
                    (weight, fan_in, 1),
                    0.0,
                    (&mut buffers.grad_in[..rows * fan_in], fan_in, 1),
                );
                std::mem::swap(&mut buffers.grad_out, &mut buffers.grad_in);
            }
        }
    }

    /// Buffers for [`Mlp::jvp`] over up to `rows` samples.
    pub fn tangent_buffers(&self, rows: usize) -> TangentBuffers {
        let widest = self.layers.iter().map(|l| l.fan_out).max().unwrap_or(0);
        TangentBuffers {
            current: vec![0.0; rows * widest],
            next: vec![0.0; rows * widest],
        }
    }

    /// The output's derivative along the parameter direction `tangent` (indexed like `params`),
    /// J·tangent, `[rows, out]`: forward mode through the activations the last
    /// [`Mlp::forward`] on `input` left in `buffers`, layer by layer ż = ẋ·Wᵀ + x·Ẇᵀ + ḃ and
    /// ẏ = (1 − y²)·ż after a Tanh (ż where y > 0 after a ReLU), with ẋ = 0 at the input.
    pub fn jvp<'t>(
        &self,
        params: &[f32],
        tangent: &[f32],
        input: &[f32],
        rows: usize,
        buffers: &MlpBuffers,
        tangents: &'t mut TangentBuffers,
    ) -> &'t [f32] {
        let TangentBuffers { current, next } = tangents;
        for (index, layer) in self.layers.iter().enumerate() {
            let (fan_in, fan_out) = (layer.fan_in, layer.fan_out);
            let x = if index == 0 {
                &input[..rows * fan_in]
            } else {
                &buffers.outputs[index - 1][..rows * fan_in]
            };
            let dz = &mut next[..rows * fan_out];
            let db = &tangent[layer.bias..layer.bias + fan_out];
            for row in dz.chunks_exact_mut(fan_out) {
                row.copy_from_slice(db);
            }
            // ż = ḃ + x · Ẇᵀ (+ ẋ · Wᵀ below the first layer, whose input does not move).
            let dw = &tangent[layer.weight..layer.weight + fan_in * fan_out];
            gemm(
                (rows, fan_in, fan_out),
                (x, fan_in, 1),
                (dw, 1, fan_in),
                1.0,
                (dz, fan_out, 1),
            );
            if index > 0 {
                let weight = &params[layer.weight..layer.weight + fan_in * fan_out];
                gemm(
                    (rows, fan_in, fan_out),
                    (&current[..rows * fan_in], fan_in, 1),
                    (weight, 1, fan_in),
                    1.0,
                    (dz, fan_out, 1),
                );
            }
            self.after(index)
                .chain(dz, &buffers.outputs[index][..rows * fan_out]);
            std::mem::swap(current, next);
        }
        let current: &'t Vec<f32> = current;
        &current[..rows * self.out_dim()]
    }
}

/// What one network keeps between its forward and backward pass.
#[derive(Debug, Clone)]
pub struct MlpBuffers {
    /// Each layer's output (after its activation, if any), `[rows, fan_out]`.
    outputs: Vec<Vec<f32>>,
    /// ∂L/∂ of the current layer's output, then of its pre-activation.
    grad_out: Vec<f32>,
    /// ∂L/∂ of the current layer's input, swapped into `grad_out` for the layer below.
    grad_in: Vec<f32>,
}

/// The tangents of [`Mlp::jvp`]: the current layer's input and output, swapped per layer.
#[derive(Debug, Clone)]
pub struct TangentBuffers {
    current: Vec<f32>,
    next: Vec<f32>,
}

/// `C = β·C + A·B` for `A` `[m, k]` and `B` `[k, n]` given as (slice, row stride, column
/// stride); `beta` is C's factor (0 ignores what C held).
fn gemm(
    (m, k, n): (usize, usize, usize),
    (a, rsa, csa): (&[f32], usize, usize),
    (b, rsb, csb): (&[f32], usize, usize),
    beta: f32,
    (c, rsc, csc): (&mut [f32], usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let span = |rows: usize, cols: usize, rs: usize, cs: usize| {
        (rows.max(1) - 1) * rs + (cols.max(1) - 1) * cs + 1
    };
    assert!(k == 0 || a.len() >= span(m, k, rsa, csa), "A is too short");
    assert!(k == 0 || b.len() >= span(k, n, rsb, csb), "B is too short");
    assert!(c.len() >= span(m, n, rsc, csc), "C is too short");
    // SAFETY: the asserts above keep every element the strides reach inside the slices, and C
    // (borrowed mutably) cannot alias A or B.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa as isize,
            csa as isize,
            b.as_ptr(),
            rsb as isize,
            csb as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            csc as isize,
        );
    }
}

/// tanh in f32 as a rational function, `x·P(x²)/Q(x²)` on `|x| ≤ 7.905` (beyond it tanh rounds
/// to ±1 in f32), within a few ulp of `f32::tanh`. It has no branch, so the loops over a layer's
/// outputs vectorize; libm's `tanhf`, which candle calls, was most of the reference's forward.
///
/// NOTE: the degree-13/6 minimax coefficients are the published ones of Eigen's and XLA's
/// `ptanh` for float.
#[inline]
pub fn tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const ALPHA: [f32; 7] = [
        4.893_524_6e-3,
        6.372_619_3e-4,
        1.485_722_4e-5,
        5.122_297e-8,
        -8.604_672e-11,
        2.000_188e-13,
        -2.760_768_5e-16,
    ];
    const BETA: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = ALPHA[6];
    for &a in ALPHA[..6].iter().rev() {
        p = p * x2 + a;
    }
    let mut q = BETA[3];
    for &b in BETA[..3].iter().rev() {
        q = q * x2 + b;
    }
    x * p / q
}
