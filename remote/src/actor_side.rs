//! A remote actor's end of the bridge: it plays the learner in the actor's private iceoryx2
//! domain (the run's services, and a node of the learner's name while the real learner is
//! reachable), forwards the actor's control messages and batches to the learner and the
//! learner's weights and restore messages to the actor. See the crate docs.

use crate::codec::{decode_weights_header, encode_rollout_header, floats_to_bytes};
use crate::frame::{Kind, RunKey};
use crate::{keys, spawn_thread, zenoh_error, BridgeStats, RemoteError};
use iceoryx2::prelude::*;
use protocol::ports::{Capacity, DownSender, RunServices, SliceLen, UpReceiver};
use protocol::transport::*;
use protocol::{ActorMessage, EventKind, RunNames};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tracing::{info, warn};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::Wait;

pub struct ActorBridgeOptions {
    /// The run, in this actor's private domain ([`RunNames::in_domain`]).
    pub names: RunNames,
    /// zenoh endpoints of the learner, e.g. `tcp/learner-host:7447`.
    pub connect: Vec<String>,
    pub secret: Vec<u8>,
    pub actor_id: u32,
}

enum Down {
    Frame(Vec<u8>),
    Learner(bool),
    /// The other bridge thread ended with this error: the learner counts as gone for good.
    Failed,
    Stop,
}

/// Runs while it lives.
pub struct ActorBridge {
    stats: Arc<BridgeStats>,
    stop: Arc<AtomicBool>,
    down: mpsc::Sender<Down>,
    learner_alive: Arc<AtomicBool>,
    learner_seen: Arc<(std::sync::Mutex<bool>, std::sync::Condvar)>,
    failure: Arc<std::sync::Mutex<Option<String>>>,
    threads: Vec<JoinHandle<()>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _waiting: zenoh::liveliness::LivelinessToken,
    session: zenoh::Session,
    // Last: the services outlive every port of the bridge and of the actor.
    _services: RunServices,
    _node: Node<Ipc>,
}

impl ActorBridge {
    /// Creates the domain's services and connects; returns once the learner is reachable, or
    /// fails after `timeout` saying so.
    pub fn start(opts: ActorBridgeOptions, timeout: Duration) -> Result<Self, RemoteError> {
        let config = iceoryx_config(&opts.names)?;
        let node = create_node(&config, "ppo-remote-services")?;
        let services = RunServices::create(
            &node,
            &opts.names,
            Capacity {
                actors: opts.actor_id as usize + 1,
            },
        )?;
        let key = RunKey::derive(&opts.secret, opts.names.run_id());
        let session = zenoh::open(keys::session_config(&[], &opts.connect)?)
            .wait()
            .map_err(|e| zenoh_error(&format!("connecting to {:?}", opts.connect), e))?;
        let (down, down_rx) = mpsc::channel();
        let mut subscribers = Vec::new();
        for key_expr in [
            keys::weights(&opts.names),
            keys::restore(&opts.names, opts.actor_id),
        ] {
            let tx = down.clone();
            subscribers.push(
                session
                    .declare_subscriber(key_expr)
                    .callback(move |sample| {
                        let _ = tx.send(Down::Frame(sample.payload().to_bytes().into_owned()));
                    })
                    .wait()
                    .map_err(|e| zenoh_error("subscriber", e))?,
            );
        }
        let tx = down.clone();
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(keys::learner_alive(&opts.names))
                .history(true)
                .callback(move |sample| {
                    let _ = tx.send(Down::Learner(sample.kind() == SampleKind::Put));
                })
                .wait()
                .map_err(|e| zenoh_error("liveliness subscriber", e))?,
        );
        let waiting = session
            .liveliness()
            .declare_token(keys::actor_waiting(&opts.names, opts.actor_id))
            .wait()
            .map_err(|e| zenoh_error("liveliness token", e))?;
        let stats = Arc::new(BridgeStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let learner_alive = Arc::new(AtomicBool::new(false));
        let learner_seen = Arc::new((std::sync::Mutex::new(false), std::sync::Condvar::new()));
        let failure = Arc::new(std::sync::Mutex::new(None));
        let opts = Arc::new(opts);
        let mut threads = Vec::new();
        {
            let (opts, key, config, stats) =
                (opts.clone(), key.clone(), config.clone(), stats.clone());
            let (alive, seen) = (learner_alive.clone(), learner_seen.clone());
            let failed = failure.clone();
            threads.push(spawn_thread(
                "remote-down",
                move || down_link(&opts, &key, &config, &stats, down_rx, &alive, &seen),
                move |e| *failed.lock().expect("failure") = Some(e.to_string()),
            )?);
        }
        {
            let (session, stop, config) = (session.clone(), stop.clone(), config.clone());
            let (failed, down) = (failure.clone(), down.clone());
            threads.push(spawn_thread(
                "remote-up",
                move || up_link(&opts, &key, &config, &session, &stop),
                // The down thread drops the learner's presence: the actor sees it gone for good.
                move |e| {
                    *failed.lock().expect("failure") = Some(e.to_string());
                    let _ = down.send(Down::Failed);
                },
            )?);
        }
        let bridge = Self {
            stats,
            stop,
            down,
            learner_alive,
            learner_seen,
            failure,
            threads,
            _subscribers: subscribers,
            _waiting: waiting,
            session,
            _services: services,
            _node: node,
        };
        if !bridge.wait_for_learner(timeout) {
            return Err(RemoteError::Config(format!(
                "no learner of this run answered within {:.0} s (is it listening, is the key the run's?)",
                timeout.as_secs_f64()
            )));
        }
        Ok(bridge)
    }

    /// Why the bridge stopped working, if it did (then the learner never comes back).
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().expect("failure").clone()
    }

    /// Waits until the learner is reachable (at once if it is); false after `timeout`, or at
    /// once when the bridge failed.
    pub fn wait_for_learner(&self, timeout: Duration) -> bool {
        let (seen, changed) = &*self.learner_seen;
        let deadline = Instant::now() + timeout;
        let mut reachable = seen.lock().expect("learner state");
        while !*reachable {
            if self.failure().is_some() {
                return false;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            reachable = changed
                .wait_timeout(reachable, left)
                .expect("learner state")
                .0;
        }
        true
    }

    pub fn learner_reachable(&self) -> bool {
        self.learner_alive.load(Ordering::Relaxed)
    }

    pub fn stats(&self) -> Arc<BridgeStats> {
        self.stats.clone()
    }
}

impl Drop for ActorBridge {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.down.send(Down::Stop);
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
        let _ = self.session.close().wait();
    }
}

/// The learner's frames → the domain's weights and restore services; the learner's presence
/// as a node of its name.
fn down_link(
    opts: &ActorBridgeOptions,
    key: &RunKey,
    config: &Config,
    stats: &BridgeStats,
    frames: mpsc::Receiver<Down>,
    alive: &AtomicBool,
    seen: &(std::sync::Mutex<bool>, std::sync::Condvar),
) -> Result<(), RemoteError> {
    let names = &opts.names;
    let node = create_node(config, "ppo-remote-down")?;
    let services = RunServices::open(&node, names, opts.actor_id)?;
    // The weights' length is the learner's to know: the bridge's memory grows to fit.
    let ports = DownSender::open(&services, SliceLen::Growing)?;
    let (weights, notifier) = (&ports.weights, &ports.notifier);
    let restore = ports.restore.first();
    // A node of the learner's name while the learner is reachable: the actor's liveness check.
    let mut presence: Option<Node<Ipc>> = None;
    let mut discards = crate::DiscardLog::default();
    while let Ok(message) = frames.recv() {
        match message {
            Down::Stop => break,
            Down::Failed => {
                alive.store(false, Ordering::Relaxed);
                presence = None;
                let (state, changed) = seen;
                *state.lock().expect("learner state") = false;
                changed.notify_all();
            }
            Down::Learner(reachable) => {
                alive.store(reachable, Ordering::Relaxed);
                if reachable && presence.is_none() {
                    presence = Some(create_node(config, &names.learner_node())?);
                    info!(actor = opts.actor_id, "learner reachable");
                } else if !reachable && presence.is_some() {
                    presence = None;
                    warn!(actor = opts.actor_id, "learner unreachable");
                }
                let (state, changed) = seen;
                *state.lock().expect("learner state") = reachable;
                changed.notify_all();
            }
            Down::Frame(bytes) => {
                BridgeStats::add(&stats.bytes, bytes.len() as u64);
                let delivered = match key.decode(&bytes) {
                    Err(e) => Err(e.to_string()),
                    Ok(frame) => match frame.kind {
                        Kind::Weights => decode_weights_header(frame.body)
                            .ok_or_else(|| "a truncated weights header".to_string())
                            .and_then(|(header, payload)| {
                                if payload.len() % 4 != 0 {
                                    return Err("a payload of partial floats".into());
                                }
                                let mut sample = weights
                                    .loan_slice(payload.len() / 4)
                                    .map_err(|e| format!("weights loan: {e:?}"))?;
                                *sample.user_header_mut() = header;
                                crate::codec::bytes_to_floats(payload, sample.payload_mut());
                                sample.send().map_err(|e| format!("weights send: {e:?}"))?;
                                notifier
                                    .notify_with_custom_event_id(event_id(EventKind::WeightsReady))
                                    .map_err(|e| format!("weights notify: {e:?}"))?;
                                Ok(())
                            }),
                        Kind::Restore if frame.actor_id == opts.actor_id => {
                            let Some(restore) = restore else {
                                continue;
                            };
                            restore
                                .loan_slice(frame.body.len())
                                .map_err(|e| format!("restore loan: {e:?}"))
                                .and_then(|mut sample| {
                                    sample.payload_mut().copy_from_slice(frame.body);
                                    sample.send().map_err(|e| format!("restore send: {e:?}"))?;
                                    Ok(())
                                })
                        }
                        kind => Err(format!("a {kind:?} frame sent to an actor")),
                    },
                };
                if let Err(reason) = delivered {
                    BridgeStats::add(&stats.discarded, 1);
                    discards.log("from the learner", bytes.len(), &reason);
                }
            }
        }
    }
    Ok(())
}

/// The actor's control messages and batches → the learner. Its first hello also declares the
/// process's liveliness token, which the learner's bridge watches.
fn up_link(
    opts: &ActorBridgeOptions,
    key: &RunKey,
    config: &Config,
    session: &zenoh::Session,
    stop: &AtomicBool,
) -> Result<(), RemoteError> {
    let names = &opts.names;
    let node = create_node(config, "ppo-remote-up")?;
    let services = RunServices::open(&node, names, opts.actor_id)?;
    let ports = UpReceiver::open(&services)?;
    let (rollouts, control, listener) = (&ports.rollouts, &ports.control, &ports.listener);
    let publisher = session
        .declare_publisher(keys::up(names, opts.actor_id))
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| zenoh_error("publisher", e))?;
    let mut token: Option<(u128, zenoh::liveliness::LivelinessToken)> = None;
    // The stop is checked after a last drain: what the actor sent before the bridge is dropped
    // (its goodbye) still goes out.
    loop {
        let stopping = stop.load(Ordering::Relaxed);
        if !stopping {
            crate::wait_for_event(listener, "bridge to-learner wait")?;
        }
        while let Ok(Some(sample)) = control.receive() {
            if let Ok(ActorMessage::Hello(hello)) = ActorMessage::decode(sample.payload()) {
                if token
                    .as_ref()
                    .is_none_or(|(node, _)| *node != hello.node_id)
                {
                    let declared = session
                        .liveliness()
                        .declare_token(keys::actor_alive(names, opts.actor_id, hello.node_id))
                        .wait()
                        .map_err(|e| zenoh_error("liveliness token", e))?;
                    token = Some((hello.node_id, declared));
                }
            }
            let frame = key.encode(Kind::Control, opts.actor_id, &[sample.payload()]);
            publisher
                .put(frame)
                .wait()
                .map_err(|e| zenoh_error("control put", e))?;
        }
        while let Ok(Some(sample)) = rollouts.receive() {
            let frame = key.encode(
                Kind::Rollout,
                opts.actor_id,
                &[
                    &encode_rollout_header(sample.user_header()),
                    &floats_to_bytes(sample.payload()),
                ],
            );
            drop(sample);
            publisher
                .put(frame)
                .wait()
                .map_err(|e| zenoh_error("rollout put", e))?;
        }
        if stopping {
            break;
        }
    }
    Ok(())
}
