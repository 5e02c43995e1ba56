//! Which authentic frames are fresh: the rules that make a frame good once.
//!
//! Every bridge process draws a random session at its start and numbers what it sends 1, 2, …
//! ([`Address`]). Nobody without the run's key can make a frame, but anybody who saw one (a
//! keyless peer receives the learner's broadcasts; a relay on the path sees everything) can send
//! it again, hold it back, or send it to a process that came later. So:
//!
//! - The learner's bridge ([`LearnerSessions`]) hands on an actor's frame only when it is
//!   addressed to the learner's own session and numbered above every frame it saw from that actor
//!   session. A frame addressed to nobody (its actor has not been welcomed yet) is answered with
//!   a welcome and nothing else: admission needs a hello sent after the welcome, which a recording
//!   cannot hold. A frame addressed to another learner session (one that has ended: the run's
//!   learner restarted) is discarded, and its sender welcomed, in case it is live and has not yet
//!   heard of this learner.
//! - An actor's bridge ([`ActorSessions`]) takes its learner's session from a welcome addressed to
//!   its own session, never goes back to a learner session it has left for another, and accepts a
//!   frame only from the learner session it took, addressed to it or to anyone, numbered above the
//!   last it saw from that session.
//!
//! A frame held back and sent after a later one is refused like a copy: numbers only go up.

use crate::frame::{Address, Frame, Kind};
use std::collections::{HashMap, HashSet};
use thiserror::Error;

/// A fresh session: 128 random bits from the operating system, never [`Address::ANYONE`].
pub fn fresh_session() -> std::io::Result<u128> {
    use std::io::Read;
    let mut bytes = [0u8; 16];
    loop {
        std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
        let session = u128::from_le_bytes(bytes);
        if session != Address::ANYONE {
            return Ok(session);
        }
    }
}

/// Why an authentic frame is not fresh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum Stale {
    #[error("replayed or out of order: number {seq}, after {last} from the same session")]
    Replayed { seq: u64, last: u64 },
    #[error("addressed to a learner process that has ended")]
    ToEndedLearner,
    #[error("from a learner process this actor has left for a later one")]
    FromEndedLearner,
    #[error("from a learner process that has not welcomed this actor")]
    NotWelcomed,
    #[error("addressed to another actor process")]
    ToAnotherActor,
}

/// The highest number seen from each sender session.
#[derive(Debug, Default)]
struct Numbers(HashMap<u128, u64>);

impl Numbers {
    /// Records `address`'s number when it is above the last from its sender.
    fn advance(&mut self, address: &Address) -> Result<(), Stale> {
        let last = self.0.entry(address.from).or_insert(0);
        if address.seq <= *last {
            return Err(Stale::Replayed {
                seq: address.seq,
                last: *last,
            });
        }
        *last = address.seq;
        Ok(())
    }
}

/// What the learner's bridge does with an actor's authentic frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpVerdict {
    /// Fresh: hand it on.
    Fresh,
    /// Addressed to nobody, as an actor's frames are before it is welcomed: welcome the
    /// sender; nothing else (it sends what matters again, addressed).
    Unwelcomed,
    /// Discard it and count it; welcome its sender when `welcome`.
    Stale { why: Stale, welcome: bool },
}

/// The learner bridge's side of the rules (see the module docs).
#[derive(Debug)]
pub struct LearnerSessions {
    own: u128,
    numbers: Numbers,
}

impl LearnerSessions {
    pub fn new(own: u128) -> Self {
        Self {
            own,
            numbers: Numbers::default(),
        }
    }

    /// The learner's session: what actors address their frames to.
    pub fn own(&self) -> u128 {
        self.own
    }

    pub fn judge(&mut self, frame: &Frame) -> UpVerdict {
        let address = frame.address;
        if let Err(why) = self.numbers.advance(&address) {
            return UpVerdict::Stale {
                why,
                welcome: false,
            };
        }
        match address.to {
            to if to == self.own => UpVerdict::Fresh,
            Address::ANYONE => UpVerdict::Unwelcomed,
            _ => UpVerdict::Stale {
                why: Stale::ToEndedLearner,
                welcome: true,
            },
        }
    }
}

/// What an actor's bridge does with the learner's authentic frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DownVerdict {
    /// Fresh: hand it on.
    Fresh,
    /// A welcome: address what is sent from now on to this learner session.
    Welcomed(u128),
}

/// An actor bridge's side of the rules (see the module docs).
#[derive(Debug)]
pub struct ActorSessions {
    own: u128,
    /// The learner session frames are addressed to; none while the learner is unreachable.
    learner: Option<u128>,
    /// The learner session last taken, reachable or not.
    last_taken: Option<u128>,
    left: HashSet<u128>,
    numbers: Numbers,
}

impl ActorSessions {
    pub fn new(own: u128) -> Self {
        Self {
            own,
            learner: None,
            last_taken: None,
            left: HashSet::new(),
            numbers: Numbers::default(),
        }
    }

    /// The actor bridge's session: what it sends from, and what a welcome must be addressed to.
    pub fn own(&self) -> u128 {
        self.own
    }

    /// The learner session to address frames to, if one welcomed this bridge and is reachable.
    pub fn learner(&self) -> Option<u128> {
        self.learner
    }

    /// The learner is unreachable: send nothing addressed until a welcome (from it again, or
    /// from the learner process that follows it).
    pub fn learner_unreachable(&mut self) {
        self.learner = None;
    }

    pub fn judge(&mut self, frame: &Frame) -> Result<DownVerdict, Stale> {
        let address = frame.address;
        if self.left.contains(&address.from) {
            return Err(Stale::FromEndedLearner);
        }
        if frame.kind == Kind::Welcome {
            if address.to != self.own {
                return Err(Stale::ToAnotherActor);
            }
            self.numbers.advance(&address)?;
            if let Some(previous) = self.last_taken.filter(|&l| l != address.from) {
                self.left.insert(previous);
            }
            self.last_taken = Some(address.from);
            self.learner = Some(address.from);
            return Ok(DownVerdict::Welcomed(address.from));
        }
        if self.learner != Some(address.from) {
            return Err(Stale::NotWelcomed);
        }
        if address.to != self.own && address.to != Address::ANYONE {
            return Err(Stale::ToAnotherActor);
        }
        self.numbers.advance(&address)?;
        Ok(DownVerdict::Fresh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LEARNER: u128 = 0x1111;
    const RESTARTED: u128 = 0x2222;
    const ACTOR: u128 = 0xaaaa;
    const OTHER_ACTOR: u128 = 0xbbbb;

    fn frame(kind: Kind, from: u128, to: u128, seq: u64) -> Frame<'static> {
        Frame {
            kind,
            actor_id: 1,
            address: Address { from, to, seq },
            body: &[],
        }
    }

    fn stale(why: Stale) -> UpVerdict {
        UpVerdict::Stale {
            why,
            welcome: false,
        }
    }

    /// An actor's frames at the learner: one addressed to nobody only earns a welcome;
    /// addressed ones are fresh once, in order; copies and late ones are stale; a frame for an
    /// earlier learner process is stale and earns a welcome.
    #[test]
    fn the_learner_hands_on_each_addressed_frame_once() {
        use Kind::{Control, Rollout};
        let mut learner = LearnerSessions::new(LEARNER);
        let mut judge = |kind, to, seq| learner.judge(&frame(kind, ACTOR, to, seq));
        assert_eq!(judge(Control, Address::ANYONE, 1), UpVerdict::Unwelcomed);
        assert_eq!(
            judge(Control, Address::ANYONE, 1),
            stale(Stale::Replayed { seq: 1, last: 1 })
        );
        assert_eq!(judge(Control, LEARNER, 2), UpVerdict::Fresh);
        assert_eq!(judge(Rollout, LEARNER, 4), UpVerdict::Fresh);
        assert_eq!(
            judge(Rollout, LEARNER, 3),
            stale(Stale::Replayed { seq: 3, last: 4 }),
            "held back past a later frame"
        );
        assert_eq!(
            judge(Rollout, LEARNER, 4),
            stale(Stale::Replayed { seq: 4, last: 4 })
        );
        assert_eq!(judge(Rollout, Address::ANYONE, 5), UpVerdict::Unwelcomed);
        assert_eq!(
            judge(Control, RESTARTED, 6),
            UpVerdict::Stale {
                why: Stale::ToEndedLearner,
                welcome: true
            }
        );
        // Each sender session has its own numbers.
        assert_eq!(
            learner.judge(&frame(Control, OTHER_ACTOR, LEARNER, 1)),
            UpVerdict::Fresh
        );
    }

    /// A restarted learner knows no numbers, but nothing recorded under its predecessor is
    /// addressed to it.
    #[test]
    fn a_restarted_learner_refuses_what_was_sent_to_its_predecessor() {
        let mut restarted = LearnerSessions::new(RESTARTED);
        for seq in [1, 2, 50] {
            assert!(matches!(
                restarted.judge(&frame(Kind::Rollout, ACTOR, LEARNER, seq)),
                UpVerdict::Stale {
                    why: Stale::ToEndedLearner,
                    ..
                }
            ));
        }
        assert_eq!(
            restarted.judge(&frame(Kind::Rollout, ACTOR, RESTARTED, 51)),
            UpVerdict::Fresh
        );
    }

    /// The learner's frames at an actor: nothing before a welcome to this actor's own session;
    /// then frames to it or to anyone, once each, in order; a welcome of a later learner moves
    /// it on for good, and the earlier learner's frames, welcomes included, stay refused.
    #[test]
    fn an_actor_follows_the_learner_that_welcomed_it_and_never_goes_back() {
        use Kind::{Restore, Weights, Welcome};
        let mut actor = ActorSessions::new(ACTOR);
        let mut judge = |kind, from, to, seq| actor.judge(&frame(kind, from, to, seq));
        assert_eq!(
            judge(Weights, LEARNER, Address::ANYONE, 1),
            Err(Stale::NotWelcomed)
        );
        assert_eq!(
            judge(Welcome, LEARNER, OTHER_ACTOR, 2),
            Err(Stale::ToAnotherActor)
        );
        assert_eq!(
            judge(Welcome, LEARNER, ACTOR, 3),
            Ok(DownVerdict::Welcomed(LEARNER))
        );
        assert_eq!(
            judge(Welcome, LEARNER, ACTOR, 3),
            Err(Stale::Replayed { seq: 3, last: 3 })
        );
        assert_eq!(
            judge(Weights, LEARNER, Address::ANYONE, 5),
            Ok(DownVerdict::Fresh)
        );
        assert_eq!(
            judge(Weights, LEARNER, Address::ANYONE, 4),
            Err(Stale::Replayed { seq: 4, last: 5 })
        );
        assert_eq!(
            judge(Restore, LEARNER, OTHER_ACTOR, 6),
            Err(Stale::ToAnotherActor)
        );
        assert_eq!(judge(Restore, LEARNER, ACTOR, 7), Ok(DownVerdict::Fresh));
        assert_eq!(
            judge(Welcome, RESTARTED, ACTOR, 1),
            Ok(DownVerdict::Welcomed(RESTARTED))
        );
        assert_eq!(
            judge(Weights, LEARNER, Address::ANYONE, 8),
            Err(Stale::FromEndedLearner)
        );
        assert_eq!(
            judge(Welcome, LEARNER, ACTOR, 9),
            Err(Stale::FromEndedLearner),
            "a welcome of the earlier learner, held back"
        );
        assert_eq!(
            judge(Weights, RESTARTED, Address::ANYONE, 2),
            Ok(DownVerdict::Fresh)
        );
    }

    /// While the learner is unreachable nothing is addressed; the same learner's next welcome
    /// (a link that came back) is taken again, and the learner is not counted as left.
    #[test]
    fn an_unreachable_learner_is_taken_again_by_its_next_welcome() {
        let mut actor = ActorSessions::new(ACTOR);
        actor
            .judge(&frame(Kind::Welcome, LEARNER, ACTOR, 1))
            .unwrap();
        actor.learner_unreachable();
        assert_eq!(actor.learner(), None);
        assert_eq!(
            actor.judge(&frame(Kind::Weights, LEARNER, Address::ANYONE, 2)),
            Err(Stale::NotWelcomed)
        );
        assert_eq!(
            actor.judge(&frame(Kind::Welcome, LEARNER, ACTOR, 3)),
            Ok(DownVerdict::Welcomed(LEARNER))
        );
        assert_eq!(actor.learner(), Some(LEARNER));
    }

    #[test]
    fn sessions_are_fresh_and_never_anyone() {
        let (a, b) = (fresh_session().unwrap(), fresh_session().unwrap());
        assert_ne!(a, b);
        assert_ne!(a, Address::ANYONE);
    }
}
