//! The parameter layout of the policy and value networks.
//!
//! Both networks are MLPs `obs_dim → hidden[0] → … → out` with the layout's [`Activation`] after
//! every hidden layer (a Tanh in the study's Fig. 2.2). The policy's output is the mean of a diagonal Gaussian and carries a
//! state-independent `log_std`; the value network outputs a scalar. Parameters are flattened in
//! the order [`ParamLayout::specs`] lists them; weights are `[out, in]`, row-major. With
//! state-dependent noise (gSDE) the `log_std` is a matrix, one log σ per pair of the policy's
//! last hidden feature and action dimension.

use serde::{Deserialize, Serialize};

/// The nonlinearity after every hidden layer of both networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// tanh (the study's Fig. 2.2, SB3's and CleanRL's default).
    #[default]
    Tanh,
    /// max(0, x) (rl-baselines3-zoo's tuned PyBullet policies).
    Relu,
}

impl Activation {
    /// Its code in the weights header.
    pub fn code(self) -> u32 {
        match self {
            Activation::Tanh => 0,
            Activation::Relu => 1,
        }
    }

    /// The activation a header code names, if any.
    pub fn from_code(code: u32) -> Option<Self> {
        [Activation::Tanh, Activation::Relu]
            .into_iter()
            .find(|a| a.code() == code)
    }
}

/// Which network a parameter belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetKind {
    /// The policy network π(a | s): the Gaussian's mean and its `log_std`.
    Policy,
    /// The value network V(s).
    Value,
}

/// One named tensor of the layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamSpec {
    /// Stable name, used as the safetensors key in checkpoints.
    pub name: String,
    /// The network it belongs to.
    pub net: NetKind,
    /// Its dimensions: `[out, in]` for a weight, `[out]` for a bias or a state-independent
    /// `log_std`, `[features, act_dim]` for gSDE's.
    pub shape: Vec<usize>,
}

impl ParamSpec {
    /// Number of floats it holds.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether it holds no float (a dimension of 0).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The shapes of both networks, from which every tensor and offset follows, and the activation
/// between their layers: all that actor and learner must agree on to run the same networks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamLayout {
    /// Input width of both networks.
    pub obs_dim: usize,
    /// Output width of the policy (and length of its `log_std`).
    pub act_dim: usize,
    /// Widths of the hidden layers, the same in both networks.
    pub hidden: Vec<usize>,
    /// The nonlinearity after each hidden layer, the same in both networks.
    pub activation: Activation,
    /// gSDE (Raffin et al. 2021): the action noise is the policy's last hidden features times a
    /// random matrix, and `log_std` holds that matrix's log σ per (feature, action) pair.
    pub state_dependent_noise: bool,
}

impl ParamLayout {
    /// The layout of networks `obs_dim → hidden… → act_dim` (policy) and `→ 1` (value), with a
    /// Tanh between layers.
    pub fn new(obs_dim: usize, act_dim: usize, hidden: &[usize]) -> Self {
        Self {
            obs_dim,
            act_dim,
            hidden: hidden.to_vec(),
            activation: Activation::Tanh,
            state_dependent_noise: false,
        }
    }

    /// The same layout with `activation` between layers.
    pub fn with_activation(self, activation: Activation) -> Self {
        Self { activation, ..self }
    }

    /// The same layout with gSDE's state-dependent noise, or without.
    pub fn with_state_dependent_noise(self, state_dependent_noise: bool) -> Self {
        Self {
            state_dependent_noise,
            ..self
        }
    }

    /// Width of the policy's last hidden layer: the features gSDE's noise is built from.
    pub fn features(&self) -> usize {
        self.hidden.last().copied().unwrap_or(self.obs_dim)
    }

    /// The shape of `policy.log_std`: `[act_dim]`, or `[features, act_dim]` with gSDE.
    pub fn log_std_shape(&self) -> Vec<usize> {
        if self.state_dependent_noise {
            vec![self.features(), self.act_dim]
        } else {
            vec![self.act_dim]
        }
    }

    fn mlp_specs(&self, net: NetKind, prefix: &str, out_dim: usize) -> Vec<ParamSpec> {
        let mut sizes = vec![self.obs_dim];
        sizes.extend(&self.hidden);
        sizes.push(out_dim);
        let mut specs = Vec::new();
        for (layer, pair) in sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            specs.push(ParamSpec {
                name: format!("{prefix}.{layer}.weight"),
                net,
                shape: vec![fan_out, fan_in],
            });
            specs.push(ParamSpec {
                name: format!("{prefix}.{layer}.bias"),
                net,
                shape: vec![fan_out],
            });
        }
        specs
    }

    /// The policy's tensors: its MLP layers, then `policy.log_std`.
    pub fn policy_specs(&self) -> Vec<ParamSpec> {
        let mut specs = self.mlp_specs(NetKind::Policy, "policy", self.act_dim);
        specs.push(ParamSpec {
            name: "policy.log_std".into(),
            net: NetKind::Policy,
            shape: self.log_std_shape(),
        });
        specs
    }

    /// The value network's tensors: its MLP layers.
    pub fn value_specs(&self) -> Vec<ParamSpec> {
        self.mlp_specs(NetKind::Value, "value", 1)
    }

    /// All tensors in flattening order: policy first, then value.
    pub fn specs(&self) -> Vec<ParamSpec> {
        let mut specs = self.policy_specs();
        specs.extend(self.value_specs());
        specs
    }

    /// Floats of the policy's parameters.
    pub fn policy_len(&self) -> usize {
        self.policy_specs().iter().map(ParamSpec::len).sum()
    }

    /// Floats of the value network's parameters.
    pub fn value_len(&self) -> usize {
        self.value_specs().iter().map(ParamSpec::len).sum()
    }

    /// Floats of both networks' parameters, the length of the flattened vector.
    pub fn total_len(&self) -> usize {
        self.policy_len() + self.value_len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: the layout counts each layer's weights and biases, plus the policy's log-std.
    #[test]
    fn counts_match_the_architecture() {
        let layout = ParamLayout::new(5, 1, &[64, 64]);
        let mlp = |out: usize| 5 * 64 + 64 + 64 * 64 + 64 + 64 * out + out;
        assert_eq!(layout.policy_len(), mlp(1) + 1);
        assert_eq!(layout.value_len(), mlp(1));
        assert_eq!(layout.specs().len(), 6 + 1 + 6);
        assert_eq!(layout.specs()[0].shape, vec![64, 5]);
        assert_eq!(layout.specs()[6].name, "policy.log_std");
        let gsde = layout.clone().with_state_dependent_noise(true);
        assert_eq!(gsde.specs()[6].shape, vec![64, 1]);
        assert_eq!(gsde.policy_len(), mlp(1) + 64);
        assert_eq!(gsde.value_len(), layout.value_len());
    }

    /// Each activation's header code reads back as itself; an unknown code names none.
    #[test]
    fn activation_codes_round_trip() {
        for activation in [Activation::Tanh, Activation::Relu] {
            assert_eq!(Activation::from_code(activation.code()), Some(activation));
        }
        assert_eq!(Activation::from_code(2), None);
    }
}
