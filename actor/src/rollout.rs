//! Collecting T steps with one policy version, written straight into the sections of a
//! (shared-memory) rollout payload: E environments (lanes) side by side, T/E steps each, with
//! one batched policy forward per step for all of them.

use envs::Env;
use model::normalize::ObsNormalization;
use model::policy::PolicyRunner;
use protocol::snapshot::{EpisodeSnapshot, RngState, SnapshotError};
use protocol::RolloutViewMut;
use rng::Rng;
use thiserror::Error;

/// Totals of one collected batch.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BatchSummary {
    pub episodes_finished: u32,
    pub non_finite_steps: u32,
}

/// One environment and the episode in progress; persists across batches (an episode may span
/// several).
pub struct Lane {
    env: Box<dyn Env>,
    /// The lane's own stream: resets and action noise.
    rng: Rng,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    episode_return: f64,
    episode_length: u32,
    /// The RNG as it was just before this episode's reset: with the actions below, all it takes
    /// to rebuild the episode (see [`EpisodeSnapshot`]).
    episode_rng: Rng,
    /// Every action applied in this episode so far, `act_dim` each.
    episode_actions: Vec<f32>,
}

/// Why a collector cannot continue from a snapshot.
#[derive(Debug, Error, PartialEq)]
pub enum RestoreError {
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    /// The replay did not reproduce the recorded episode: another build or platform.
    #[error("replaying the episode did not reproduce it ({0}); was the snapshot written by another build?")]
    Diverged(String),
    /// The snapshot has another number of lanes than this actor steps.
    #[error("the snapshot holds {found} environments, this actor steps {expected}")]
    Lanes { found: usize, expected: usize },
}

fn rng_state(rng: &Rng) -> RngState {
    let (state, spare_normal) = rng.to_parts();
    RngState {
        state,
        spare_normal,
    }
}

fn rng_from(state: &RngState) -> Rng {
    Rng::from_parts(state.state, state.spare_normal)
}

impl Lane {
    pub fn new(mut env: Box<dyn Env>, mut rng: Rng) -> Self {
        let id = env.id();
        let mut obs = vec![0.0; id.obs_dim()];
        let episode_rng = rng.clone();
        env.reset(&mut rng, &mut obs);
        Self {
            env,
            rng,
            next_obs: obs.clone(),
            obs,
            episode_return: 0.0,
            episode_length: 0,
            episode_rng,
            episode_actions: Vec::new(),
        }
    }

    /// The state to continue from elsewhere with [`Lane::restore`].
    pub fn snapshot(&self) -> EpisodeSnapshot {
        EpisodeSnapshot {
            format: EpisodeSnapshot::FORMAT,
            env: self.env.id(),
            rng: rng_state(&self.rng),
            episode_rng: rng_state(&self.episode_rng),
            episode_actions: self.episode_actions.clone(),
            episode_return: self.episode_return,
            episode_length: self.episode_length,
            obs: self.obs.clone(),
        }
    }

    /// A lane that continues exactly where the one that wrote `snapshot` stopped: the episode
    /// is replayed in `env` (a fresh one) and checked against the recorded state.
    pub fn restore(env: Box<dyn Env>, snapshot: &EpisodeSnapshot) -> Result<Self, RestoreError> {
        let id = env.id();
        snapshot.check(id)?;
        let act_dim = id.act_dim();
        let mut lane = Self::new(env, rng_from(&snapshot.episode_rng));
        for (step, action) in snapshot.episode_actions.chunks_exact(act_dim).enumerate() {
            let result = lane.env.step(action, &mut lane.next_obs);
            if result.terminated || result.truncated {
                return Err(RestoreError::Diverged(format!(
                    "the episode ended at step {} of {}",
                    step + 1,
                    snapshot.episode_length
                )));
            }
            lane.episode_return += f64::from(result.reward);
            std::mem::swap(&mut lane.obs, &mut lane.next_obs);
        }
        let same_obs = lane
            .obs
            .iter()
            .zip(&snapshot.obs)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if !same_obs || lane.episode_return.to_bits() != snapshot.episode_return.to_bits() {
            return Err(RestoreError::Diverged(format!(
                "after {} steps: return {} instead of {}, observation {}",
                snapshot.episode_length,
                lane.episode_return,
                snapshot.episode_return,
                if same_obs { "equal" } else { "different" }
            )));
        }
        lane.episode_length = snapshot.episode_length;
        lane.episode_actions
            .extend_from_slice(&snapshot.episode_actions);
        lane.rng = rng_from(&snapshot.rng);
        Ok(lane)
    }

    /// Steps taken in the episode in progress.
    pub fn episode_length(&self) -> u32 {
        self.episode_length
    }
}

/// The lanes of one actor and the scratch space of their batched policy calls.
pub struct Collector {
    lanes: Vec<Lane>,
    /// `[E, obs_dim]`: each lane's normalized observation, the policy's batched input.
    obs_norm: Vec<f32>,
    action: Vec<f32>,
    /// gSDE: each lane's noise matrix, drawn from the lane's stream at the start of every
    /// batch and then every `sde_sample_freq` steps (so not part of a snapshot).
    noise: Vec<Vec<f32>>,
}

impl Collector {
    /// A collector over `lanes` (at least one).
    pub fn new(lanes: Vec<Lane>) -> Self {
        let (d, a) = lanes
            .first()
            .map_or((0, 0), |l| (l.env.id().obs_dim(), l.env.id().act_dim()));
        Self {
            obs_norm: vec![0.0; lanes.len() * d],
            action: vec![0.0; a],
            noise: vec![Vec::new(); lanes.len()],
            lanes,
        }
    }

    pub fn lanes(&self) -> &[Lane] {
        &self.lanes
    }

    /// Each lane's snapshot, in lane order.
    pub fn snapshot(&self) -> Vec<EpisodeSnapshot> {
        self.lanes.iter().map(Lane::snapshot).collect()
    }

    /// A collector whose lanes continue the snapshots' episodes, in fresh environments from
    /// `make_env`; the snapshot must have one lane per environment asked for.
    pub fn restore(
        lanes: usize,
        make_env: impl Fn() -> Box<dyn Env>,
        snapshots: &[EpisodeSnapshot],
    ) -> Result<Self, RestoreError> {
        if snapshots.len() != lanes {
            return Err(RestoreError::Lanes {
                found: snapshots.len(),
                expected: lanes,
            });
        }
        let lanes = snapshots
            .iter()
            .map(|s| Lane::restore(make_env(), s))
            .collect::<Result<_, _>>()?;
        Ok(Self::new(lanes))
    }

    /// Step every lane T/E times (T = `out.log_probs.len()`, E the lanes), filling every section
    /// of `out`: lane k's steps are rows k·T/E .. (k+1)·T/E.
    pub fn collect(
        &mut self,
        policy: &PolicyRunner,
        norm: &ObsNormalization,
        out: RolloutViewMut<'_>,
    ) -> candle_core::Result<BatchSummary> {
        let lanes = self.lanes.len();
        let steps = out.log_probs.len();
        if lanes == 0 || !steps.is_multiple_of(lanes) {
            candle_core::bail!("{steps} steps cannot be split over {lanes} environments");
        }
        let lane_steps = steps / lanes;
        let d = self.obs_norm.len() / lanes;
        let a = self.action.len();
        let mut summary = BatchSummary::default();
        out.final_obs.fill(0.0);
        for t in 0..lane_steps {
            for (k, lane) in self.lanes.iter().enumerate() {
                let row = k * lane_steps + t;
                out.obs[row * d..(row + 1) * d].copy_from_slice(&lane.obs);
                norm.apply(&lane.obs, &mut self.obs_norm[k * d..(k + 1) * d]);
            }
            let (means, values, features) = if policy.state_dependent_noise() {
                policy.forward_with_features(&self.obs_norm, lanes)?
            } else {
                let (means, values) = policy.forward(&self.obs_norm, lanes)?;
                (means, values, Vec::new())
            };
            let width = features.len() / lanes;
            for (k, lane) in self.lanes.iter_mut().enumerate() {
                let row = k * lane_steps + t;
                let mean = &means[k * a..(k + 1) * a];
                out.log_probs[row] = if policy.state_dependent_noise() {
                    if policy.draws_noise_at(t) {
                        policy.draw_noise(&mut lane.rng, &mut self.noise[k]);
                    }
                    let z = &features[k * width..(k + 1) * width];
                    policy.sample_state_dependent(mean, z, &self.noise[k], &mut self.action)
                } else {
                    policy.sample(mean, &mut lane.rng, &mut self.action)
                };
                out.values[row] = values[k];
                out.actions[row * a..(row + 1) * a].copy_from_slice(&self.action);

                let step = lane.env.step(&self.action, &mut lane.next_obs);
                lane.episode_actions.extend_from_slice(&self.action);
                out.rewards[row] = step.reward;
                out.terminated[row] = f32::from(u8::from(step.terminated));
                out.truncated[row] = f32::from(u8::from(step.truncated && !step.terminated));
                summary.non_finite_steps += u32::from(step.non_finite);
                lane.episode_return += f64::from(step.reward);
                lane.episode_length += 1;

                let ended = step.terminated || step.truncated;
                if (step.truncated && !step.terminated) || t + 1 == lane_steps {
                    out.final_obs[row * d..(row + 1) * d].copy_from_slice(&lane.next_obs);
                }
                if ended {
                    let e = summary.episodes_finished as usize;
                    out.episode_returns[e] = lane.episode_return as f32;
                    out.episode_lengths[e] = lane.episode_length as f32;
                    summary.episodes_finished += 1;
                    lane.episode_return = 0.0;
                    lane.episode_length = 0;
                    lane.episode_actions.clear();
                    lane.episode_rng.clone_from(&lane.rng);
                    lane.env.reset(&mut lane.rng, &mut lane.obs);
                } else {
                    std::mem::swap(&mut lane.obs, &mut lane.next_obs);
                }
            }
        }
        Ok(summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use model::policy::ActorCritic;
    use protocol::snapshot::{decode_lanes, encode_lanes};
    use protocol::{EnvId, ParamLayout, RolloutLayout};

    const STEPS: usize = 600;

    fn policy(id: EnvId) -> PolicyRunner {
        let layout = ParamLayout::new(id.obs_dim(), id.act_dim(), &[64, 64]);
        let mut rng = Rng::new(99);
        let flat: Vec<f32> = (0..layout.total_len())
            .map(|_| (0.3 * rng.normal()) as f32)
            .collect();
        let model = ActorCritic::from_flat(&layout, &flat, false, &Device::Cpu).unwrap();
        PolicyRunner::new(model, id.obs_dim()).unwrap()
    }

    fn no_norm(id: EnvId) -> ObsNormalization {
        ObsNormalization {
            enabled: false,
            mean: vec![0.0; id.obs_dim()],
            var: vec![1.0; id.obs_dim()],
            eps: 1e-8,
            clip: 10.0,
        }
    }

    fn lanes(id: EnvId, seeds: &[u64]) -> Collector {
        let lanes = seeds
            .iter()
            .map(|&seed| Lane::new(envs::make(id), Rng::new(seed)))
            .collect();
        Collector::new(lanes)
    }

    fn batch(collector: &mut Collector, runner: &PolicyRunner, id: EnvId) -> (Vec<f32>, u32) {
        let layout = RolloutLayout::with_envs(id, STEPS, collector.lanes().len());
        let mut payload = vec![0.0; layout.len()];
        let summary = collector
            .collect(runner, &no_norm(id), layout.view_mut(&mut payload).unwrap())
            .unwrap();
        (payload, summary.episodes_finished)
    }

    fn bits(values: &[f32]) -> Vec<u32> {
        values.iter().map(|v| v.to_bits()).collect()
    }

    /// Invariant: a collector restored from its snapshot (encoded and decoded, in fresh envs)
    /// produces bit for bit the batches the original produces next, with one lane and with
    /// several, even when a snapshot falls mid-episode after earlier episodes ended (so nothing
    /// of an ended episode may linger in the simulator).
    #[test]
    fn restored_collector_continues_identically() {
        for (id, seeds) in [
            (EnvId::PendulumSwingup, &[5][..]),
            (EnvId::Ant, &[5][..]),
            (EnvId::Ant, &[5, 6, 7][..]),
        ] {
            let runner = policy(id);
            let mut original = lanes(id, seeds);
            let mut ended = 0;
            let mut batches = 0;
            while ended == 0 || original.lanes()[0].episode_length() == 0 {
                ended += batch(&mut original, &runner, id).1;
                batches += 1;
                assert!(batches < 10, "{id}: no episode ended in {batches} batches");
            }
            let bytes = encode_lanes(&original.snapshot());
            let snapshots = decode_lanes(&bytes).unwrap();
            assert_eq!(snapshots.len(), seeds.len());
            let mut restored =
                Collector::restore(seeds.len(), || envs::make(id), &snapshots).unwrap();
            for k in 0..2 {
                let (a, _) = batch(&mut original, &runner, id);
                let (b, _) = batch(&mut restored, &runner, id);
                assert_eq!(
                    bits(&a),
                    bits(&b),
                    "{id}: batch {k} after the restore differs"
                );
            }
            assert_eq!(original.snapshot(), restored.snapshot());
            let err = Collector::restore(seeds.len() + 1, || envs::make(id), &snapshots)
                .err()
                .unwrap();
            assert!(matches!(err, RestoreError::Lanes { .. }), "{err}");
        }
    }

    /// Invariant: each lane is its own episode stream: lane k of an E-lane batch is the batch
    /// a one-lane collector with lane k's stream collects, up to the rounding of the batched
    /// forward (identical where it rounds alike), and its rows sit at k·T/E.
    #[test]
    fn lanes_are_independent_episode_streams() {
        let id = EnvId::PendulumSwingup;
        let runner = policy(id);
        let layout = RolloutLayout::with_envs(id, STEPS, 3);
        let (many, _) = batch(&mut lanes(id, &[11, 12, 13]), &runner, id);
        let many = layout.view(&many).unwrap();
        for (k, seed) in [11, 12, 13].into_iter().enumerate() {
            let one_layout = RolloutLayout::new(id, STEPS / 3);
            let mut one = lanes(id, &[seed]);
            let mut payload = vec![0.0; one_layout.len()];
            one.collect(
                &runner,
                &no_norm(id),
                one_layout.view_mut(&mut payload).unwrap(),
            )
            .unwrap();
            let one = one_layout.view(&payload).unwrap();
            let lane = many.lane(&layout, k);
            assert_eq!(lane.obs[..5], one.obs[..5], "lane {k}: first observation");
            assert_eq!(lane.terminated, one.terminated, "lane {k}");
            for (a, b) in lane.rewards.iter().zip(one.rewards) {
                assert!(
                    (a - b).abs() <= 1e-4 * (1.0 + b.abs()),
                    "lane {k}: {a} vs {b}"
                );
            }
        }
    }

    /// Invariant: a snapshot that does not describe a reachable state of this env is refused
    /// with the reason, never continued from.
    #[test]
    fn bad_snapshots_are_refused() {
        let id = EnvId::Ant;
        let runner = policy(id);
        let mut collector = lanes(id, &[6]);
        while collector.lanes()[0].episode_length() < 20 {
            batch(&mut collector, &runner, id);
        }
        let good = collector.lanes()[0].snapshot();
        assert!(Lane::restore(envs::make(id), &good).is_ok());

        let mut tampered = good.clone();
        // Flipped to the other end of the range, so it differs even after the env's clipping.
        let applied = tampered.episode_actions[3].clamp(-1.0, 1.0);
        tampered.episode_actions[3] = if applied > 0.0 { -1.0 } else { 1.0 };
        let err = Lane::restore(envs::make(id), &tampered).err().unwrap();
        assert!(matches!(err, RestoreError::Diverged(_)), "{err}");

        let mut rng_moved = good.clone();
        rng_moved.episode_rng = rng_state(&Rng::new(7));
        let err = Lane::restore(envs::make(id), &rng_moved).err().unwrap();
        assert!(matches!(err, RestoreError::Diverged(_)), "{err}");

        let mut short = good.clone();
        short.episode_actions.pop();
        let err = Lane::restore(envs::make(id), &short).err().unwrap();
        assert!(
            matches!(err, RestoreError::Snapshot(SnapshotError::Inconsistent(_))),
            "{err}"
        );

        let err = Lane::restore(envs::make(EnvId::PendulumSwingup), &good)
            .err()
            .unwrap();
        assert!(
            matches!(err, RestoreError::Snapshot(SnapshotError::WrongEnv { .. })),
            "{err}"
        );
    }
}
