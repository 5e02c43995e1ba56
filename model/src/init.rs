//! Initial parameters: PyTorch's default `nn.Linear` init, or orthogonal init with per-layer
//! gains (SB3's `ortho_init`, CleanRL's `layer_init`: √2 for hidden layers, 0.01 for the policy
//! head, 1.0 for the value head; biases zero).

use protocol::{NetKind, ParamLayout};
use rng::Rng;

/// Flat initial parameters in [`ParamLayout::specs`] order.
pub fn initial_params(
    layout: &ParamLayout,
    ortho: bool,
    init_log_std: f64,
    rng: &mut Rng,
) -> Vec<f32> {
    let specs = layout.specs();
    let layers = layout.hidden.len() + 1;
    let mut flat = Vec::with_capacity(layout.total_len());
    for spec in &specs {
        if spec.name.ends_with("log_std") {
            flat.extend(std::iter::repeat_n(init_log_std as f32, spec.len()));
            continue;
        }
        let layer: usize = spec
            .name
            .split('.')
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let is_weight = spec.name.ends_with("weight");
        let fan_in = if is_weight { spec.shape[1] } else { 0 };
        match (ortho, is_weight) {
            (true, true) => {
                let gain = match (layer + 1 == layers, spec.net) {
                    (false, _) => std::f64::consts::SQRT_2,
                    (true, NetKind::Policy) => 0.01,
                    (true, NetKind::Value) => 1.0,
                };
                flat.extend(orthogonal(spec.shape[0], spec.shape[1], gain, rng));
            }
            (true, false) => flat.extend(std::iter::repeat_n(0.0f32, spec.len())),
            (false, _) => {
                // torch: weights and biases U(−1/√fan_in, 1/√fan_in), fan_in of the layer.
                let fan_in = if is_weight {
                    fan_in
                } else {
                    layer_fan_in(layout, layer)
                };
                let bound = 1.0 / (fan_in as f64).sqrt();
                flat.extend((0..spec.len()).map(|_| rng.uniform_range(-bound, bound) as f32));
            }
        }
    }
    flat
}

fn layer_fan_in(layout: &ParamLayout, layer: usize) -> usize {
    if layer == 0 {
        layout.obs_dim
    } else {
        layout.hidden[layer - 1]
    }
}

/// A `rows × cols` matrix with orthonormal rows (or columns, whichever are fewer), times `gain`:
/// Gram–Schmidt on a Gaussian matrix, as torch's `orthogonal_` does with QR.
fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut Rng) -> Vec<f32> {
    let (n, m) = if rows <= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(n);
    while basis.len() < n {
        let mut v: Vec<f64> = (0..m).map(|_| rng.normal()).collect();
        for b in &basis {
            let dot: f64 = v.iter().zip(b).map(|(x, y)| x * y).sum();
            v.iter_mut().zip(b).for_each(|(x, y)| *x -= dot * y);
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-8 {
            v.iter_mut().for_each(|x| *x /= norm);
            basis.push(v);
        }
    }
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let value = if rows <= cols {
                basis[r][c]
            } else {
                basis[c][r]
            };
            out[r * cols + c] = (gain * value) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: orthogonal init gives W·Wᵀ = gain²·I for wide matrices (and WᵀW for tall ones).
    #[test]
    fn orthogonal_rows_are_orthonormal() {
        let mut rng = Rng::new(5);
        for (rows, cols) in [(4, 9), (9, 4)] {
            let w = orthogonal(rows, cols, 2.0, &mut rng);
            let (n, along_rows) = if rows <= cols {
                (rows, true)
            } else {
                (cols, false)
            };
            for i in 0..n {
                for j in 0..n {
                    let dot: f64 = if along_rows {
                        (0..cols)
                            .map(|c| f64::from(w[i * cols + c]) * f64::from(w[j * cols + c]))
                            .sum()
                    } else {
                        (0..rows)
                            .map(|r| f64::from(w[r * cols + i]) * f64::from(w[r * cols + j]))
                            .sum()
                    };
                    let expected = if i == j { 4.0 } else { 0.0 };
                    assert!((dot - expected).abs() < 1e-5, "({i},{j}) = {dot}");
                }
            }
        }
    }

    /// Invariant: the log-std starts where asked; torch-default weights stay inside their bound.
    #[test]
    fn default_init_respects_bounds_and_log_std() {
        let layout = ParamLayout::new(5, 1, &[64, 64]);
        let flat = initial_params(&layout, false, -0.3466, &mut Rng::new(1));
        assert_eq!(flat.len(), layout.total_len());
        let first_layer = &flat[..5 * 64];
        let bound = 1.0 / 5f32.sqrt();
        assert!(first_layer.iter().all(|w| w.abs() <= bound));
        let log_std_at = layout.policy_len() - 1;
        assert_eq!(flat[log_std_at], -0.3466);
    }
}
