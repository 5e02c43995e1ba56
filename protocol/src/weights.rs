//! The weights broadcast: everything an actor needs to act as policy version v.
//!
//! Payload: the flattened policy parameters, the value parameters (the actor reports V_old(s_t)
//! with each step), then the observation normalizer's mean and variance and the reward
//! normalizer's variance, all of version v.

use crate::error::{expect_eq, expect_finite};
use crate::{Activation, EnvId, ParamLayout, ProtocolError, PROTOCOL_VERSION};
use iceoryx2::prelude::ZeroCopySend;

/// Deepest MLP the header can describe.
pub const MAX_HIDDEN_LAYERS: usize = 4;

/// Most actors one run can have (the header lists each one's admitted pid).
pub const MAX_ACTORS: usize = 64;

/// What the learner asks the actors to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Command {
    /// Collect T steps with these weights and publish them.
    Collect = 0,
    /// The run is over (its budget is spent): exit for good. The payload is empty.
    Stop = 1,
    /// The learner stops before the run's end (a signal, a failure, `--stop-after-iterations`):
    /// exit, to be started again when the run resumes. The payload is empty.
    Suspend = 2,
}

/// What a weights message asks of the actors and how to read its payload: the command, the
/// batch and policy version, the network's shape and normalization, and who is admitted.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("ppo_weights_header_v6")]
pub struct WeightsHeader {
    /// The learner's [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// [`crate::services::run_tag`] of the run id, so weights of another run are refused.
    pub run_tag: u64,
    /// The version of the weights in the payload.
    pub policy_version: u64,
    /// The batch to collect with them: the index of the iteration that trains on it. An actor
    /// collects each batch once. Without policy lag it equals `policy_version`; with lag 1 the
    /// actors collect batch b with version b − 1 while the learner trains on batch b − 1.
    pub batch: u64,
    /// `Command as u32`.
    pub command: u32,
    /// `EnvId as u32`: the run's environment.
    pub env_code: u32,
    /// Observation length of the environment: the networks' input.
    pub obs_dim: u32,
    /// Action length of the environment: the policy's output.
    pub act_dim: u32,
    /// T: steps each actor collects with this version.
    pub steps_per_actor: u32,
    /// E: environments each actor steps side by side, T/E steps each (E divides T).
    pub envs_per_actor: u32,
    /// How many entries of `hidden` are layers, 1 to [`MAX_HIDDEN_LAYERS`].
    pub hidden_layers: u32,
    /// Widths of the hidden layers; entries past `hidden_layers` are not read.
    pub hidden: [u32; MAX_HIDDEN_LAYERS],
    /// 1 when the policy mean goes through a final Tanh.
    pub tanh_mean: u32,
    /// [`Activation::code`] of the nonlinearity after each hidden layer.
    pub activation: u32,
    /// 1 with gSDE's state-dependent noise ([`ParamLayout::state_dependent_noise`]).
    pub state_dependent_noise: u32,
    /// With gSDE, each environment draws a new noise matrix every this many of its steps (and
    /// at the start of every batch); 0: only at the start of every batch.
    pub sde_sample_freq: u32,
    /// 1 when observations are normalized with the statistics in the payload.
    pub normalize_obs: u32,
    /// Normalized observations are clipped to ±this.
    pub obs_clip: f32,
    /// ε added to the variance when normalizing observations.
    pub norm_eps: f32,
    /// N: the run's actor ids are 0..N.
    pub actors: u32,
    /// For each actor id, the pid the learner admitted (0 = none yet). An actor collects only
    /// once it finds its own pid here; one that finds another pid was refused (a duplicate id)
    /// and must exit.
    pub admitted_pids: [u32; MAX_ACTORS],
    /// For each actor id, the iceoryx2 node id of the admitted process (0 = none yet): what an
    /// actor compares with its own, since pids repeat across containers.
    pub admitted_nodes: [u128; MAX_ACTORS],
    /// For each actor id, the incarnation its admitted process collects as: how many processes
    /// held the id before in this run. It seeds the actor's random stream, so a replacement
    /// (spawned, or restarted by systemd) never repeats its predecessor's draws.
    pub incarnations: [u32; MAX_ACTORS],
}

// Arrays over 32 have no derived Default.
impl Default for WeightsHeader {
    fn default() -> Self {
        Self {
            protocol_version: 0,
            run_tag: 0,
            policy_version: 0,
            batch: 0,
            command: 0,
            env_code: 0,
            obs_dim: 0,
            act_dim: 0,
            steps_per_actor: 0,
            envs_per_actor: 0,
            hidden_layers: 0,
            hidden: [0; MAX_HIDDEN_LAYERS],
            tanh_mean: 0,
            activation: 0,
            state_dependent_noise: 0,
            sde_sample_freq: 0,
            normalize_obs: 0,
            obs_clip: 0.0,
            norm_eps: 0.0,
            actors: 0,
            admitted_pids: [0; MAX_ACTORS],
            admitted_nodes: [0; MAX_ACTORS],
            incarnations: [0; MAX_ACTORS],
        }
    }
}

impl WeightsHeader {
    /// The node id and pid of the process admitted for `actor_id`, if any.
    pub fn admitted(&self, actor_id: u32) -> Option<(u128, u32)> {
        let id = actor_id as usize;
        let node = self.admitted_nodes.get(id).copied().filter(|n| *n != 0)?;
        Some((node, self.admitted_pids[id]))
    }

    /// The incarnation `actor_id` collects as.
    pub fn incarnation(&self, actor_id: u32) -> u32 {
        self.incarnations
            .get(actor_id as usize)
            .copied()
            .unwrap_or(0)
    }

    /// What the learner asks; an unknown command is `Invalid`.
    pub fn command(&self) -> Result<Command, ProtocolError> {
        match self.command {
            0 => Ok(Command::Collect),
            1 => Ok(Command::Stop),
            2 => Ok(Command::Suspend),
            other => Err(ProtocolError::Invalid {
                field: "command",
                detail: format!("unknown command {other}"),
            }),
        }
    }

    /// The network layout this header describes.
    pub fn param_layout(&self) -> Result<ParamLayout, ProtocolError> {
        let layers = self.hidden_layers as usize;
        if layers == 0 || layers > MAX_HIDDEN_LAYERS {
            return Err(ProtocolError::Invalid {
                field: "hidden_layers",
                detail: format!("{layers} is outside 1..={MAX_HIDDEN_LAYERS}"),
            });
        }
        let hidden: Vec<usize> = self.hidden[..layers].iter().map(|h| *h as usize).collect();
        if hidden.contains(&0) {
            return Err(ProtocolError::Invalid {
                field: "hidden",
                detail: "a hidden layer has size 0".into(),
            });
        }
        let activation =
            Activation::from_code(self.activation).ok_or_else(|| ProtocolError::Invalid {
                field: "activation",
                detail: format!("{} names no activation", self.activation),
            })?;
        let state_dependent_noise = match self.state_dependent_noise {
            0 => false,
            1 => true,
            other => {
                return Err(ProtocolError::Invalid {
                    field: "state_dependent_noise",
                    detail: format!("{other} is neither 0 nor 1"),
                })
            }
        };
        Ok(
            ParamLayout::new(self.obs_dim as usize, self.act_dim as usize, &hidden)
                .with_activation(activation)
                .with_state_dependent_noise(state_dependent_noise),
        )
    }

    /// Check the header against the actor's own run, environment and protocol.
    pub fn validate(&self, run_tag: u64, env: EnvId) -> Result<(), ProtocolError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(ProtocolError::Version {
                expected: PROTOCOL_VERSION,
                got: self.protocol_version,
            });
        }
        if self.run_tag != run_tag {
            return Err(ProtocolError::Run {
                expected: run_tag,
                got: self.run_tag,
            });
        }
        self.command()?;
        if self.env_code != env as u32 {
            return Err(ProtocolError::Env {
                expected: env,
                got: self.env_code,
            });
        }
        expect_eq("obs_dim", env.obs_dim() as u64, self.obs_dim as u64)?;
        expect_eq("act_dim", env.act_dim() as u64, self.act_dim as u64)?;
        if self.actors == 0 || self.actors as usize > MAX_ACTORS {
            return Err(ProtocolError::Invalid {
                field: "actors",
                detail: format!("{} is outside 1..={MAX_ACTORS}", self.actors),
            });
        }
        if self.steps_per_actor == 0 {
            return Err(ProtocolError::Invalid {
                field: "steps_per_actor",
                detail: "must be at least 1".into(),
            });
        }
        if self.envs_per_actor == 0 || !self.steps_per_actor.is_multiple_of(self.envs_per_actor) {
            return Err(ProtocolError::Invalid {
                field: "envs_per_actor",
                detail: format!(
                    "{} does not divide the {} steps per actor",
                    self.envs_per_actor, self.steps_per_actor
                ),
            });
        }
        self.param_layout()?;
        Ok(())
    }
}

/// Where each section of the weights payload lies.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WeightsLayout {
    /// The networks whose parameters lead the payload.
    pub params: ParamLayout,
}

/// Read-only sections of a weights payload.
#[derive(Debug, Clone, Copy)]
pub struct WeightsView<'a> {
    /// The policy's flattened parameters, in [`ParamLayout::policy_specs`] order.
    pub policy: &'a [f32],
    /// The value network's, in [`ParamLayout::value_specs`] order.
    pub value: &'a [f32],
    /// The observation normalizer's running mean, `obs_dim` long.
    pub obs_mean: &'a [f32],
    /// Its running variance, `obs_dim` long, never negative.
    pub obs_var: &'a [f32],
    /// The reward normalizer's running variance.
    pub reward_var: f32,
}

impl WeightsLayout {
    /// The payload layout of networks `params`.
    pub fn new(params: ParamLayout) -> Self {
        Self { params }
    }

    /// Payload length in floats: the parameters, mean and variance, and the reward variance.
    pub fn len(&self) -> usize {
        self.params.total_len() + 2 * self.params.obs_dim + 1
    }

    /// Whether the payload holds no float (never: it has at least the reward variance).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Fill `payload` (length [`Self::len`]) from the parts.
    pub fn write(
        &self,
        payload: &mut [f32],
        params: &[f32],
        obs_mean: &[f32],
        obs_var: &[f32],
        reward_var: f32,
    ) -> Result<(), ProtocolError> {
        expect_eq("payload", self.len() as u64, payload.len() as u64)?;
        expect_eq(
            "params",
            self.params.total_len() as u64,
            params.len() as u64,
        )?;
        expect_eq(
            "obs_mean",
            self.params.obs_dim as u64,
            obs_mean.len() as u64,
        )?;
        expect_eq("obs_var", self.params.obs_dim as u64, obs_var.len() as u64)?;
        let (p, rest) = payload.split_at_mut(params.len());
        p.copy_from_slice(params);
        let (m, rest) = rest.split_at_mut(obs_mean.len());
        m.copy_from_slice(obs_mean);
        let (v, rest) = rest.split_at_mut(obs_var.len());
        v.copy_from_slice(obs_var);
        rest[0] = reward_var;
        Ok(())
    }

    /// Split and check a received payload: right length, finite, variances positive.
    pub fn view<'a>(&self, payload: &'a [f32]) -> Result<WeightsView<'a>, ProtocolError> {
        if payload.len() != self.len() {
            return Err(ProtocolError::PayloadLength {
                expected: self.len(),
                got: payload.len(),
            });
        }
        expect_finite("weights", payload)?;
        let (policy, rest) = payload.split_at(self.params.policy_len());
        let (value, rest) = rest.split_at(self.params.value_len());
        let (obs_mean, rest) = rest.split_at(self.params.obs_dim);
        let (obs_var, rest) = rest.split_at(self.params.obs_dim);
        if let Some(i) = obs_var.iter().position(|v| *v < 0.0) {
            return Err(ProtocolError::Invalid {
                field: "obs_var",
                detail: format!("entry {i} is negative"),
            });
        }
        Ok(WeightsView {
            policy,
            value,
            obs_mean,
            obs_var,
            reward_var: rest[0],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> WeightsHeader {
        WeightsHeader {
            protocol_version: PROTOCOL_VERSION,
            run_tag: 9,
            policy_version: 0,
            batch: 0,
            command: Command::Collect as u32,
            env_code: EnvId::PendulumSwingup as u32,
            obs_dim: 5,
            act_dim: 1,
            steps_per_actor: 1024,
            envs_per_actor: 4,
            hidden_layers: 2,
            hidden: [64, 64, 0, 0],
            tanh_mean: 1,
            activation: 0,
            state_dependent_noise: 0,
            sde_sample_freq: 0,
            normalize_obs: 1,
            obs_clip: 10.0,
            norm_eps: 1e-8,
            actors: 2,
            admitted_pids: [0; MAX_ACTORS],
            admitted_nodes: [0; MAX_ACTORS],
            incarnations: [0; MAX_ACTORS],
        }
    }

    /// Invariant: parameters and statistics written into a payload read back unchanged.
    #[test]
    fn payload_round_trips() {
        let h = header();
        let layout = WeightsLayout::new(h.param_layout().unwrap());
        let params: Vec<f32> = (0..layout.params.total_len())
            .map(|i| i as f32 * 1e-3)
            .collect();
        let mut payload = vec![0.0; layout.len()];
        layout
            .write(&mut payload, &params, &[1.0; 5], &[2.0; 5], 3.0)
            .unwrap();
        let v = layout.view(&payload).unwrap();
        assert_eq!(v.policy, &params[..layout.params.policy_len()]);
        assert_eq!(v.value, &params[layout.params.policy_len()..]);
        assert_eq!(v.obs_mean, &[1.0; 5]);
        assert_eq!(v.obs_var, &[2.0; 5]);
        assert_eq!(v.reward_var, 3.0);
    }

    /// Invariant: another protocol version, environment or dimension is refused, naming the field.
    #[test]
    fn mismatches_are_rejected() {
        header().validate(9, EnvId::PendulumSwingup).unwrap();
        let mut h = header();
        h.protocol_version = 0;
        assert!(matches!(
            h.validate(9, EnvId::PendulumSwingup),
            Err(ProtocolError::Version { .. })
        ));
        assert!(matches!(
            header().validate(9, EnvId::Ant),
            Err(ProtocolError::Env { .. })
        ));
        let mut h = header();
        h.act_dim = 8;
        let err = h.validate(9, EnvId::PendulumSwingup).unwrap_err();
        assert_eq!(
            err,
            ProtocolError::Dimension {
                field: "act_dim",
                expected: 1,
                got: 8
            }
        );
        for (value, command) in [(1, Command::Stop), (2, Command::Suspend)] {
            let mut h = header();
            h.command = value;
            assert_eq!(h.command(), Ok(command));
        }
        let mut h = header();
        h.command = 7;
        assert!(matches!(
            h.validate(9, EnvId::PendulumSwingup),
            Err(ProtocolError::Invalid {
                field: "command",
                ..
            })
        ));
        for actors in [0, MAX_ACTORS as u32 + 1] {
            let mut h = header();
            h.actors = actors;
            assert!(matches!(
                h.validate(9, EnvId::PendulumSwingup),
                Err(ProtocolError::Invalid {
                    field: "actors",
                    ..
                })
            ));
        }
        for envs in [0, 3] {
            let mut h = header();
            h.envs_per_actor = envs;
            assert!(matches!(
                h.validate(9, EnvId::PendulumSwingup),
                Err(ProtocolError::Invalid {
                    field: "envs_per_actor",
                    ..
                })
            ));
        }
        let mut h = header();
        h.hidden_layers = 9;
        assert!(matches!(
            h.param_layout(),
            Err(ProtocolError::Invalid {
                field: "hidden_layers",
                ..
            })
        ));
        let mut h = header();
        h.activation = Activation::Relu.code();
        assert_eq!(h.param_layout().unwrap().activation, Activation::Relu);
        h.activation = 7;
        assert!(matches!(
            h.validate(9, EnvId::PendulumSwingup),
            Err(ProtocolError::Invalid {
                field: "activation",
                ..
            })
        ));
        let mut h = header();
        h.state_dependent_noise = 1;
        assert_eq!(h.param_layout().unwrap().log_std_shape(), vec![64, 1]);
        h.state_dependent_noise = 2;
        assert!(matches!(
            h.validate(9, EnvId::PendulumSwingup),
            Err(ProtocolError::Invalid {
                field: "state_dependent_noise",
                ..
            })
        ));
    }

    /// Invariant: a short or non-finite weights payload is refused.
    #[test]
    fn bad_payloads_are_rejected() {
        let layout = WeightsLayout::new(header().param_layout().unwrap());
        assert!(matches!(
            layout.view(&[0.0; 4]),
            Err(ProtocolError::PayloadLength { .. })
        ));
        let mut payload = vec![0.0; layout.len()];
        payload[10] = f32::NAN;
        assert_eq!(
            layout.view(&payload).unwrap_err(),
            ProtocolError::NonFinite {
                section: "weights",
                index: 10
            }
        );
    }
}
