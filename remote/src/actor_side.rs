//! A remote actor's end of the bridge: it plays the learner in the actor's private iceoryx2
//! domain (the run's services, and a node of the learner's name while the real learner is
//! reachable), forwards the actor's control messages and batches to the learner and the
//! learner's weights and restore messages to the actor. See the crate docs.

use crate::codec::{decode_weights_header, encode_rollout_header, floats_to_bytes};
use crate::frame::{Address, Frame, Kind, RunKey};
use crate::session::{ActorSessions, DownVerdict};
use crate::{keys, spawn_thread, zenoh_error, BridgeStats, RemoteError};
use iceoryx2::prelude::*;
use protocol::ports::{Capacity, DownSender, RunServices, SliceLen, UpReceiver};
use protocol::transport::*;
use protocol::{EventKind, RunNames};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tracing::{debug, info, warn};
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

/// The learner session the bridge addresses its frames to (none while none welcomed it or the
/// learner is unreachable), and how many welcomes it has taken.
#[derive(Default)]
struct Addressee {
    learner: Option<u128>,
    welcomes: u64,
    /// How many times the learner became reachable.
    reachable: u64,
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
    _session_token: zenoh::liveliness::LivelinessToken,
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
        let own = crate::session::fresh_session()
            .map_err(|e| RemoteError::Config(format!("no random session: {e}")))?;
        let session = zenoh::open(keys::session_config(&[], &opts.connect)?)
            .wait()
            .map_err(|e| zenoh_error(&format!("connecting to {:?}", opts.connect), e))?;
        let (down, down_rx) = mpsc::channel();
        let mut subscribers = Vec::new();
        for key_expr in [
            keys::weights(&opts.names),
            keys::restore(&opts.names, opts.actor_id),
            keys::welcome(&opts.names, opts.actor_id, own),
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
        let session_token = session
            .liveliness()
            .declare_token(keys::actor_session(&opts.names, opts.actor_id, own))
            .wait()
            .map_err(|e| zenoh_error("liveliness token", e))?;
        let stats = Arc::new(BridgeStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let learner_alive = Arc::new(AtomicBool::new(false));
        let learner_seen = Arc::new((std::sync::Mutex::new(false), std::sync::Condvar::new()));
        let failure = Arc::new(std::sync::Mutex::new(None));
        let addressee = Arc::new(std::sync::Mutex::new(Addressee::default()));
        let opts = Arc::new(opts);
        let mut threads = Vec::new();
        {
            let (opts, key, config, stats) =
                (opts.clone(), key.clone(), config.clone(), stats.clone());
            let (alive, seen) = (learner_alive.clone(), learner_seen.clone());
            let (failed, addressee) = (failure.clone(), addressee.clone());
            threads.push(spawn_thread(
                "remote-down",
                move || {
                    let link = DownLink {
                        opts: &opts,
                        key: &key,
                        stats: &stats,
                        sessions: ActorSessions::new(own),
                        addressee: &addressee,
                    };
                    link.run(&config, down_rx, &alive, &seen)
                },
                move |e| *failed.lock().expect("failure") = Some(e.to_string()),
            )?);
        }
        {
            let (session, stop, config) = (session.clone(), stop.clone(), config.clone());
            let (failed, down) = (failure.clone(), down.clone());
            threads.push(spawn_thread(
                "remote-up",
                move || {
                    let link = UpLink {
                        opts: &opts,
                        key: &key,
                        own,
                        addressee: &addressee,
                        sent: 0,
                    };
                    link.run(&config, &session, &stop)
                },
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
            _session_token: session_token,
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
        let stats = &self.stats;
        info!(
            discarded = stats.discarded(),
            stale = stats.stale(),
            "bridge to the learner: {} messages discarded ({} of them replayed or stale)",
            stats.discarded(),
            stats.stale()
        );
    }
}

/// The learner's frames → the domain's weights and restore services; the learner's presence
/// as a node of its name.
struct DownLink<'a> {
    opts: &'a ActorBridgeOptions,
    key: &'a RunKey,
    stats: &'a BridgeStats,
    sessions: ActorSessions,
    addressee: &'a std::sync::Mutex<Addressee>,
}

impl DownLink<'_> {
    fn run(
        mut self,
        config: &Config,
        frames: mpsc::Receiver<Down>,
        alive: &AtomicBool,
        seen: &(std::sync::Mutex<bool>, std::sync::Condvar),
    ) -> Result<(), RemoteError> {
        let names = &self.opts.names;
        let node = create_node(config, "ppo-remote-down")?;
        let services = RunServices::open(&node, names, self.opts.actor_id)?;
        // The weights' length is the learner's to know: the bridge's memory grows to fit.
        let ports = DownSender::open(&services, SliceLen::Growing)?;
        // A node of the learner's name while the learner is reachable: the actor's liveness check.
        let mut presence: Option<Node<Ipc>> = None;
        let mut discards = crate::DiscardLog::default();
        let set_reachable = |reachable: bool| {
            alive.store(reachable, Ordering::Relaxed);
            let (state, changed) = seen;
            *state.lock().expect("learner state") = reachable;
            changed.notify_all();
        };
        while let Ok(message) = frames.recv() {
            match message {
                Down::Stop => break,
                Down::Failed => {
                    presence = None;
                    self.unreachable();
                    set_reachable(false);
                }
                Down::Learner(reachable) => {
                    if reachable && presence.is_none() {
                        presence = Some(create_node(config, &names.learner_node())?);
                        self.addressee.lock().expect("addressee").reachable += 1;
                        info!(actor = self.opts.actor_id, "learner reachable");
                    } else if !reachable && presence.is_some() {
                        presence = None;
                        warn!(actor = self.opts.actor_id, "learner unreachable");
                    }
                    if !reachable {
                        self.unreachable();
                    }
                    set_reachable(reachable);
                }
                Down::Frame(bytes) => {
                    BridgeStats::add(&self.stats.bytes, bytes.len() as u64);
                    if let Err((reason, stale)) = self.deliver(&bytes, &ports) {
                        BridgeStats::add(&self.stats.discarded, 1);
                        BridgeStats::add(&self.stats.stale, u64::from(stale));
                        discards.log("from the learner", bytes.len(), &reason);
                    }
                }
            }
        }
        Ok(())
    }

    fn unreachable(&mut self) {
        self.sessions.learner_unreachable();
        self.addressee.lock().expect("addressee").learner = None;
    }

    /// Checks one frame of the learner's and hands what it carries to the actor; the error says
    /// why not, and whether the frame was authentic but stale.
    fn deliver(&mut self, bytes: &[u8], ports: &DownSender) -> Result<(), (String, bool)> {
        let frame = self.key.decode(bytes).map_err(|e| (e.to_string(), false))?;
        match self
            .sessions
            .judge(&frame)
            .map_err(|e| (e.to_string(), true))?
        {
            DownVerdict::Welcomed(learner) => {
                let mut addressee = self.addressee.lock().expect("addressee");
                addressee.learner = Some(learner);
                addressee.welcomes += 1;
                debug!(actor = self.opts.actor_id, "welcomed by the learner");
                Ok(())
            }
            DownVerdict::Fresh => self.hand_on(&frame, ports).map_err(|e| (e, false)),
        }
    }

    fn hand_on(&self, frame: &Frame, ports: &DownSender) -> Result<(), String> {
        match frame.kind {
            Kind::Weights => {
                let (header, payload) = decode_weights_header(frame.body)
                    .ok_or_else(|| "a truncated weights header".to_string())?;
                if payload.len() % 4 != 0 {
                    return Err("a payload of partial floats".into());
                }
                let mut sample = ports
                    .weights
                    .loan_slice(payload.len() / 4)
                    .map_err(|e| format!("weights loan: {e:?}"))?;
                *sample.user_header_mut() = header;
                crate::codec::bytes_to_floats(payload, sample.payload_mut());
                sample.send().map_err(|e| format!("weights send: {e:?}"))?;
                ports
                    .notifier
                    .notify_with_custom_event_id(event_id(EventKind::WeightsReady))
                    .map_err(|e| format!("weights notify: {e:?}"))?;
                Ok(())
            }
            Kind::Restore if frame.actor_id == self.opts.actor_id => {
                let Some(restore) = ports.restore.first() else {
                    return Ok(());
                };
                let mut sample = restore
                    .loan_slice(frame.body.len())
                    .map_err(|e| format!("restore loan: {e:?}"))?;
                sample.payload_mut().copy_from_slice(frame.body);
                sample.send().map_err(|e| format!("restore send: {e:?}"))?;
                Ok(())
            }
            kind => Err(format!("a {kind:?} frame sent to an actor")),
        }
    }
}

/// The actor's control messages and batches → the learner, each frame numbered and addressed
/// to the learner session that welcomed the bridge. While none has (at the start, and after the
/// learner was unreachable), each goes out addressed to nobody, which earns the bridge a welcome
/// and nothing else, and is kept: once the welcome comes, what was kept is sent again,
/// addressed. A batch sent while the link was down is so not lost.
struct UpLink<'a> {
    opts: &'a ActorBridgeOptions,
    key: &'a RunKey,
    own: u128,
    addressee: &'a std::sync::Mutex<Addressee>,
    /// Frames sent: the last one's number.
    sent: u64,
}

/// The most messages kept for a welcome: the actor sends little before its learner answers
/// (hellos, one batch and its snapshot, a goodbye).
const KEPT_FOR_A_WELCOME: usize = 8;

impl UpLink<'_> {
    fn run(
        mut self,
        config: &Config,
        session: &zenoh::Session,
        stop: &AtomicBool,
    ) -> Result<(), RemoteError> {
        let names = &self.opts.names;
        let node = create_node(config, "ppo-remote-up")?;
        let services = RunServices::open(&node, names, self.opts.actor_id)?;
        let ports = UpReceiver::open(&services)?;
        let (rollouts, control, listener) = (&ports.rollouts, &ports.control, &ports.listener);
        let publisher = session
            .declare_publisher(keys::up(names, self.opts.actor_id))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| zenoh_error("publisher", e))?;
        let put = |frame: Vec<u8>, kind: Kind| {
            publisher
                .put(frame)
                .wait()
                .map_err(|e| zenoh_error(&format!("{kind:?} put"), e))
        };
        // Sent to nobody since the last welcome, oldest first.
        let mut kept: std::collections::VecDeque<(Kind, Vec<u8>)> = Default::default();
        let (mut welcomes_seen, mut reachable_seen) = (0, 0);
        // The stop is checked after a last drain: what the actor sent before the bridge is
        // dropped (its goodbye) still goes out.
        loop {
            let stopping = stop.load(Ordering::Relaxed);
            if !stopping {
                crate::wait_for_event(listener, "bridge to-learner wait")?;
            }
            let (learner, welcomes, reachable) = {
                let addressee = self.addressee.lock().expect("addressee");
                (addressee.learner, addressee.welcomes, addressee.reachable)
            };
            if welcomes != welcomes_seen {
                welcomes_seen = welcomes;
                if let Some(learner) = learner {
                    for (kind, body) in kept.drain(..) {
                        put(self.frame(kind, learner, &[&body]), kind)?;
                    }
                }
            }
            // The learner is back but has not welcomed this bridge: ask again with what is kept
            // (sent to nobody while the link was down, it was lost).
            if reachable != reachable_seen {
                reachable_seen = reachable;
                if learner.is_none() {
                    for (kind, body) in &kept {
                        put(self.frame(*kind, Address::ANYONE, &[body]), *kind)?;
                    }
                }
            }
            let mut messages = Vec::new();
            while let Ok(Some(sample)) = control.receive() {
                messages.push((Kind::Control, sample.payload().to_vec()));
            }
            while let Ok(Some(sample)) = rollouts.receive() {
                let body = [
                    encode_rollout_header(sample.user_header()),
                    floats_to_bytes(sample.payload()),
                ]
                .concat();
                messages.push((Kind::Rollout, body));
            }
            for (kind, body) in messages {
                let to = learner.unwrap_or(Address::ANYONE);
                put(self.frame(kind, to, &[&body]), kind)?;
                if learner.is_none() {
                    if kept.len() == KEPT_FOR_A_WELCOME {
                        kept.pop_front();
                    }
                    kept.push_back((kind, body));
                }
            }
            if stopping {
                break;
            }
        }
        Ok(())
    }

    /// The next frame this bridge sends, to learner session `to`.
    fn frame(&mut self, kind: Kind, to: u128, parts: &[&[u8]]) -> Vec<u8> {
        self.sent += 1;
        let address = Address {
            from: self.own,
            to,
            seq: self.sent,
        };
        self.key.encode(kind, self.opts.actor_id, address, parts)
    }
}
