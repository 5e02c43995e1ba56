//! The weights broadcast: the header of a version (the run's dimensions, N, who is admitted
//! under which id) with the flattened parameters and the normalizer statistics, and the stop.

use super::Fleet;
use crate::config::ValidConfig;
use crate::error::LearnerError;
use crate::ppo::update::Learner;
use crate::train::batch::Normalizers;
use candle_core::Device;
use model::policy::ActorCritic;
use protocol::weights::WeightsLayout;
use protocol::{Command, RunNames, WeightsHeader, MAX_ACTORS, MAX_HIDDEN_LAYERS, PROTOCOL_VERSION};

/// Who holds each actor id, as the weights header carries it.
pub struct Roster {
    pub pids: [u32; MAX_ACTORS],
    pub nodes: [u128; MAX_ACTORS],
    pub incarnations: [u32; MAX_ACTORS],
}

/// One version's weights message, flattened once; the roster is filled in at each publish.
pub struct Weights {
    pub header: WeightsHeader,
    layout: WeightsLayout,
    params: Vec<f32>,
    obs_mean: Vec<f32>,
    obs_var: Vec<f32>,
    reward_var: f32,
    /// The networks of `params`, in storage of their own (a learner's `Var`s change in place).
    collector: ActorCritic,
}

impl Weights {
    /// Batch `batch`, to collect with the current parameters and observation statistics as
    /// policy version `version`.
    pub fn new(
        config: &ValidConfig,
        names: &RunNames,
        (batch, version): (u64, u64),
        learner: &Learner,
        norms: &Normalizers,
    ) -> Result<Self, LearnerError> {
        let steps = config.derived().steps_per_actor;
        let (obs_mean, obs_var) = norms.obs_mean_var();
        let mut header = weights_header(config, names, version, Command::Collect, steps);
        header.batch = batch;
        let params = learner.flat_params()?;
        let collector = ActorCritic::from_flat(
            &learner.layout,
            &params,
            config.ppo().tanh_mean,
            &Device::Cpu,
        )?;
        Ok(Self {
            header,
            layout: WeightsLayout::new(learner.layout.clone()),
            params,
            obs_mean,
            obs_var,
            reward_var: norms.reward.return_stats.var[0] as f32,
            collector,
        })
    }

    /// The observation statistics the actors normalize with while collecting this batch, and
    /// the networks they act and compute values with.
    pub fn collected_with(&self) -> crate::train::batch::CollectedWith<'_> {
        crate::train::batch::CollectedWith {
            obs_mean: &self.obs_mean,
            obs_var: &self.obs_var,
            model: &self.collector,
        }
    }

    /// The stop command, which every actor obeys whatever version it holds.
    pub fn stop(config: &ValidConfig, names: &RunNames) -> WeightsHeader {
        let steps = config.derived().steps_per_actor;
        let mut header = weights_header(config, names, u64::MAX, Command::Stop, steps);
        header.batch = u64::MAX;
        header
    }
}

impl Fleet {
    /// Publish `weights`, naming the admitted process of each actor id.
    pub(super) fn publish(&self, weights: &Weights) -> Result<(), LearnerError> {
        let roster = self.roster();
        let mut header = weights.header;
        header.admitted_pids = roster.pids;
        header.admitted_nodes = roster.nodes;
        header.incarnations = roster.incarnations;
        let layout = &weights.layout;
        self.ports
            .publish_weights(header, layout.len(), |payload| {
                layout.write(
                    payload,
                    &weights.params,
                    &weights.obs_mean,
                    &weights.obs_var,
                    weights.reward_var,
                )
            })?;
        Ok(())
    }

    /// `Stop` when the run is over, else `Suspend`: an actor a supervisor restarts on failure
    /// then exits for good only when nothing is left to collect.
    pub(super) fn publish_stop(&self, run_over: bool) -> Result<(), LearnerError> {
        let mut header = self.run.stop;
        if !run_over {
            header.command = Command::Suspend as u32;
        }
        self.ports.publish_weights(header, 0, |_| Ok(()))?;
        Ok(())
    }
}

fn weights_header(
    config: &ValidConfig,
    names: &RunNames,
    version: u64,
    command: Command,
    steps: usize,
) -> WeightsHeader {
    let ppo = config.ppo();
    let env = config.run().env;
    let mut hidden = [0u32; MAX_HIDDEN_LAYERS];
    for (slot, h) in hidden.iter_mut().zip(&ppo.hidden_sizes) {
        *slot = *h as u32;
    }
    WeightsHeader {
        protocol_version: PROTOCOL_VERSION,
        run_tag: names.tag(),
        policy_version: version,
        batch: version,
        command: command as u32,
        env_code: env as u32,
        obs_dim: env.obs_dim() as u32,
        act_dim: env.act_dim() as u32,
        steps_per_actor: steps as u32,
        envs_per_actor: config.system().envs_per_actor as u32,
        hidden_layers: ppo.hidden_sizes.len() as u32,
        hidden,
        tanh_mean: u32::from(ppo.tanh_mean),
        activation: ppo.activation.code(),
        state_dependent_noise: u32::from(ppo.state_dependent_noise),
        sde_sample_freq: ppo.sde_sample_freq,
        normalize_obs: u32::from(ppo.normalize_obs),
        obs_clip: ppo.obs_clip as f32,
        norm_eps: ppo.norm_eps as f32,
        actors: config.system().actors as u32,
        admitted_pids: [0; MAX_ACTORS],
        admitted_nodes: [0; MAX_ACTORS],
        incarnations: [0; MAX_ACTORS],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: a version's weights keep the networks they were made from: when the learner's
    /// parameters change afterwards (in place, as an update changes them), the networks a batch
    /// is assembled with are still those the actors collected it with.
    #[test]
    fn weights_keep_the_networks_they_were_made_from() {
        let (config, _, state) = crate::train::state::default_fresh();
        let d = config.run().env.obs_dim();
        let names = RunNames::new("weights-test").unwrap();
        let weights = Weights::new(&config, &names, (0, 0), &state.learner, &state.norms).unwrap();
        let tanh_mean = config.ppo().tanh_mean;
        let obs = candle_core::Tensor::from_vec(vec![0.3f32; d], (1, d), &Device::Cpu).unwrap();
        let value = |m: &ActorCritic| m.value(&obs).unwrap().to_vec1::<f32>().unwrap();
        let before = value(&state.learner.model(tanh_mean).unwrap());
        assert_eq!(value(weights.collected_with().model), before);
        for var in &state.learner.vars {
            var.set(&(var.as_tensor() * 2.0).unwrap()).unwrap();
        }
        assert_ne!(value(&state.learner.model(tanh_mean).unwrap()), before);
        assert_eq!(value(weights.collected_with().model), before);
    }
}
