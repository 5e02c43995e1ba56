//! The iceoryx2 services of a run and the ports on them, with every setting the two sides must
//! agree on. The learner creates every service (it knows N); an actor only opens them, so its
//! settings cannot diverge from the learner's. Nothing outside this module builds a service or
//! a port with settings.
//!
//! Settings that matter:
//! - rollouts: safe overflow OFF and `RetryUntilDelivered`, so an unread batch is never
//!   overwritten; N publishers.
//! - weights: safe overflow ON and history 1: a newer version supersedes an unread older one
//!   (an actor only ever acts with the newest), and an actor that joins late still receives the
//!   current version.
//! - control: safe overflow OFF, so no hello or goodbye is lost.
//! - `restore-<id>`: one per actor id, for the episode snapshot a resumed learner hands over;
//!   created first, so an actor that could open the other services and finds no restore
//!   service for its id knows the id is beyond the run's N.
//!
//! The ports come in four sets, one per end of each direction (*up*: actor → learner, *down*:
//! learner → actor): [`UpSender`] and [`DownReceiver`] are an actor's, [`UpReceiver`] and
//! [`DownSender`] the learner's. The bridges of remote actors hold the same sets: the learner's
//! bridge speaks for a remote actor with an actor's, a remote actor's bridge plays the learner
//! with the learner's.

use crate::transport::{service_name, Ipc, TransportError};
use crate::{RolloutHeader, RunNames, WeightsHeader};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use std::time::Duration;

/// The rollout service: batches ([`RolloutHeader`] and a flat `[f32]` payload), actors → learner.
pub type RolloutService = publish_subscribe::PortFactory<Ipc, [f32], RolloutHeader>;
/// The weights service: each policy version or command ([`WeightsHeader`]), learner → actors.
pub type WeightsService = publish_subscribe::PortFactory<Ipc, [f32], WeightsHeader>;
/// A service of bincode bytes: control messages (actors → learner) or an actor's restore service.
pub type ControlService = publish_subscribe::PortFactory<Ipc, [u8], ()>;
/// An event service: the wake-ups that go with every message of one direction.
pub type EventService = event::PortFactory<Ipc>;
/// An actor's port for its batches.
pub type RolloutPublisher = Publisher<Ipc, [f32], RolloutHeader>;
/// The learner's port for every actor's batches.
pub type RolloutSubscriber = Subscriber<Ipc, [f32], RolloutHeader>;
/// The learner's port for the weights broadcast.
pub type WeightsPublisher = Publisher<Ipc, [f32], WeightsHeader>;
/// An actor's port for the weights broadcast.
pub type WeightsSubscriber = Subscriber<Ipc, [f32], WeightsHeader>;
/// An actor's port for its control messages.
pub type ControlPublisher = Publisher<Ipc, [u8], ()>;
/// The learner's port for every actor's control messages.
pub type ControlSubscriber = Subscriber<Ipc, [u8], ()>;
/// The learner's port for one actor id's episode snapshot.
pub type RestorePublisher = Publisher<Ipc, [u8], ()>;
/// An actor's port for its episode snapshot.
pub type RestoreSubscriber = Subscriber<Ipc, [u8], ()>;
/// Sends the wake-ups of one direction.
pub type EventNotifier = Notifier<Ipc>;
/// Waits for the wake-ups of one direction.
pub type EventListener = Listener<Ipc>;

/// Unread batches a rollout subscriber holds from each publisher (also the most the service
/// allows). With safe overflow off, a publisher facing a full buffer waits rather than overwrite.
pub const ROLLOUT_BUFFER: usize = 2;

/// Unread weights a subscriber holds (also the most the service allows); with safe overflow on,
/// a newer version replaces the oldest unread one.
pub const WEIGHTS_BUFFER: usize = 2;

/// Unread control messages a subscriber holds from each publisher (also the most the service
/// allows): hellos, snapshots and a goodbye queue here while the learner trains.
pub const CONTROL_BUFFER: usize = 8;

/// Unread snapshots an actor's restore subscriber holds (also the most the service allows):
/// only the newest counts, and safe overflow replaces an unread one.
pub const RESTORE_BUFFER: usize = 1;

/// Samples a rollout or weights subscriber may hold at once.
pub const BORROWED_SAMPLES: usize = 2;

/// Samples a rollout, weights or restore publisher loans at once: each is written and sent
/// before the next is loaned.
pub const LOANED_SAMPLES: usize = 1;

/// Weights a subscriber receives when it connects: the current version, so an actor that joins
/// late need not wait for the next.
pub const WEIGHTS_HISTORY: usize = 1;

/// Ports of one kind at the learner's end of a service (the rollout and control subscribers,
/// the weights and restore publishers, the to-learner listener, the to-actors notifier): the
/// learner's own, and room for one more.
pub const LEARNER_END_PORTS: usize = 2;

/// Subscribers of one actor id's restore service: its actor, a replacement while the dead
/// one's port is not cleaned yet, the learner's bridge to remote actors, and one to spare.
pub const RESTORE_SUBSCRIBERS: usize = 4;

/// Capacities derived from the number of actors. Replacements of crashed actors may briefly
/// coexist with the dead one's ports until those are cleaned, hence the headroom.
#[derive(Debug, Clone, Copy)]
pub struct Capacity {
    /// N: the run's actor ids are 0..N.
    pub actors: usize,
}

impl Capacity {
    /// Ports of one kind at the actors' end of a service: two per actor id, and two more.
    fn ports(&self) -> usize {
        2 * self.actors + 2
    }

    /// Nodes that may open a service: two per actor id, and four more.
    fn nodes(&self) -> usize {
        2 * self.actors + 4
    }
}

/// Every service of a run, created (learner) or opened (actor).
pub struct RunServices {
    /// Batches, actors → learner.
    pub rollouts: RolloutService,
    /// Weights and commands, learner → actors.
    pub weights: WeightsService,
    /// Control messages, actors → learner.
    pub control: ControlService,
    /// Wake-ups for the learner: a batch or a control message arrived.
    pub to_learner: EventService,
    /// Wake-ups for the actors: weights arrived.
    pub to_actors: EventService,
    /// The learner holds one per actor id; an actor its own (none when its id is beyond N).
    pub restore: Vec<ControlService>,
}

/// Learner side: create the restore service of every actor id.
fn create_restore_services(
    node: &Node<Ipc>,
    names: &RunNames,
    cap: Capacity,
) -> Result<Vec<ControlService>, TransportError> {
    (0..cap.actors as u32)
        .map(|id| {
            let name = names.restore(id);
            node.service_builder(&service_name(&name)?)
                .publish_subscribe::<[u8]>()
                // A snapshot nobody reads must not block the learner; only the newest counts.
                .enable_safe_overflow(true)
                .max_publishers(LEARNER_END_PORTS)
                .max_subscribers(RESTORE_SUBSCRIBERS)
                .max_nodes(cap.nodes())
                .subscriber_max_buffer_size(RESTORE_BUFFER)
                .history_size(0)
                .create()
                .map_err(|e| TransportError::new(name, e))
        })
        .collect()
}

/// Open the restore service of `actor_id`; fails while it does not exist.
fn open_restore_service(
    node: &Node<Ipc>,
    names: &RunNames,
    actor_id: u32,
) -> Result<ControlService, TransportError> {
    let name = names.restore(actor_id);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .open()
        .map_err(|e| TransportError::new(name, e))
}

/// Open the restore services of actor ids `0..actors`, for a process that hands every actor
/// its snapshot (the learner's bridge to remote actors).
pub fn open_restore_services(
    node: &Node<Ipc>,
    names: &RunNames,
    actors: usize,
) -> Result<Vec<ControlService>, TransportError> {
    (0..actors as u32)
        .map(|id| open_restore_service(node, names, id))
        .collect()
}

impl RunServices {
    /// Learner side: create the services (fails if a live run with this id exists).
    pub fn create(
        node: &Node<Ipc>,
        names: &RunNames,
        cap: Capacity,
    ) -> Result<Self, TransportError> {
        let restore = create_restore_services(node, names, cap)?;
        let rollouts = node
            .service_builder(&service_name(&names.rollouts())?)
            .publish_subscribe::<[f32]>()
            .user_header::<RolloutHeader>()
            .enable_safe_overflow(false)
            .max_publishers(cap.ports())
            .max_subscribers(LEARNER_END_PORTS)
            .max_nodes(cap.nodes())
            .subscriber_max_buffer_size(ROLLOUT_BUFFER)
            .subscriber_max_borrowed_samples(BORROWED_SAMPLES)
            .history_size(0)
            .create()
            .map_err(|e| TransportError::new(names.rollouts(), e))?;
        let weights = node
            .service_builder(&service_name(&names.weights())?)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .enable_safe_overflow(true)
            .max_publishers(LEARNER_END_PORTS)
            .max_subscribers(cap.ports())
            .max_nodes(cap.nodes())
            .subscriber_max_buffer_size(WEIGHTS_BUFFER)
            .subscriber_max_borrowed_samples(BORROWED_SAMPLES)
            .history_size(WEIGHTS_HISTORY)
            .create()
            .map_err(|e| TransportError::new(names.weights(), e))?;
        let control = node
            .service_builder(&service_name(&names.control())?)
            .publish_subscribe::<[u8]>()
            .enable_safe_overflow(false)
            .max_publishers(cap.ports())
            .max_subscribers(LEARNER_END_PORTS)
            .max_nodes(cap.nodes())
            .subscriber_max_buffer_size(CONTROL_BUFFER)
            .history_size(0)
            .create()
            .map_err(|e| TransportError::new(names.control(), e))?;
        let to_learner = node
            .service_builder(&service_name(&names.to_learner())?)
            .event()
            .max_notifiers(cap.ports())
            .max_listeners(LEARNER_END_PORTS)
            .max_nodes(cap.nodes())
            .create()
            .map_err(|e| TransportError::new(names.to_learner(), e))?;
        let to_actors = node
            .service_builder(&service_name(&names.to_actors())?)
            .event()
            .max_notifiers(LEARNER_END_PORTS)
            .max_listeners(cap.ports())
            .max_nodes(cap.nodes())
            .create()
            .map_err(|e| TransportError::new(names.to_actors(), e))?;
        Ok(Self {
            rollouts,
            weights,
            control,
            to_learner,
            to_actors,
            restore,
        })
    }

    /// Actor side: open the learner's services, and the restore service of `actor_id` if the run
    /// has one. Fails while the services do not exist yet.
    pub fn open(node: &Node<Ipc>, names: &RunNames, actor_id: u32) -> Result<Self, TransportError> {
        let rollouts = node
            .service_builder(&service_name(&names.rollouts())?)
            .publish_subscribe::<[f32]>()
            .user_header::<RolloutHeader>()
            .enable_safe_overflow(false)
            .open()
            .map_err(|e| TransportError::new(names.rollouts(), e))?;
        let weights = node
            .service_builder(&service_name(&names.weights())?)
            .publish_subscribe::<[f32]>()
            .user_header::<WeightsHeader>()
            .open()
            .map_err(|e| TransportError::new(names.weights(), e))?;
        let control = node
            .service_builder(&service_name(&names.control())?)
            .publish_subscribe::<[u8]>()
            .enable_safe_overflow(false)
            .open()
            .map_err(|e| TransportError::new(names.control(), e))?;
        let to_learner = node
            .service_builder(&service_name(&names.to_learner())?)
            .event()
            .open()
            .map_err(|e| TransportError::new(names.to_learner(), e))?;
        let to_actors = node
            .service_builder(&service_name(&names.to_actors())?)
            .event()
            .open()
            .map_err(|e| TransportError::new(names.to_actors(), e))?;
        // Created before the others: missing now means the id is beyond the run's actors.
        let restore = open_restore_service(node, names, actor_id)
            .into_iter()
            .collect();
        Ok(Self {
            rollouts,
            weights,
            control,
            to_learner,
            to_actors,
            restore,
        })
    }

    /// Actor side: keep trying to open until `timeout`, for actors started before their learner.
    pub fn open_with_retry(
        node: &Node<Ipc>,
        names: &RunNames,
        actor_id: u32,
        timeout: Duration,
    ) -> Result<Self, TransportError> {
        let start = std::time::Instant::now();
        loop {
            match Self::open(node, names, actor_id) {
                Ok(services) => return Ok(services),
                // The first service missing means no learner of this run: say so, not only
                // which segment iceoryx2 did not find.
                Err(e) if start.elapsed() >= timeout && e.what == names.rollouts() => {
                    return Err(TransportError {
                        what: format!("run {}", names.run_id()),
                        detail: format!(
                            "no learner of this run within {:.1} s (start it first, as the same user on this host, or allow longer with --connect-timeout-s); {}: {}",
                            timeout.as_secs_f64(),
                            e.what,
                            e.detail
                        ),
                    })
                }
                Err(e) if start.elapsed() >= timeout => return Err(e),
                // No event exists to await before the services do: poll at a slow pace.
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        }
    }

    /// An actor's port for batches of `len` floats; it waits for a full subscriber buffer
    /// rather than drop a batch.
    pub fn rollout_publisher(&self, len: usize) -> Result<RolloutPublisher, TransportError> {
        self.rollouts
            .publisher_builder()
            .initial_max_slice_len(len)
            .max_loaned_samples(LOANED_SAMPLES)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .create()
            .map_err(|e| TransportError::new("rollout publisher", e))
    }

    /// The learner's port for every actor's batches.
    pub fn rollout_subscriber(&self) -> Result<RolloutSubscriber, TransportError> {
        self.rollouts
            .subscriber_builder()
            .buffer_size(ROLLOUT_BUFFER)
            .create()
            .map_err(|e| TransportError::new("rollout subscriber", e))
    }

    /// The learner's port for the weights broadcast, its payloads as long as `len` says.
    pub fn weights_publisher(&self, len: SliceLen) -> Result<WeightsPublisher, TransportError> {
        let builder = self
            .weights
            .publisher_builder()
            .max_loaned_samples(LOANED_SAMPLES);
        let builder = match len {
            SliceLen::Exact(len) => builder.initial_max_slice_len(len),
            SliceLen::Growing => builder
                .initial_max_slice_len(1)
                .allocation_strategy(AllocationStrategy::PowerOfTwo),
        };
        builder
            .create()
            .map_err(|e| TransportError::new("weights publisher", e))
    }

    /// An actor's port for the weights broadcast.
    pub fn weights_subscriber(&self) -> Result<WeightsSubscriber, TransportError> {
        self.weights
            .subscriber_builder()
            .buffer_size(WEIGHTS_BUFFER)
            .create()
            .map_err(|e| TransportError::new("weights subscriber", e))
    }

    /// An actor's port for its control messages: it starts at [`MAX_CONTROL_BYTES`] and grows
    /// to fit (E environments' snapshots outgrow one episode's).
    ///
    /// [`MAX_CONTROL_BYTES`]: crate::control::MAX_CONTROL_BYTES
    pub fn control_publisher(&self) -> Result<ControlPublisher, TransportError> {
        self.control
            .publisher_builder()
            .initial_max_slice_len(crate::control::MAX_CONTROL_BYTES)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| TransportError::new("control publisher", e))
    }

    /// The learner's port for every actor's control messages.
    pub fn control_subscriber(&self) -> Result<ControlSubscriber, TransportError> {
        self.control
            .subscriber_builder()
            .buffer_size(CONTROL_BUFFER)
            .create()
            .map_err(|e| TransportError::new("control subscriber", e))
    }

    /// A publisher on each restore service held, in actor-id order: they start at
    /// [`MAX_CONTROL_BYTES`] and grow to fit (an actor with E environments gets E episodes).
    ///
    /// [`MAX_CONTROL_BYTES`]: crate::control::MAX_CONTROL_BYTES
    pub fn restore_publishers(&self) -> Result<Vec<RestorePublisher>, TransportError> {
        self.restore
            .iter()
            .map(|service| {
                service
                    .publisher_builder()
                    .initial_max_slice_len(crate::control::MAX_CONTROL_BYTES)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .max_loaned_samples(LOANED_SAMPLES)
                    .create()
                    .map_err(|e| TransportError::new("restore publisher", e))
            })
            .collect()
    }

    /// A subscriber on each restore service held, in actor-id order.
    pub fn restore_subscribers(&self) -> Result<Vec<RestoreSubscriber>, TransportError> {
        self.restore
            .iter()
            .map(|service| {
                service
                    .subscriber_builder()
                    .buffer_size(RESTORE_BUFFER)
                    .create()
                    .map_err(|e| TransportError::new("restore subscriber", e))
            })
            .collect()
    }

    /// An actor's port that wakes the learner.
    pub fn to_learner_notifier(&self) -> Result<EventNotifier, TransportError> {
        self.to_learner
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::new("to-learner notifier", e))
    }

    /// The learner's port that waits for the actors.
    pub fn to_learner_listener(&self) -> Result<EventListener, TransportError> {
        self.to_learner
            .listener_builder()
            .create()
            .map_err(|e| TransportError::new("to-learner listener", e))
    }

    /// The learner's port that wakes the actors.
    pub fn to_actors_notifier(&self) -> Result<EventNotifier, TransportError> {
        self.to_actors
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::new("to-actors notifier", e))
    }

    /// An actor's port that waits for the learner.
    pub fn to_actors_listener(&self) -> Result<EventListener, TransportError> {
        self.to_actors
            .listener_builder()
            .create()
            .map_err(|e| TransportError::new("to-actors listener", e))
    }
}

/// How long the payloads of a weights publisher are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SliceLen {
    /// Always this many floats (the learner knows its layout): the memory is allocated once.
    Exact(usize),
    /// Not known in advance (a bridge forwards what arrives): the memory grows to fit.
    Growing,
}

/// The ports an actor sends to the learner from, but its rollout publisher, which follows the
/// batch layout ([`RunServices::rollout_publisher`]).
pub struct UpSender {
    /// Hello, snapshot and goodbye messages.
    pub control: ControlPublisher,
    /// Wakes the learner after each message and batch.
    pub notifier: EventNotifier,
}

impl UpSender {
    /// An actor's sending ports.
    pub fn open(services: &RunServices) -> Result<Self, TransportError> {
        Ok(Self {
            control: services.control_publisher()?,
            notifier: services.to_learner_notifier()?,
        })
    }
}

/// The ports the learner receives every actor's messages on.
pub struct UpReceiver {
    /// Every actor's batches.
    pub rollouts: RolloutSubscriber,
    /// Every actor's control messages.
    pub control: ControlSubscriber,
    /// Woken by each batch and control message.
    pub listener: EventListener,
}

impl UpReceiver {
    /// The learner's receiving ports.
    pub fn open(services: &RunServices) -> Result<Self, TransportError> {
        Ok(Self {
            rollouts: services.rollout_subscriber()?,
            control: services.control_subscriber()?,
            listener: services.to_learner_listener()?,
        })
    }
}

/// The ports the learner sends to the actors from.
pub struct DownSender {
    /// The weights broadcast.
    pub weights: WeightsPublisher,
    /// One per restore service held, in actor-id order.
    pub restore: Vec<RestorePublisher>,
    /// Wakes the actors after each weights message.
    pub notifier: EventNotifier,
}

impl DownSender {
    /// The learner's sending ports, its weights payloads as long as `weights` says.
    pub fn open(services: &RunServices, weights: SliceLen) -> Result<Self, TransportError> {
        Ok(Self {
            weights: services.weights_publisher(weights)?,
            restore: services.restore_publishers()?,
            notifier: services.to_actors_notifier()?,
        })
    }
}

/// The ports an actor receives the learner's messages on.
pub struct DownReceiver {
    /// The weights broadcast.
    pub weights: WeightsSubscriber,
    /// One per restore service held, in actor-id order (an actor holds its own, if the run has
    /// its id).
    pub restore: Vec<RestoreSubscriber>,
    /// Woken by each weights message.
    pub listener: EventListener,
}

impl DownReceiver {
    /// An actor's receiving ports. The restore subscribers come first: a resumed learner
    /// answers an actor's hello with its snapshot, so they must exist before the hello.
    pub fn open(services: &RunServices) -> Result<Self, TransportError> {
        let restore = services.restore_subscribers()?;
        Ok(Self {
            weights: services.weights_subscriber()?,
            restore,
            listener: services.to_actors_listener()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::{create_node, iceoryx_config, remove_run_files};

    /// Invariant: an actor that finds no learner of its run says so, naming the run.
    #[test]
    fn no_learner_is_named_as_such() {
        let names = RunNames::new(&format!("nolearner-{}", std::process::id())).unwrap();
        let config = iceoryx_config(&names).unwrap();
        let node = create_node(&config, "actor-test").unwrap();
        let Err(error) = RunServices::open_with_retry(&node, &names, 0, Duration::ZERO) else {
            panic!("services opened without a learner");
        };
        let message = error.to_string();
        assert!(
            message.contains(&format!("run {}", names.run_id()))
                && message.contains("no learner of this run within 0.0 s"),
            "{message}"
        );
        drop(node);
        remove_run_files(&names);
    }

    /// Invariant: every port of both sides opens on the services as the learner creates them:
    /// each subscriber's buffer fits its service, and an actor finds its own restore service.
    #[test]
    fn both_sides_open_their_ports() {
        let names = RunNames::new(&format!("ports-{}", std::process::id())).unwrap();
        let config = iceoryx_config(&names).unwrap();
        let learner = create_node(&config, "learner-test").unwrap();
        let actor = create_node(&config, "actor-test").unwrap();
        let created = RunServices::create(&learner, &names, Capacity { actors: 2 }).unwrap();
        let up = UpReceiver::open(&created).unwrap();
        let down = DownSender::open(&created, SliceLen::Exact(16)).unwrap();
        assert_eq!(down.restore.len(), 2);
        let opened = RunServices::open(&actor, &names, 1).unwrap();
        let actor_up = UpSender::open(&opened).unwrap();
        let actor_down = DownReceiver::open(&opened).unwrap();
        let rollouts = opened.rollout_publisher(32).unwrap();
        assert_eq!(actor_down.restore.len(), 1);
        assert_eq!(up.rollouts.buffer_size(), ROLLOUT_BUFFER);
        assert_eq!(up.control.buffer_size(), CONTROL_BUFFER);
        assert_eq!(actor_down.weights.buffer_size(), WEIGHTS_BUFFER);
        assert_eq!(actor_down.restore[0].buffer_size(), RESTORE_BUFFER);
        assert!(
            RunServices::open(&actor, &names, 2)
                .unwrap()
                .restore
                .is_empty(),
            "no restore service beyond N"
        );
        assert_eq!(open_restore_services(&actor, &names, 2).unwrap().len(), 2);
        drop((rollouts, actor_up, actor_down, opened, up, down, created));
        drop((actor, learner));
        remove_run_files(&names);
    }
}
