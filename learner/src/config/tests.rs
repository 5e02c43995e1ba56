//! The config's unit tests: presets, layering, aliases, pairs, limits and every refusal.

use std::path::{Path, PathBuf};

use protocol::EnvId;

use super::test_support::*;
use super::*;

fn parse_overrides(text: &str) -> Overrides {
    ConfigFile::parse(text, Path::new("test.toml"))
        .unwrap()
        .into_parts()
        .1
}

/// Resolves a file's text over the study preset.
fn resolve_text(text: &str) -> Result<ValidConfig, ConfigError> {
    let (preset, overrides) = ConfigFile::parse(text, Path::new("test.toml"))?.into_parts();
    let mut config = Config::preset(preset.unwrap_or_default());
    config.apply(&overrides);
    config.validate()
}

fn assert_rejected(text: &str, field: &str) {
    match resolve_text(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(error) => assert!(
            error.to_string().contains(field),
            "{field} not named in: {error}"
        ),
    }
}

fn write_file(dir: &tempfile::TempDir, text: &str) -> PathBuf {
    let path = dir.path().join(CONFIG_FILE_NAME);
    std::fs::write(&path, text).unwrap();
    path
}

/// The study preset is Table 3.1 of PPO.md plus the study's stated choices.
#[test]
fn study_preset_is_table_3_1() {
    let valid = Config::resolve(Some(Preset::Study), None, &Overrides::default()).unwrap();
    let ppo = valid.ppo();
    assert_eq!(ppo.clip, 0.2);
    assert_eq!(ppo.gamma, 0.99);
    assert_eq!(ppo.init_action_variance, Some(0.5));
    assert_eq!(ppo.samples_per_iteration, Some(2048));
    assert_eq!(ppo.epochs, 10);
    assert_eq!(ppo.advantage_norm_eps, 1e-10);
    assert_eq!(ppo.learning_rate, 2e-4);
    assert_eq!(ppo.hidden_sizes, [64, 64]);
    assert!(ppo.tanh_mean);
    assert_eq!(ppo.value_loss, ValueLoss::Huber);
    assert_eq!(ppo.huber_delta, 1.0);
    assert_eq!((ppo.advantage, ppo.gae_lambda), (AdvantageKind::Gae, 0.95));
    assert_eq!(ppo.objective, Objective::Clip);
    assert_eq!(ppo.minibatch_size, Some(64));
    assert_eq!(ppo.max_grad_norm, Some(0.5));
    assert!(ppo.normalize_obs && ppo.normalize_reward && ppo.normalize_advantage);
    assert_eq!((ppo.obs_clip, ppo.reward_clip), (10.0, 10.0));
    assert_eq!(ppo.adam_eps, 1e-8);
    assert_eq!((ppo.kl_target, ppo.kl_beta_init), (0.01, 1.0));
    let scope = (ppo.advantage_norm_scope, ppo.advantage_std);
    assert_eq!(scope, (AdvantageNormScope::Minibatch, AdvantageStd::Sample));
    let d = valid.derived();
    assert_eq!(
        (
            d.steps_per_actor,
            d.batch_size,
            d.minibatch_size,
            d.num_minibatches
        ),
        (1024, 2048, 64, 32)
    );
    assert!((d.init_log_std - 0.5f64.sqrt().ln()).abs() < 1e-15);
}

/// The sb3 preset is SB3's PPO defaults as PPO.md lists them.
#[test]
fn sb3_preset_is_sb3_defaults() {
    let valid = Config::resolve(Some(Preset::Sb3), None, &Overrides::default()).unwrap();
    let ppo = valid.ppo();
    assert_eq!(ppo.learning_rate, 3e-4);
    assert!(!ppo.anneal_lr);
    assert_eq!(ppo.steps_per_actor, Some(2048));
    assert_eq!(ppo.minibatch_size, Some(64));
    assert_eq!(ppo.epochs, 10);
    assert_eq!(ppo.gae_lambda, 0.95);
    assert_eq!(ppo.max_grad_norm, Some(0.5));
    assert_eq!(ppo.init_log_std, Some(0.0));
    assert_eq!(ppo.value_loss, ValueLoss::Mse);
    assert_eq!(ppo.value_clip, None);
    assert_eq!(ppo.value_clip_style, ValueClipStyle::Sb3);
    assert!(!ppo.tanh_mean);
    assert_eq!((ppo.vf_coef, ppo.ent_coef), (0.5, 0.0));
    assert_eq!(ppo.adam_eps, 1e-5);
    assert!(ppo.ortho_init);
    let scope = (ppo.advantage_norm_scope, ppo.advantage_std);
    assert_eq!(scope, (AdvantageNormScope::Minibatch, AdvantageStd::Sample));
    let d = valid.derived();
    assert_eq!(
        (
            d.steps_per_actor,
            d.batch_size,
            d.minibatch_size,
            d.init_log_std
        ),
        (2048, 4096, 64, 0.0)
    );
}

/// The cleanrl preset is ppo_continuous_action.py's defaults as PPO.md lists them.
#[test]
fn cleanrl_preset_is_ppo_continuous_action() {
    let valid = Config::resolve(Some(Preset::CleanRl), None, &Overrides::default()).unwrap();
    let ppo = valid.ppo();
    assert_eq!(ppo.learning_rate, 3e-4);
    assert!(ppo.anneal_lr);
    assert_eq!(ppo.num_minibatches, Some(32));
    assert_eq!(ppo.value_clip, Some(ppo.clip));
    assert_eq!(ppo.value_clip_style, ValueClipStyle::CleanRl);
    assert_eq!(ppo.adam_eps, 1e-5);
    assert!(ppo.ortho_init);
    let scope = (ppo.advantage_norm_scope, ppo.advantage_std);
    assert_eq!(scope, (AdvantageNormScope::Minibatch, AdvantageStd::Sample));
    assert_eq!(ppo.steps_per_actor, Some(2048));
    assert_eq!(ppo.epochs, 10);
    assert!(!ppo.tanh_mean);
    assert_eq!(ppo.init_log_std, Some(0.0));
    assert_eq!(ppo.value_loss, ValueLoss::Mse);
    assert_eq!(ppo.vf_coef, 0.5);
    assert_eq!(ppo.max_grad_norm, Some(0.5));
    assert!(ppo.normalize_obs && ppo.normalize_reward);
    let d = valid.derived();
    assert_eq!(
        (d.batch_size, d.num_minibatches, d.minibatch_size),
        (4096, 32, 128)
    );
}

/// Without a preset anywhere the study's is used, and `Config::default` is the same.
#[test]
fn default_preset_is_study() {
    let valid = Config::resolve(None, None, &Overrides::default()).unwrap();
    assert_eq!(valid.config(), &Config::preset(Preset::Study));
    assert_eq!(Config::default(), Config::preset(Preset::Study));
    assert_eq!(valid.run(), &RunConfig::default());
    assert_eq!(valid.system().actors, 2);
}

/// SB3's and CleanRL's names, and `lr`, set this project's fields in a TOML file.
#[test]
fn toml_aliases_set_the_same_fields() {
    let valid = resolve_text(
        "[run]\nenv_id = \"ant\"\ntotal_timesteps = 5000\n\
         [ppo]\nn_steps = 256\nbatch_size = 128\nclip_range = 0.1\nn_epochs = 4\nlr = 1e-3\nlog_std_init = -0.5\n\
         [system]\nnum_envs = 4\n",
    )
    .unwrap();
    let ppo = valid.ppo();
    assert_eq!(valid.run().env, EnvId::Ant);
    assert_eq!(valid.run().total_steps, 5000);
    assert_eq!(
        (ppo.steps_per_actor, ppo.samples_per_iteration),
        (Some(256), None)
    );
    assert_eq!(ppo.minibatch_size, Some(128));
    assert_eq!((ppo.clip, ppo.epochs, ppo.learning_rate), (0.1, 4, 1e-3));
    assert_eq!(valid.derived().init_log_std, -0.5);
    assert_eq!(valid.system().actors, 4);
    assert_eq!(valid.derived().batch_size, 1024);
}

/// Every alias the names table lists is accepted in TOML and means its field.
#[test]
fn every_listed_alias_works_in_toml() {
    let tables: Vec<_> = [Preset::Study, Preset::Sb3, Preset::CleanRl, Preset::Zoo]
        .map(changed_table)
        .into();
    for row in names().iter().filter(|row| !row.aliases.is_empty()) {
        let (section, key) = row.field.split_once('.').unwrap();
        let value = tables
            .iter()
            .find_map(|table| table[section].get(key))
            .unwrap();
        let by_name = parse_overrides(&format!("[{section}]\n{key} = {value}"));
        assert_ne!(by_name, Overrides::default());
        for alias in row.aliases {
            assert_eq!(
                parse_overrides(&format!("[{section}]\n{alias} = {value}")),
                by_name,
                "alias {alias}"
            );
        }
    }
}

/// CleanRL's num_minibatches gives M = N·T / num_minibatches.
#[test]
fn num_minibatches_derives_the_minibatch_size() {
    let valid = resolve_text("[ppo]\nnum_minibatches = 8\n").unwrap();
    assert_eq!(valid.ppo().minibatch_size, None);
    assert_eq!(
        (
            valid.derived().num_minibatches,
            valid.derived().minibatch_size
        ),
        (8, 256)
    );
}

/// T is samples_per_iteration shared among the actors: 2048 / 2 = 1024, 2048 / 4 = 512.
#[test]
fn steps_per_actor_derives_from_samples_and_actors() {
    assert_eq!(
        resolve_text("[ppo]\nsamples_per_iteration = 2048\n")
            .unwrap()
            .derived()
            .steps_per_actor,
        1024
    );
    let four = resolve_text("[system]\nactors = 4\n").unwrap();
    assert_eq!(
        (four.derived().steps_per_actor, four.derived().batch_size),
        (512, 2048)
    );
}

/// T and N·T both given and consistent is accepted.
#[test]
fn consistent_steps_and_samples_are_accepted() {
    let valid =
        resolve_text("[ppo]\nsteps_per_actor = 1024\nsamples_per_iteration = 2048\n").unwrap();
    assert_eq!(valid.derived().steps_per_actor, 1024);
}

/// The file overrides the preset, and the command line overrides the file.
#[test]
fn command_line_overrides_file_overrides_preset() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, "[ppo]\nlearning_rate = 1e-3\ngamma = 0.9\n");
    let mut cli = Overrides::default();
    cli.ppo.learning_rate = Some(5e-4);
    let valid = Config::resolve(Some(Preset::Sb3), Some(&path), &cli).unwrap();
    assert_eq!(valid.ppo().learning_rate, 5e-4);
    assert_eq!(valid.ppo().gamma, 0.9);
    assert_eq!(
        valid.ppo().value_loss,
        ValueLoss::Mse,
        "the rest is the preset's"
    );
}

/// The file's `preset` key picks the base, and the command line's preset wins over it.
#[test]
fn file_preset_is_used_unless_the_command_line_names_one() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, "preset = \"cleanrl\"\n");
    let from_file = Config::resolve(None, Some(&path), &Overrides::default()).unwrap();
    assert_eq!(
        from_file.ppo(),
        &PpoConfig::preset(Preset::CleanRl, EnvId::PendulumSwingup)
    );
    let from_cli = Config::resolve(Some(Preset::Sb3), Some(&path), &Overrides::default()).unwrap();
    assert_eq!(
        from_cli.ppo(),
        &PpoConfig::preset(Preset::Sb3, EnvId::PendulumSwingup)
    );
}

/// A layer giving one member of an either-or pair replaces the pair given below it.
#[test]
fn a_layer_replaces_a_whole_pair() {
    let valid =
        resolve_text("[ppo]\nsteps_per_actor = 512\nnum_minibatches = 4\ninit_log_std = -1.0\n")
            .unwrap();
    let ppo = valid.ppo();
    assert_eq!(
        (ppo.steps_per_actor, ppo.samples_per_iteration),
        (Some(512), None)
    );
    assert_eq!((ppo.minibatch_size, ppo.num_minibatches), (None, Some(4)));
    assert_eq!(
        (ppo.init_action_variance, ppo.init_log_std),
        (None, Some(-1.0))
    );
    assert_eq!(
        (valid.derived().batch_size, valid.derived().minibatch_size),
        (1024, 256)
    );
}

/// "off" switches a limit off and a number switches it on, in TOML.
#[test]
fn off_switches_a_limit_off() {
    let valid =
        resolve_text("[ppo]\nmax_grad_norm = \"off\"\nvalue_clip = 0.3\ntarget_kl = 0.02\n")
            .unwrap();
    assert_eq!(
        (
            valid.ppo().max_grad_norm,
            valid.ppo().value_clip,
            valid.ppo().target_kl
        ),
        (None, Some(0.3), Some(0.02))
    );
    let error = resolve_text("[ppo]\nmax_grad_norm = \"none\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("a number or \"off\"") && error.contains("line 2"),
        "{error}"
    );
}

/// A negative learning rate gets exactly the message the field and range are named in.
#[test]
fn negative_learning_rate_message() {
    let error = resolve_text("[ppo]\nlearning_rate = -0.1\n").unwrap_err();
    assert_eq!(
        error.to_string(),
        "ppo.learning_rate = -0.1 is out of range: must be > 0 and finite"
    );
}

macro_rules! rejects {
    ($($(#[$doc:meta])* $name:ident: $text:expr => $field:expr;)*) => {
        $( $(#[$doc])* #[test] fn $name() { assert_rejected($text, $field); } )*
    };
}

rejects! {
    /// A learning rate that is not a finite number is rejected.
    rejects_infinite_learning_rate: "[ppo]\nlearning_rate = inf" => "ppo.learning_rate";
    /// Zero actors are rejected.
    rejects_zero_actors: "[system]\nactors = 0" => "system.actors";
    /// T = 0 is rejected.
    rejects_zero_steps_per_actor: "[ppo]\nsteps_per_actor = 0" => "ppo.steps_per_actor";
    /// A T that does not fit the weights header's u32 is rejected.
    rejects_huge_steps_per_actor: "[ppo]\nsteps_per_actor = 5000000000" => "ppo.steps_per_actor";
    /// Zero samples per iteration are rejected.
    rejects_zero_samples: "[ppo]\nsamples_per_iteration = 0" => "ppo.samples_per_iteration";
    /// Samples per iteration that the actors cannot share equally are rejected.
    rejects_samples_not_shared_equally: "[ppo]\nsamples_per_iteration = 2049" => "system.actors";
    /// T and N·T that disagree are rejected, naming both.
    rejects_disagreeing_steps_and_samples: "[ppo]\nsteps_per_actor = 512\nsamples_per_iteration = 2048" => "ppo.steps_per_actor × system.actors = 512 × 2";
    /// K = 0 is rejected.
    rejects_zero_epochs: "[ppo]\nepochs = 0" => "ppo.epochs";
    /// M = 0 is rejected.
    rejects_zero_minibatch: "[ppo]\nminibatch_size = 0" => "ppo.minibatch_size";
    /// M > N·T is rejected.
    rejects_minibatch_larger_than_batch: "[ppo]\nminibatch_size = 4096" => "ppo.minibatch_size = 4096";
    /// An M that leaves a partial minibatch is rejected.
    rejects_minibatch_not_dividing_batch: "[ppo]\nminibatch_size = 100" => "N·T = 2048";
    /// Zero minibatches are rejected.
    rejects_zero_num_minibatches: "[ppo]\nnum_minibatches = 0" => "ppo.num_minibatches";
    /// More minibatches than samples are rejected.
    rejects_more_minibatches_than_samples: "[ppo]\nnum_minibatches = 4096" => "ppo.num_minibatches";
    /// minibatch_size and num_minibatches given together are rejected.
    rejects_minibatch_size_with_num_minibatches: "[ppo]\nminibatch_size = 64\nnum_minibatches = 32" => "ppo.num_minibatches";
    /// γ = 0 is rejected.
    rejects_zero_gamma: "[ppo]\ngamma = 0.0" => "ppo.gamma";
    /// γ > 1 is rejected.
    rejects_gamma_above_one: "[ppo]\ngamma = 1.01" => "in (0, 1]";
    /// λ < 0 is rejected.
    rejects_negative_lambda: "[ppo]\ngae_lambda = -0.1" => "ppo.gae_lambda";
    /// λ > 1 is rejected.
    rejects_lambda_above_one: "[ppo]\ngae_lambda = 1.5" => "ppo.gae_lambda";
    /// ε ≤ 0 is rejected.
    rejects_non_positive_clip: "[ppo]\nclip = 0.0" => "ppo.clip";
    /// ε ≥ 1 is rejected.
    rejects_clip_of_one: "[ppo]\nclip = 1.0" => "ppo.clip";
    /// d_targ ≤ 0 is rejected.
    rejects_non_positive_kl_target: "[ppo]\nkl_target = 0.0" => "ppo.kl_target";
    /// β₀ ≤ 0 is rejected.
    rejects_non_positive_kl_beta: "[ppo]\nkl_beta_init = 0.0" => "ppo.kl_beta_init";
    /// TRPO's δ ≤ 0 is rejected.
    rejects_non_positive_max_kl: "[ppo]\nmax_kl = 0.0" => "ppo.max_kl";
    /// No conjugate-gradient iteration is rejected.
    rejects_zero_cg_iterations: "[ppo]\ncg_iterations = 0" => "ppo.cg_iterations";
    /// A negative damping is rejected.
    rejects_negative_cg_damping: "[ppo]\ncg_damping = -0.1" => "ppo.cg_damping";
    /// A line search of no steps is rejected.
    rejects_zero_line_search_steps: "[ppo]\nline_search_steps = 0" => "ppo.line_search_steps";
    /// A line search that does not shrink the step is rejected.
    rejects_line_search_shrink_of_one: "[ppo]\nline_search_shrink = 1.0" => "ppo.line_search_shrink";
    /// An accept ratio of 1 or more (no step would pass) is rejected.
    rejects_line_search_accept_ratio_of_one: "[ppo]\nline_search_accept_ratio = 1.0" => "ppo.line_search_accept_ratio";
    /// δ ≤ 0 is rejected.
    rejects_non_positive_huber_delta: "[ppo]\nhuber_delta = -1.0" => "ppo.huber_delta";
    /// A value clip ≤ 0 is rejected ("off" is the way to switch it off).
    rejects_non_positive_value_clip: "[ppo]\nvalue_clip = 0.0" => "ppo.value_clip";
    /// A negative c1 is rejected.
    rejects_negative_vf_coef: "[ppo]\nvf_coef = -0.5" => "ppo.vf_coef";
    /// A negative c2 is rejected.
    rejects_negative_ent_coef: "[ppo]\nent_coef = -0.01" => "ppo.ent_coef";
    /// A gradient norm limit ≤ 0 is rejected.
    rejects_non_positive_max_grad_norm: "[ppo]\nmax_grad_norm = 0.0" => "ppo.max_grad_norm";
    /// Adam's ε ≤ 0 is rejected.
    rejects_non_positive_adam_eps: "[ppo]\nadam_eps = 0.0" => "ppo.adam_eps";
    /// Adam's β1 ≥ 1 is rejected.
    rejects_adam_beta1_of_one: "[ppo]\nadam_beta1 = 1.0" => "ppo.adam_beta1";
    /// Adam's β2 < 0 is rejected.
    rejects_negative_adam_beta2: "[ppo]\nadam_beta2 = -0.1" => "ppo.adam_beta2";
    /// An advantage normalization ε ≤ 0 is rejected.
    rejects_non_positive_advantage_eps: "[ppo]\nadvantage_norm_eps = 0.0" => "ppo.advantage_norm_eps";
    /// No hidden layers are rejected.
    rejects_empty_hidden_sizes: "[ppo]\nhidden_sizes = []" => "ppo.hidden_sizes";
    /// A hidden layer of width 0 is rejected.
    rejects_zero_hidden_size: "[ppo]\nhidden_sizes = [64, 0]" => "ppo.hidden_sizes = [64, 0]";
    /// More hidden layers than the weights header describes are rejected.
    rejects_too_many_hidden_layers: "[ppo]\nhidden_sizes = [8, 8, 8, 8, 8]" => "ppo.hidden_sizes";
    /// init_action_variance and init_log_std given together are rejected.
    rejects_variance_with_log_std: "[ppo]\ninit_action_variance = 0.5\ninit_log_std = 0.0" => "ppo.init_action_variance and ppo.init_log_std";
    /// A variance ≤ 0 is rejected.
    rejects_non_positive_variance: "[ppo]\ninit_action_variance = 0.0" => "ppo.init_action_variance";
    /// A non-finite initial log-std is rejected.
    rejects_non_finite_log_std: "[ppo]\ninit_log_std = nan" => "ppo.init_log_std";
    /// An observation clip ≤ 0 is rejected.
    rejects_non_positive_obs_clip: "[ppo]\nobs_clip = 0.0" => "ppo.obs_clip";
    /// A reward clip ≤ 0 is rejected.
    rejects_non_positive_reward_clip: "[ppo]\nreward_clip = -10.0" => "ppo.reward_clip";
    /// A normalizer ε ≤ 0 is rejected.
    rejects_non_positive_norm_eps: "[ppo]\nnorm_eps = 0.0" => "ppo.norm_eps";
    /// A target KL ≤ 0 is rejected ("off" is the way to switch it off).
    rejects_non_positive_target_kl: "[ppo]\ntarget_kl = 0.0" => "ppo.target_kl";
    /// A budget of 0 steps is rejected.
    rejects_zero_total_steps: "[run]\ntotal_steps = 0" => "run.total_steps";
    /// A run id that is not a plain name is rejected.
    rejects_run_id_with_a_slash: "[run]\nrun_id = \"a/b\"" => "run.run_id";
    /// A batch timeout ≤ 0 is rejected.
    rejects_non_positive_batch_timeout: "[system]\nbatch_timeout_s = 0.0" => "system.batch_timeout_s";
    /// Evaluating every 0 steps is rejected (leaving eval_every out is the way not to evaluate).
    rejects_zero_eval_every: "[system]\neval_every = 0" => "system.eval_every = 0 is out of range: must be a number of env steps >= 1";
    /// A negative eval_every is rejected, naming the line.
    rejects_negative_eval_every: "[system]\neval_every = -10000" => "eval_every = -10000";
    /// Evaluations of no episodes are rejected.
    rejects_zero_eval_episodes: "[system]\neval_episodes = 0" => "system.eval_episodes = 0 is out of range: must be >= 1";
    /// More remote actors than actors is rejected.
    rejects_more_remote_actors_than_actors: "[system]\nactors = 2\nremote_actors = 3\nlisten = \"tcp/0.0.0.0:7447\"\nkey_file = \"k\"" => "system.remote_actors = 3 is out of range: must be at most system.actors = 2";
    /// Remote actors with nowhere to connect are rejected.
    rejects_remote_actors_without_listen: "[system]\nremote_actors = 1" => "system.remote_actors = 1 is out of range: must be 0 unless system.listen";
    /// Listening without a key would admit anyone: rejected.
    rejects_listen_without_a_key_file: "[system]\nlisten = \"tcp/0.0.0.0:7447\"" => "given only with system.key_file";
    /// An endpoint that is not one is rejected.
    rejects_an_endpoint_without_a_protocol: "[system]\nlisten = \"7447\"\nkey_file = \"k\"" => "system.listen";
    /// A port beyond 65535 is refused here, not by zenoh after the run started.
    rejects_an_endpoint_with_an_impossible_port: "[system]\nlisten = \"tcp/127.0.0.1:99999\"\nkey_file = \"k\"" => "system.listen = \"tcp/127.0.0.1:99999\" is out of range";
    /// A run id the shared-memory names cannot carry is refused with the rule they follow.
    rejects_run_id_with_a_dot: "[run]\nrun_id = \"a.b\"" => "run.run_id = \"a.b\" is out of range: must be 1 to 37 characters of letters, digits, '-' or '_'";
    /// An empty run directory would write the run into the working directory.
    rejects_an_empty_run_dir: "[run]\nrun_dir = \"\"" => "run.run_dir = \"\" is out of range: must be a non-empty path";
    /// A timeout that does not fit a Duration is refused (it panicked when the run started).
    rejects_a_batch_timeout_beyond_a_duration: "[system]\nbatch_timeout_s = 1e20" => "system.batch_timeout_s = 1e20 is out of range";
    /// A candle pool too large to create is refused (it aborted the learner).
    rejects_a_learner_pool_beyond_any_use: "[system]\nupdate_backend = \"candle\"\nlearner_threads = 100000" => "system.learner_threads = 100000 is out of range: must be at most 64";
    /// The fused update has two halves: a third thread is refused, not silently dropped.
    rejects_a_third_fused_update_thread: "[system]\nlearner_threads = 3" => "system.learner_threads = 3 is out of range: must be 0, 1 or 2 with system.update_backend = fused";
    /// A layer so wide that its weights exhaust memory is refused (it aborted the learner).
    rejects_a_hidden_layer_beyond_memory: "[ppo]\nhidden_sizes = [100000, 64]" => "each 1 to 4096";
    /// An initial std that overflows f32 would make every action non-finite.
    rejects_an_initial_log_std_beyond_f32: "[ppo]\ninit_log_std = 100.0" => "ppo.init_log_std = 100 is out of range: must be >= -10 and <= 10";
    /// The same as a variance.
    rejects_an_initial_variance_beyond_f32: "[ppo]\ninit_action_variance = 1e300" => "ppo.init_action_variance = 1e300 is out of range";
    /// An update of a million epochs would not stop for a signal in hours.
    rejects_epochs_beyond_the_limit: "[ppo]\nepochs = 1000000" => "ppo.epochs = 1000000 is out of range: must be >= 1 and <= 1000";
    /// T beyond what one shared-memory batch holds is refused before any actor starts.
    rejects_steps_per_actor_beyond_a_segment: "[ppo]\nsteps_per_actor = 2000000" => "ppo.steps_per_actor = 2000000 is out of range: must be >= 1 and <= 1048576";
}

/// Runs do not evaluate unless eval_every is given, and then run 10 episodes, as
/// EXPERIMENTS.md's final tables; the config.toml of a run that does not evaluate has no
/// eval_every, and one that does reads back the same.
#[test]
fn evaluation_is_off_unless_given() {
    let valid = Config::resolve(None, None, &Overrides::default()).unwrap();
    assert_eq!(valid.system().eval_every, None);
    assert_eq!(valid.system().eval_episodes, 10);
    assert!(!valid.to_toml_string().unwrap().contains("eval_every"));
    let valid = resolve_text("[system]\neval_every = 20480\nn_eval_episodes = 5\n").unwrap();
    assert_eq!(
        (valid.system().eval_every, valid.system().eval_episodes),
        (Some(20480), 5)
    );
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, &valid.to_toml_string().unwrap());
    let again = Config::resolve(None, Some(&path), &Overrides::default()).unwrap();
    assert_eq!(again, valid);
}

/// TRPO on the candle update is refused, naming both settings; on the fused update it is valid.
#[test]
fn trpo_needs_the_fused_update() {
    let error =
        resolve_text("[ppo]\nobjective = \"trpo\"\n[system]\nupdate_backend = \"candle\"\n")
            .unwrap_err()
            .to_string();
    assert!(
        error.starts_with("system.update_backend = candle is out of range: must be fused when ppo.objective = trpo"),
        "{error}"
    );
    assert!(resolve_text("[ppo]\nobjective = \"trpo\"\n").is_ok());
    assert!(resolve_text("[system]\nupdate_backend = \"candle\"\n").is_ok());
}

/// A seed TOML cannot store is rejected, so the run's config.toml can always be written.
#[test]
fn rejects_seed_beyond_toml_integers() {
    let mut config = Config::default();
    config.run.seed = u64::MAX;
    assert!(config
        .validate()
        .unwrap_err()
        .to_string()
        .contains("run.seed"));
}

/// A config built in code without either member of a pair is rejected, naming both.
#[test]
fn rejects_a_pair_with_no_member() {
    let mut config = Config::default();
    config.ppo.samples_per_iteration = None;
    let error = config.validate().unwrap_err().to_string();
    assert!(
        error.contains("ppo.steps_per_actor") && error.contains("ppo.samples_per_iteration"),
        "{error}"
    );
}

/// An unknown key is rejected with its name, its line and the file's path.
#[test]
fn unknown_key_is_named_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, "[ppo]\ngamma = 0.9\nlearning_rat = 1e-3\n");
    let error = Config::resolve(None, Some(&path), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("learning_rat") && error.contains("line 3"),
        "{error}"
    );
    assert!(error.contains(&path.display().to_string()), "{error}");
    assert_rejected("[pppo]\ngamma = 0.9\n", "pppo");
}

/// Malformed TOML is rejected with the parser's line and column and the file's path.
#[test]
fn malformed_toml_is_named_with_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, "[ppo]\ngamma = 0.9\nclip = \n");
    let error = Config::resolve(None, Some(&path), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(error.contains("line 3, column"), "{error}");
    assert!(error.starts_with(&path.display().to_string()), "{error}");
}

/// An unknown enum value is rejected with the allowed spellings.
#[test]
fn unknown_enum_value_lists_the_allowed_ones() {
    let error = resolve_text("[ppo]\nobjective = \"kl_penalty\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("kl-penalty") && error.contains("cpi"),
        "{error}"
    );
    let error = resolve_text("[run]\nenv = \"foo\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("pendulum-swingup") && error.contains("ant"),
        "{error}"
    );
}

/// A missing config file is reported with its path.
#[test]
fn missing_file_is_named() {
    let error = Config::resolve(
        None,
        Some(Path::new("no/such/config.toml")),
        &Overrides::default(),
    )
    .unwrap_err();
    assert!(error.to_string().contains("no/such/config.toml"), "{error}");
}

/// Every preset's ValidConfig, written as TOML and read back with --config, is the same config.
#[test]
fn toml_round_trip_gives_the_same_config() {
    let dir = tempfile::tempdir().unwrap();
    for preset in [Preset::Study, Preset::Sb3, Preset::CleanRl, Preset::Zoo] {
        let mut overrides = Overrides::default();
        overrides.run.run_id = Some("run-1".into());
        overrides.run.run_dir = Some(dir.path().join("run-1"));
        overrides.ppo.target_kl = Some(Some(0.015));
        overrides.ppo.max_grad_norm = Some(None);
        let valid = Config::resolve(Some(preset), None, &overrides).unwrap();
        let path = write_file(&dir, &valid.to_toml_string().unwrap());
        let read_back = Config::resolve(None, Some(&path), &Overrides::default()).unwrap();
        assert_eq!(read_back, valid, "{preset:?}");
    }
}

/// Every field of a file is applied: a file changing every value of one preset, read over
/// another, gives exactly the changed values.
#[test]
fn every_field_of_a_file_is_applied() {
    for preset in [Preset::Study, Preset::Sb3, Preset::CleanRl, Preset::Zoo] {
        let changed = changed_table(preset);
        let mut config = Config::preset(other_preset(preset));
        config.apply(&parse_overrides(&toml::to_string(&changed).unwrap()));
        assert_eq!(config_table(&config), changed, "{preset:?}");
    }
}

/// `print_names` prints one line per field with its names and meaning.
#[test]
fn print_names_prints_every_row() {
    let mut out = Vec::new();
    print_names(&mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    for row in names() {
        let line = text
            .lines()
            .find(|line| line.starts_with(&format!("{} ", row.field)))
            .unwrap();
        assert!(
            line.contains(row.sb3) && line.contains(row.cleanrl) && line.ends_with(row.meaning),
            "{line}"
        );
    }
    assert!(text
        .lines()
        .any(|line| line.starts_with("ppo.minibatch_size") && line.contains("batch_size (!)")));
}
