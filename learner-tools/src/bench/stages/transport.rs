//! One rollout batch over iceoryx2 beside a plain copy of its bytes, and over zenoh as a remote
//! actor sends it.

use super::*;

/// A payload with no two neighbouring floats equal, so no copy can be elided.
pub(super) fn payload_pattern(len: usize) -> Vec<f32> {
    (0..len).map(|i| i as f32).collect()
}

/// Median µs of copying `len` floats into a preallocated buffer: the floor of any transport.
pub(super) fn memcpy_us(len: usize, reps: usize) -> f64 {
    let source = payload_pattern(len);
    let mut dest = vec![0.0f32; len];
    let Ok(us) = median_us::<Infallible>(reps, || {
        dest.copy_from_slice(std::hint::black_box(&source));
        std::hint::black_box(&mut dest);
        Ok(())
    });
    us
}

/// Median µs of one rollout batch of `layout` through the run's rollout service, publisher and
/// subscriber in this process; removes the run's files afterwards, whatever happened.
pub(super) fn publish_us(layout: &RolloutLayout, reps: usize) -> Result<f64, BenchError> {
    let names = RunNames::new(&unique_run_id("transport"))?;
    let timed = publish_and_receive_us(&names, layout.len(), reps);
    protocol::transport::remove_run_files(&names);
    timed
}

pub(super) fn publish_and_receive_us(
    names: &RunNames,
    len: usize,
    reps: usize,
) -> Result<f64, BenchError> {
    let config = protocol::transport::iceoryx_config(names)?;
    // Declaration order is reverse drop order: ports, then services, then the node.
    let node = protocol::transport::build_node(&config, "ppo-bench", SignalHandlingMode::Disabled)?;
    protocol::transport::restrict_global_segment(&config)?;
    let services = RunServices::create(&node, names, Capacity { actors: 1 })?;
    let publisher = services.rollout_publisher(len)?;
    let subscriber = services.rollout_subscriber()?;
    let source = payload_pattern(len);
    let mut received = vec![0.0f32; len];
    median_us::<BenchError>(reps, || {
        let mut sample = publisher
            .loan_slice(len)
            .map_err(|e| TransportError::new("bench rollout loan", e))?;
        *sample.user_header_mut() = RolloutHeader::default();
        sample.payload_mut().copy_from_slice(&source);
        sample
            .send()
            .map_err(|e| TransportError::new("bench rollout send", e))?;
        let sample = subscriber
            .receive()
            .map_err(|e| TransportError::new("bench rollout receive", e))?
            .ok_or(BenchError::NotReceived)?;
        received.copy_from_slice(sample.payload());
        std::hint::black_box(&mut received);
        Ok(())
    })
}

/// A free TCP port on loopback.
pub(super) fn free_port() -> Result<u16, BenchError> {
    let io = |source| BenchError::Io {
        what: "cannot find a free TCP port".into(),
        source,
    };
    let listener = std::net::TcpListener::bind("127.0.0.1:0").map_err(io)?;
    Ok(listener.local_addr().map_err(io)?.port())
}

/// Median µs of one rollout batch of `layout` from a remote actor's bridge to the learner's, as
/// they send it: frame (header fields, payload floats, HMAC), a zenoh put over TCP on loopback
/// between two sessions of this process, then verify and decode back into floats.
pub(super) fn zenoh_us(layout: &RolloutLayout, reps: usize) -> Result<f64, BenchError> {
    use remote::codec::{bytes_to_floats, decode_rollout_header, encode_rollout_header};
    use remote::frame::{Address, Kind, RunKey};
    use zenoh::Wait;
    let zenoh = |e: zenoh::Error| BenchError::Zenoh(e.to_string());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let config = |listen: &[String], connect: &[String]| {
        remote::keys::session_config(listen, connect).map_err(|e| BenchError::Zenoh(e.to_string()))
    };
    let learner = zenoh::open(config(std::slice::from_ref(&endpoint), &[])?)
        .wait()
        .map_err(zenoh)?;
    let actor = zenoh::open(config(&[], std::slice::from_ref(&endpoint))?)
        .wait()
        .map_err(zenoh)?;
    let key_expr = "ppo/bench/up/0";
    let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
    let _subscriber = learner
        .declare_subscriber(key_expr)
        .callback(move |sample| {
            let _ = tx.send(sample.payload().to_bytes().into_owned());
        })
        .wait()
        .map_err(zenoh)?;
    let publisher = actor
        .declare_publisher(key_expr)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(zenoh)?;
    let key = RunKey::derive(b"the bench's secret, 16 bytes or more", "bench");
    let header = RolloutHeader::default();
    let payload = payload_pattern(layout.len());
    let mut received = vec![0.0f32; layout.len()];
    // The subscription reaches the publisher's session a moment after it is declared.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        publisher.put(vec![0u8]).wait().map_err(zenoh)?;
        if rx.recv_timeout(Duration::from_millis(50)).is_ok() {
            break;
        }
        if Instant::now() > deadline {
            return Err(BenchError::NotReceived);
        }
    }
    while rx.try_recv().is_ok() {}
    let timed = median_us::<BenchError>(reps, || {
        let frame = key.encode(
            Kind::Rollout,
            0,
            Address::default(),
            &[
                &encode_rollout_header(&header),
                &remote::codec::floats_to_bytes(&payload),
            ],
        );
        publisher.put(frame).wait().map_err(zenoh)?;
        let bytes = rx
            .recv_timeout(Duration::from_secs(10))
            .map_err(|_| BenchError::NotReceived)?;
        let frame = key
            .decode(&bytes)
            .map_err(|e| BenchError::Zenoh(e.to_string()))?;
        let (_, floats) = decode_rollout_header(frame.body).ok_or(BenchError::NotReceived)?;
        bytes_to_floats(floats, &mut received);
        std::hint::black_box(&mut received);
        Ok(())
    });
    let _ = actor.close().wait();
    let _ = learner.close().wait();
    timed
}

/// Transport and memcpy of one batch of T steps, at each environment's size.
pub(super) fn transport_timings(
    steps: usize,
    reps: usize,
) -> Result<BTreeMap<EnvId, TransportTiming>, BenchError> {
    EnvId::ALL
        .into_iter()
        .map(|env| {
            let layout = RolloutLayout::new(env, steps);
            let timing = TransportTiming::new(
                layout.len() * std::mem::size_of::<f32>(),
                publish_us(&layout, reps)?,
                memcpy_us(layout.len(), reps),
                zenoh_us(&layout, reps)?,
            );
            Ok((env, timing))
        })
        .collect()
}
