//! Seeded property tests of the bincode messages: control and restore messages, episode
//! snapshots and their lanes. From valid encodings and thousands of mutations of them, a decode
//! is an error or a value that encodes and decodes to itself, never a panic, and it allocates at
//! most what its limit allows whatever length the bytes declare.
//!
//! NOTE: the property is on values, not bytes: bincode reads a variable-length integer written
//! wider than it needs (`fb 05 00` for 5), so bytes that decode need not be the ones `encode`
//! writes.

use crate::control::MAX_CONTROL_MESSAGE_BYTES;
use crate::snapshot::{decode_lanes, encode_lanes, RngState};
use crate::{ActorHello, ActorMessage, EnvId, EpisodeSnapshot, GoodbyeReason, RestoreMessage};
use rng::fuzz::{hex, rounds, splice, LargestAllocation, Mutator};

/// The most a snapshot's decode may allocate at once: what serde reserves ahead for a sequence
/// of a declared length (1 MiB), or the elements actually read.
fn snapshot_allocation_bound(input: &[u8]) -> usize {
    (1 << 20) + 16 * input.len()
}

/// `valid` mutated `edits` times, each truncation of it, and its length prefixes declared huge:
/// at every position, one byte replaced by a variable-length integer of an edge value in each
/// of bincode's widths (`fb` u16, `fc` u32, `fd` u64), so every length the message has is
/// tried at 0, at its type's maximum and at random values.
fn inputs(m: &mut Mutator, valid: &[u8], edits: usize) -> Vec<Vec<u8>> {
    let mut inputs: Vec<Vec<u8>> = (0..valid.len()).map(|len| valid[..len].to_vec()).collect();
    for at in 0..valid.len() {
        let value = m.integer().to_le_bytes();
        let (marker, width) = [(0xfb, 2), (0xfc, 4), (0xfd, 8)][m.below(3)];
        let varint = [&[marker][..], &value[..width]].concat();
        inputs.push(splice(valid, at, 1, &varint));
    }
    inputs.extend((0..edits).map(|_| m.mutate(valid)));
    inputs
}

fn text(m: &mut Mutator) -> String {
    const PIECES: [&str; 6] = ["run", "-", "é", "\0", "🦀", "x"];
    (0..m.below(12))
        .map(|_| PIECES[m.below(PIECES.len())])
        .collect()
}

fn env(m: &mut Mutator) -> EnvId {
    EnvId::ALL[m.below(EnvId::ALL.len())]
}

fn random_message(m: &mut Mutator) -> ActorMessage {
    let (actor_id, incarnation) = (m.integer() as u32, m.integer() as u32);
    match m.below(3) {
        0 => ActorMessage::Hello(ActorHello {
            protocol_version: m.integer() as u32,
            run_id: text(m),
            actor_id,
            incarnation,
            env: env(m),
            obs_dim: m.integer() as u32,
            act_dim: m.integer() as u32,
            pid: m.integer() as u32,
            node_id: (m.integer() as u128) << 64 | m.integer() as u128,
            pid_namespace: m.integer(),
        }),
        1 => ActorMessage::Goodbye {
            actor_id,
            incarnation,
            reason: match m.below(3) {
                0 => GoodbyeReason::Stopped,
                1 => GoodbyeReason::Signal,
                _ => GoodbyeReason::Error(text(m)),
            },
        },
        _ => ActorMessage::Snapshot {
            actor_id,
            incarnation,
            node_id: m.integer() as u128,
            batch: m.integer(),
            state: m.random(48),
        },
    }
}

/// Invariant: a control message or restore message decodes to an error or to a message that
/// encodes and decodes to itself, allocating at most the messages' limit. 120 messages ×
/// (every length, every length prefix huge, 1500 edits) + 5000 random inputs, for each type.
#[test]
fn control_messages_decode_to_errors_or_themselves() {
    let mut m = Mutator::new(0xF4A3_0101);
    let check_control = |bytes: &[u8], what: &str| {
        let (decoded, largest) = LargestAllocation::during(|| ActorMessage::decode(bytes));
        assert!(
            largest <= MAX_CONTROL_MESSAGE_BYTES,
            "{what}: {largest} bytes allocated for {}",
            hex(bytes)
        );
        if let Ok(message) = decoded {
            let again = message.encode().map(|b| ActorMessage::decode(&b));
            assert!(
                matches!(&again, Ok(Ok(m)) if *m == message),
                "{what}: {message:?} encodes to {again:?}; input {}",
                hex(bytes)
            );
        }
    };
    let check_restore = |bytes: &[u8], what: &str| {
        let (decoded, largest) = LargestAllocation::during(|| RestoreMessage::decode(bytes));
        assert!(
            largest <= MAX_CONTROL_MESSAGE_BYTES,
            "{what}: {largest} bytes allocated for {}",
            hex(bytes)
        );
        if let Ok(message) = decoded {
            let again = message.encode().map(|b| RestoreMessage::decode(&b));
            assert!(
                matches!(&again, Ok(Ok(m)) if *m == message),
                "{what}: {message:?} encodes to {again:?}; input {}",
                hex(bytes)
            );
        }
    };
    for case in 0..120 {
        let message = random_message(&mut m);
        let valid = message.encode().unwrap();
        assert_eq!(ActorMessage::decode(&valid), Ok(message), "case {case}");
        for (i, bytes) in inputs(&mut m, &valid, 1500).iter().enumerate() {
            check_control(bytes, &format!("control {case}, input {i}"));
        }
        let restore = RestoreMessage {
            actor_id: m.integer() as u32,
            node_id: m.integer() as u128,
            batch: m.integer(),
            state: m.random(48),
        };
        let valid = restore.encode().unwrap();
        assert_eq!(RestoreMessage::decode(&valid), Ok(restore), "case {case}");
        for (i, bytes) in inputs(&mut m, &valid, 1500).iter().enumerate() {
            check_restore(bytes, &format!("restore {case}, input {i}"));
        }
    }
    for i in 0..rounds(5000) {
        let random = m.random(120);
        check_control(&random, &format!("random {i}"));
        check_restore(&random, &format!("random {i}"));
    }
}

fn rng_state(m: &mut Mutator) -> RngState {
    RngState {
        state: [m.integer(), m.integer()],
        spare_normal: (m.below(2) == 0).then(|| m.integer()),
    }
}

/// A snapshot of random content, its floats any bits (NaN included): decoding does not judge
/// values, [`EpisodeSnapshot::check`] judges lengths.
fn random_snapshot(m: &mut Mutator) -> EpisodeSnapshot {
    let floats = |m: &mut Mutator| -> Vec<f32> {
        let len = m.below(12);
        (0..len)
            .map(|_| f32::from_bits(m.integer() as u32))
            .collect()
    };
    EpisodeSnapshot {
        format: EpisodeSnapshot::FORMAT,
        env: env(m),
        rng: rng_state(m),
        episode_rng: rng_state(m),
        episode_actions: floats(m),
        episode_return: f64::from_bits(m.integer()),
        episode_length: m.integer() as u32,
        obs: floats(m),
    }
}

/// Invariant: a snapshot or a message of lanes decodes to an error or to snapshots that encode
/// and decode to the same bytes (compared as bytes: a NaN is not equal to itself), of this
/// format, that [`EpisodeSnapshot::check`] judges without a panic; each decode allocates at most
/// [`snapshot_allocation_bound`]. 150 messages of 0 to 3 lanes × (every length, every length
/// prefix huge, 2000 edits) + 5000 random inputs.
#[test]
fn snapshots_decode_to_errors_or_themselves() {
    let mut m = Mutator::new(0xF4A3_0102);
    let check = |bytes: &[u8], what: &str| {
        let (decoded, largest) =
            LargestAllocation::during(|| (EpisodeSnapshot::decode(bytes), decode_lanes(bytes)));
        let bound = snapshot_allocation_bound(bytes);
        assert!(
            largest <= bound,
            "{what}: {largest} bytes allocated (at most {bound}) for {}",
            hex(bytes)
        );
        let (one, lanes) = decoded;
        if let Ok(one) = one {
            let again = EpisodeSnapshot::decode(&one.encode()).map(|s| s.encode());
            assert_eq!(again, Ok(one.encode()), "{what}: {}", hex(bytes));
            assert_eq!(
                lanes.as_ref().map(|l| encode_lanes(l)),
                Ok(one.encode()),
                "{what}: a snapshot is one lane: {}",
                hex(bytes)
            );
        }
        if let Ok(lanes) = lanes {
            let encoded = encode_lanes(&lanes);
            let again = decode_lanes(&encoded).map(|l| encode_lanes(&l));
            assert_eq!(again, Ok(encoded), "{what}: {}", hex(bytes));
            for lane in &lanes {
                assert_eq!(
                    lane.format,
                    EpisodeSnapshot::FORMAT,
                    "{what}: {}",
                    hex(bytes)
                );
                for env in EnvId::ALL {
                    let _ = lane.check(env);
                }
            }
        }
    };
    for case in 0..150 {
        let lanes: Vec<EpisodeSnapshot> =
            (0..m.below(4)).map(|_| random_snapshot(&mut m)).collect();
        let valid = encode_lanes(&lanes);
        let decoded = decode_lanes(&valid).map(|l| encode_lanes(&l));
        assert_eq!(decoded, Ok(valid.clone()), "case {case}");
        for (i, bytes) in inputs(&mut m, &valid, 2000).iter().enumerate() {
            check(bytes, &format!("lanes {case}, input {i}"));
        }
    }
    for i in 0..rounds(5000) {
        check(&m.random(200), &format!("random {i}"));
    }
}
