//! The rollout batch: T steps of one actor, collected with one policy version.
//!
//! An actor that steps E environments side by side (its *lanes*) sends T/E steps of each: every
//! section holds lane 0's steps, then lane 1's, and so on, so [`RolloutView::lane`] is a plain
//! sub-slice and a lane reads like the batch of a one-environment actor.
//!
//! The header travels as iceoryx2's user header, the sections as one flat `[f32]` payload
//! (flags are 0.0/1.0) so the learner reads the actor's memory without a copy. Observations and
//! rewards are raw: the learner owns the normalizer statistics (PPO.md, "Normalization across
//! actors").

use crate::error::{expect_eq, expect_finite};

/// The most steps one actor collects per iteration: its batch is one shared-memory segment of
/// T rows (the ant's row is 284 bytes, 300 MB at this limit), created when the actor starts, and
/// a larger one fails there with nothing but iceoryx2's "UnableToCreateDataSegment".
pub const MAX_STEPS_PER_ACTOR: usize = 1 << 20;
use crate::{EnvId, ProtocolError, PROTOCOL_VERSION};
use iceoryx2::prelude::ZeroCopySend;

/// What a batch is: who collected it, for which iteration and with which policy, and its
/// dimensions, checked against the run before its payload is read.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("ppo_rollout_header_v4")]
pub struct RolloutHeader {
    /// The actor's [`PROTOCOL_VERSION`].
    pub protocol_version: u32,
    /// [`crate::services::run_tag`] of the run id, so a stray publisher of another run is refused.
    pub run_tag: u64,
    /// The id of the actor that collected it, 0..N.
    pub actor_id: u32,
    /// How many times this actor id was (re)started; tells a replacement's batches apart.
    pub incarnation: u32,
    /// The policy version whose weights produced every action of the batch.
    pub policy_version: u64,
    /// The batch it is ([`crate::WeightsHeader::batch`]).
    pub batch: u64,
    /// Per-actor batch counter, so a lost or repeated batch is visible.
    pub batch_seq: u64,
    /// `EnvId as u32`.
    pub env_code: u32,
    /// Observation length of the environment.
    pub obs_dim: u32,
    /// Action length of the environment.
    pub act_dim: u32,
    /// T, the number of steps in the batch.
    pub steps: u32,
    /// E, the environments (lanes) the steps come from, T/E each.
    pub envs: u32,
    /// Episodes that ended inside this batch; their raw returns and lengths are in the payload.
    pub episodes_finished: u32,
    /// Steps whose simulator state went non-finite (ended as terminated) in this batch.
    pub non_finite_steps: u32,
    /// Seconds the actor spent stepping (simulator + policy) for this batch.
    pub collect_seconds: f32,
    /// The actor's process id, for the logs and metrics.
    pub pid: u32,
    /// The actor's iceoryx2 node id: the learner only takes batches from the admitted process of
    /// each actor id (a duplicate started by mistake is ignored). Unlike the pid, unique across
    /// PID namespaces (containers).
    pub node_id: u128,
}

impl RolloutHeader {
    /// Check every field against what the learner expects for this iteration.
    pub fn validate(
        &self,
        run_tag: u64,
        env: EnvId,
        layout: &RolloutLayout,
        (batch, policy_version): (u64, u64),
    ) -> Result<(), ProtocolError> {
        let steps = layout.steps;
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
        if self.env_code != env as u32 {
            return Err(ProtocolError::Env {
                expected: env,
                got: self.env_code,
            });
        }
        expect_eq("obs_dim", env.obs_dim() as u64, self.obs_dim as u64)?;
        expect_eq("act_dim", env.act_dim() as u64, self.act_dim as u64)?;
        expect_eq("steps", steps as u64, self.steps as u64)?;
        expect_eq("envs", layout.envs as u64, self.envs as u64)?;
        if self.episodes_finished > self.steps {
            return Err(ProtocolError::Invalid {
                field: "episodes_finished",
                detail: format!(
                    "{} exceeds the {} steps of the batch",
                    self.episodes_finished, self.steps
                ),
            });
        }
        if self.batch != batch {
            return Err(ProtocolError::Invalid {
                field: "batch",
                detail: format!("batch {} where batch {batch} is due", self.batch),
            });
        }
        if self.policy_version != policy_version {
            return Err(ProtocolError::PolicyVersion {
                expected: policy_version,
                got: self.policy_version,
            });
        }
        Ok(())
    }
}

/// Where each section of the payload lies, for given dimensions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RolloutLayout {
    /// Observation length: the width of `obs` and `final_obs`.
    pub obs_dim: usize,
    /// Action length: the width of `actions`.
    pub act_dim: usize,
    /// T: all the steps of the batch, over every lane.
    pub steps: usize,
    /// E: lanes (environments) of T/E steps each; E divides T.
    pub envs: usize,
}

/// Read-only sections of a rollout payload.
#[derive(Debug, Clone, Copy)]
pub struct RolloutView<'a> {
    /// `[T, obs_dim]` raw observations s_t.
    pub obs: &'a [f32],
    /// `[T, act_dim]` the sampled actions (before the environment clips them).
    pub actions: &'a [f32],
    /// `[T]` log π_old(a_t | s_t).
    pub log_probs: &'a [f32],
    /// `[T]` raw rewards.
    pub rewards: &'a [f32],
    /// `[T]` 1.0 where the episode ended inside the MDP at t (no bootstrap).
    pub terminated: &'a [f32],
    /// `[T]` 1.0 where the time limit cut the episode at t (bootstrap from `final_obs`).
    pub truncated: &'a [f32],
    /// `[T]` V_old(s_t) as the actor computed it.
    pub values: &'a [f32],
    /// `[T, obs_dim]` the raw observation after step t; meaningful where `truncated` is set and
    /// at the last step (the bootstrap state of the unfinished episode), zero elsewhere.
    pub final_obs: &'a [f32],
    /// `[T]` raw returns of the episodes that ended in this batch (the first
    /// `episodes_finished` entries are meaningful).
    pub episode_returns: &'a [f32],
    /// `[T]` their lengths in steps.
    pub episode_lengths: &'a [f32],
}

/// Writable sections of a rollout payload; same meaning as [`RolloutView`].
#[derive(Debug)]
pub struct RolloutViewMut<'a> {
    /// See [`RolloutView::obs`].
    pub obs: &'a mut [f32],
    /// See [`RolloutView::actions`].
    pub actions: &'a mut [f32],
    /// See [`RolloutView::log_probs`].
    pub log_probs: &'a mut [f32],
    /// See [`RolloutView::rewards`].
    pub rewards: &'a mut [f32],
    /// See [`RolloutView::terminated`].
    pub terminated: &'a mut [f32],
    /// See [`RolloutView::truncated`].
    pub truncated: &'a mut [f32],
    /// See [`RolloutView::values`].
    pub values: &'a mut [f32],
    /// See [`RolloutView::final_obs`].
    pub final_obs: &'a mut [f32],
    /// See [`RolloutView::episode_returns`].
    pub episode_returns: &'a mut [f32],
    /// See [`RolloutView::episode_lengths`].
    pub episode_lengths: &'a mut [f32],
}

impl RolloutLayout {
    /// A batch of `steps` from one environment.
    pub fn new(env: EnvId, steps: usize) -> Self {
        Self::with_envs(env, steps, 1)
    }

    /// A batch of `steps` over `envs` lanes (`envs` divides `steps`; at least 1).
    pub fn with_envs(env: EnvId, steps: usize, envs: usize) -> Self {
        Self {
            obs_dim: env.obs_dim(),
            act_dim: env.act_dim(),
            steps,
            envs: envs.max(1),
        }
    }

    /// Steps of each lane, T/E.
    pub fn lane_steps(&self) -> usize {
        self.steps / self.envs
    }

    fn section_lens(&self) -> [usize; 10] {
        let t = self.steps;
        [
            t * self.obs_dim,
            t * self.act_dim,
            t,
            t,
            t,
            t,
            t,
            t * self.obs_dim,
            t,
            t,
        ]
    }

    /// Total payload length in floats.
    pub fn len(&self) -> usize {
        self.section_lens().iter().sum()
    }

    /// Whether the payload holds no float (a batch of no steps).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn check_len(&self, got: usize) -> Result<(), ProtocolError> {
        if got == self.len() {
            Ok(())
        } else {
            Err(ProtocolError::PayloadLength {
                expected: self.len(),
                got,
            })
        }
    }

    /// Split a received payload into its sections; it must be [`Self::len`] long.
    pub fn view<'a>(&self, payload: &'a [f32]) -> Result<RolloutView<'a>, ProtocolError> {
        self.check_len(payload.len())?;
        let lens = self.section_lens();
        let mut rest = payload;
        let mut take = |len: usize| {
            let (head, tail) = rest.split_at(len);
            rest = tail;
            head
        };
        Ok(RolloutView {
            obs: take(lens[0]),
            actions: take(lens[1]),
            log_probs: take(lens[2]),
            rewards: take(lens[3]),
            terminated: take(lens[4]),
            truncated: take(lens[5]),
            values: take(lens[6]),
            final_obs: take(lens[7]),
            episode_returns: take(lens[8]),
            episode_lengths: take(lens[9]),
        })
    }

    /// Split a loaned payload into its sections to write; it must be [`Self::len`] long.
    pub fn view_mut<'a>(
        &self,
        payload: &'a mut [f32],
    ) -> Result<RolloutViewMut<'a>, ProtocolError> {
        self.check_len(payload.len())?;
        let lens = self.section_lens();
        let mut rest = payload;
        let mut take = |len: usize| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(len);
            rest = tail;
            head
        };
        Ok(RolloutViewMut {
            obs: take(lens[0]),
            actions: take(lens[1]),
            log_probs: take(lens[2]),
            rewards: take(lens[3]),
            terminated: take(lens[4]),
            truncated: take(lens[5]),
            values: take(lens[6]),
            final_obs: take(lens[7]),
            episode_returns: take(lens[8]),
            episode_lengths: take(lens[9]),
        })
    }
}

impl<'a> RolloutView<'a> {
    /// Lane `k`'s T/E steps, as the batch of a one-environment actor (its episode sections are
    /// empty: finished episodes are listed once, for the whole batch).
    pub fn lane(&self, layout: &RolloutLayout, k: usize) -> RolloutView<'a> {
        let t = layout.lane_steps();
        let (d, a) = (layout.obs_dim, layout.act_dim);
        let rows = |section: &'a [f32], width: usize| &section[k * t * width..(k + 1) * t * width];
        RolloutView {
            obs: rows(self.obs, d),
            actions: rows(self.actions, a),
            log_probs: rows(self.log_probs, 1),
            rewards: rows(self.rewards, 1),
            terminated: rows(self.terminated, 1),
            truncated: rows(self.truncated, 1),
            values: rows(self.values, 1),
            final_obs: rows(self.final_obs, d),
            episode_returns: &[],
            episode_lengths: &[],
        }
    }

    /// Reject non-finite numbers and flags that are not 0/1, in the parts the learner reads.
    pub fn validate(
        &self,
        layout: &RolloutLayout,
        episodes_finished: usize,
    ) -> Result<(), ProtocolError> {
        expect_finite("obs", self.obs)?;
        expect_finite("actions", self.actions)?;
        expect_finite("log_probs", self.log_probs)?;
        expect_finite("rewards", self.rewards)?;
        expect_finite("values", self.values)?;
        for (name, flags) in [
            ("terminated", self.terminated),
            ("truncated", self.truncated),
        ] {
            if let Some(index) = flags.iter().position(|f| *f != 0.0 && *f != 1.0) {
                return Err(ProtocolError::Invalid {
                    field: name,
                    detail: format!("flag at step {index} is {}, not 0 or 1", flags[index]),
                });
            }
        }
        let d = layout.obs_dim;
        let lane_steps = layout.lane_steps();
        for t in 0..layout.steps {
            let needs_bootstrap = self.truncated[t] == 1.0 || (t + 1) % lane_steps == 0;
            if needs_bootstrap {
                expect_finite("final_obs", &self.final_obs[t * d..(t + 1) * d]).map_err(|_| {
                    ProtocolError::NonFinite {
                        section: "final_obs",
                        index: t,
                    }
                })?;
            }
        }
        expect_finite(
            "episode_returns",
            &self.episode_returns[..episodes_finished],
        )?;
        expect_finite(
            "episode_lengths",
            &self.episode_lengths[..episodes_finished],
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> RolloutHeader {
        RolloutHeader {
            protocol_version: PROTOCOL_VERSION,
            run_tag: 42,
            actor_id: 1,
            incarnation: 0,
            policy_version: 3,
            batch: 3,
            batch_seq: 3,
            env_code: EnvId::PendulumSwingup as u32,
            obs_dim: 5,
            act_dim: 1,
            steps: 8,
            envs: 1,
            episodes_finished: 0,
            non_finite_steps: 0,
            collect_seconds: 0.1,
            pid: 77,
            node_id: 99,
        }
    }

    /// Invariant: what is written through `view_mut` reads back through `view`, section by section.
    #[test]
    fn payload_round_trips() {
        let layout = RolloutLayout::new(EnvId::PendulumSwingup, 8);
        let mut payload = vec![0.0f32; layout.len()];
        {
            let v = layout.view_mut(&mut payload).unwrap();
            v.obs
                .iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = i as f32);
            v.rewards[7] = 2.5;
            v.truncated[7] = 1.0;
            v.final_obs[35..40].copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0]);
            v.episode_returns[0] = -3.0;
        }
        let v = layout.view(&payload).unwrap();
        assert_eq!(v.obs.len(), 40);
        assert_eq!(v.obs[39], 39.0);
        assert_eq!(v.rewards[7], 2.5);
        assert_eq!(v.truncated[7], 1.0);
        assert_eq!(&v.final_obs[35..40], &[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(v.episode_returns[0], -3.0);
        v.validate(&layout, 1).unwrap();
    }

    /// Invariant: lane k of an E-lane batch is its k-th block of T/E rows in every section, and
    /// each lane's last step must carry a finite bootstrap observation.
    #[test]
    fn lanes_are_blocks_of_rows() {
        let layout = RolloutLayout::with_envs(EnvId::PendulumSwingup, 8, 2);
        assert_eq!(layout.lane_steps(), 4);
        let mut payload = vec![0.0f32; layout.len()];
        {
            let v = layout.view_mut(&mut payload).unwrap();
            v.obs
                .iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = i as f32);
            v.rewards
                .iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = i as f32);
        }
        let v = layout.view(&payload).unwrap();
        let lane = v.lane(&layout, 1);
        assert_eq!(lane.rewards, &[4.0, 5.0, 6.0, 7.0]);
        assert_eq!(lane.obs.len(), 20);
        assert_eq!(lane.obs[0], 20.0);
        assert!(lane.episode_returns.is_empty());
        v.validate(&layout, 0).unwrap();
        let mut poisoned = payload.clone();
        layout.view_mut(&mut poisoned).unwrap().final_obs[3 * 5] = f32::NAN;
        let err = layout
            .view(&poisoned)
            .unwrap()
            .validate(&layout, 0)
            .unwrap_err();
        assert_eq!(
            err,
            ProtocolError::NonFinite {
                section: "final_obs",
                index: 3
            }
        );
    }

    /// Invariant: a header matching the run passes; each mismatched field is named in the error.
    #[test]
    fn header_mismatches_are_named() {
        let ok = header();
        let l8 = RolloutLayout::new(EnvId::PendulumSwingup, 8);
        let l8 = &l8;
        ok.validate(42, EnvId::PendulumSwingup, l8, (3, 3)).unwrap();
        let mut h = ok;
        h.protocol_version = 99;
        assert_eq!(
            h.validate(42, EnvId::PendulumSwingup, l8, (3, 3)),
            Err(ProtocolError::Version {
                expected: PROTOCOL_VERSION,
                got: 99
            })
        );
        let mut h = ok;
        h.obs_dim = 28;
        let err = h
            .validate(42, EnvId::PendulumSwingup, l8, (3, 3))
            .unwrap_err();
        assert_eq!(
            err,
            ProtocolError::Dimension {
                field: "obs_dim",
                expected: 5,
                got: 28
            }
        );
        assert!(err.to_string().contains("obs_dim"));
        let mut h = ok;
        h.batch = 4;
        assert!(matches!(
            h.validate(42, EnvId::PendulumSwingup, l8, (3, 3)),
            Err(ProtocolError::Invalid { field: "batch", .. })
        ));
        // Batch 4 collected with version 3: what policy lag 1 expects.
        h.validate(42, EnvId::PendulumSwingup, l8, (4, 3)).unwrap();
        let mut h = ok;
        h.policy_version = 2;
        assert_eq!(
            h.validate(42, EnvId::PendulumSwingup, l8, (3, 3)),
            Err(ProtocolError::PolicyVersion {
                expected: 3,
                got: 2
            })
        );
        assert!(matches!(
            ok.validate(7, EnvId::PendulumSwingup, l8, (3, 3)),
            Err(ProtocolError::Run { .. })
        ));
        assert!(matches!(
            ok.validate(42, EnvId::Ant, l8, (3, 3)),
            Err(ProtocolError::Env { .. })
        ));
        assert!(matches!(
            ok.validate(
                42,
                EnvId::PendulumSwingup,
                &RolloutLayout::new(EnvId::PendulumSwingup, 16),
                (3, 3)
            ),
            Err(ProtocolError::Dimension { field: "steps", .. })
        ));
        let four_lanes = RolloutLayout::with_envs(EnvId::PendulumSwingup, 8, 4);
        assert!(matches!(
            ok.validate(42, EnvId::PendulumSwingup, &four_lanes, (3, 3)),
            Err(ProtocolError::Dimension { field: "envs", .. })
        ));
    }

    /// Invariant: a wrong payload length, a NaN, or a flag that is not 0/1 is rejected.
    #[test]
    fn bad_payloads_are_rejected() {
        let layout = RolloutLayout::new(EnvId::PendulumSwingup, 8);
        assert_eq!(
            layout.view(&[0.0; 3]).unwrap_err(),
            ProtocolError::PayloadLength {
                expected: layout.len(),
                got: 3
            }
        );
        let mut payload = vec![0.0f32; layout.len()];
        layout.view_mut(&mut payload).unwrap().rewards[2] = f32::NAN;
        let err = layout
            .view(&payload)
            .unwrap()
            .validate(&layout, 0)
            .unwrap_err();
        assert_eq!(
            err,
            ProtocolError::NonFinite {
                section: "rewards",
                index: 2
            }
        );

        let mut payload = vec![0.0f32; layout.len()];
        layout.view_mut(&mut payload).unwrap().terminated[1] = 0.5;
        let err = layout
            .view(&payload)
            .unwrap()
            .validate(&layout, 0)
            .unwrap_err();
        assert!(matches!(
            err,
            ProtocolError::Invalid {
                field: "terminated",
                ..
            }
        ));

        let mut payload = vec![0.0f32; layout.len()];
        layout.view_mut(&mut payload).unwrap().final_obs[7 * 5] = f32::INFINITY;
        let err = layout
            .view(&payload)
            .unwrap()
            .validate(&layout, 0)
            .unwrap_err();
        assert_eq!(
            err,
            ProtocolError::NonFinite {
                section: "final_obs",
                index: 7
            }
        );
    }
}
