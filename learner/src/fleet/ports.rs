//! The learner's iceoryx2 ports: it creates every service of the run, subscribes to rollouts
//! and control messages, publishes weights, and hands a resumed actor its episode snapshot.

use iceoryx2::port::ReceiveError;
use iceoryx2::prelude::*;
use protocol::ports::{Capacity, DownSender, RunServices, SliceLen, UpReceiver};
use protocol::transport::*;
use protocol::{
    ActorMessage, EventKind, ProtocolError, RestoreMessage, RolloutHeader, RunNames, WeightsHeader,
};
use std::time::Duration;

pub struct LearnerPorts {
    pub config: Config,
    // Field order is drop order: ports before their services, services before the node.
    /// Batches, control messages and the actors' wake-ups.
    up: UpReceiver,
    /// Weights, one restore publisher per actor id, and the wake-ups for the actors.
    down: DownSender,
    _services: RunServices,
    node: Node<Ipc>,
}

/// What woke the learner up.
#[derive(Debug, Default, Clone, Copy)]
pub struct Wakeup {
    pub rollouts: bool,
    pub control: bool,
}

/// A receive error: fatal, unless it is a connection to a sender that failed, which a dying or
/// just-cleaned-up actor causes; that one is logged and the next receive tries again (what the
/// actor sent is lost with it, and the batch deadline covers an actor that stays silent).
fn passing_failure(what: &str, error: ReceiveError) -> Result<(), TransportError> {
    match error {
        ReceiveError::ConnectionFailure(_) => {
            tracing::warn!("{what}: {error:?}; an actor's ports went away, receiving again later");
            Ok(())
        }
        ReceiveError::ExceedsMaxBorrows => Err(TransportError::new(what, error)),
    }
}

/// How long a restarted learner waits for the previous processes of its run to leave.
const STALE_RUN_GRACE: Duration = Duration::from_secs(15);

/// Create services with `create`. If a previous process of this run id left them (a killed
/// learner before `--resume`), clean up its dead nodes and wait for its actors, which notice
/// the dead learner within a second and exit, so the services can be made anew.
fn create_after_stale_run<T>(
    node: &Node<Ipc>,
    names: &RunNames,
    mut create: impl FnMut() -> Result<T, TransportError>,
) -> Result<T, TransportError> {
    let start = std::time::Instant::now();
    let mut warned = false;
    loop {
        node.try_cleanup_dead_nodes();
        match create() {
            Ok(services) => return Ok(services),
            Err(e) if start.elapsed() < STALE_RUN_GRACE => {
                if !warned {
                    tracing::warn!(run_id = names.run_id(), "services of this run exist ({e}); waiting for its previous processes to exit");
                    warned = true;
                }
                // No event announces that another process left: poll slowly.
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => return Err(e),
        }
    }
}

impl LearnerPorts {
    /// Create the run's services. `weights_len` is the weights payload length in floats.
    pub fn create(
        names: &RunNames,
        actors: usize,
        weights_len: usize,
    ) -> Result<Self, TransportError> {
        let config = iceoryx_config(names)?;
        // Another live learner of this run id: the run is not stale, so waiting cannot help.
        if let Some(id) = protocol::transport::find_alive_node(&config, &names.learner_node()) {
            let pid = id.pid::<Ipc>().map_or(0, |p| p.value());
            return Err(TransportError {
                what: format!("run id {:?}", names.run_id()),
                detail: format!(
                    "in use by a running learner (pid {pid}); give another --run-id, or stop that learner first"
                ),
            });
        }
        // Signals belong to tokio in the learner; iceoryx2 must not install its own handlers.
        let node = protocol::transport::build_node(
            &config,
            &names.learner_node(),
            SignalHandlingMode::Disabled,
        )?;
        protocol::transport::restrict_global_segment(&config)?;
        for stale in protocol::transport::clean_stale_runs(names) {
            tracing::info!(run_id = %stale, "removed the shared memory a crashed earlier run left behind");
        }
        let cap = Capacity { actors };
        let services =
            create_after_stale_run(&node, names, || RunServices::create(&node, names, cap))?;
        let up = UpReceiver::open(&services)?;
        let down = DownSender::open(&services, SliceLen::Exact(weights_len))?;
        Ok(Self {
            config,
            up,
            down,
            _services: services,
            node,
        })
    }

    /// Publish a weights message; `fill` writes the payload (`len` floats) in place.
    pub fn publish_weights(
        &self,
        header: WeightsHeader,
        len: usize,
        fill: impl FnOnce(&mut [f32]) -> Result<(), ProtocolError>,
    ) -> Result<(), TransportError> {
        let mut sample = self
            .down
            .weights
            .loan_slice(len)
            .map_err(|e| TransportError::new("weights loan", e))?;
        *sample.user_header_mut() = header;
        fill(sample.payload_mut()).map_err(|e| TransportError::new("weights payload", e))?;
        sample
            .send()
            .map_err(|e| TransportError::new("weights send", e))?;
        self.down
            .notifier
            .notify_with_custom_event_id(event_id(EventKind::WeightsReady))
            .map_err(|e| TransportError::new("weights notify", e))?;
        Ok(())
    }

    /// Hand actor `message.actor_id` its episode snapshot (before the weights that admit it).
    pub fn publish_restore(&self, message: &RestoreMessage) -> Result<(), TransportError> {
        let bytes = message
            .encode()
            .map_err(|e| TransportError::new("restore message", e))?;
        let publisher = self
            .down
            .restore
            .get(message.actor_id as usize)
            .ok_or_else(|| TransportError::new("restore publisher", "no such actor id"))?;
        let mut sample = publisher
            .loan_slice(bytes.len())
            .map_err(|e| TransportError::new("restore loan", e))?;
        sample.payload_mut().copy_from_slice(&bytes);
        sample
            .send()
            .map_err(|e| TransportError::new("restore send", e))?;
        Ok(())
    }

    /// Block until an actor notifies or `timeout` passes; drains every pending notification.
    pub fn wait(&self, timeout: Duration) -> Result<Wakeup, TransportError> {
        let mut wakeup = Wakeup::default();
        let mut record =
            |activation: EventActivation| match EventKind::from_id(activation.id.as_value()) {
                Some(EventKind::RolloutReady) => wakeup.rollouts = true,
                Some(EventKind::Control) => wakeup.control = true,
                _ => {}
            };
        self.up
            .listener
            .timed_wait(&mut record, timeout)
            .map_err(|e| TransportError::new("to-learner wait", e))?;
        self.up
            .listener
            .try_wait(&mut record)
            .map_err(|e| TransportError::new("to-learner drain", e))?;
        Ok(wakeup)
    }

    /// Hand every pending rollout to `on_batch`; the sample is released when it returns.
    pub fn receive_rollouts(
        &self,
        mut on_batch: impl FnMut(&RolloutHeader, &[f32]),
    ) -> Result<usize, TransportError> {
        let mut count = 0;
        loop {
            match self.up.rollouts.receive() {
                Ok(Some(sample)) => {
                    on_batch(sample.user_header(), sample.payload());
                    count += 1;
                }
                Ok(None) => return Ok(count),
                Err(e) => return passing_failure("rollout receive", e).map(|()| count),
            }
        }
    }

    /// Every pending control message, decoded (or the reason it could not be).
    pub fn receive_control(
        &self,
    ) -> Result<Vec<Result<ActorMessage, ProtocolError>>, TransportError> {
        let mut messages = Vec::new();
        loop {
            match self.up.control.receive() {
                Ok(Some(sample)) => messages.push(ActorMessage::decode(sample.payload())),
                Ok(None) => return Ok(messages),
                Err(e) => return passing_failure("control receive", e).map(|()| messages),
            }
        }
    }

    /// Remove the ports and files of dead actor processes (call after reaping them), so a
    /// replacement can take their place.
    pub fn cleanup_dead_nodes(&self) {
        self.node.try_cleanup_dead_nodes();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The longest run id the config accepts creates every service of a run, also in the
    /// longest domain a remote actor makes (`r` and a 7-digit pid): a longer id failed in
    /// iceoryx2 after validation had passed it.
    #[test]
    fn the_longest_run_id_creates_its_services() {
        quiet_iceoryx_logs();
        let id = format!(
            "{}{}",
            std::process::id(),
            "x".repeat(protocol::services::MAX_RUN_ID_LEN)
        );
        let id = &id[..protocol::services::MAX_RUN_ID_LEN];
        let names = RunNames::new(id).unwrap();
        let remote = names.clone().in_domain("r4194304").unwrap();
        for names in [names, remote] {
            let ports = LearnerPorts::create(&names, 2, 1024);
            assert!(ports.is_ok(), "{}: {:?}", names.file_prefix(), ports.err());
            drop(ports);
            remove_run_files_if_unused(&names);
        }
    }
}
