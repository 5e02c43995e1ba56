//! The rollout and weights headers and their `f32` payloads as bytes, field by field in
//! little-endian (a `#[repr(C)]` header's padding bytes are not data, so the struct's memory is
//! never sent as it lies). Each field is named on both sides: a field added to a header is a
//! compile error here until it travels too.

use protocol::weights::MAX_HIDDEN_LAYERS;
use protocol::{RolloutHeader, WeightsHeader, MAX_ACTORS};

/// Appends little-endian fields.
struct Writer(Vec<u8>);

impl Writer {
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u128(&mut self, v: u128) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
}

/// Reads little-endian fields; `None` once the bytes run out.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let (head, rest) = self.0.split_at_checked(N)?;
        self.0 = rest;
        head.try_into().ok()
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.take().map(u64::from_le_bytes)
    }
    fn u128(&mut self) -> Option<u128> {
        self.take().map(u128::from_le_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.take().map(f32::from_le_bytes)
    }
}

pub fn encode_rollout_header(h: &RolloutHeader) -> Vec<u8> {
    let RolloutHeader {
        protocol_version,
        run_tag,
        actor_id,
        incarnation,
        policy_version,
        batch,
        batch_seq,
        env_code,
        obs_dim,
        act_dim,
        steps,
        envs,
        episodes_finished,
        non_finite_steps,
        collect_seconds,
        pid,
        node_id,
    } = *h;
    let mut w = Writer(Vec::with_capacity(ROLLOUT_HEADER_BYTES));
    w.u32(protocol_version);
    w.u64(run_tag);
    w.u32(actor_id);
    w.u32(incarnation);
    w.u64(policy_version);
    w.u64(batch);
    w.u64(batch_seq);
    w.u32(env_code);
    w.u32(obs_dim);
    w.u32(act_dim);
    w.u32(steps);
    w.u32(envs);
    w.u32(episodes_finished);
    w.u32(non_finite_steps);
    w.f32(collect_seconds);
    w.u32(pid);
    w.u128(node_id);
    w.0
}

/// Bytes of an encoded [`RolloutHeader`].
pub const ROLLOUT_HEADER_BYTES: usize = 4 + 8 + 4 + 4 + 8 * 3 + 4 * 9 + 16;

/// The header and the rest of `bytes` (its payload's bytes); `None` when too short.
pub fn decode_rollout_header(bytes: &[u8]) -> Option<(RolloutHeader, &[u8])> {
    let mut r = Reader(bytes);
    let header = RolloutHeader {
        protocol_version: r.u32()?,
        run_tag: r.u64()?,
        actor_id: r.u32()?,
        incarnation: r.u32()?,
        policy_version: r.u64()?,
        batch: r.u64()?,
        batch_seq: r.u64()?,
        env_code: r.u32()?,
        obs_dim: r.u32()?,
        act_dim: r.u32()?,
        steps: r.u32()?,
        envs: r.u32()?,
        episodes_finished: r.u32()?,
        non_finite_steps: r.u32()?,
        collect_seconds: r.f32()?,
        pid: r.u32()?,
        node_id: r.u128()?,
    };
    Some((header, r.0))
}

pub fn encode_weights_header(h: &WeightsHeader) -> Vec<u8> {
    let WeightsHeader {
        protocol_version,
        run_tag,
        policy_version,
        batch,
        command,
        env_code,
        obs_dim,
        act_dim,
        steps_per_actor,
        envs_per_actor,
        hidden_layers,
        hidden,
        tanh_mean,
        activation,
        state_dependent_noise,
        sde_sample_freq,
        normalize_obs,
        obs_clip,
        norm_eps,
        actors,
        admitted_pids,
        admitted_nodes,
        incarnations,
    } = *h;
    let mut w = Writer(Vec::new());
    w.u32(protocol_version);
    w.u64(run_tag);
    w.u64(policy_version);
    w.u64(batch);
    for v in [
        command,
        env_code,
        obs_dim,
        act_dim,
        steps_per_actor,
        envs_per_actor,
        hidden_layers,
    ] {
        w.u32(v);
    }
    hidden.iter().for_each(|&v| w.u32(v));
    w.u32(tanh_mean);
    w.u32(activation);
    w.u32(state_dependent_noise);
    w.u32(sde_sample_freq);
    w.u32(normalize_obs);
    w.f32(obs_clip);
    w.f32(norm_eps);
    w.u32(actors);
    admitted_pids.iter().for_each(|&v| w.u32(v));
    admitted_nodes.iter().for_each(|&v| w.u128(v));
    incarnations.iter().for_each(|&v| w.u32(v));
    w.0
}

pub fn decode_weights_header(bytes: &[u8]) -> Option<(WeightsHeader, &[u8])> {
    let mut r = Reader(bytes);
    let mut header = WeightsHeader {
        protocol_version: r.u32()?,
        run_tag: r.u64()?,
        policy_version: r.u64()?,
        batch: r.u64()?,
        command: r.u32()?,
        env_code: r.u32()?,
        obs_dim: r.u32()?,
        act_dim: r.u32()?,
        steps_per_actor: r.u32()?,
        envs_per_actor: r.u32()?,
        hidden_layers: r.u32()?,
        ..WeightsHeader::default()
    };
    for i in 0..MAX_HIDDEN_LAYERS {
        header.hidden[i] = r.u32()?;
    }
    header.tanh_mean = r.u32()?;
    header.activation = r.u32()?;
    header.state_dependent_noise = r.u32()?;
    header.sde_sample_freq = r.u32()?;
    header.normalize_obs = r.u32()?;
    header.obs_clip = r.f32()?;
    header.norm_eps = r.f32()?;
    header.actors = r.u32()?;
    for i in 0..MAX_ACTORS {
        header.admitted_pids[i] = r.u32()?;
    }
    for i in 0..MAX_ACTORS {
        header.admitted_nodes[i] = r.u128()?;
    }
    for i in 0..MAX_ACTORS {
        header.incarnations[i] = r.u32()?;
    }
    Some((header, r.0))
}

pub fn floats_to_bytes(floats: &[f32]) -> Vec<u8> {
    floats.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Fills `out` from `bytes` (exactly `4 · out.len()` of them); false on a length mismatch.
pub fn bytes_to_floats(bytes: &[u8], out: &mut [f32]) -> bool {
    if bytes.len() != 4 * out.len() {
        return false;
    }
    for (v, chunk) in out.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes(chunk.try_into().expect("4 bytes"));
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: every field of both headers survives the trip, and a truncated header is
    /// refused rather than read past.
    #[test]
    fn headers_round_trip() {
        let rollout = RolloutHeader {
            protocol_version: 6,
            run_tag: 0x1234_5678_9abc_def0,
            actor_id: 3,
            incarnation: 2,
            policy_version: 11,
            batch: 12,
            batch_seq: 13,
            env_code: 1,
            obs_dim: 28,
            act_dim: 8,
            steps: 1024,
            envs: 4,
            episodes_finished: 5,
            non_finite_steps: 6,
            collect_seconds: 0.25,
            pid: 4242,
            node_id: u128::MAX - 7,
        };
        let mut bytes = encode_rollout_header(&rollout);
        assert_eq!(bytes.len(), ROLLOUT_HEADER_BYTES);
        bytes.extend_from_slice(&[1, 2, 3]);
        let (decoded, rest) = decode_rollout_header(&bytes).unwrap();
        assert_eq!((decoded, rest), (rollout, &[1u8, 2, 3][..]));
        assert!(decode_rollout_header(&bytes[..ROLLOUT_HEADER_BYTES - 1]).is_none());

        let mut weights = WeightsHeader {
            protocol_version: 6,
            run_tag: 99,
            policy_version: 7,
            batch: 8,
            command: 1,
            env_code: 1,
            obs_dim: 5,
            act_dim: 1,
            steps_per_actor: 1024,
            envs_per_actor: 2,
            hidden_layers: 2,
            tanh_mean: 1,
            activation: 1,
            state_dependent_noise: 1,
            sde_sample_freq: 4,
            normalize_obs: 1,
            obs_clip: 10.0,
            norm_eps: 1e-8,
            actors: 3,
            ..WeightsHeader::default()
        };
        weights.hidden[..2].copy_from_slice(&[64, 32]);
        weights.admitted_pids[2] = 77;
        weights.admitted_nodes[63] = 1 << 100;
        weights.incarnations[1] = 4;
        let bytes = encode_weights_header(&weights);
        let (decoded, rest) = decode_weights_header(&bytes).unwrap();
        assert_eq!((decoded, rest.len()), (weights, 0));
        assert!(decode_weights_header(&bytes[..bytes.len() - 1]).is_none());
    }

    #[test]
    fn floats_round_trip_and_lengths_are_checked() {
        let floats = [1.5f32, -0.0, f32::MAX];
        let bytes = floats_to_bytes(&floats);
        let mut out = [0.0f32; 3];
        assert!(bytes_to_floats(&bytes, &mut out));
        assert_eq!(out.map(f32::to_bits), floats.map(f32::to_bits));
        assert!(!bytes_to_floats(&bytes[..11], &mut out));
    }
}
