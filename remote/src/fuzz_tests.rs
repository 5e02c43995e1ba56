//! Seeded property tests of what the bridges read from the network: frames, the rollout and
//! weights headers, a rollout frame's body and the zenoh keys. Each takes valid inputs and
//! thousands of mutations of them; a decoder must refuse what it cannot read, without a panic
//! and without allocating, and what it accepts must encode back to the same bytes.

use crate::codec::{
    decode_rollout_header, decode_weights_header, encode_rollout_header, encode_weights_header,
    ROLLOUT_HEADER_BYTES,
};
use crate::frame::{Address, Frame, Kind, RunKey};
use crate::keys::{actor_session, parse_actor_session, parse_up, up};
use crate::learner_side::rollout_parts;
use protocol::{RolloutHeader, RunNames, WeightsHeader, MAX_ACTORS, MAX_HIDDEN_LAYERS};
use rng::fuzz::{hex, rounds, LargestAllocation, Mutator};

const KINDS: [Kind; 5] = [
    Kind::Rollout,
    Kind::Control,
    Kind::Weights,
    Kind::Restore,
    Kind::Welcome,
];

fn key() -> RunKey {
    RunKey::derive(b"the property tests' shared secret", "run-fuzz")
}

/// `decode` on `bytes`, which must allocate nothing (no length it reads is trusted to size a
/// buffer).
fn without_allocating<T>(what: &str, bytes: &[u8], decode: impl FnOnce() -> T) -> T {
    let (value, largest) = LargestAllocation::during(decode);
    assert_eq!(
        largest,
        0,
        "{what}: allocated {largest} bytes for {}",
        hex(bytes)
    );
    value
}

/// Invariant: an authentic frame decodes to what was encoded, and no change to it is accepted:
/// each bit flipped, each truncation, random edits (bytes inserted, deleted, overwritten, words
/// set to edge values), random bytes, and random bytes behind a valid header (so the tag is what
/// refuses them). 8 frames × (every bit, every length, 2500 edits) + 2 × 4000 random inputs.
#[test]
fn no_change_to_an_authentic_frame_is_accepted() {
    let key = key();
    let mut m = Mutator::new(0xF4A3_0001);
    for case in 0..8 {
        let body = m.random(160);
        let (kind, actor_id) = (KINDS[case % KINDS.len()], m.integer() as u32);
        let address = Address {
            from: u128_of(&mut m),
            to: u128_of(&mut m),
            seq: m.integer(),
        };
        let frame = key.encode(kind, actor_id, address, &[&body]);
        let decoded = without_allocating("frame", &frame, || key.decode(&frame));
        let expected = Frame {
            kind,
            actor_id,
            address,
            body: &body,
        };
        assert_eq!(decoded, Ok(expected), "case {case}: {}", hex(&frame));
        let refused = |bad: &[u8], what: &str| {
            if bad != frame {
                let decoded = without_allocating(what, bad, || key.decode(bad));
                assert!(
                    decoded.is_err(),
                    "case {case}, {what}: accepted {}",
                    hex(bad)
                );
            }
        };
        for bit in 0..8 * frame.len() {
            let mut bad = frame.clone();
            bad[bit / 8] ^= 1 << (bit % 8);
            refused(&bad, &format!("bit {bit} flipped"));
        }
        for len in 0..frame.len() {
            refused(&frame[..len], &format!("truncated to {len}"));
        }
        for i in 0..rounds(2500) {
            refused(&m.mutate(&frame), &format!("edit {i}"));
        }
    }
    let header = &key.encode(Kind::Control, 0, Address::default(), &[])[..64];
    for i in 0..rounds(4000) {
        let random = m.random(300);
        for bad in [random.clone(), [header, &random].concat()] {
            let decoded = without_allocating("random", &bad, || key.decode(&bad));
            assert!(decoded.is_err(), "random {i}: accepted {}", hex(&bad));
        }
    }
}

fn u128_of(m: &mut Mutator) -> u128 {
    (m.integer() as u128) << 64 | m.integer() as u128
}

fn random_rollout_header(m: &mut Mutator) -> RolloutHeader {
    RolloutHeader {
        protocol_version: m.integer() as u32,
        run_tag: m.integer(),
        actor_id: m.integer() as u32,
        incarnation: m.integer() as u32,
        policy_version: m.integer(),
        batch: m.integer(),
        batch_seq: m.integer(),
        env_code: m.integer() as u32,
        obs_dim: m.integer() as u32,
        act_dim: m.integer() as u32,
        steps: m.integer() as u32,
        envs: m.integer() as u32,
        episodes_finished: m.integer() as u32,
        non_finite_steps: m.integer() as u32,
        // Any bits, NaNs included: the codec carries bits, it does not judge them.
        collect_seconds: f32::from_bits(m.integer() as u32),
        pid: m.integer() as u32,
        node_id: u128_of(m),
    }
}

fn random_weights_header(m: &mut Mutator) -> WeightsHeader {
    let mut h = WeightsHeader {
        protocol_version: m.integer() as u32,
        run_tag: m.integer(),
        policy_version: m.integer(),
        batch: m.integer(),
        command: m.integer() as u32,
        env_code: m.integer() as u32,
        obs_dim: m.integer() as u32,
        act_dim: m.integer() as u32,
        steps_per_actor: m.integer() as u32,
        envs_per_actor: m.integer() as u32,
        hidden_layers: m.integer() as u32,
        tanh_mean: m.integer() as u32,
        normalize_obs: m.integer() as u32,
        obs_clip: f32::from_bits(m.integer() as u32),
        norm_eps: f32::from_bits(m.integer() as u32),
        actors: m.integer() as u32,
        ..WeightsHeader::default()
    };
    for i in 0..MAX_HIDDEN_LAYERS {
        h.hidden[i] = m.integer() as u32;
    }
    for i in 0..MAX_ACTORS {
        h.admitted_pids[i] = m.integer() as u32;
        h.admitted_nodes[i] = u128_of(m);
        h.incarnations[i] = m.integer() as u32;
    }
    h
}

/// A header decoder's check of some bytes, named by the second argument.
type Check<'a> = &'a dyn Fn(&[u8], &str);

/// Checks one header decoder on `bytes`: it reads a header exactly when there are enough bytes
/// for one, allocates nothing, and what it reads encodes back to the bytes it took (the rest is
/// handed on untouched).
fn check_header<H>(
    what: &str,
    bytes: &[u8],
    header_len: usize,
    decode: impl Fn(&[u8]) -> Option<(H, &[u8])>,
    encode: impl Fn(&H) -> Vec<u8>,
) {
    match without_allocating(what, bytes, || decode(bytes)) {
        None => assert!(
            bytes.len() < header_len,
            "{what}: {} bytes refused: {}",
            bytes.len(),
            hex(bytes)
        ),
        Some((header, rest)) => assert_eq!(
            [encode(&header), rest.to_vec()].concat(),
            bytes,
            "{what}: does not encode back: {}",
            hex(bytes)
        ),
    }
}

/// Invariant: both headers, with random field values (edge values, NaN bits) and a payload
/// behind them, survive every truncation and 3000 edits each as [`check_header`] says; so do
/// random bytes. 20 headers of each kind × (every length, 3000 edits) + 3000 random inputs.
#[test]
fn headers_decode_exactly_what_they_encode() {
    let mut m = Mutator::new(0xF4A3_0002);
    let weights_len = encode_weights_header(&WeightsHeader::default()).len();
    let rollout = |bytes: &[u8], what: &str| {
        check_header(
            what,
            bytes,
            ROLLOUT_HEADER_BYTES,
            decode_rollout_header,
            encode_rollout_header,
        )
    };
    let weights = |bytes: &[u8], what: &str| {
        check_header(
            what,
            bytes,
            weights_len,
            decode_weights_header,
            encode_weights_header,
        )
    };
    for case in 0..20 {
        let payload = m.random(64);
        let valid_rollout = [
            encode_rollout_header(&random_rollout_header(&mut m)),
            payload.clone(),
        ]
        .concat();
        let valid_weights = [
            encode_weights_header(&random_weights_header(&mut m)),
            payload,
        ]
        .concat();
        let decoders: [(&str, &[u8], Check); 2] = [
            ("rollout", &valid_rollout, &rollout),
            ("weights", &valid_weights, &weights),
        ];
        for (what, valid, check) in decoders {
            for len in 0..=valid.len() {
                check(
                    &valid[..len],
                    &format!("{what} header {case} truncated to {len}"),
                );
            }
            for i in 0..rounds(3000) {
                check(&m.mutate(valid), &format!("{what} header {case}, edit {i}"));
            }
        }
    }
    for i in 0..rounds(3000) {
        let random = m.random(2 * weights_len);
        rollout(&random, &format!("random {i}"));
        weights(&random, &format!("random {i}"));
    }
}

/// Invariant: the learner's bridge takes an authentic rollout frame's body apart only when it is
/// a whole header and whole floats, and then into exactly the bytes it was; anything else is an
/// error, not a panic. 20 bodies × (every length, 3000 edits), each sent as an authentic frame.
#[test]
fn an_authentic_but_malformed_rollout_body_is_refused() {
    let key = key();
    let mut m = Mutator::new(0xF4A3_0003);
    for case in 0..20 {
        let floats = 4 * m.below(16);
        let valid = [
            encode_rollout_header(&random_rollout_header(&mut m)),
            m.bytes(floats),
        ]
        .concat();
        let mut bodies: Vec<Vec<u8>> = (0..=valid.len()).map(|len| valid[..len].to_vec()).collect();
        bodies.extend((0..3000).map(|_| m.mutate(&valid)));
        for (i, body) in bodies.iter().enumerate() {
            let frame = key.encode(Kind::Rollout, 1, Address::default(), &[body]);
            let decoded = key.decode(&frame).expect("an authentic frame");
            let whole = body.len() >= ROLLOUT_HEADER_BYTES
                && (body.len() - ROLLOUT_HEADER_BYTES).is_multiple_of(4);
            let what = || format!("case {case}, body {i}: {}", hex(body));
            match rollout_parts(decoded.body) {
                Err(_) => assert!(!whole, "{}: refused", what()),
                Ok((header, payload)) => {
                    assert!(whole, "{}: accepted", what());
                    assert_eq!(
                        [encode_rollout_header(&header), payload.to_vec()].concat(),
                        *body,
                        "{}",
                        what()
                    );
                }
            }
        }
    }
}

/// A random valid run id: 1 to 37 of the characters `RunNames` allows.
fn run_id(m: &mut Mutator) -> String {
    const CHARS: &[u8] = b"abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_";
    let len = 1 + m.below(protocol::services::MAX_RUN_ID_LEN);
    (0..len)
        .map(|_| CHARS[m.below(CHARS.len())] as char)
        .collect()
}

/// Tokens that make keys look almost right: separators, signs, leading zeros, hex digits out of
/// range or in the wrong case, the keys' literal segments, a wildcard, a number past `u32`.
const KEY_TOKENS: &[&str] = &[
    "/",
    "+",
    "-",
    "0",
    "00",
    "7",
    "a",
    "f",
    "g",
    "A",
    "F",
    "ppo",
    "up",
    "down",
    "welcome",
    "alive",
    "actor",
    "*",
    " ",
    "é",
    "4294967296",
];

/// Invariant: the two parsers read back each key their encoders make, and a mutated or random
/// key only when it is exactly the key of what it parses to (so `ppo/r/up/+7`, `x/7` or a
/// session in upper case are no actor's keys). 30 runs × 2 keys × 1500 edits + 3000 random keys.
#[test]
fn keys_parse_only_as_their_encoders_write_them() {
    let mut m = Mutator::new(0xF4A3_0004);
    // What each parser makes of `key`, encoded again by its encoder (`None`: refused).
    let again = |key: &str| -> [Option<String>; 2] {
        let names = |run: Option<&str>| run.and_then(|run| RunNames::new(run).ok());
        let run = names(key.split('/').nth(1));
        // A parse whose run is not a run id encodes to no key at all.
        let encode = |names: Option<&RunNames>, encode: &dyn Fn(&RunNames) -> String| {
            names.map_or_else(|| "<not a run id>".to_owned(), encode)
        };
        [
            parse_up(key).map(|id| encode(run.as_ref(), &|n| up(n, id))),
            parse_actor_session(key).map(|(r, id, session)| {
                encode(names(Some(r)).as_ref(), &|n| actor_session(n, id, session))
            }),
        ]
    };
    let check = |key: &str, what: &str| {
        for encoded in again(key).into_iter().flatten() {
            assert_eq!(encoded, key, "{what}: {key:?} ({})", hex(key.as_bytes()));
        }
    };
    for case in 0..30 {
        let names = RunNames::new(&run_id(&mut m)).unwrap();
        let (id, session) = (m.integer() as u32, u128_of(&mut m));
        let keys = [up(&names, id), actor_session(&names, id, session)];
        for (which, key) in keys.iter().enumerate() {
            let parsed = again(key);
            for (parser, encoded) in parsed.iter().enumerate() {
                let expected = (parser == which).then(|| key.clone());
                assert_eq!(
                    *encoded, expected,
                    "case {case}: parser {parser} on {key:?}"
                );
            }
            for i in 0..rounds(1500) {
                let bad = m.mutate_with(key.as_bytes(), KEY_TOKENS);
                check(
                    &String::from_utf8_lossy(&bad),
                    &format!("case {case}, key {which}, edit {i}"),
                );
            }
        }
    }
    for i in 0..rounds(3000) {
        let random = m.random(80);
        check(&String::from_utf8_lossy(&random), &format!("random {i}"));
    }
}
