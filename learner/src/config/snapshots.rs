//! The config's outward forms, pinned to files captured from the learner: the resolved config.toml and the bincode encoding of `Config` of each
//! preset and of flag, alias and file combinations, every refusal's message, `learner names` and
//! `learner --help`. A difference is a change of behaviour that checkpoints, the table of refusals
//! in `docs/errors.md` or users' scripts would see. A deliberate change (a new setting) is captured
//! anew with `UPDATE_FIXTURES=1 cargo test --release -p learner --lib snapshots` and reviewed in
//! the fixtures' diff.
use std::path::Path;

use clap::{CommandFactory, Parser};

use crate::cli::Cli;
use crate::config::print_names;

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/config");

/// `(name, config file text, flags)` of each resolved config compared.
#[rustfmt::skip]
const CONFIGS: &[(&str, Option<&str>, &[&str])] = &[
    ("study", None, &[]),
    ("sb3", None, &["--preset", "sb3"]),
    ("cleanrl", None, &["--preset", "cleanrl"]),
    ("sb3_aliases", None, &["--preset", "sb3", "--n-steps", "512", "--batch-size", "128", "--clip-range", "0.1", "--lr", "1e-3", "--num-envs", "4", "--n-epochs", "4", "--total-timesteps", "100000", "--env-id", "ant"]),
    ("cleanrl_aliases", None, &["--preset", "cleanrl", "--num-steps", "256", "--update-epochs", "3", "--clip-coef", "0.3", "--norm-adv", "false", "--log-std-init", "-0.5", "--clip-obs", "5", "--clip-reward", "4", "--n-envs", "8", "--clip-range-vf", "0.1"]),
    ("pairs_over_study", None, &["--samples-per-iteration", "4096", "--num-minibatches", "8", "--init-log-std", "-1"]),
    ("steps_over_study", None, &["--steps-per-actor", "512", "--init-action-variance", "0.25"]),
    ("sb3_with_variance", None, &["--preset", "sb3", "--init-action-variance", "0.25", "--samples-per-iteration", "8192", "--minibatch-size", "256"]),
    ("limits_on", None, &["--value-clip", "0.2", "--max-grad-norm", "off", "--target-kl", "0.015"]),
    ("limits_off", None, &["--preset", "cleanrl", "--value-clip", "off", "--max-grad-norm", "1.5", "--target-kl", "off"]),
    ("run_and_system", None, &["--seed", "7", "--run-id", "fixture", "--run-dir", "/tmp/fixture-run", "--external", "--checkpoint-every", "3", "--log-json", "--progress", "never", "--batch-timeout-s", "30", "--max-actor-restarts", "2", "--learner-threads", "2", "--actors", "4", "--envs-per-actor", "8", "--policy-lag", "1", "--total-steps", "5000"]),
    ("every_other_flag", None, &["--hidden-sizes", "128,64,32", "--tanh-mean", "false", "--log-std-mode", "fixed", "--ortho-init", "--normalize-obs", "false", "--normalize-reward", "true", "--norm-eps", "1e-6", "--advantage", "rewards-to-go", "--objective", "kl-penalty", "--kl-target", "0.02", "--kl-beta-init", "2", "--value-loss", "mse", "--value-clip-style", "cleanrl", "--huber-delta", "2", "--vf-coef", "1", "--ent-coef", "0.01", "--adam-eps", "1e-7", "--adam-beta1", "0.8", "--adam-beta2", "0.99", "--advantage-norm-scope", "batch", "--advantage-std", "population", "--advantage-norm-eps", "1e-6", "--anneal-lr", "--gamma", "0.95", "--gae-lambda", "0.9", "--epochs", "3", "--log-format", "json", "--normalize-advantage", "false", "--external", "false"]),
    ("file_with_aliases", Some("preset = \"sb3\"\n[run]\nenv_id = \"ant\"\ntotal_timesteps = 5000\n[ppo]\nn_steps = 256\nbatch_size = 128\nclip_range = 0.1\nn_epochs = 4\nlr = 1e-3\nlog_std_init = -0.5\nclip_range_vf = 0.3\nnorm_adv = false\nclip_obs = 3\nclip_reward = 2.5\n[system]\nnum_envs = 4\n"), &["--lr", "5e-4", "--num-minibatches", "4"]),
    ("trpo_sb3_contrib_names", None, &["--objective", "trpo", "--max-kl", "0.02", "--cg-max-steps", "15", "--cg-damping", "0.01", "--line-search-max-iter", "8", "--line-search-shrinking-factor", "0.8", "--line-search-accept-ratio", "0"]),
    ("trpo_file", Some("[ppo]\nobjective = \"trpo\"\ncg_iters = 12\nline_search_steps = 5\nline_search_shrink = 0.7\n"), &[]),
    ("evaluation", Some("[system]\neval_every = 50000\n"), &["--n-eval-episodes", "5"]),
    ("zoo_hopper", None, &["--preset", "zoo", "--env", "hopper"]),
    ("zoo_ant_from_file", Some("preset = \"zoo\"\n[run]\nenv = \"ant\"\n"), &[]),
    ("zoo_swingup", None, &["--preset", "zoo"]),
    ("zoo_names", None, &["--preset", "sb3", "--use-sde", "--sde-sample-freq", "8", "--activation", "relu", "--anneal-clip", "--clip-range", "0.3"]),
    ("file_limits", Some("[ppo]\nmax_grad_norm = \"off\"\nvalue_clip = 0.3\ntarget_kl = 0.02\nnum_steps = 128\nupdate_epochs = 2\n"), &["--preset", "cleanrl", "--target-kl", "off"]),
];

/// `(config file text, flags)` of each refused input whose message is compared.
#[rustfmt::skip]
const ERRORS: &[(Option<&str>, &[&str])] = &[
    (Some("[ppo]\nlearning_rate = inf"), &[]),
    (Some("[system]\nactors = 0"), &[]),
    (Some("[ppo]\nsteps_per_actor = 0"), &[]),
    (Some("[ppo]\nsteps_per_actor = 5000000000"), &[]),
    (Some("[ppo]\nsamples_per_iteration = 0"), &[]),
    (Some("[ppo]\nsamples_per_iteration = 2049"), &[]),
    (Some("[ppo]\nsamples_per_iteration = 20000000000\n[system]\nactors = 2"), &[]),
    (Some("[ppo]\nsteps_per_actor = 512\nsamples_per_iteration = 2048"), &[]),
    (Some("[ppo]\nepochs = 0"), &[]),
    (Some("[ppo]\nminibatch_size = 0"), &[]),
    (Some("[ppo]\nminibatch_size = 4096"), &[]),
    (Some("[ppo]\nminibatch_size = 100"), &[]),
    (Some("[ppo]\nnum_minibatches = 0"), &[]),
    (Some("[ppo]\nnum_minibatches = 4096"), &[]),
    (Some("[ppo]\nminibatch_size = 64\nnum_minibatches = 32"), &[]),
    (Some("[ppo]\ngamma = 0.0"), &[]),
    (Some("[ppo]\ngamma = 1.01"), &[]),
    (Some("[ppo]\ngae_lambda = -0.1"), &[]),
    (Some("[ppo]\ngae_lambda = 1.5"), &[]),
    (Some("[ppo]\nclip = 0.0"), &[]),
    (Some("[ppo]\nclip = 1.0"), &[]),
    (Some("[ppo]\nkl_target = 0.0"), &[]),
    (Some("[ppo]\nkl_beta_init = 0.0"), &[]),
    (Some("[ppo]\nhuber_delta = -1.0"), &[]),
    (Some("[ppo]\nvalue_clip = 0.0"), &[]),
    (Some("[ppo]\nvf_coef = -0.5"), &[]),
    (Some("[ppo]\nent_coef = -0.01"), &[]),
    (Some("[ppo]\nmax_grad_norm = 0.0"), &[]),
    (Some("[ppo]\nadam_eps = 0.0"), &[]),
    (Some("[ppo]\nadam_beta1 = 1.0"), &[]),
    (Some("[ppo]\nadam_beta2 = -0.1"), &[]),
    (Some("[ppo]\nadvantage_norm_eps = 0.0"), &[]),
    (Some("[ppo]\nhidden_sizes = []"), &[]),
    (Some("[ppo]\nhidden_sizes = [64, 0]"), &[]),
    (Some("[ppo]\nhidden_sizes = [8, 8, 8, 8, 8]"), &[]),
    (Some("[ppo]\ninit_action_variance = 0.5\ninit_log_std = 0.0"), &[]),
    (Some("[ppo]\ninit_action_variance = 0.0"), &[]),
    (Some("[ppo]\ninit_log_std = nan"), &[]),
    (Some("[ppo]\nobs_clip = 0.0"), &[]),
    (Some("[ppo]\nreward_clip = -10.0"), &[]),
    (Some("[ppo]\nnorm_eps = 0.0"), &[]),
    (Some("[ppo]\ntarget_kl = 0.0"), &[]),
    (Some("[run]\ntotal_steps = 0"), &[]),
    (Some("[run]\nrun_id = \"a/b\""), &[]),
    (Some("[run]\nrun_id = \"..\""), &[]),
    (Some("[system]\nbatch_timeout_s = 0.0"), &[]),
    (Some("[system]\ncheckpoint_every = -1"), &[]),
    (Some("[system]\neval_every = 0"), &[]),
    (Some("[system]\neval_every = -1"), &[]),
    (Some("[system]\neval_episodes = 0"), &[]),
    (Some("[ppo]\ngamma = 0.9\nlearning_rat = 1e-3\n"), &[]),
    (Some("[pppo]\ngamma = 0.9\n"), &[]),
    (Some("[run]\nenv = \"foo\"\n"), &[]),
    (Some("[ppo]\nobjective = \"kl_penalty\"\n"), &[]),
    (Some("[ppo]\nmax_grad_norm = \"none\"\n"), &[]),
    (Some("[ppo]\nvalue_clip = true\n"), &[]),
    (Some("[ppo]\ngamma = 0.9\nclip = \n"), &[]),
    (Some("[ppo]\nlearning_rate = = 3\n"), &[]),
    (Some("[ppo]\nepochs = 1.5\n"), &[]),
    (Some("[ppo]\nn_epochs = 2\nepochs = 3\n"), &[]),
    (Some("preset = \"ppo2\"\n"), &[]),
    (Some("[system]\nexternal = \"yes\"\n"), &[]),
    (Some("[ppo]\ngamma = 2.0\nclip = 5.0\n[system]\nactors = 0\n[run]\ntotal_steps = 0\n"), &[]),
    (Some("[ppo]\nsteps_per_actor = 0\nepochs = 0\nlearning_rate = 0.0\n"), &[]),
    (None, &["--lr", "-0.1"]),
    (None, &["--learning-rate", "-0.1"]),
    (None, &["--actors", "0"]),
    (None, &["--actors", "65"]),
    (None, &["--env", "cartpole"]),
    (None, &["--seed", "abc"]),
    (None, &["--seed", "18446744073709551615"]),
    (None, &["--value-clip", "none"]),
    (None, &["--objective", "kl_penalty"]),
    (None, &["--log-json", "--log-format", "text"]),
    (None, &["--steps-per-actor", "512", "--samples-per-iteration", "2048"]),
    (None, &["--minibatch-size", "4096"]),
    (None, &["--minibatch-size", "64", "--num-minibatches", "32"]),
    (None, &["--init-action-variance", "0.5", "--init-log-std", "0"]),
    (None, &["--hidden-sizes", "0,64"]),
    (None, &["--hidden-sizes", "a,64"]),
    (None, &["--run-id", "a/b", "--total-steps", "2048"]),
    (None, &["--auto-resume"]),
    (None, &["--stop-after-iterations", "0"]),
    (None, &["--anneal-lr", "maybe"]),
    (None, &["--n-steps", "1", "--steps-per-actor", "2"]),
    (None, &["--batch-size", "x"]),
    (None, &["--learner-threads", "-1"]),
    (None, &["--gamma", "nan"]),
    (None, &["--gamma", "1.5"]),
    (None, &["--gae-lambda", "2"]),
    (None, &["--use-sde", "--objective", "kl-penalty"]),
    (None, &["--activation", "sigmoid"]),
    (None, &["--sde-sample-freq", "-1"]),
    (None, &["--sde-sample-freq", "4294967296"]),
    (None, &["--clip", "0"]),
    (None, &["--epochs", "0"]),
    (None, &["--steps-per-actor", "0"]),
    (None, &["--progress", "sometimes"]),
    (None, &["--max-actor-restarts", "5000000000"]),
    (None, &["--resume", "/nonexistent/run"]),
    (None, &["--resume", "runs/a", "--config", "b.toml"]),
    (None, &["--resume", "runs/a", "--run-dir", "runs/b"]),
    (None, &["--resume", "runs/a", "--preset", "sb3"]),
    (None, &["--learning-rat", "0.1"]),
    (None, &["--envs-per-actor", "0"]),
    (None, &["--envs-per-actor", "3"]),
    (None, &["--policy-lag", "2"]),
    (None, &["--eval-every", "0"]),
    (None, &["--eval-every", "-10000"]),
    (None, &["--eval-every", "1e5"]),
    (None, &["--eval-episodes", "0"]),
    (None, &["--actors", "2", "names"]),
    (None, &["--objective", "trpo", "--update-backend", "candle"]),
    (Some("[ppo]\nobjective = \"trpo\"\n[system]\nupdate_backend = \"candle\"\n"), &[]),
    (None, &["--max-kl", "0"]),
    (None, &["--cg-iterations", "0"]),
    (Some("[ppo]\ncg_damping = -1.0"), &[]),
    (None, &["--line-search-steps", "0"]),
    (None, &["--line-search-shrink", "1"]),
    (None, &["--line-search-accept-ratio", "1"]),
];

fn cli(file: Option<&Path>, args: &[&str]) -> Result<Cli, clap::Error> {
    let file_args = file
        .map(|path| vec!["--config".to_string(), path.display().to_string()])
        .unwrap_or_default();
    Cli::try_parse_from(
        std::iter::once("learner".to_string())
            .chain(file_args)
            .chain(args.iter().map(|arg| arg.to_string())),
    )
}

fn with_file<R>(text: Option<&str>, f: impl FnOnce(Option<&Path>) -> R) -> R {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("given.toml");
    if let Some(text) = text {
        std::fs::write(&path, text).unwrap();
    }
    f(text.map(|_| path.as_path()))
}

fn resolved(file: Option<&str>, args: &[&str]) -> (String, String) {
    with_file(file, |path| {
        let valid = cli(path, args).unwrap().train.resolve().unwrap();
        let bytes =
            bincode::serde::encode_to_vec(valid.config(), bincode::config::standard()).unwrap();
        let hex: String = bytes.iter().map(|byte| format!("{byte:02x}")).collect();
        (valid.to_toml_string().unwrap(), hex)
    })
}

fn refusal(file: Option<&str>, args: &[&str]) -> String {
    with_file(file, |path| {
        let message = match cli(path, args) {
            Err(error) => error.to_string(),
            Ok(cli) => match cli.train.resolve_run() {
                Ok(_) => panic!("accepted: {file:?} {args:?}"),
                Err(error) => error.to_string(),
            },
        };
        match path {
            Some(path) => message.replace(&path.display().to_string(), "FILE"),
            None => message,
        }
    })
}

fn errors_text() -> String {
    ERRORS
        .iter()
        .map(|(file, args)| {
            format!(
                "=== file {file:?}, flags {args:?}\n{}\n",
                refusal(*file, args)
            )
        })
        .collect()
}

fn names_text() -> String {
    let mut out = Vec::new();
    print_names(&mut out).unwrap();
    String::from_utf8(out).unwrap()
}

fn help_text() -> String {
    let mut command = Cli::command();
    format!(
        "{}\n=== long\n{}",
        command.render_help(),
        command.render_long_help()
    )
}

/// The captured text of `name`. With `UPDATE_FIXTURES=1`, `actual` is written as the new
/// capture first: for a deliberate change of an outward form, reviewed in the fixtures' diff.
fn fixture_or_update(name: &str, actual: &str) -> String {
    let path = Path::new(DIR).join(name);
    if std::env::var_os("UPDATE_FIXTURES").is_some_and(|v| v == "1") {
        std::fs::write(&path, actual).unwrap_or_else(|error| panic!("{}: {error}", path.display()));
    }
    std::fs::read_to_string(&path).unwrap_or_else(|error| panic!("{}: {error}", path.display()))
}

/// Each case's config.toml and bincode encoding are the captured ones.
#[test]
fn resolved_configs_match_the_fixtures() {
    let mut hexes = String::new();
    let resolved: Vec<_> = CONFIGS
        .iter()
        .map(|(name, file, args)| {
            let (toml, hex) = resolved(*file, args);
            hexes.push_str(&format!("{name} {hex}\n"));
            (name, toml, hex)
        })
        .collect();
    let encodings = fixture_or_update("bincode.txt", &hexes);
    for (name, toml, hex) in resolved {
        assert_eq!(
            toml,
            fixture_or_update(&format!("{name}.toml"), &toml),
            "{name}"
        );
        let captured = encodings
            .lines()
            .find_map(|line| line.strip_prefix(&format!("{name} ")))
            .unwrap_or_else(|| panic!("{name} is not in bincode.txt"));
        assert_eq!(hex, captured, "{name}");
    }
}

/// Every refusal's message is the captured one.
#[test]
fn refusals_match_the_fixture() {
    let text = errors_text();
    assert_eq!(text, fixture_or_update("errors.txt", &text));
}

/// `learner names` prints the captured table.
#[test]
fn names_match_the_fixture() {
    let text = names_text();
    assert_eq!(text, fixture_or_update("names.txt", &text));
}

/// `learner -h` and `learner --help` print the captured text.
#[test]
fn help_matches_the_fixture() {
    let text = help_text();
    assert_eq!(text, fixture_or_update("help.txt", &text));
}
