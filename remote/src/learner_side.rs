//! The learner's end of the bridge: remote actors' frames into the run's iceoryx2 services
//! (from one proxy node per remote process), the weights and restore messages out to the
//! network. See the crate docs.

use crate::codec::{
    bytes_to_floats, decode_rollout_header, encode_weights_header, floats_to_bytes,
};
use crate::frame::{Address, Kind, RunKey};
use crate::session::{LearnerSessions, UpVerdict};
use crate::{keys, spawn_thread, zenoh_error, BridgeStats, DiscardLog, RemoteError};
use iceoryx2::prelude::*;
use protocol::ports::{
    open_restore_services, DownReceiver, RolloutPublisher, RunServices, UpSender,
};
use protocol::transport::*;
use protocol::{ActorMessage, EventKind, RestoreMessage, RolloutHeader, RunNames, WeightsHeader};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;
use tracing::{debug, info, warn};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::Wait;

pub struct LearnerBridgeOptions {
    pub names: RunNames,
    /// The learner's iceoryx2 configuration (its run's prefix).
    pub iceoryx: Config,
    /// zenoh endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// The run's shared secret (the key file's content).
    pub secret: Vec<u8>,
    /// N: the run's actor ids are 0..N.
    pub actors: usize,
    /// Raised when a bridge thread fails (its error is then [`BridgeStats::failure`]): the
    /// learner's stop flag, so the run ends (with a checkpoint) instead of waiting for remote
    /// actors that can no longer be heard.
    pub abort: Arc<AtomicBool>,
}

/// A remote process as the down link addresses it: its own node id, and its bridge's session.
#[derive(Debug, Clone, Copy)]
struct RemoteProcess {
    node: u128,
    session: u128,
}

/// The remote processes the learner knows, by the node id it knows each by (its proxy's).
#[derive(Default)]
struct Remotes {
    by_proxy: HashMap<u128, RemoteProcess>,
}

impl Remotes {
    fn remote_of(&self, proxy: u128) -> Option<RemoteProcess> {
        self.by_proxy.get(&proxy).copied()
    }
}

/// The learner's frames out, whichever thread sends them: one numbering, taken and sent under
/// one lock, so that the order of the numbers is the order they go out in.
struct DownFrames {
    key: RunKey,
    session: zenoh::Session,
    own: u128,
    sent: Mutex<u64>,
}

impl DownFrames {
    fn put(
        &self,
        key_expr: &str,
        kind: Kind,
        actor_id: u32,
        to: u128,
        parts: &[&[u8]],
    ) -> Result<(), RemoteError> {
        let mut sent = self.sent.lock().expect("down frames");
        *sent += 1;
        let address = Address {
            from: self.own,
            to,
            seq: *sent,
        };
        let frame = self.key.encode(kind, actor_id, address, parts);
        self.session
            .put(key_expr, frame)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| zenoh_error(&format!("{kind:?} put"), e))
    }
}

enum Up {
    Frame { key: String, bytes: Vec<u8> },
    Liveliness { key: String, alive: bool },
    Stop,
}

/// Runs while it lives: dropping it stops the threads and closes the session.
pub struct LearnerBridge {
    stats: Arc<BridgeStats>,
    stop: Arc<AtomicBool>,
    up: mpsc::Sender<Up>,
    threads: Vec<JoinHandle<()>>,
    // Undeclared before the session closes.
    _token: zenoh::liveliness::LivelinessToken,
    _frames: zenoh::pubsub::Subscriber<()>,
    _liveliness: zenoh::pubsub::Subscriber<()>,
    session: zenoh::Session,
}

impl LearnerBridge {
    pub fn start(opts: LearnerBridgeOptions) -> Result<Self, RemoteError> {
        let key = RunKey::derive(&opts.secret, opts.names.run_id());
        let session = zenoh::open(keys::session_config(&opts.listen, &[])?)
            .wait()
            .map_err(|e| zenoh_error(&format!("listening on {:?}", opts.listen), e))?;
        let (up, up_rx) = mpsc::channel();
        let frames_tx = up.clone();
        let frames = session
            .declare_subscriber(keys::ANY_UP)
            .callback(move |sample| {
                let _ = frames_tx.send(Up::Frame {
                    key: sample.key_expr().as_str().to_owned(),
                    bytes: sample.payload().to_bytes().into_owned(),
                });
            })
            .wait()
            .map_err(|e| zenoh_error("subscriber", e))?;
        let liveliness_tx = up.clone();
        let liveliness = session
            .liveliness()
            .declare_subscriber(keys::ANY_ACTOR_SESSION)
            .history(true)
            .callback(move |sample| {
                let _ = liveliness_tx.send(Up::Liveliness {
                    key: sample.key_expr().as_str().to_owned(),
                    alive: sample.kind() == SampleKind::Put,
                });
            })
            .wait()
            .map_err(|e| zenoh_error("liveliness subscriber", e))?;
        let token = session
            .liveliness()
            .declare_token(keys::learner_alive(&opts.names))
            .wait()
            .map_err(|e| zenoh_error("liveliness token", e))?;
        let stats = Arc::new(BridgeStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let remotes = Arc::new(Mutex::new(Remotes::default()));
        let resend = Arc::new(AtomicBool::new(false));
        let own = crate::session::fresh_session()
            .map_err(|e| RemoteError::Config(format!("no random session: {e}")))?;
        let down = Arc::new(DownFrames {
            key,
            session: session.clone(),
            own,
            sent: Mutex::new(0),
        });
        info!(listen = ?opts.listen, "listening for remote actors");
        let opts = Arc::new(opts);
        let mut threads = Vec::new();
        let on_error = |stats: Arc<BridgeStats>, abort: Arc<AtomicBool>| {
            move |e: &RemoteError| {
                stats.fail(e);
                abort.store(true, Ordering::SeqCst);
            }
        };
        {
            let (opts, down, stats, remotes, resend) = (
                opts.clone(),
                down.clone(),
                stats.clone(),
                remotes.clone(),
                resend.clone(),
            );
            let failed = on_error(stats.clone(), opts.abort.clone());
            threads.push(spawn_thread(
                "remote-up",
                move || {
                    UpLink::new(&opts, down, stats, remotes, resend).run(up_rx);
                    Ok(())
                },
                failed,
            )?);
        }
        {
            let (stop, remotes) = (stop.clone(), remotes.clone());
            let failed = on_error(stats.clone(), opts.abort.clone());
            threads.push(spawn_thread(
                "remote-down",
                move || down_link(&opts, &down, &stop, &remotes, &resend),
                failed,
            )?);
        }
        Ok(Self {
            stats,
            stop,
            up,
            threads,
            _token: token,
            _frames: frames,
            _liveliness: liveliness,
            session,
        })
    }

    pub fn stats(&self) -> Arc<BridgeStats> {
        self.stats.clone()
    }
}

impl Drop for LearnerBridge {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.up.send(Up::Stop);
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
        let _ = self.session.close().wait();
        let stats = &self.stats;
        info!(
            batches = stats.batches(),
            bytes = stats.bytes.load(Ordering::Relaxed),
            discarded = stats.discarded(),
            stale = stats.stale(),
            "remote actors: {} batches received over the network, {} messages discarded ({} of them replayed or stale)",
            stats.batches(),
            stats.discarded(),
            stats.stale()
        );
    }
}

/// One remote process in the learner's run: a node of its own, and the ports it sends from.
struct Proxy {
    // Field order is drop order: ports before their services, services before the node.
    /// Made for the first batch's length, and again whenever it changes.
    rollouts: Option<(RolloutPublisher, usize)>,
    /// The remote actor's control messages and wake-ups for the learner.
    up: UpSender,
    services: RunServices,
    node: Node<Ipc>,
}

impl Proxy {
    fn new(opts: &LearnerBridgeOptions, actor_id: u32) -> Result<Self, TransportError> {
        let node = learner_process_node(&opts.iceoryx, &opts.names.actor_node(actor_id))?;
        let services = RunServices::open(&node, &opts.names, actor_id)?;
        Ok(Self {
            rollouts: None,
            up: UpSender::open(&services)?,
            services,
            node,
        })
    }

    fn node_id(&self) -> u128 {
        self.node.id().value()
    }

    fn send_control(&self, bytes: &[u8]) -> Result<(), TransportError> {
        let mut sample = self
            .up
            .control
            .loan_slice(bytes.len())
            .map_err(|e| TransportError::new("remote control loan", e))?;
        sample.payload_mut().copy_from_slice(bytes);
        sample
            .send()
            .map_err(|e| TransportError::new("remote control send", e))?;
        self.up
            .notifier
            .notify_with_custom_event_id(event_id(EventKind::Control))
            .map_err(|e| TransportError::new("remote control notify", e))?;
        Ok(())
    }

    fn send_rollout(
        &mut self,
        header: protocol::RolloutHeader,
        payload: &[u8],
    ) -> Result<(), TransportError> {
        let len = payload.len() / 4;
        if self.rollouts.as_ref().is_none_or(|(_, l)| *l != len) {
            self.rollouts = None;
            let publisher = self.services.rollout_publisher(len)?;
            self.rollouts = Some((publisher, len));
        }
        let (publisher, _) = self.rollouts.as_ref().expect("created above");
        let mut sample = publisher
            .loan_slice(len)
            .map_err(|e| TransportError::new("remote rollout loan", e))?;
        *sample.user_header_mut() = header;
        bytes_to_floats(payload, sample.payload_mut());
        sample
            .send()
            .map_err(|e| TransportError::new("remote rollout send", e))?;
        self.up
            .notifier
            .notify_with_custom_event_id(event_id(EventKind::RolloutReady))
            .map_err(|e| TransportError::new("remote rollout notify", e))?;
        Ok(())
    }
}

/// A remote process the learner admitted: which actor id it is, its own node id, and its proxy.
struct Admitted {
    actor_id: u32,
    node: u128,
    proxy: Proxy,
}

/// Remote actors → the learner's services.
struct UpLink<'a> {
    opts: &'a LearnerBridgeOptions,
    down: Arc<DownFrames>,
    sessions: LearnerSessions,
    stats: Arc<BridgeStats>,
    remotes: Arc<Mutex<Remotes>>,
    resend: Arc<AtomicBool>,
    /// By the session of the process's bridge.
    proxies: HashMap<u128, Admitted>,
    /// Sessions whose liveliness went, oldest first: when each proxy goes.
    gone: Vec<(std::time::Instant, u128)>,
    discards: DiscardLog,
}

/// How long a remote process's proxy outlives its liveliness, for its last messages.
const GONE_GRACE: Duration = Duration::from_millis(300);

/// Why a frame was discarded, and whether it was authentic but stale.
struct Discard {
    reason: String,
    stale: bool,
}

impl From<String> for Discard {
    fn from(reason: String) -> Self {
        Self {
            reason,
            stale: false,
        }
    }
}

impl From<&str> for Discard {
    fn from(reason: &str) -> Self {
        reason.to_owned().into()
    }
}

impl<'a> UpLink<'a> {
    fn new(
        opts: &'a LearnerBridgeOptions,
        down: Arc<DownFrames>,
        stats: Arc<BridgeStats>,
        remotes: Arc<Mutex<Remotes>>,
        resend: Arc<AtomicBool>,
    ) -> Self {
        Self {
            opts,
            sessions: LearnerSessions::new(down.own),
            down,
            stats,
            remotes,
            resend,
            proxies: HashMap::new(),
            gone: Vec::new(),
            discards: DiscardLog::default(),
        }
    }

    fn run(mut self, frames: mpsc::Receiver<Up>) {
        loop {
            // A process's last messages (its goodbye) can arrive after its liveliness is gone:
            // zenoh sends the undeclaration ahead of queued data. Its proxy goes a moment later.
            let message = match self.gone.first() {
                None => frames
                    .recv()
                    .map_err(|_| mpsc::RecvTimeoutError::Disconnected),
                Some(&(due, _)) => {
                    frames.recv_timeout(due.saturating_duration_since(std::time::Instant::now()))
                }
            };
            let message = match message {
                Ok(message) => message,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    let (_, session) = self.gone.remove(0);
                    self.remove_proxy(session);
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            };
            match message {
                Up::Stop => break,
                Up::Frame { key, bytes } => {
                    BridgeStats::add(&self.stats.bytes, bytes.len() as u64);
                    if let Err(discard) = self.forward(&key, &bytes) {
                        BridgeStats::add(&self.stats.discarded, 1);
                        BridgeStats::add(&self.stats.stale, u64::from(discard.stale));
                        self.discards.log(&key, bytes.len(), &discard.reason);
                    }
                }
                Up::Liveliness { key, alive } => self.liveliness(&key, alive),
            }
        }
    }

    fn liveliness(&mut self, key: &str, alive: bool) {
        let Some((run, actor_id, session)) = keys::parse_actor_session(key) else {
            return;
        };
        if run != self.opts.names.run_id() {
            if alive {
                BridgeStats::add(&self.stats.discarded, 1);
                warn!(
                    actor = actor_id,
                    other_run = run,
                    "refused a remote actor of another run: it connected to this learner's endpoint, and nothing of it is read"
                );
            }
            return;
        }
        if alive {
            debug!(actor = actor_id, "a remote actor of this run connected");
            // Back within the grace (a link that flapped): it stays.
            self.gone.retain(|&(_, gone)| gone != session);
        } else if self.proxies.contains_key(&session) {
            self.gone
                .push((std::time::Instant::now() + GONE_GRACE, session));
        }
    }

    fn remove_proxy(&mut self, session: u128) {
        if let Some(admitted) = self.proxies.remove(&session) {
            self.remotes
                .lock()
                .expect("remotes")
                .by_proxy
                .remove(&admitted.proxy.node_id());
            warn!(
                actor = admitted.actor_id,
                "remote actor unreachable (its process ended, or its link is lost); the learner sees it as a dead actor"
            );
        }
    }

    /// Welcomes the bridge of `session`: from now on it addresses its frames to this learner.
    fn welcome(&self, actor_id: u32, session: u128) {
        let key_expr = keys::welcome(&self.opts.names, actor_id, session);
        if let Err(e) = self
            .down
            .put(&key_expr, Kind::Welcome, actor_id, session, &[])
        {
            warn!(actor = actor_id, "could not welcome a remote actor: {e}");
        }
    }

    /// Checks one frame and hands what it carries to the learner; the error says why not.
    fn forward(&mut self, key: &str, bytes: &[u8]) -> Result<(), Discard> {
        let key_actor = keys::parse_up(key).ok_or("not an actor's key")?;
        let frame = self.key().decode(bytes).map_err(|e| e.to_string())?;
        if frame.actor_id != key_actor {
            return Err(format!(
                "the frame is actor {}'s, its key actor {key_actor}'s",
                frame.actor_id
            )
            .into());
        }
        if frame.actor_id as usize >= self.opts.actors {
            return Err(format!(
                "actor id {} is beyond the run's {} actors (ids 0..{})",
                frame.actor_id, self.opts.actors, self.opts.actors
            )
            .into());
        }
        let session = frame.address.from;
        match self.sessions.judge(&frame) {
            UpVerdict::Fresh => {}
            UpVerdict::Unwelcomed => {
                self.welcome(frame.actor_id, session);
                return Ok(());
            }
            UpVerdict::Stale { why, welcome } => {
                if welcome {
                    self.welcome(frame.actor_id, session);
                }
                return Err(Discard {
                    reason: why.to_string(),
                    stale: true,
                });
            }
        }
        match frame.kind {
            Kind::Control => self.control(frame.actor_id, session, frame.body),
            Kind::Rollout => self.rollout(frame.actor_id, session, frame.body),
            Kind::Weights | Kind::Restore | Kind::Welcome => {
                Err("a learner's message, sent to the learner".into())
            }
        }
    }

    fn key(&self) -> &RunKey {
        &self.down.key
    }

    /// The admitted process of `session` if it is `actor_id`'s and its node is `node`.
    fn admitted(&self, session: u128, actor_id: u32, node: u128) -> Option<&Admitted> {
        self.proxies
            .get(&session)
            .filter(|a| a.actor_id == actor_id && a.node == node)
    }

    fn control(&mut self, actor_id: u32, session: u128, body: &[u8]) -> Result<(), Discard> {
        let mut message = ActorMessage::decode(body).map_err(|e| e.to_string())?;
        match &mut message {
            ActorMessage::Hello(hello) => {
                if hello.actor_id != actor_id {
                    return Err(format!(
                        "a hello of actor {} from actor {actor_id}",
                        hello.actor_id
                    )
                    .into());
                }
                let node = hello.node_id;
                if self.admitted(session, actor_id, node).is_none() {
                    // The session's earlier process (the bridge's actor joined again) is gone.
                    self.remove_proxy(session);
                    let proxy = Proxy::new(self.opts, actor_id).map_err(|e| e.to_string())?;
                    info!(
                        actor = actor_id,
                        pid = hello.pid,
                        "remote actor says hello (pid on its host)"
                    );
                    self.remotes
                        .lock()
                        .expect("remotes")
                        .by_proxy
                        .insert(proxy.node_id(), RemoteProcess { node, session });
                    self.proxies.insert(
                        session,
                        Admitted {
                            actor_id,
                            node,
                            proxy,
                        },
                    );
                }
                hello.node_id = self.proxies[&session].proxy.node_id();
                // Its pid is another host's: the learner must never signal it.
                hello.pid_namespace = 0;
                // Weights published before the proxy existed name nobody of its: send again.
                self.resend.store(true, Ordering::Relaxed);
            }
            ActorMessage::Snapshot { node_id, .. } => {
                let admitted = self
                    .admitted(session, actor_id, *node_id)
                    .ok_or("a snapshot from a process that said no hello")?;
                *node_id = admitted.proxy.node_id();
            }
            ActorMessage::Goodbye { .. } => {
                self.proxies
                    .get(&session)
                    .filter(|a| a.actor_id == actor_id)
                    .ok_or("a goodbye from a process that said no hello")?;
            }
        };
        let bytes = message.encode().map_err(|e| e.to_string())?;
        self.proxies[&session]
            .proxy
            .send_control(&bytes)
            .map_err(|e| e.to_string().into())
    }

    fn rollout(&mut self, actor_id: u32, session: u128, body: &[u8]) -> Result<(), Discard> {
        let (mut header, payload) = rollout_parts(body)?;
        self.admitted(session, actor_id, header.node_id)
            .ok_or("a batch from a process that said no hello")?;
        let proxy = &mut self.proxies.get_mut(&session).expect("admitted").proxy;
        header.node_id = proxy.node_id();
        proxy
            .send_rollout(header, payload)
            .map_err(|e| e.to_string())?;
        BridgeStats::add(&self.stats.batches, 1);
        Ok(())
    }
}

/// The header and payload bytes of a rollout frame's body; the error says why they are not.
pub(crate) fn rollout_parts(body: &[u8]) -> Result<(RolloutHeader, &[u8]), String> {
    let (header, payload) = decode_rollout_header(body).ok_or("a truncated rollout header")?;
    if payload.len() % 4 != 0 {
        return Err(format!(
            "a payload of {} bytes is not whole floats",
            payload.len()
        ));
    }
    Ok((header, payload))
}

/// The learner's weights and restore messages → the remote actors.
fn down_link(
    opts: &LearnerBridgeOptions,
    down: &DownFrames,
    stop: &AtomicBool,
    remotes: &Mutex<Remotes>,
    resend: &AtomicBool,
) -> Result<(), RemoteError> {
    let names = &opts.names;
    let node = learner_process_node(&opts.iceoryx, "ppo-remote-bridge")?;
    let mut services = RunServices::open(&node, names, 0)?;
    // Every actor id's, not only 0's: any of them may be remote.
    services.restore = open_restore_services(&node, names, opts.actors)?;
    let ports = DownReceiver::open(&services)?;
    let (weights, listener, restores) = (&ports.weights, &ports.listener, &ports.restore);
    let weights_key = keys::weights(names);
    let mut latest: Option<(WeightsHeader, Vec<f32>)> = None;
    while !stop.load(Ordering::Relaxed) {
        crate::wait_for_event(listener, "bridge to-actors wait")?;
        let mut fresh = false;
        loop {
            match weights.receive() {
                Ok(Some(sample)) => {
                    latest = Some((*sample.user_header(), sample.payload().to_vec()));
                    fresh = true;
                }
                Ok(None) => break,
                Err(e) => {
                    warn!("bridge weights receive: {e:?}");
                    break;
                }
            }
        }
        // Restores first: the learner writes an actor's snapshot before the weights it is
        // for, and the actor takes it when those weights arrive; zenoh keeps one session's
        // puts in order, so sent in this order it is there in time on the actor's side.
        for (id, restore) in restores.iter().enumerate() {
            while let Ok(Some(sample)) = restore.receive() {
                let Ok(mut message) = RestoreMessage::decode(sample.payload()) else {
                    continue;
                };
                let Some(remote) = remotes.lock().expect("remotes").remote_of(message.node_id)
                else {
                    // A local actor's.
                    continue;
                };
                message.node_id = remote.node;
                let bytes = message.encode()?;
                let key_expr = keys::restore(names, id as u32);
                down.put(
                    &key_expr,
                    Kind::Restore,
                    id as u32,
                    remote.session,
                    &[&bytes],
                )?;
            }
        }
        if resend.swap(false, Ordering::Relaxed) || fresh {
            if let Some((header, payload)) = &latest {
                let mut header = *header;
                let remotes = remotes.lock().expect("remotes");
                for node in header.admitted_nodes.iter_mut() {
                    if let Some(remote) = remotes.remote_of(*node) {
                        *node = remote.node;
                    }
                }
                drop(remotes);
                down.put(
                    &weights_key,
                    Kind::Weights,
                    u32::MAX,
                    Address::ANYONE,
                    &[&encode_weights_header(&header), &floats_to_bytes(payload)],
                )?;
            }
        }
    }
    Ok(())
}

/// A node of the learner process: signals are tokio's there, so iceoryx2 installs no handler.
fn learner_process_node(config: &Config, name: &str) -> Result<Node<Ipc>, TransportError> {
    build_node(config, name, SignalHandlingMode::Disabled)
}
