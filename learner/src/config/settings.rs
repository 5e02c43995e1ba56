//! Every setting, once: its config field and doc line, its type and how it is given, its flag's
//! help, its aliases, its range check and its names in the PPO paper, SB3 and CleanRL (the
//! columns of `learner names`). [`super::macros`] says what an entry turns into.
//!
//! The order is the TOML file's, the names table's and the order in which the checks run, so the
//! first field out of range is the one reported.

use std::path::PathBuf;

use protocol::{
    Activation, EnvId, RunNames, MAX_ACTORS, MAX_HIDDEN_LAYERS, MAX_STEPS_PER_ACTOR, MAX_TIMEOUT_S,
};

use super::macros::settings;
use super::rules::{at_least, at_most, between, non_negative, positive, rule};
use super::{
    AdvantageKind, AdvantageNormScope, AdvantageStd, LogFormat, LogStdMode, Objective, Progress,
    UpdateBackend, ValueClipStyle, ValueLoss, TOML_INT_MAX,
};

/// A flag's count of environment steps: a whole number from 1, so that 0 and negative counts get
/// a message saying so rather than the integer parser's.
fn step_count(text: &str) -> Result<u64, String> {
    match text.parse::<i128>() {
        Ok(steps) if (1..=i128::from(TOML_INT_MAX)).contains(&steps) => Ok(steps as u64),
        _ => Err(format!(
            "must be a whole number of env steps from 1 to {TOML_INT_MAX}"
        )),
    }
}

/// `--sde-sample-freq`: a step count, with SB3's spelling of "once per rollout" (−1) pointed at
/// ours (0) rather than refused as a number out of range.
fn sde_sample_freq(text: &str) -> Result<u32, String> {
    match text.parse::<i64>() {
        Ok(-1) => Err("SB3's -1 (one noise matrix per rollout) is 0 here".into()),
        Ok(steps) if (0..=i64::from(u32::MAX)).contains(&steps) => Ok(steps as u32),
        _ => Err(format!(
            "must be a whole number of steps from 0 (one noise matrix per batch) to {}",
            u32::MAX
        )),
    }
}

/// The widest hidden layer: a 4096-wide layer's weights are 64 MB of f32, and the learner keeps
/// four copies (parameters, gradient, two Adam moments); wider ones run out of memory before the
/// first iteration (an abort, not an error).
const MAX_HIDDEN_WIDTH: usize = 4096;

/// Whether the hidden layers fit the weights header and memory: 1 to MAX_HIDDEN_LAYERS widths,
/// each 1 to MAX_HIDDEN_WIDTH.
fn usable_hidden_sizes(sizes: &[usize]) -> bool {
    (1..=MAX_HIDDEN_LAYERS).contains(&sizes.len())
        && sizes
            .iter()
            .all(|&width| (1..=MAX_HIDDEN_WIDTH).contains(&width))
}

/// The most threads the learner's update may ask for: a candle pool of a hundred thousand
/// aborted the learner (thread creation fails inside rayon, a panic that cannot unwind), and
/// 64-wide layers have no use for more than a few.
const MAX_LEARNER_THREADS: usize = 64;

/// The largest |initial log-std|: e^10 ≈ 22026 is already far beyond any action range, and an
/// e^100 std overflows f32, so every action would be non-finite.
const MAX_ABS_INIT_LOG_STD: f64 = 10.0;

/// A backoff in seconds: finite, 0 (none) to [`MAX_BACKOFF_S`] (the cap every wait stops at).
fn backoff_s() -> super::rules::Rule<f64> {
    rule(
        |&seconds: &f64| (0.0..=MAX_BACKOFF_S).contains(&seconds),
        format!(">= 0 and <= {MAX_BACKOFF_S} seconds"),
    )
}

/// The longest backoff before a replacement, the cap of its doubling.
const MAX_BACKOFF_S: f64 = 60.0;

/// A timeout in seconds: finite, above 0 and at most [`MAX_TIMEOUT_S`].
fn timeout_s() -> super::rules::Rule<f64> {
    rule(
        |&seconds: &f64| seconds > 0.0 && seconds <= MAX_TIMEOUT_S,
        format!("> 0 and <= {MAX_TIMEOUT_S:e} seconds"),
    )
}

settings! {
    /// What a run trains on, for how long, and where it is kept (the `[run]` table).
    [run] RunConfig;
    /// The `[run]` values of one layer above the preset (a TOML file or the command line), one per
    /// [`RunConfig`] field; `None` keeps the value below.
    RunOverrides {
        /// The environment every actor simulates.
        env: EnvId, value {
            flag: "Environment to train on." [value_parser = EnvId::value_parser()],
            aliases: ["env_id"],
            names: "—", "env", "env_id", "environment to train on: pendulum-swingup, ant, half-cheetah, hopper or walker2d",
        }
        /// Seed of the run; every random choice in it derives from this, so a run can be repeated.
        seed: u64, value {
            flag: "Seed every random choice of the run derives from.",
            check: rule(|&seed| seed <= TOML_INT_MAX, format!("<= {TOML_INT_MAX}, the largest TOML integer")),
            names: "—", "seed", "seed", "seed every random choice of the run derives from",
        }
        /// Budget of environment steps over all actors; training stops at the first iteration that reaches it.
        total_steps: u64, value {
            flag: "Budget of environment steps over all actors.",
            aliases: ["total_timesteps"],
            check: between(1, TOML_INT_MAX),
            names: "—", "total_timesteps", "total_timesteps", "budget of env steps over all actors",
        }
        /// Name of the run, also the prefix of its shared-memory services; none lets the caller generate one.
        run_id: String, optional {
            flag: "Name of the run and prefix of its services [default: generated].",
            check: rule(|run_id: &String| RunNames::new(run_id).is_ok(), format!("1 to {} characters of letters, digits, '-' or '_'", protocol::services::MAX_RUN_ID_LEN)),
            names: "—", "—", "run_name", "name of the run and prefix of its services; generated when not given",
        }
        /// Directory for the run's config, logs and checkpoints; none lets the caller derive it from the run id.
        run_dir: PathBuf, optional {
            flag: "Directory of the run's config, logs and checkpoints [default: derived from the run id].",
            check: rule(|dir: &PathBuf| !dir.as_os_str().is_empty(), "a non-empty path"),
            names: "—", "—", "—", "directory of the run's config, logs and checkpoints",
        }
    }

    /// The PPO hyperparameters (the `[ppo]` table); the PPO paper's symbols in the doc lines.
    [ppo] PpoConfig;
    /// The `[ppo]` values of one layer above the preset (a TOML file or the command line), one per
    /// [`PpoConfig`] field; `None` keeps the value below, and a limit switched off is `Some(None)`.
    PpoOverrides {
        /// T: environment steps each actor runs per iteration. Given either this or `samples_per_iteration`.
        steps_per_actor: usize, either(samples_per_iteration) {
            flag: "T: env steps per actor per iteration (instead of --samples-per-iteration).",
            aliases: ["n_steps", "num_steps"],
            check: between(1, MAX_STEPS_PER_ACTOR),
            names: "T", "n_steps", "num_steps", "env steps per actor per iteration (or give samples_per_iteration)",
        }
        /// N·T: samples one iteration trains on, the study's "N = 2048"; T is this divided by the actors.
        samples_per_iteration: usize, either(steps_per_actor) {
            flag: "N·T: samples per iteration over all actors, the study's N; T = this / actors.",
            check: at_least(1),
            names: "N·T (the study's N)", "n_steps × n_envs", "batch_size", "samples per iteration over all actors; T = this / actors",
        }
        /// K: passes over an iteration's samples.
        epochs: usize, value {
            flag: "K: passes over each iteration's samples.",
            aliases: ["n_epochs", "update_epochs"],
            // The stop signal is checked between iterations: an update of more epochs than this
            // would keep a stopping learner busy for hours.
            check: between(1, 1000),
            names: "K", "n_epochs", "update_epochs", "passes over each iteration's samples",
        }
        /// M: samples per gradient step. Given either this or `num_minibatches`.
        minibatch_size: usize, either(num_minibatches) {
            flag: "M: samples per gradient step (SB3's --batch-size; instead of --num-minibatches).",
            aliases: ["batch_size"],
            check: at_least(1),
            names: "M", "batch_size (!)", "minibatch_size", "samples per gradient step (or give num_minibatches)",
        }
        /// Gradient steps per epoch, CleanRL's way of giving M (= N·T / this).
        num_minibatches: usize, either(minibatch_size) {
            flag: "Gradient steps per epoch (CleanRL); M = N·T / this.",
            check: at_least(1),
            names: "—", "—", "num_minibatches", "gradient steps per epoch; M = N·T / this",
        }
        /// Adam step size, the same for the policy and the value network.
        learning_rate: f64, value {
            flag: "Adam step size of both networks.",
            aliases: ["lr"],
            check: positive(),
            names: "Adam stepsize", "learning_rate", "learning_rate", "Adam step size of both networks",
        }
        /// Decay the learning rate linearly to 0 over the run (the paper's α on Atari).
        anneal_lr: bool, switch {
            flag: "Decay the learning rate linearly to 0 over the run.",
            names: "α (Atari)", "— (schedule)", "anneal_lr", "decay the learning rate linearly to 0 over the run",
        }
        /// γ: discount of future rewards.
        gamma: f64, value {
            flag: "γ: discount.",
            check: rule(|&gamma| gamma > 0.0 && gamma <= 1.0, "in (0, 1]"),
            names: "γ", "gamma", "gamma", "discount",
        }
        /// λ: GAE's trade-off between bias (0, one-step TD) and variance (1, Monte Carlo).
        gae_lambda: f64, value {
            flag: "λ: GAE's bias/variance trade-off.",
            check: rule(|lambda| (0.0..=1.0).contains(lambda), "in [0, 1]"),
            names: "λ", "gae_lambda", "gae_lambda", "GAE's bias/variance trade-off",
        }
        /// How Â_t is estimated.
        advantage: AdvantageKind, value {
            flag: "Advantage estimator." [value_enum],
            names: "Â_t", "— (GAE)", "— (GAE)", "advantage estimator: gae or rewards-to-go (the study's)",
        }
        /// Which surrogate the policy maximizes.
        objective: Objective, value {
            flag: "Surrogate objective." [value_enum],
            names: "L^CLIP, L^CPI, L^KLPEN", "— (clip)", "— (clip)", "surrogate objective: clip, cpi, kl-penalty (adaptive β), kl-penalty-fixed or trpo (the TRPO step on L^CPI)",
        }
        /// ε: the probability ratio is clipped to [1 - ε, 1 + ε] in L^CLIP.
        clip: f64, value {
            flag: "ε: clip range of the probability ratio.",
            aliases: ["clip_range", "clip_coef"],
            check: rule(
                |&clip| clip > 0.0 && clip < 1.0,
                "in (0, 1), so that the ratio's lower bound 1 - clip stays positive",
            ),
            names: "ε", "clip_range", "clip_coef", "clip range of the probability ratio",
        }
        /// Decay ε linearly to 0 over the run, as SB3's `lin_` schedules do: each update uses
        /// ε·(1 − steps collected so far / total_steps), counted after its batch is collected.
        anneal_clip: bool, switch {
            flag: "Decay the clip range linearly to 0 over the run (SB3's lin_ schedule).",
            names: "—", "clip_range = lin_ε", "—", "decay the clip range linearly to 0 over the run (counted after each batch, as SB3)",
        }
        /// d_targ: the KL that L^KLPEN's β is adapted towards.
        kl_target: f64, value {
            flag: "d_targ: the KL the penalty's β adapts towards (kl-penalty).",
            check: positive(),
            names: "d_targ", "—", "—", "KL the penalty's β adapts towards (kl-penalty only)",
        }
        /// β₀: L^KLPEN's initial penalty coefficient, and its β throughout with kl-penalty-fixed.
        kl_beta_init: f64, value {
            flag: "β₀: initial KL penalty coefficient (kl-penalty), or the fixed β (kl-penalty-fixed).",
            // NOTE: β only ever doubles or halves, so starting at 0 would switch the penalty off for good.
            check: positive(),
            names: "β", "—", "—", "initial KL penalty coefficient (kl-penalty), the fixed β (kl-penalty-fixed)",
        }
        /// δ: TRPO's trust region, the mean KL(π_old ‖ π_θ) the quadratic model allows a step.
        max_kl: f64, value {
            flag: "δ: TRPO's trust region, the mean KL of a policy step (trpo).",
            check: positive(),
            names: "δ (TRPO)", "target_kl (sb3-contrib TRPO)", "—", "TRPO's trust region: mean KL of a policy step (trpo only; Baselines trpo_mpi max_kl)",
        }
        /// Conjugate-gradient iterations of TRPO's solve of F·s = g.
        cg_iterations: usize, value {
            flag: "Conjugate-gradient iterations of the TRPO step (trpo).",
            aliases: ["cg_iters", "cg_max_steps"],
            check: at_least(1),
            names: "—", "cg_max_steps (sb3-contrib TRPO)", "—", "conjugate-gradient iterations of the TRPO step (trpo only; Baselines cg_iters)",
        }
        /// Added to the Fisher-vector product, F·v + damping·v, so the solve stays well posed.
        cg_damping: f64, value {
            flag: "Damping added to TRPO's Fisher-vector product (trpo).",
            check: non_negative(),
            names: "—", "cg_damping (sb3-contrib TRPO)", "—", "damping added to the Fisher-vector product (trpo only; Baselines cg_damping)",
        }
        /// Trial steps of TRPO's backtracking line search before it keeps θ_old.
        line_search_steps: usize, value {
            flag: "Trial steps of TRPO's line search (trpo).",
            aliases: ["line_search_max_iter"],
            check: at_least(1),
            names: "—", "line_search_max_iter (sb3-contrib TRPO)", "—", "trial steps of the TRPO line search before keeping θ_old (trpo only; Baselines 10)",
        }
        /// Each trial step of the line search is this times the one before.
        line_search_shrink: f64, value {
            flag: "Factor between TRPO's trial steps (trpo).",
            aliases: ["line_search_shrinking_factor"],
            check: rule(|&shrink| shrink > 0.0 && shrink < 1.0, "in (0, 1)"),
            names: "—", "line_search_shrinking_factor (sb3-contrib TRPO)", "—", "factor between the TRPO line search's trial steps (trpo only; Baselines 0.5)",
        }
        /// The least share of the linearly expected improvement gᵀ·step a trial step must achieve.
        line_search_accept_ratio: f64, value {
            flag: "Least share of the expected improvement a TRPO step must achieve; 0 = any improvement (trpo).",
            check: rule(|ratio| (0.0..1.0).contains(ratio), "in [0, 1)"),
            names: "—", "— (0)", "—", "least share of the expected improvement a TRPO step must achieve (trpo only; Baselines 0, modular_rl accept_ratio 0.1)",
        }
        /// Loss of V against the return targets.
        value_loss: ValueLoss, value {
            flag: "Value loss." [value_enum],
            names: "L^VF", "— (MSE)", "— (0.5·MSE)", "value loss: huber (the study's) or mse",
        }
        /// δ: where the Huber loss turns from quadratic to linear.
        huber_delta: f64, value {
            flag: "δ: where the Huber loss turns linear.",
            check: positive(),
            names: "—", "—", "—", "where the Huber loss turns linear",
        }
        /// Clip V's move from the rollout's values to ± this in the value loss, the way
        /// `value_clip_style` says (SB3's `clip_range_vf` or CleanRL's `clip_vloss`); "off" to not clip.
        value_clip: f64, off {
            flag: "Clip V's change from the rollout's values to ± this (see --value-clip-style), or off.",
            aliases: ["clip_range_vf"],
            check: positive(),
            names: "—", "clip_range_vf", "clip_vloss (with clip_coef)", "clip V's change from the rollout's values; off to not clip",
        }
        /// How `value_clip` bounds the value loss: `sb3`, the loss of the clipped prediction;
        /// `cleanrl`, the larger of the clipped and unclipped losses, the MSE halved.
        value_clip_style: ValueClipStyle, value {
            flag: "How value_clip bounds the value loss: sb3 (loss of the clipped prediction) or cleanrl (max of clipped and unclipped, MSE halved)." [value_enum],
            names: "—", "— (sb3)", "— (cleanrl)", "value clipping: sb3 (loss of the clipped prediction) or cleanrl (max of clipped and unclipped losses, MSE halved)",
        }
        /// c1: weight of the value loss in the combined loss.
        vf_coef: f64, value {
            flag: "c1: weight of the value loss.",
            check: non_negative(),
            names: "c1", "vf_coef", "vf_coef", "weight of the value loss",
        }
        /// c2: weight of the entropy bonus, which keeps exploration up.
        ent_coef: f64, value {
            flag: "c2: weight of the entropy bonus.",
            check: non_negative(),
            names: "c2", "ent_coef", "ent_coef", "weight of the entropy bonus",
        }
        /// Scale the gradient down to this global norm when it is larger; "off" to never scale.
        max_grad_norm: f64, off {
            flag: "Clip the global gradient norm to this, or off.",
            check: positive(),
            names: "—", "max_grad_norm", "max_grad_norm", "clip the global gradient norm; off to not clip",
        }
        /// Adam's ε, which bounds the step where the second moment is tiny.
        adam_eps: f64, value {
            flag: "Adam's epsilon.",
            check: positive(),
            names: "—", "— (1e-5: MlpPolicy's, not torch's 1e-8)", "— (1e-5)", "Adam's epsilon",
        }
        /// Adam's β1: decay rate of the gradient's running mean.
        adam_beta1: f64, value {
            flag: "Adam's first-moment decay β1.",
            check: rule(|beta| (0.0..1.0).contains(beta), "in [0, 1)"),
            names: "—", "— (torch 0.9)", "— (torch 0.9)", "Adam's first-moment decay",
        }
        /// Adam's β2: decay rate of the gradient's running square.
        adam_beta2: f64, value {
            flag: "Adam's second-moment decay β2.",
            check: rule(|beta| (0.0..1.0).contains(beta), "in [0, 1)"),
            names: "—", "— (torch 0.999)", "— (torch 0.999)", "Adam's second-moment decay",
        }
        /// Shift and scale advantages to zero mean and unit variance before the loss.
        normalize_advantage: bool, switch {
            flag: "Normalize advantages to zero mean and unit variance.",
            aliases: ["norm_adv"],
            names: "—", "normalize_advantage", "norm_adv", "normalize advantages to zero mean, unit variance",
        }
        /// Over which samples the advantage mean and std are taken.
        advantage_norm_scope: AdvantageNormScope, value {
            flag: "Normalize advantages per minibatch or per batch." [value_enum],
            names: "—", "— (minibatch)", "— (minibatch)", "normalize advantages per minibatch or per batch",
        }
        /// Which std the advantages are divided by: sample (n − 1) or population (n), in either scope.
        advantage_std: AdvantageStd, value {
            flag: "Std estimator of advantage normalization: sample (n - 1) or population (n)." [value_enum],
            names: "—", "— (sample)", "— (sample)", "std of advantage normalization: sample (n − 1, torch.std as SB3 and CleanRL) or population (n)",
        }
        /// Added to the advantage std before dividing (the study's "numeric stability").
        advantage_norm_eps: f64, value {
            flag: "Added to the advantage std before dividing (the study's numeric stability).",
            check: positive(),
            names: "numeric stability (the study)", "— (1e-8)", "— (1e-8)", "added to the advantage std before dividing",
        }
        /// Widths of the hidden layers of the policy and of the value MLP, each followed by the activation.
        hidden_sizes: Vec<usize>, value {
            flag: "Hidden layer widths of the policy and value MLPs, comma-separated."
                [value_delimiter = ',', value_name = "WIDTHS"],
            check: rule(|sizes: &Vec<usize>| usable_hidden_sizes(sizes), format!("1 to {MAX_HIDDEN_LAYERS} layer widths, each 1 to {MAX_HIDDEN_WIDTH}")),
            names: "64, 64", "net_arch", "— (64, 64)", "hidden layer widths of the policy and value MLPs",
        }
        /// The nonlinearity after each hidden layer of both networks.
        activation: Activation, value {
            flag: "Nonlinearity after each hidden layer of both networks." [value_enum],
            names: "— (tanh)", "activation_fn", "— (Tanh)", "nonlinearity after each hidden layer of both networks",
        }
        /// Put a Tanh on the policy's mean, keeping it inside the action range (the study).
        tanh_mean: bool, switch {
            flag: "Tanh on the policy mean output.",
            names: "—", "—", "—", "Tanh on the policy mean output (the study's)",
        }
        /// gSDE (Raffin et al. 2021, SB3's `use_sde`): the action noise is the policy's last hidden
        /// features times a random matrix drawn per environment, so it varies smoothly with the
        /// state; log σ is learned per (feature, action) pair. With objective clip or cpi.
        state_dependent_noise: bool, switch {
            flag: "gSDE: state-dependent exploration noise (SB3's use_sde).",
            aliases: ["use_sde"],
            names: "—", "use_sde", "—", "gSDE: noise = last hidden features × a random matrix, log σ per (feature, action)",
        }
        /// With gSDE, each environment draws a new noise matrix every this many of its steps and
        /// at the start of every batch; 0 draws one per batch only (SB3's −1).
        sde_sample_freq: u32, value {
            flag: "gSDE: draw a new noise matrix every this many steps per environment (0: once per batch)."
                [value_parser = sde_sample_freq, value_name = "STEPS"],
            names: "—", "sde_sample_freq (−1 ≙ 0)", "—", "gSDE: steps between noise matrix draws per environment; 0 once per batch",
        }
        /// Whether the log-std is trained.
        log_std_mode: LogStdMode, value {
            flag: "Learned or fixed log-std." [value_enum],
            names: "—", "— (learned)", "— (learned)", "learned or fixed log-std",
        }
        /// The study's σ: the initial action *variance*, so std = √σ. Given either this or `init_log_std`.
        init_action_variance: f64, either(init_log_std) {
            flag: "The study's σ: initial action variance, std = sqrt(σ) (instead of --init-log-std).",
            check: rule(|&variance: &f64| (0.5 * variance.ln()).abs() <= MAX_ABS_INIT_LOG_STD, format!("between e^-{0} and e^{0}, a log-std within ±{1}", 2.0 * MAX_ABS_INIT_LOG_STD, MAX_ABS_INIT_LOG_STD)),
            names: "σ (the study)", "—", "—", "initial action variance, std = sqrt(σ) (or give init_log_std)",
        }
        /// Initial log of the action std (SB3's `log_std_init`). Given either this or `init_action_variance`.
        init_log_std: f64, either(init_action_variance) {
            flag: "Initial log of the action std (instead of --init-action-variance).",
            aliases: ["log_std_init"],
            check: between(-MAX_ABS_INIT_LOG_STD, MAX_ABS_INIT_LOG_STD),
            names: "—", "log_std_init", "— (0)", "initial log of the action std (or give init_action_variance)",
        }
        /// Orthogonal weights, zero biases: gain √2 on hidden layers, 0.01 on the policy head, 1 on the value head.
        ortho_init: bool, switch {
            flag: "Orthogonal init: gain √2 hidden, 0.01 policy head, 1 value head.",
            names: "—", "ortho_init", "— (layer_init)", "orthogonal init: gain √2 hidden, 0.01 policy head, 1 value head",
        }
        /// Normalize observations by the learner's running mean and variance (SB3's VecNormalize).
        normalize_obs: bool, switch {
            flag: "Normalize observations by the learner's running statistics.",
            names: "—", "VecNormalize norm_obs", "NormalizeObservation", "normalize observations by the learner's running statistics",
        }
        /// Divide rewards by the running std of the discounted return (VecNormalize, with γ).
        normalize_reward: bool, switch {
            flag: "Scale rewards by the running std of the discounted return.",
            names: "—", "VecNormalize norm_reward", "NormalizeReward", "scale rewards by the running std of the discounted return",
        }
        /// Normalized observations are clipped to ± this.
        obs_clip: f64, value {
            flag: "Clip normalized observations to ± this.",
            aliases: ["clip_obs"],
            check: positive(),
            names: "—", "clip_obs", "— (10)", "clip normalized observations to ± this",
        }
        /// Normalized rewards are clipped to ± this.
        reward_clip: f64, value {
            flag: "Clip normalized rewards to ± this.",
            aliases: ["clip_reward"],
            check: positive(),
            names: "—", "clip_reward", "— (10)", "clip normalized rewards to ± this",
        }
        /// Added to the running variances before their square root.
        norm_eps: f64, value {
            flag: "Added to running variances before the square root.",
            check: positive(),
            names: "—", "epsilon (VecNormalize)", "epsilon", "added to running variances before the square root",
        }
        /// After each epoch, skip the iteration's remaining ones when the approx_kl of the epoch's
        /// last minibatch (taken before its step) exceeds this, as CleanRL checks it; "off" runs all K.
        target_kl: f64, off {
            flag: "Stop the epochs when an epoch's last minibatch saw approx_kl above this (CleanRL's check), or off.",
            check: positive(),
            names: "—", "target_kl (at 1.5×)", "target_kl", "stop the epochs when an epoch's last minibatch saw approx_kl above this (CleanRL's check); off to not stop",
        }
    }

    /// How the learner runs its actors and reports (the `[system]` table).
    [system] SystemConfig;
    /// The `[system]` values of one layer above the preset (a TOML file or the command line), one
    /// per [`SystemConfig`] field; `None` keeps the value below.
    SystemOverrides {
        /// N: actor processes, each with its own simulator.
        actors: usize, value {
            flag: "N: actor processes, each with its own simulator.",
            aliases: ["n_envs", "num_envs"],
            check: rule(|actors| (1..=MAX_ACTORS).contains(actors), format!("between 1 and {MAX_ACTORS}")),
            names: "N", "n_envs", "num_envs", "actor processes, each with its own simulator",
        }
        /// E: environments each actor steps side by side with one batched policy forward per
        /// step, T/E steps each (each environment's rollout is T/E steps long).
        envs_per_actor: usize, value {
            flag: "E: environments each actor steps side by side, T/E steps each.",
            check: rule(|envs| (1..=1024).contains(envs), "between 1 and 1024".to_string()),
            names: "—", "— (n_envs per process)", "—", "environments per actor process, batched through one policy forward; each runs T/E steps",
        }
        /// L: how many versions behind the learner the actors may collect. 0 is Algorithm 2
        /// exactly; 1 pipelines: the actors collect batch v + 1 with θ_v while the learner trains
        /// on batch v (each batch carries the log-probabilities of the policy that collected it).
        policy_lag: u64, value {
            flag: "L: 0 = Algorithm 2 exactly; 1 = actors collect the next batch with θ_v while the learner trains.",
            check: rule(|lag| *lag <= 1, "0 or 1".to_string()),
            names: "—", "—", "—", "0: collect, then train (Algorithm 2); 1: collect batch v+1 with θ_v while training on batch v",
        }
        /// The actors are started by someone else (another machine, a debugger) instead of spawned.
        external: bool, switch {
            flag: "Wait for actors started elsewhere instead of spawning them.",
            names: "—", "—", "—", "actors are started elsewhere instead of spawned",
        }
        /// R: of the N actor ids, the last R are for actors on other hosts (`actor --connect`),
        /// which the learner does not spawn; it listens for them on `listen`.
        remote_actors: usize, value {
            flag: "R: the last R of the N actor ids are for actors on other hosts (actor --connect).",
            check: rule(|remote| *remote <= MAX_ACTORS, format!("at most {MAX_ACTORS}")),
            names: "—", "—", "—", "the last R actor ids are for actors on other hosts, which connect over zenoh",
        }
        /// zenoh endpoint to listen on for remote actors, e.g. `tcp/0.0.0.0:7447`; none listens on
        /// nothing (every actor is on this host).
        listen: String, optional {
            flag: "zenoh endpoint for remote actors, e.g. tcp/0.0.0.0:7447 [default: none]."
                [value_name = "ENDPOINT"],
            check: rule(|endpoint: &String| remote::keys::endpoint_problem(endpoint).is_none(), "a zenoh endpoint tcp/HOST:PORT (PORT 0 to 65535), such as tcp/0.0.0.0:7447"),
            names: "—", "—", "—", "zenoh endpoint remote actors connect to; none for a one-host run",
        }
        /// The run's shared secret for remote actors (mode 0600; created when missing). Only its
        /// path is ever logged or saved.
        key_file: PathBuf, optional {
            flag: "Shared secret remote actors authenticate with (created, mode 0600, when missing)."
                [value_name = "FILE"],
            names: "—", "—", "—", "the run's shared secret for remote actors; created when missing",
        }
        /// Write a checkpoint every this many iterations; 0 writes one only at the end.
        checkpoint_every: u64, value {
            flag: "Iterations between checkpoints; 0 writes one only at the end.",
            check: at_most(TOML_INT_MAX),
            names: "—", "—", "—", "iterations between checkpoints; 0 = only at the end",
        }
        /// Environment steps between evaluations of the deterministic policy, which also runs
        /// after the last iteration; none (the default) never evaluates.
        eval_every: u64, optional {
            flag: "Env steps between evaluations of the deterministic policy [default: none]."
                [value_parser = step_count, value_name = "STEPS"],
            check: rule(|&steps| (1..=TOML_INT_MAX).contains(&steps), "a number of env steps >= 1; leave it out to not evaluate"),
            names: "—", "eval_freq × n_envs", "—", "env steps between evaluations of the deterministic policy (and one at the end); none to not evaluate",
        }
        /// Full episodes of each evaluation; EXPERIMENTS.md asks for at least 5, 10 in final tables.
        eval_episodes: usize, value {
            flag: "Episodes of each evaluation.",
            aliases: ["n_eval_episodes"],
            check: at_least(1),
            names: "—", "n_eval_episodes", "eval_episodes (evaluate)", "full episodes of each evaluation",
        }
        /// Format of the log lines.
        log_format: LogFormat, value {
            flag: "Format of the log lines." [value_enum],
            names: "—", "—", "—", "log lines as text or json",
        }
        /// When to draw a progress bar.
        progress: Progress, value {
            flag: "When to draw a progress bar." [value_enum],
            names: "—", "—", "—", "progress bar: auto, always or never",
        }
        /// Seconds to wait for an actor's batch before counting the actor as hung.
        batch_timeout_s: f64, value {
            flag: "Seconds without a batch before an actor counts as hung.",
            check: timeout_s(),
            names: "—", "—", "—", "seconds without a batch before an actor counts as hung",
        }
        /// Restarts of one crashed or hung actor id within `actor_restart_window_s` before the
        /// run gives up.
        max_actor_restarts: u32, value {
            flag: "Restarts of one failed actor within --actor-restart-window-s before the run gives up.",
            names: "—", "—", "—", "restarts of one failed actor within the restart window before the run gives up",
        }
        /// The window over which `max_actor_restarts` is counted: a restart older than this
        /// no longer counts.
        actor_restart_window_s: f64, value {
            flag: "Seconds over which an actor's restarts are counted against --max-actor-restarts.",
            check: timeout_s(),
            names: "—", "—", "—", "seconds over which an actor's restarts count (systemd's StartLimitIntervalSec)",
        }
        /// Seconds before a crashed actor's replacement starts, doubled for each earlier
        /// restart of the same id within the window (at most 60 s); 0 restarts at once.
        actor_restart_backoff_s: f64, value {
            flag: "Seconds before a crashed actor's replacement starts, doubled for each earlier restart in the window (at most 60).",
            check: backoff_s(),
            names: "—", "—", "—", "wait before a replacement, doubled per restart in the window",
        }
        /// Threads of the learner's update. The fused backend's: 1, or 2 with the value network's
        /// half of each minibatch step beside the policy's (the same result bit for bit);
        /// 0 = automatic, 2 while the actors wait for the update (no policy lag, two cores or more),
        /// else 1. The candle backend's pool; 0 = automatic, `RAYON_NUM_THREADS` if set, else one
        /// (these networks are too small for a pool).
        learner_threads: usize, value {
            flag: "Threads of the learner's update; 0 = automatic (fused: 2 unless --policy-lag; candle: RAYON_NUM_THREADS if set, else 1).",
            check: rule(|n| *n <= MAX_LEARNER_THREADS, format!("at most {MAX_LEARNER_THREADS}")),
            names: "—", "—", "—", "threads of the learner's update; 0 = automatic (fused: the two networks side by side unless under policy lag; candle: RAYON_NUM_THREADS if set, else 1)",
        }
        /// Also write every metric of each iteration as TensorBoard scalars to
        /// `RUN_DIR/tensorboard/` (at step = global_step).
        tensorboard: bool, switch {
            flag: "Also write the metrics as TensorBoard event files in RUN_DIR/tensorboard/.",
            names: "—", "tensorboard_log", "— (always)", "also write the metrics as TensorBoard scalars in RUN_DIR/tensorboard/",
        }
        /// Which implementation runs the PPO update: `fused` (hand-written forward and backward over
        /// flat buffers, equal to `candle` up to float rounding) or `candle` (autograd, the reference).
        update_backend: UpdateBackend, value {
            flag: "PPO update implementation: fused (fast) or candle (the autograd reference)." [value_enum],
            names: "—", "—", "—", "PPO update: fused (fast) or candle (the reference)",
        }
    }
}
