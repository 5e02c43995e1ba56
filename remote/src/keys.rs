//! The zenoh key expressions of a run, and the session settings both sides use.

use crate::RemoteError;
use protocol::RunNames;

/// Actor `actor_id` → learner: its control messages and rollout batches.
pub fn up(names: &RunNames, actor_id: u32) -> String {
    format!("ppo/{}/up/{actor_id}", names.run_id())
}

/// What the learner listens to: every run's `up`, so that another run's actor connecting here
/// is heard, and refused with a reason, rather than ignored.
pub const ANY_UP: &str = "ppo/*/up/*";

/// Learner → every remote actor: the weights.
pub fn weights(names: &RunNames) -> String {
    format!("ppo/{}/down/weights", names.run_id())
}

/// Learner → remote actor `actor_id`: the episode snapshot of a resumed run.
pub fn restore(names: &RunNames, actor_id: u32) -> String {
    format!("ppo/{}/down/restore/{actor_id}", names.run_id())
}

/// The learner's liveliness token: present while it runs.
pub fn learner_alive(names: &RunNames) -> String {
    format!("ppo/{}/alive/learner", names.run_id())
}

/// A remote actor bridge's liveliness token, from its start to its end: `…/actor/<id>/<session>`
/// (its [`crate::frame::Address::from`]). While it lives, the learner keeps the proxy of the
/// process that spoke in that session; it also lets a learner log an actor of another run that
/// connected to its endpoint (such an actor never sends a frame, as no learner of its run answers).
pub fn actor_session(names: &RunNames, actor_id: u32, session: u128) -> String {
    format!("ppo/{}/actor/{actor_id}/{session:032x}", names.run_id())
}

/// Every run's [`actor_session`] tokens.
pub const ANY_ACTOR_SESSION: &str = "ppo/*/actor/*/*";

/// The run id, actor id and session of an [`actor_session`] key.
pub fn parse_actor_session(key: &str) -> Option<(&str, u32, u128)> {
    match segments(key)[..] {
        ["ppo", run, "actor", actor, session] => Some((run, actor_id(actor)?, hex_u128(session)?)),
        _ => None,
    }
}

/// Learner → the bridge of actor `actor_id` whose session is `session`: its welcome.
pub fn welcome(names: &RunNames, actor_id: u32, session: u128) -> String {
    format!(
        "ppo/{}/down/welcome/{actor_id}/{session:032x}",
        names.run_id()
    )
}

/// A 128-bit number written as the keys write it: 32 lower-case hex digits.
fn hex_u128(text: &str) -> Option<u128> {
    (text.len() == 32 && text.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')))
        .then(|| u128::from_str_radix(text, 16).ok())
        .flatten()
}

/// The `/`-separated segments of `key`, if its second is a run id (`RunNames` would accept it).
///
/// NOTE: the keys are parsed whole and every number as the key functions write it, so that a
/// key parses only if it is the key of what it parses to: `ppo/r/up/+7` or `x/7` is no actor's.
fn segments(key: &str) -> Vec<&str> {
    let segments: Vec<&str> = key.split('/').collect();
    match segments.get(1) {
        Some(run) if RunNames::new(run).is_ok() => segments,
        _ => Vec::new(),
    }
}

/// An actor id written as [`up`] writes it: decimal, no sign, no leading zero.
fn actor_id(text: &str) -> Option<u32> {
    let id: u32 = text.parse().ok()?;
    (id.to_string() == text).then_some(id)
}

/// The actor id of an [`up`] key.
pub fn parse_up(key: &str) -> Option<u32> {
    match segments(key)[..] {
        ["ppo", _, "up", actor] => actor_id(actor),
        _ => None,
    }
}

/// Peer mode on both sides, no scouting (the endpoints are given), and a link lease short
/// enough that a dead host is noticed within seconds.
/// Why `endpoint` is not one this build of zenoh can use, or `None`: `tcp/HOST:PORT` (the one
/// transport built in), HOST a name or an address (`[…]` for IPv6), PORT 0 to 65535; zenoh's
/// own message for a bad one is a JSON5 dump naming its source files.
pub fn endpoint_problem(endpoint: &str) -> Option<String> {
    // zenoh's metadata (`?…`) and configuration (`#…`) suffixes are not part of the address.
    let address = endpoint.split(['?', '#']).next().unwrap_or_default();
    let Some(("tcp", host_port)) = address.split_once('/') else {
        return Some(format!(
            "{endpoint:?} is not a zenoh endpoint of the form tcp/HOST:PORT (only TCP is built in)"
        ));
    };
    let Some((host, port)) = host_port.rsplit_once(':') else {
        return Some(format!("{endpoint:?} names no port: tcp/HOST:PORT"));
    };
    if host.trim().is_empty() {
        return Some(format!("{endpoint:?} names no host: tcp/HOST:PORT"));
    }
    if port.parse::<u16>().is_err() {
        return Some(format!(
            "{endpoint:?} has port {port:?}: a port is a number from 0 to 65535"
        ));
    }
    None
}

pub fn session_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, RemoteError> {
    let mut config = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| RemoteError::Config(format!("zenoh {key} = {value}: {e}")))
    };
    let list = |endpoints: &[String]| {
        let quoted: Vec<String> = endpoints.iter().map(|e| format!("{e:?}")).collect();
        format!("[{}]", quoted.join(","))
    };
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    set("listen/endpoints", list(listen))?;
    set("connect/endpoints", list(connect))?;
    // A remote actor started before its learner keeps trying; so does one whose learner restarted.
    set("connect/timeout_ms", "-1".into())?;
    set("connect/exit_on_failure", "false".into())?;
    // Retry soon (zenoh waits 1 s, then up to 4 s): an actor started with its learner joins at
    // once, and a restarted learner is found within a second.
    set(
        "connect/retry",
        "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }".into(),
    )?;
    set("transport/link/tx/lease", LEASE_MS.to_string())?;
    // Above the frame limit, so an oversized message still reaches the bridge to be counted;
    // beyond this zenoh drops it itself.
    set(
        "transport/link/rx/max_message_size",
        (2 * crate::frame::MAX_FRAME_BYTES).to_string(),
    )?;
    Ok(config)
}

/// How long a silent link lives (zenoh's default is 10 s).
pub const LEASE_MS: u64 = 3000;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_parse_back() {
        let names = RunNames::new("run-a").unwrap();
        assert_eq!(parse_up(&up(&names, 12)), Some(12));
        assert_eq!(
            parse_actor_session(&actor_session(&names, 3, 0xabc << 90)),
            Some(("run-a", 3, 0xabc << 90))
        );
        assert_eq!(parse_up("ppo/run-a/up/x"), None);
    }

    /// Regression (found by `fuzz_tests::keys_parse_only_as_their_encoders_write_them`): the
    /// parsers read only the last segments, so an `up` key parsed as another kind, `x/7` and
    /// `ppo/r/up/+7` as actor 7's, and a number of any length or case as a node id.
    #[test]
    fn keys_of_other_shapes_are_no_actors() {
        let node = "0".repeat(31) + "1";
        for key in [
            "x/7",
            "ppo/r/up/+7",
            "ppo/r/up/07",
            "ppo/r/up/7/x",
            "ppo/r a/up/7",
        ] {
            assert_eq!(parse_up(key), None, "{key}");
        }
        for key in [
            format!("ppo/r/actor/7/{}A", "0".repeat(31)),
            "ppo/r/actor/7/1".into(),
            format!("ppo/r/actor/+7/{node}"),
            format!("ppo/r/other/7/{node}"),
            format!("x/r/actor/7/{node}"),
            format!("ppo/r/actor/7/{node}/x"),
        ] {
            assert_eq!(parse_actor_session(&key), None, "{key}");
        }
        assert_eq!(
            parse_actor_session(&format!("ppo/r/actor/7/{node}")),
            Some(("r", 7, 1))
        );
    }

    /// Invariant: the session settings are accepted by zenoh's own config parser.
    #[test]
    fn endpoints_are_checked_before_zenoh_sees_them() {
        for good in [
            "tcp/0.0.0.0:7447",
            "tcp/learner-host:7447",
            "tcp/[::1]:0",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert_eq!(endpoint_problem(good), None, "{good}");
        }
        for (bad, says) in [
            ("garbage", "not a zenoh endpoint"),
            ("udp/127.0.0.1:7447", "only TCP"),
            ("tcp/127.0.0.1", "no port"),
            ("tcp/:7447", "no host"),
            ("tcp/127.0.0.1:99999", "from 0 to 65535"),
            ("tcp/127.0.0.1:x", "from 0 to 65535"),
        ] {
            let problem = endpoint_problem(bad).unwrap_or_default();
            assert!(problem.contains(says), "{bad}: {problem}");
        }
    }

    #[test]
    fn session_config_is_valid() {
        session_config(&["tcp/127.0.0.1:0".into()], &[]).unwrap();
        session_config(&[], &["tcp/127.0.0.1:7447".into()]).unwrap();
    }
}
