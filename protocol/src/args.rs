//! The actor's command line, defined once: the `actor` binary parses it, the learner renders it
//! for the actors it spawns ([`ActorArgs::to_args`]), and so does `learner bench` for its remote
//! actors and for `actor bench` ([`ActorBenchArgs`]).

use crate::EnvId;
use std::ffi::OsString;
use std::path::PathBuf;

/// `--seed` when none is given.
pub const DEFAULT_SEED: u64 = 1;

/// `--connect-timeout-s` when none is given.
pub const DEFAULT_CONNECT_TIMEOUT_S: f64 = 30.0;

/// The flags of an actor process (`actor --help` lists them with these doc lines).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct ActorArgs {
    /// The run to join (the learner's `--run-id`).
    #[arg(long)]
    pub run_id: String,
    /// This actor's id, 0..N.
    #[arg(long)]
    pub actor_id: u32,
    /// Environment: pendulum-swingup, ant, half-cheetah, hopper or walker2d.
    #[arg(long, value_parser = EnvId::value_parser(), hide_possible_values = true)]
    pub env: EnvId,
    /// Base seed of the run; the actor's stream is derived from it, its id and incarnation.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// How many times this actor id was started before (set by the learner on restarts).
    #[arg(long, default_value_t = 0)]
    pub incarnation: u32,
    /// Seconds to wait for the learner's services to appear.
    #[arg(long, default_value_t = DEFAULT_CONNECT_TIMEOUT_S)]
    pub connect_timeout_s: f64,
    /// Log JSON lines instead of human-readable text.
    #[arg(long)]
    pub log_json: bool,
    /// Join a learner on another host over zenoh, e.g. tcp/learner-host:7447 (its --listen).
    #[arg(long, value_name = "ENDPOINT", requires = "key_file")]
    pub connect: Option<String>,
    /// The run's shared secret (the learner's --key-file, copied here; mode 0600).
    #[arg(long, value_name = "FILE", requires = "connect")]
    pub key_file: Option<PathBuf>,
}

impl ActorArgs {
    /// Actor `actor_id` of run `run_id` on `env`, every other flag at its default: a first start
    /// on the learner's host.
    pub fn new(run_id: &str, actor_id: u32, env: EnvId) -> Self {
        Self {
            run_id: run_id.to_owned(),
            actor_id,
            env,
            seed: DEFAULT_SEED,
            incarnation: 0,
            connect_timeout_s: DEFAULT_CONNECT_TIMEOUT_S,
            log_json: false,
            connect: None,
            key_file: None,
        }
    }

    /// The command line that parses back to these flags, every value given. It starts with
    /// `--run-id R --actor-id N `, by which a process list finds an actor.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = [
            ("--run-id", self.run_id.clone()),
            ("--actor-id", self.actor_id.to_string()),
            ("--env", self.env.name().to_owned()),
            ("--seed", self.seed.to_string()),
            ("--incarnation", self.incarnation.to_string()),
            // `Display` of an f64 is the shortest text that parses back to the same value.
            ("--connect-timeout-s", self.connect_timeout_s.to_string()),
        ]
        .into_iter()
        .flat_map(|(flag, value)| [flag.into(), value.into()])
        .collect();
        if self.log_json {
            args.push("--log-json".into());
        }
        if let Some(endpoint) = &self.connect {
            args.extend(["--connect".into(), endpoint.into()]);
        }
        if let Some(key_file) = &self.key_file {
            args.extend(["--key-file".into(), key_file.into()]);
        }
        args
    }
}

/// `actor bench`: what `learner bench` runs in an actor process.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct ActorBenchArgs {
    /// The measurement, as the JSON of `protocol::bench::ActorBenchSpec`.
    #[arg(long)]
    pub spec: String,
}

impl ActorBenchArgs {
    /// The first argument that makes an actor process run the bench instead of joining a run.
    pub const SUBCOMMAND: &'static str = "bench";

    /// The command line of `actor bench` with these flags, the subcommand first.
    pub fn to_args(&self) -> Vec<OsString> {
        vec![
            Self::SUBCOMMAND.into(),
            "--spec".into(),
            self.spec.clone().into(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Actor {
        #[command(flatten)]
        args: ActorArgs,
    }

    #[derive(Debug, Parser)]
    struct Bench {
        #[command(flatten)]
        args: ActorBenchArgs,
    }

    fn parse(args: &ActorArgs) -> ActorArgs {
        let argv = std::iter::once(OsString::from("actor")).chain(args.to_args());
        Actor::try_parse_from(argv).unwrap().args
    }

    /// Invariant: the rendered command line parses back to the same flags, every field set
    /// away from its default, optional ones given and not.
    #[test]
    fn actor_args_round_trip() {
        let local = ActorArgs::new("run-1", 3, EnvId::PendulumSwingup);
        assert_eq!(parse(&local), local);
        let remote = ActorArgs {
            seed: u64::MAX,
            incarnation: 7,
            connect_timeout_s: 0.1 + 0.2,
            log_json: true,
            connect: Some("tcp/learner-host:7447".into()),
            key_file: Some(PathBuf::from("/etc/ppo/run key")),
            ..ActorArgs::new("a_run-2", 63, EnvId::Ant)
        };
        assert_eq!(parse(&remote), remote);
    }

    /// Invariant: the defaults a learner renders are the ones an actor parses without flags.
    #[test]
    fn defaults_are_the_parsers() {
        let parsed =
            Actor::try_parse_from(["actor", "--run-id", "r", "--actor-id", "0", "--env", "ant"])
                .unwrap();
        assert_eq!(parsed.args, ActorArgs::new("r", 0, EnvId::Ant));
    }

    /// Invariant: the command line starts as a process list finds an actor by.
    #[test]
    fn the_actor_is_found_by_its_first_flags() {
        let args = ActorArgs::new("r", 2, EnvId::Ant).to_args();
        let line: Vec<_> = args.iter().map(|a| a.to_str().unwrap()).collect();
        assert!(line.join(" ").starts_with("--run-id r --actor-id 2 "));
    }

    /// Invariant: an unknown environment is refused, listing the allowed ones.
    #[test]
    fn unknown_env_is_refused() {
        let error = Actor::try_parse_from([
            "actor",
            "--run-id",
            "r",
            "--actor-id",
            "0",
            "--env",
            "humanoid",
        ])
        .unwrap_err()
        .to_string();
        assert!(
            error.contains("pendulum-swingup") && error.contains("ant"),
            "{error}"
        );
    }

    /// Invariant: the bench's command line parses back after its subcommand.
    #[test]
    fn bench_args_round_trip() {
        let args = ActorBenchArgs {
            spec: r#"{"seed": 1, "policy": {"hidden_sizes": [64, 64]}}"#.into(),
        };
        let argv = args.to_args();
        assert_eq!(argv[0], ActorBenchArgs::SUBCOMMAND);
        let parsed = Bench::try_parse_from(
            std::iter::once("actor bench".into()).chain(argv.into_iter().skip(1)),
        )
        .unwrap();
        assert_eq!(parsed.args, args);
    }
}
