//! The checks across settings and the values derived from them, computed once by
//! [`Config::validate`]: T from `steps_per_actor` or `samples_per_iteration`, M from
//! `minibatch_size` or `num_minibatches`, the initial log-std from `init_action_variance` or
//! `init_log_std`, and the number of iterations; that TRPO runs on the fused update, which
//! takes at most two threads, and gSDE with the clip and CPI objectives.

use super::rules::require;
use super::{Config, ConfigError, Derived, Objective, PpoConfig, UpdateBackend};

impl Config {
    /// Computes the derived values; the fields are already checked one by one.
    pub(super) fn derive(&self) -> Result<Derived, ConfigError> {
        let actors = self.system.actors;
        let steps_per_actor = self.ppo.resolve_steps_per_actor(actors)?;
        let batch_size =
            steps_per_actor
                .checked_mul(actors)
                .ok_or_else(|| ConfigError::OutOfRange {
                    field: "ppo.steps_per_actor",
                    value: steps_per_actor.to_string(),
                    allowed: format!(
                        "small enough that N·T fits in memory with system.actors = {actors}"
                    ),
                })?;
        let envs = self.system.envs_per_actor;
        require(
            steps_per_actor.is_multiple_of(envs),
            "system.envs_per_actor",
            envs,
            format!("a divisor of T = ppo.steps_per_actor = {steps_per_actor}, so every environment runs the same T/E steps"),
        )?;
        let remote = self.system.remote_actors;
        require(
            remote <= actors,
            "system.remote_actors",
            remote,
            format!("at most system.actors = {actors}: remote actors take the last R of the N ids"),
        )?;
        require(
            remote == 0 || self.system.listen.is_some(),
            "system.remote_actors",
            remote,
            "0 unless system.listen names an endpoint for the remote actors to connect to",
        )?;
        require(
            self.system.listen.is_none() || self.system.key_file.is_some(),
            "system.listen",
            self.system.listen.clone().unwrap_or_default(),
            "given only with system.key_file (--key-file): remote actors authenticate with the run's key",
        )?;
        let (minibatch_size, num_minibatches) = self.ppo.resolve_minibatches(batch_size)?;
        require(
            self.ppo.objective != Objective::Trpo || self.system.update_backend != UpdateBackend::Candle,
            "system.update_backend",
            "candle",
            "fused when ppo.objective = trpo: TRPO's Fisher-vector products are written for the fused update only (candle's autograd has no forward mode)",
        )?;
        require(
            !self.ppo.state_dependent_noise
                || matches!(self.ppo.objective, Objective::Clip | Objective::Cpi),
            "ppo.state_dependent_noise",
            true,
            "false unless ppo.objective is clip or cpi: the KL penalty's and TRPO's closed-form KL are written for a state-independent std",
        )?;
        let threads = self.system.learner_threads;
        require(
            threads <= 2 || self.system.update_backend == UpdateBackend::Candle,
            "system.learner_threads",
            threads,
            "0, 1 or 2 with system.update_backend = fused: its update is the two networks side by side, a third thread would have nothing to do (candle's pool takes up to 64)",
        )?;
        Ok(Derived {
            steps_per_actor,
            batch_size,
            minibatch_size,
            num_minibatches,
            init_log_std: self.ppo.resolve_init_log_std()?,
            iterations: self.run.total_steps.div_ceil(batch_size as u64),
        })
    }
}

impl PpoConfig {
    /// T, from `steps_per_actor` or from `samples_per_iteration` shared among `actors`.
    fn resolve_steps_per_actor(&self, actors: usize) -> Result<usize, ConfigError> {
        match (self.steps_per_actor, self.samples_per_iteration) {
            (Some(t), None) => Ok(t),
            (None, Some(samples)) => {
                require(
                    samples.is_multiple_of(actors),
                    "ppo.samples_per_iteration",
                    samples,
                    format!(
                        "a multiple of system.actors = {actors}, so every actor runs the same T"
                    ),
                )?;
                let t = samples / actors;
                require(
                    t <= protocol::MAX_STEPS_PER_ACTOR,
                    "ppo.samples_per_iteration",
                    samples,
                    format!(
                        "<= {} × system.actors, the most steps one actor's batch holds",
                        protocol::MAX_STEPS_PER_ACTOR
                    ),
                )?;
                Ok(t)
            }
            (Some(t), Some(samples)) if t.checked_mul(actors) == Some(samples) => Ok(t),
            (Some(t), Some(samples)) => Err(ConfigError::Disagree {
                field: "ppo.samples_per_iteration",
                value: samples.to_string(),
                other: format!("ppo.steps_per_actor × system.actors = {t} × {actors}"),
            }),
            (None, None) => Err(ConfigError::Missing {
                first: "ppo.steps_per_actor",
                second: "ppo.samples_per_iteration",
            }),
        }
    }

    /// (M, N·T / M), from `minibatch_size` or from `num_minibatches`; either must divide N·T.
    fn resolve_minibatches(&self, batch_size: usize) -> Result<(usize, usize), ConfigError> {
        let divides_batch = |field, value: usize| {
            require(
                value <= batch_size && batch_size.is_multiple_of(value),
                field,
                value,
                format!("a divisor of the batch size N·T = {batch_size}, so that every minibatch is full"),
            )
        };
        match (self.minibatch_size, self.num_minibatches) {
            (Some(m), None) => {
                divides_batch("ppo.minibatch_size", m)?;
                Ok((m, batch_size / m))
            }
            (None, Some(count)) => {
                divides_batch("ppo.num_minibatches", count)?;
                Ok((batch_size / count, count))
            }
            (Some(_), Some(_)) => Err(ConfigError::Conflict {
                first: "ppo.minibatch_size",
                second: "ppo.num_minibatches",
            }),
            (None, None) => Err(ConfigError::Missing {
                first: "ppo.minibatch_size",
                second: "ppo.num_minibatches",
            }),
        }
    }

    /// The initial log-std; from a variance σ, log √σ = ln(σ) / 2.
    fn resolve_init_log_std(&self) -> Result<f64, ConfigError> {
        match (self.init_action_variance, self.init_log_std) {
            (Some(variance), None) => Ok(0.5 * variance.ln()),
            (None, Some(log_std)) => Ok(log_std),
            (Some(_), Some(_)) => Err(ConfigError::Conflict {
                first: "ppo.init_action_variance",
                second: "ppo.init_log_std",
            }),
            (None, None) => Err(ConfigError::Missing {
                first: "ppo.init_action_variance",
                second: "ppo.init_log_std",
            }),
        }
    }
}
