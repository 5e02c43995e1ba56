//! The actor process: say hello and wait for weights that admit it (a resumed learner first
//! hands over the episode this actor id had in progress), then weights → collect T steps →
//! snapshot and publish, until the learner says stop or disappears.

use crate::rollout::{BatchSummary, Collector, Lane, RestoreError};
use candle_core::Device;
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use model::normalize::ObsNormalization;
use model::policy::{ActorCritic, PolicyRunner};
use protocol::ports::{DownReceiver, RestoreSubscriber, RolloutPublisher, RunServices, UpSender};
use protocol::snapshot::{decode_lanes, encode_lanes};
use protocol::transport::{self, *};
use protocol::weights::WeightsLayout;
use protocol::{
    ActorHello, ActorMessage, Command, EnvId, EventKind, GoodbyeReason, ProtocolError,
    RestoreMessage, RolloutHeader, RolloutLayout, RunNames, PROTOCOL_VERSION,
};
use rng::Rng;
use std::time::{Duration, Instant};
use thiserror::Error;
use tracing::{debug, info, info_span, warn};

/// Everything an actor needs to know at start; the rest arrives with the weights.
#[derive(Debug, Clone)]
pub struct ActorOptions {
    pub run_id: String,
    pub actor_id: u32,
    /// How many times this actor id was started before (0 for the first start).
    pub incarnation: u32,
    pub env: EnvId,
    pub seed: u64,
    /// How long to wait for the learner's services to appear.
    pub connect_timeout: Duration,
    /// How often to check, while waiting for weights, that the learner is still alive.
    pub liveness_interval: Duration,
    /// The private iceoryx2 domain of a remote actor ([`RunNames::in_domain`]), where its bridge
    /// plays the learner; `None` joins the learner's own services on this host.
    pub domain: Option<String>,
}

impl ActorOptions {
    /// The run's names, in this actor's domain if it has one.
    pub fn names(&self) -> Result<RunNames, ProtocolError> {
        let names = RunNames::new(&self.run_id)?;
        match &self.domain {
            Some(domain) => names.in_domain(domain),
            None => Ok(names),
        }
    }
}

/// Why the actor stopped (all are clean exits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActorExit {
    /// The run is over.
    Stopped,
    /// The learner stopped before the run's end; it will be resumed.
    Suspended,
    LearnerGone,
    Signal,
}

#[derive(Debug, Error)]
pub enum ActorError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The learner admitted another process under this actor id.
    #[error("actor id {actor_id} is already taken by process {pid}; start this actor with a free --actor-id")]
    DuplicateId { actor_id: u32, pid: u32 },
    /// The learner sent something this actor cannot act on.
    #[error("weights from the learner rejected: {0}")]
    Protocol(#[from] ProtocolError),
    #[error("policy: {0}")]
    Model(#[from] candle_core::Error),
    /// The learner's weights say the run has fewer actors than this id needs.
    #[error("actor id {actor_id} is out of range: the run has {actors} actors (ids 0..{actors})")]
    IdOutOfRange { actor_id: u32, actors: u32 },
}

enum Next {
    Collect {
        header: Box<protocol::WeightsHeader>,
        runner: PolicyRunner,
        norm: ObsNormalization,
    },
    Exit(ActorExit),
}

/// An actor's ports on its run's services, and who it is to the learner.
struct Ports {
    /// Weights and the episode snapshot from the learner, and its wake-ups.
    down: DownReceiver,
    /// Control messages to the learner, and its wake-ups.
    up: UpSender,
    /// This actor's iceoryx2 node id: its identity towards the learner.
    node_id: u128,
}

/// Run one actor until it is told to stop. `Ok` is a clean exit.
pub fn run(opts: &ActorOptions) -> Result<ActorExit, ActorError> {
    let mut actor = Actor::join(opts)?;
    let hello = actor.hello();
    let mut learner = LearnerWatch::find(&actor.config, &actor.names);
    send_control(&actor.ports, &hello)?;
    info!(actor = opts.actor_id, run_id = %opts.run_id, env = %opts.env, "actor connected");
    let exit = actor.collect_until_told(&hello, &mut learner)?;
    actor.say_goodbye(exit)?;
    Ok(exit)
}

/// One actor process joined to its run: its node, services and ports, and what it carries
/// from one batch to the next.
struct Actor<'a> {
    opts: &'a ActorOptions,
    names: RunNames,
    config: Config,
    // Field order is drop order: ports before their services, services before the node.
    /// Made for the first batch's layout, and again whenever the layout changes.
    publisher: Option<(RolloutPublisher, RolloutLayout)>,
    ports: Ports,
    services: RunServices,
    _node: Node<Ipc>,
    /// The incarnation it collects as: the learner may count this process as a replacement.
    incarnation: u32,
    /// Built once the first weights say how many environments to step.
    collector: Option<Collector>,
    /// Batches published by this process, for the header's `batch_seq`.
    batch_seq: u64,
    /// The batch collected last; `None` until admitted.
    last_batch: Option<u64>,
}

impl<'a> Actor<'a> {
    /// Open the run's services (waiting for the learner up to the connect timeout) and this
    /// actor's ports on them.
    fn join(opts: &'a ActorOptions) -> Result<Self, ActorError> {
        let names = opts.names()?;
        let config = iceoryx_config(&names)?;
        let node = create_node(&config, &names.actor_node(opts.actor_id))?;
        let services =
            RunServices::open_with_retry(&node, &names, opts.actor_id, opts.connect_timeout)?;
        // Before the hello: a resumed learner answers the hello with this actor's snapshot.
        let ports = Ports {
            down: DownReceiver::open(&services)?,
            up: UpSender::open(&services)?,
            node_id: node.id().value(),
        };
        Ok(Self {
            opts,
            names,
            config,
            publisher: None,
            ports,
            services,
            _node: node,
            incarnation: opts.incarnation,
            collector: None,
            batch_seq: 0,
            last_batch: None,
        })
    }

    /// The hello that asks the learner to admit this process.
    fn hello(&self) -> ActorMessage {
        let opts = self.opts;
        ActorMessage::Hello(ActorHello {
            protocol_version: PROTOCOL_VERSION,
            run_id: opts.run_id.clone(),
            actor_id: opts.actor_id,
            incarnation: opts.incarnation,
            env: opts.env,
            obs_dim: opts.env.obs_dim() as u32,
            act_dim: opts.env.act_dim() as u32,
            pid: std::process::id(),
            node_id: self.ports.node_id,
            pid_namespace: transport::pid_namespace(),
        })
    }

    /// Weights → collect → publish, until the learner says stop, a signal arrives or the
    /// learner is gone. Until admitted (its first batch), `hello` is repeated in case it went
    /// unheard.
    fn collect_until_told(
        &mut self,
        hello: &ActorMessage,
        learner: &mut LearnerWatch,
    ) -> Result<ActorExit, ActorError> {
        loop {
            let unanswered_hello = self.last_batch.is_none().then_some(hello);
            let next = wait_for_weights(
                self.opts,
                &self.names,
                &self.config,
                &self.ports,
                self.last_batch,
                unanswered_hello,
                learner,
            )?;
            let (header, runner, norm) = match next {
                Next::Exit(exit) => return Ok(exit),
                Next::Collect {
                    header,
                    runner,
                    norm,
                } => (header, runner, norm),
            };
            if self.last_batch.is_none() {
                self.admitted(&header)?;
            }
            self.publish_batch(&header, &runner, &norm)?;
        }
    }

    /// On the weights that admitted this process: collect as the incarnation the learner
    /// assigned, and continue the episode of the snapshot it handed over, if any.
    fn admitted(&mut self, header: &protocol::WeightsHeader) -> Result<(), ActorError> {
        let assigned = header.incarnation(self.opts.actor_id);
        if assigned != self.incarnation {
            info!(
                actor = self.opts.actor_id,
                incarnation = assigned,
                "the learner counts this process as a replacement: a fresh random stream"
            );
            self.incarnation = assigned;
        }
        // The learner sent a snapshot (if it has one) before the weights that admitted us.
        if let Some(restore) = self.ports.down.restore.first() {
            self.collector = take_restore(self.opts, self.ports.node_id, restore, header)?;
        }
        Ok(())
    }

    /// Collect the batch `header` asks for straight into a loaned sample, then send the
    /// episode snapshot and publish the batch.
    fn publish_batch(
        &mut self,
        header: &protocol::WeightsHeader,
        runner: &PolicyRunner,
        norm: &ObsNormalization,
    ) -> Result<(), ActorError> {
        let (opts, lanes) = (self.opts, header.envs_per_actor as usize);
        let steps = header.steps_per_actor as usize;
        let collector = collector_for(&mut self.collector, opts, self.incarnation, lanes);
        let (port, layout) =
            publisher_for(&mut self.publisher, &self.services, opts.env, steps, lanes)?;
        let span = info_span!(
            "collect",
            actor = opts.actor_id,
            policy_version = header.policy_version,
            batch = header.batch,
            steps
        );
        let _enter = span.enter();
        let started = Instant::now();
        let mut sample = port
            .loan_slice(layout.len())
            .map_err(|e| TransportError::new("rollout loan", e))?;
        let summary = collector.collect(runner, norm, layout.view_mut(sample.payload_mut())?)?;
        let collect_seconds = started.elapsed().as_secs_f32();
        // Sent before the batch, so the learner holds it once it holds the batch.
        send_snapshot(opts, &self.ports, self.incarnation, header.batch, collector)?;
        *sample.user_header_mut() = self.rollout_header(header, &summary, collect_seconds);
        sample
            .send()
            .map_err(|e| TransportError::new("rollout send", e))?;
        self.ports
            .up
            .notifier
            .notify_with_custom_event_id(event_id(EventKind::RolloutReady))
            .map_err(|e| TransportError::new("rollout notify", e))?;
        log_batch(
            opts.actor_id,
            self.batch_seq,
            steps,
            &summary,
            collect_seconds,
        );
        self.batch_seq += 1;
        self.last_batch = Some(header.batch);
        Ok(())
    }

    /// The header of the batch just collected for `weights`.
    fn rollout_header(
        &self,
        weights: &protocol::WeightsHeader,
        summary: &BatchSummary,
        collect_seconds: f32,
    ) -> RolloutHeader {
        let env = self.opts.env;
        RolloutHeader {
            protocol_version: PROTOCOL_VERSION,
            run_tag: self.names.tag(),
            actor_id: self.opts.actor_id,
            incarnation: self.incarnation,
            policy_version: weights.policy_version,
            batch: weights.batch,
            batch_seq: self.batch_seq,
            env_code: env as u32,
            obs_dim: env.obs_dim() as u32,
            act_dim: env.act_dim() as u32,
            steps: weights.steps_per_actor,
            envs: weights.envs_per_actor,
            episodes_finished: summary.episodes_finished,
            non_finite_steps: summary.non_finite_steps,
            collect_seconds,
            pid: std::process::id(),
            node_id: self.ports.node_id,
        }
    }

    /// Tell the learner why this actor leaves, unless the learner is gone.
    fn say_goodbye(&self, exit: ActorExit) -> Result<(), ActorError> {
        let reason = match exit {
            ActorExit::Stopped | ActorExit::Suspended => GoodbyeReason::Stopped,
            ActorExit::Signal => GoodbyeReason::Signal,
            ActorExit::LearnerGone => GoodbyeReason::Error("learner gone".into()),
        };
        if exit != ActorExit::LearnerGone {
            let goodbye = ActorMessage::Goodbye {
                actor_id: self.opts.actor_id,
                incarnation: self.incarnation,
                reason,
            };
            send_control(&self.ports, &goodbye)?;
        }
        Ok(())
    }
}

/// The collector for `lanes` environments: the one in `slot` if it steps as many, else fresh
/// episodes.
fn collector_for<'c>(
    slot: &'c mut Option<Collector>,
    opts: &ActorOptions,
    incarnation: u32,
    lanes: usize,
) -> &'c mut Collector {
    if slot.as_ref().is_some_and(|c| c.lanes().len() != lanes) {
        *slot = None;
    }
    slot.get_or_insert_with(|| fresh_collector(opts, incarnation, lanes))
}

/// The rollout publisher for batches of `steps` over `lanes` environments: the one in `slot`
/// if it has that layout, else a new one (made before the old one goes).
fn publisher_for<'p>(
    slot: &'p mut Option<(RolloutPublisher, RolloutLayout)>,
    services: &RunServices,
    env: EnvId,
    steps: usize,
    lanes: usize,
) -> Result<&'p (RolloutPublisher, RolloutLayout), TransportError> {
    if slot
        .as_ref()
        .is_none_or(|(_, layout)| layout.steps != steps || layout.envs != lanes)
    {
        let layout = RolloutLayout::with_envs(env, steps, lanes);
        *slot = Some((services.rollout_publisher(layout.len())?, layout));
    }
    let Some(publisher) = slot.as_ref() else {
        unreachable!("publisher was just created")
    };
    Ok(publisher)
}

/// Send the episode snapshot of `collector` after batch `batch`; one that cannot be encoded is
/// only logged (a resumed run then restarts this actor's episode).
fn send_snapshot(
    opts: &ActorOptions,
    ports: &Ports,
    incarnation: u32,
    batch: u64,
    collector: &Collector,
) -> Result<(), TransportError> {
    let snapshot = ActorMessage::Snapshot {
        actor_id: opts.actor_id,
        incarnation,
        node_id: ports.node_id,
        batch,
        state: encode_lanes(&collector.snapshot()),
    };
    match snapshot.encode() {
        Ok(bytes) => send_control_bytes(ports, &bytes)?,
        Err(e) => warn!(
            actor = opts.actor_id,
            "episode snapshot not sent ({e}); a resumed run restarts this actor's episode"
        ),
    }
    Ok(())
}

/// What the log says of a published batch.
fn log_batch(
    actor_id: u32,
    batch_seq: u64,
    steps: usize,
    summary: &BatchSummary,
    collect_seconds: f32,
) {
    if summary.non_finite_steps > 0 {
        warn!(
            actor = actor_id,
            steps = summary.non_finite_steps,
            "simulator went non-finite; episodes ended"
        );
    }
    debug!(
        actor = actor_id,
        batch_seq,
        steps_per_s = steps as f32 / collect_seconds.max(1e-9),
        episodes = summary.episodes_finished,
        "batch published"
    );
}

fn send_control(ports: &Ports, message: &ActorMessage) -> Result<(), ActorError> {
    send_control_bytes(ports, &message.encode()?)?;
    Ok(())
}

fn send_control_bytes(ports: &Ports, bytes: &[u8]) -> Result<(), TransportError> {
    let mut sample = ports
        .up
        .control
        .loan_slice(bytes.len())
        .map_err(|e| TransportError::new("control loan", e))?;
    sample.payload_mut().copy_from_slice(bytes);
    sample
        .send()
        .map_err(|e| TransportError::new("control send", e))?;
    ports
        .up
        .notifier
        .notify_with_custom_event_id(event_id(EventKind::Control))
        .map_err(|e| TransportError::new("control notify", e))?;
    Ok(())
}

/// Stream of lane `lane` of actor `actor_id`'s incarnation `incarnation`: lane 0 is the one
/// stream a one-environment actor always had.
fn lane_stream(actor_id: u32, incarnation: u32, lane: usize) -> u64 {
    (lane as u64) << 48 | u64::from(actor_id) << 32 | u64::from(incarnation)
}

/// Fresh episodes in `lanes` environments, each with its own random stream.
fn fresh_collector(opts: &ActorOptions, incarnation: u32, lanes: usize) -> Collector {
    let lanes = (0..lanes)
        .map(|k| {
            let stream = lane_stream(opts.actor_id, incarnation, k);
            Lane::new(envs::make(opts.env), Rng::derive(opts.seed, stream))
        })
        .collect();
    Collector::new(lanes)
}

/// The collector of the snapshot the learner handed this process for the version of `header`,
/// its episodes replayed and checked; `None` when there is none or it cannot be continued (then
/// fresh episodes start, and the log says why).
fn take_restore(
    opts: &ActorOptions,
    node_id: u128,
    restore: &RestoreSubscriber,
    header: &protocol::WeightsHeader,
) -> Result<Option<Collector>, ActorError> {
    let batch = header.batch;
    let mut found = None;
    while let Some(sample) = restore
        .receive()
        .map_err(|e| TransportError::new("restore receive", e))?
    {
        match RestoreMessage::decode(sample.payload()) {
            Ok(m) if m.actor_id == opts.actor_id && m.node_id == node_id && m.batch == batch => {
                found = Some(m)
            }
            Ok(m) => debug!(
                actor = opts.actor_id,
                node_id = m.node_id,
                batch = m.batch,
                "a snapshot meant for another process or batch; ignored"
            ),
            Err(e) => warn!(actor = opts.actor_id, "snapshot message rejected: {e}"),
        }
    }
    let Some(message) = found else {
        return Ok(None);
    };
    let lanes = header.envs_per_actor as usize;
    let restored = decode_lanes(&message.state)
        .map_err(RestoreError::from)
        .and_then(|snapshots| Collector::restore(lanes, || envs::make(opts.env), &snapshots));
    match restored {
        Ok(collector) => {
            let steps: Vec<u32> = collector.lanes().iter().map(Lane::episode_length).collect();
            info!(
                actor = opts.actor_id,
                steps = ?steps,
                "continuing the episode in progress from the snapshot"
            );
            Ok(Some(collector))
        }
        Err(e) => {
            warn!(actor = opts.actor_id, "cannot continue the episode from the learner's snapshot ({e}); starting a fresh one");
            Ok(None)
        }
    }
}

/// How long the learner may be out of sight (not found, or its state unreadable) before the
/// actor counts it as gone: four liveness ticks at the default interval.
const LEARNER_GRACE: Duration = Duration::from_secs(2);

/// The learner this actor serves: once it is gone, so is the actor, even if a restarted learner
/// takes the same name (that one hands out its own ids and snapshots to its own actors).
struct LearnerWatch {
    id: Option<UniqueNodeId>,
    /// Since when the learner has been out of sight, if it is.
    unseen_since: Option<Instant>,
    grace: Duration,
}

impl LearnerWatch {
    fn find(config: &Config, names: &RunNames) -> Self {
        Self {
            id: transport::find_alive_node(config, &names.learner_node()),
            unseen_since: None,
            grace: LEARNER_GRACE,
        }
    }

    /// Whether the learner is gone: its node dead or removed, or out of sight for the grace
    /// ([`LEARNER_GRACE`]). A learner not found at the start is looked for again (listing the
    /// nodes can miss one while another process removes a dead node's files), and a state
    /// that cannot be read is asked again, so neither ends the actor at once.
    fn gone(&mut self, config: &Config, names: &RunNames) -> bool {
        if self.id.is_none() {
            self.id = transport::find_alive_node(config, &names.learner_node());
        }
        let liveness = self.id.map_or(NodeLiveness::Unknown, |id| {
            transport::node_liveness(config, &id)
        });
        match liveness {
            NodeLiveness::Alive => {
                self.unseen_since = None;
                false
            }
            NodeLiveness::Gone => true,
            NodeLiveness::Unknown => {
                let unseen = self.unseen_since.get_or_insert_with(Instant::now).elapsed();
                debug!(
                    unseen_s = unseen.as_secs_f32(),
                    found = self.id.is_some(),
                    "the learner is out of sight; asking again"
                );
                unseen >= self.grace
            }
        }
    }
}

/// How long another process may hold this actor's id, while this one waits for admission,
/// before this one counts as a duplicate: four hello repeats at the default liveness interval.
const DUPLICATE_GRACE: Duration = Duration::from_secs(2);

/// Block (WaitSet) until weights arrive, a stop, a signal, or the learner's death.
fn wait_for_weights(
    opts: &ActorOptions,
    names: &RunNames,
    config: &Config,
    ports: &Ports,
    last_batch: Option<u64>,
    unanswered_hello: Option<&ActorMessage>,
    learner: &mut LearnerWatch,
) -> Result<Next, ActorError> {
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(|e| TransportError::new("waitset", e))?;
    let listener_guard = waitset
        .attach_notification(&ports.down.listener)
        .map_err(|e| TransportError::new("waitset attach", e))?;
    let tick_guard = waitset
        .attach_interval(opts.liveness_interval)
        .map_err(|e| TransportError::new("waitset interval", e))?;
    // When another process was first seen holding this id while this one waited for admission.
    let mut held_by_another_since: Option<Instant> = None;
    loop {
        match receive_latest_weights(opts, names, ports, last_batch) {
            Ok(Some(next)) => return Ok(next),
            Ok(None) => {}
            // NOTE: weights published before the learner read this hello still name the id's
            // previous holder (a restarted actor whose predecessor just died): only a holder
            // that stays for DUPLICATE_GRACE, hellos repeated meanwhile, makes this a duplicate.
            Err(duplicate @ ActorError::DuplicateId { .. }) if last_batch.is_none() => {
                let since = *held_by_another_since.get_or_insert_with(Instant::now);
                if since.elapsed() >= DUPLICATE_GRACE {
                    return Err(duplicate);
                }
                debug!(
                    actor = opts.actor_id,
                    "{duplicate}; waiting for the learner to read our hello"
                );
            }
            Err(e) => return Err(e),
        }
        let mut tick = false;
        let mut drained = Ok(0);
        let result = waitset
            .wait_and_process_once(|attachment| {
                if attachment.has_event_from(&listener_guard) {
                    // Drain every pending notification, or the WaitSet wakes again at once.
                    drained = ports.down.listener.try_wait(|_| {});
                }
                if attachment.has_event_from(&tick_guard) {
                    tick = true;
                }
                CallbackProgression::Continue
            })
            .map_err(|e| TransportError::new("waitset wait", e))?;
        drained.map_err(|e| TransportError::new("to-actors listener", e))?;
        // SIGTERM and SIGINT end the actor; any other signal (SIGCONT after a SIGSTOP) only
        // interrupted the wait.
        if matches!(result, WaitSetRunResult::TerminationRequest) {
            return Ok(Next::Exit(ActorExit::Signal));
        }
        // The caller says what follows (exit, or wait for a remote learner to come back).
        if tick && learner.gone(config, names) {
            return Ok(Next::Exit(ActorExit::LearnerGone));
        }
        if let (true, Some(hello)) = (tick, unanswered_hello) {
            debug!(
                actor = opts.actor_id,
                "not admitted yet; saying hello again"
            );
            send_control(ports, hello)?;
        }
    }
}

/// Take the newest weights sample, if any; older unread ones are superseded.
fn receive_latest_weights(
    opts: &ActorOptions,
    names: &RunNames,
    ports: &Ports,
    last_batch: Option<u64>,
) -> Result<Option<Next>, ActorError> {
    let mut latest = None;
    while let Some(sample) = ports
        .down
        .weights
        .receive()
        .map_err(|e| TransportError::new("weights receive", e))?
    {
        latest = Some(sample);
    }
    let Some(sample) = latest else {
        return Ok(None);
    };
    let header = *sample.user_header();
    header.validate(names.tag(), opts.env)?;
    match header.command()? {
        Command::Stop => return Ok(Some(Next::Exit(ActorExit::Stopped))),
        Command::Suspend => return Ok(Some(Next::Exit(ActorExit::Suspended))),
        Command::Collect => {}
    }
    if opts.actor_id >= header.actors {
        return Err(ActorError::IdOutOfRange {
            actor_id: opts.actor_id,
            actors: header.actors,
        });
    }
    match header.admitted(opts.actor_id) {
        Some((node, pid)) if node != ports.node_id => {
            return Err(ActorError::DuplicateId {
                actor_id: opts.actor_id,
                pid,
            })
        }
        Some(_) => {}
        // Not admitted yet: the learner re-sends the weights once it has read our hello.
        None => return Ok(None),
    }
    if last_batch.is_some_and(|last| header.batch <= last) {
        // A re-broadcast of a batch this actor already collected (for a newly joined peer).
        return Ok(None);
    }
    let layout = WeightsLayout::new(header.param_layout()?);
    let view = layout.view(sample.payload())?;
    let mut params = Vec::with_capacity(layout.params.total_len());
    params.extend_from_slice(view.policy);
    params.extend_from_slice(view.value);
    let model =
        ActorCritic::from_flat(&layout.params, &params, header.tanh_mean == 1, &Device::Cpu)?;
    let runner = PolicyRunner::new(model, layout.params.obs_dim)?
        .with_sde_sample_freq(header.sde_sample_freq);
    let norm = ObsNormalization {
        enabled: header.normalize_obs == 1,
        mean: view.obs_mean.to_vec(),
        var: view.obs_var.to_vec(),
        eps: header.norm_eps,
        clip: header.obs_clip,
    };
    Ok(Some(Next::Collect {
        header: Box::new(header),
        runner,
        norm,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(name: &str) -> (RunNames, Config) {
        let names = RunNames::new(&format!("t-watch-{name}-{}", std::process::id())).unwrap();
        let config = iceoryx_config(&names).unwrap();
        (names, config)
    }

    #[test]
    fn a_learner_found_late_is_followed_until_its_node_goes() {
        let (names, config) = run("late");
        let mut watch = LearnerWatch::find(&config, &names);
        assert!(watch.id.is_none());
        assert!(!watch.gone(&config, &names), "within the grace");
        let learner = transport::create_node(&config, &names.learner_node()).unwrap();
        assert!(!watch.gone(&config, &names));
        assert_eq!(watch.id, Some(*learner.id()));
        assert!(
            watch.unseen_since.is_none(),
            "seen again: the grace starts over"
        );
        drop(learner);
        assert!(watch.gone(&config, &names));
        transport::remove_run_files_if_unused(&names);
    }

    #[test]
    fn a_restarted_learner_of_the_same_name_is_not_the_one_served() {
        let (names, config) = run("restart");
        let first = transport::create_node(&config, &names.learner_node()).unwrap();
        let mut watch = LearnerWatch::find(&config, &names);
        assert!(!watch.gone(&config, &names));
        drop(first);
        let _second = transport::create_node(&config, &names.learner_node()).unwrap();
        assert!(watch.gone(&config, &names));
        transport::remove_run_files_if_unused(&names);
    }

    #[test]
    fn a_learner_out_of_sight_past_the_grace_is_gone() {
        let (names, config) = run("never");
        let mut watch = LearnerWatch::find(&config, &names);
        watch.grace = Duration::ZERO;
        assert!(watch.gone(&config, &names));
        watch.grace = Duration::from_secs(3600);
        watch.unseen_since = None;
        assert!(!watch.gone(&config, &names));
    }
}
