//! An on-path relay for the tests: two zenoh sessions, one the actors connect to and one
//! connected to the learner, that carry the run's frames and liveliness tokens across, record
//! every frame, and can send any of them again or declare tokens of their own. It holds no key:
//! what it sends is only what it saw.

use std::collections::{HashMap, HashSet};
use std::sync::{mpsc, Arc, Mutex};
use zenoh::sample::SampleKind;
use zenoh::Wait;

#[derive(Default)]
struct Recorded {
    /// Every distinct frame, in the order first seen: (key expression, bytes).
    frames: Vec<(String, Vec<u8>)>,
    seen: HashSet<Vec<u8>>,
    /// The liveliness tokens carried, in the order first seen.
    tokens: Vec<String>,
}

/// Which session something came in on.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum Side {
    Actors,
    Learner,
}

enum Event {
    Frame(Side, String, Vec<u8>),
    Token(Side, String, bool),
    Stop,
}

pub struct Relay {
    /// Where actors connect to reach the learner through it.
    pub endpoint: String,
    recorded: Arc<Mutex<Recorded>>,
    events: mpsc::Sender<Event>,
    thread: Option<std::thread::JoinHandle<()>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    to_actors: zenoh::Session,
    to_learner: zenoh::Session,
}

impl Relay {
    /// A relay to the learner listening on `learner_endpoint`.
    pub fn start(learner_endpoint: &str) -> Self {
        let endpoint = format!("tcp/127.0.0.1:{}", e2e::free_tcp_port());
        let open = |listen: &[String], connect: &[String]| {
            zenoh::open(remote::keys::session_config(listen, connect).unwrap())
                .wait()
                .unwrap()
        };
        let to_actors = open(std::slice::from_ref(&endpoint), &[]);
        let to_learner = open(&[], &[learner_endpoint.to_owned()]);
        let (events, inbox) = mpsc::channel();
        let mut subscribers = Vec::new();
        for (side, session, frames) in [
            (Side::Actors, &to_actors, "ppo/*/up/**"),
            (Side::Learner, &to_learner, "ppo/*/down/**"),
        ] {
            let tx = events.clone();
            subscribers.push(
                session
                    .declare_subscriber(frames)
                    .callback(move |sample| {
                        let key = sample.key_expr().as_str().to_owned();
                        let bytes = sample.payload().to_bytes().into_owned();
                        let _ = tx.send(Event::Frame(side, key, bytes));
                    })
                    .wait()
                    .unwrap(),
            );
            let tx = events.clone();
            subscribers.push(
                session
                    .liveliness()
                    .declare_subscriber("ppo/**")
                    .history(true)
                    .callback(move |sample| {
                        let key = sample.key_expr().as_str().to_owned();
                        let alive = sample.kind() == SampleKind::Put;
                        let _ = tx.send(Event::Token(side, key, alive));
                    })
                    .wait()
                    .unwrap(),
            );
        }
        let recorded = Arc::new(Mutex::new(Recorded::default()));
        let thread = {
            let (recorded, to_actors, to_learner) =
                (recorded.clone(), to_actors.clone(), to_learner.clone());
            std::thread::spawn(move || carry(inbox, &recorded, &to_actors, &to_learner))
        };
        Self {
            endpoint,
            recorded,
            events,
            thread: Some(thread),
            _subscribers: subscribers,
            to_actors,
            to_learner,
        }
    }

    /// The frames recorded so far whose key expression contains `part`, in order.
    pub fn frames(&self, part: &str) -> Vec<(String, Vec<u8>)> {
        let recorded = self.recorded.lock().unwrap();
        recorded
            .frames
            .iter()
            .filter(|(key, _)| key.contains(part))
            .cloned()
            .collect()
    }

    /// The liveliness tokens carried so far whose key contains `part`, in order.
    pub fn tokens(&self, part: &str) -> Vec<String> {
        let recorded = self.recorded.lock().unwrap();
        recorded
            .tokens
            .iter()
            .filter(|key| key.contains(part))
            .cloned()
            .collect()
    }

    /// Sends `frames` again, in order, each on to where it was going.
    pub fn replay(&self, frames: &[(String, Vec<u8>)]) {
        for (key, bytes) in frames {
            let onward = if key.contains("/up/") {
                &self.to_learner
            } else {
                &self.to_actors
            };
            put(onward, key, bytes.clone());
        }
    }

    /// Declares a liveliness token of `key` to the learner, as a forger would; undeclared when
    /// dropped.
    pub fn forge_token(&self, key: &str) -> zenoh::liveliness::LivelinessToken {
        self.to_learner
            .liveliness()
            .declare_token(key.to_owned())
            .wait()
            .unwrap()
    }
}

fn put(session: &zenoh::Session, key: &str, bytes: Vec<u8>) {
    session
        .put(key, bytes)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .unwrap();
}

/// The relay's thread: each frame recorded and sent on, each token mirrored on the other side.
fn carry(
    inbox: mpsc::Receiver<Event>,
    recorded: &Mutex<Recorded>,
    to_actors: &zenoh::Session,
    to_learner: &zenoh::Session,
) {
    let mut mirrored: HashMap<(Side, String), zenoh::liveliness::LivelinessToken> = HashMap::new();
    while let Ok(event) = inbox.recv() {
        match event {
            Event::Stop => break,
            Event::Frame(side, key, bytes) => {
                {
                    let mut recorded = recorded.lock().unwrap();
                    if recorded.seen.insert(bytes.clone()) {
                        recorded.frames.push((key.clone(), bytes.clone()));
                    }
                }
                let onward = if side == Side::Actors {
                    to_learner
                } else {
                    to_actors
                };
                put(onward, &key, bytes);
            }
            Event::Token(side, key, alive) => {
                let onward = if side == Side::Actors {
                    to_learner
                } else {
                    to_actors
                };
                if !alive {
                    mirrored.remove(&(side, key));
                    continue;
                }
                // Its own mirrored tokens come back on the other side's subscriber: not again.
                let other = if side == Side::Actors {
                    Side::Learner
                } else {
                    Side::Actors
                };
                if mirrored.contains_key(&(other, key.clone())) {
                    continue;
                }
                {
                    let mut recorded = recorded.lock().unwrap();
                    if !recorded.tokens.contains(&key) {
                        recorded.tokens.push(key.clone());
                    }
                }
                let token = onward
                    .liveliness()
                    .declare_token(key.clone())
                    .wait()
                    .unwrap();
                mirrored.insert((side, key), token);
            }
        }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        let _ = self.events.send(Event::Stop);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        let _ = self.to_actors.close().wait();
        let _ = self.to_learner.close().wait();
    }
}
