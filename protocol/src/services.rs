//! Names of every iceoryx2 resource of a run, derived from the run id, so two runs on one host
//! never see each other's data. Nothing else spells a service name.

use crate::ProtocolError;

/// Event ids; one enum so both sides agree on their meaning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum EventKind {
    /// An actor published a rollout batch.
    RolloutReady = 1,
    /// An actor published a control message.
    Control = 2,
    /// The learner published weights (or a stop command).
    WeightsReady = 3,
}

impl EventKind {
    /// The kind of an iceoryx2 event id, if it is one.
    pub fn from_id(id: usize) -> Option<Self> {
        [Self::RolloutReady, Self::Control, Self::WeightsReady]
            .into_iter()
            .find(|k| *k as usize == id)
    }
}

/// Longest run id accepted. It is part of every shared-memory file name, between `iox2_ppo_`
/// and a remote actor's domain (`.r` and a pid of up to 7 digits), and iceoryx2 refuses names
/// beyond its limits with a bare `ResourceCreationFailed`: measured, 46 characters is the most a
/// run on one host can use, 37 in a remote actor's domain (test
/// `the_longest_run_id_creates_its_services`). The generated ids have at most 35.
pub const MAX_RUN_ID_LEN: usize = 37;

/// What every file name of one of our runs begins with, before the run's own part.
const FILE_PREFIX: &str = "iox2_ppo_";

/// Every name of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunNames {
    run_id: String,
    /// A private iceoryx2 domain of the run (a remote actor's host-local services).
    domain: Option<String>,
}

/// FNV-1a of the run id: a compact tag for headers.
pub fn run_tag(run_id: &str) -> u64 {
    run_id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |hash, byte| {
        (hash ^ byte as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl RunNames {
    /// Accepts ids of 1..=64 characters from `[A-Za-z0-9_-]`, so they are safe in file names.
    pub fn new(run_id: &str) -> Result<Self, ProtocolError> {
        let valid_chars = run_id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if run_id.is_empty() || run_id.len() > MAX_RUN_ID_LEN || !valid_chars {
            return Err(ProtocolError::Invalid {
                field: "run_id",
                detail: format!(
                    "{run_id:?} must be 1 to {MAX_RUN_ID_LEN} characters of letters, digits, '-' or '_'"
                ),
            });
        }
        Ok(Self {
            run_id: run_id.to_owned(),
            domain: None,
        })
    }

    /// The same run in a private iceoryx2 domain: its own files (another prefix), with the
    /// run's id, tag and service names. A remote actor's bridge plays the learner there, so
    /// the actor never touches a shared memory file of the learner's host. `domain` is 1 to 32
    /// letters and digits.
    pub fn in_domain(mut self, domain: &str) -> Result<Self, ProtocolError> {
        if domain.is_empty()
            || domain.len() > 32
            || !domain.chars().all(|c| c.is_ascii_alphanumeric())
        {
            return Err(ProtocolError::Invalid {
                field: "domain",
                detail: format!("{domain:?} must be 1 to 32 letters or digits"),
            });
        }
        self.domain = Some(domain.to_owned());
        Ok(self)
    }

    /// The run id, as given.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The run id, with `.domain` for a domain's names: how logs name whose files they mean.
    pub fn key(&self) -> String {
        match &self.domain {
            None => self.run_id.clone(),
            Some(domain) => format!("{}.{domain}", self.run_id),
        }
    }

    /// [`run_tag`] of the run id, which every header carries.
    pub fn tag(&self) -> u64 {
        run_tag(&self.run_id)
    }

    /// Prefix of every shared-memory and lock file iceoryx2 creates for this run, so leftovers
    /// of one run can be found (and cleaned) without touching another's:
    /// `iox2_ppo_<run id>.<domain>_`, the domain empty on the run's own host. '.' is in no run
    /// id and '_' in no domain, so no run's prefix starts another's: `x`'s files are never
    /// taken for `x_y`'s or a domain's, and [`RunNames::of_file`] reads the run back exactly.
    pub fn file_prefix(&self) -> String {
        format!(
            "{FILE_PREFIX}{}.{}_",
            self.run_id,
            self.domain.as_deref().unwrap_or("")
        )
    }

    /// The run (in its domain, if any) whose [`file_prefix`](Self::file_prefix) begins
    /// `file_name`; `None` for a file of none of our runs.
    pub fn of_file(file_name: &str) -> Option<Self> {
        let rest = file_name.strip_prefix(FILE_PREFIX)?;
        let (run_id, after_run) = rest.split_once('.')?;
        let (domain, _) = after_run.split_once('_')?;
        let run = Self::new(run_id).ok()?;
        match domain {
            "" => Some(run),
            domain => run.in_domain(domain).ok(),
        }
    }

    fn service(&self, what: &str) -> String {
        format!("ppo/{}/{what}", self.run_id)
    }

    /// Pub-sub, actors → learner: rollout batches.
    pub fn rollouts(&self) -> String {
        self.service("rollouts")
    }

    /// Pub-sub, learner → actors: weights and commands.
    pub fn weights(&self) -> String {
        self.service("weights")
    }

    /// Pub-sub, actors → learner: bincode control messages.
    pub fn control(&self) -> String {
        self.service("control")
    }

    /// Pub-sub, learner → one actor: the episode snapshot a resumed run hands to `actor_id`.
    pub fn restore(&self, actor_id: u32) -> String {
        self.service(&format!("restore-{actor_id}"))
    }

    /// Event, actors → learner.
    pub fn to_learner(&self) -> String {
        self.service("to-learner")
    }

    /// Event, learner → actors.
    pub fn to_actors(&self) -> String {
        self.service("to-actors")
    }

    /// iceoryx2 node name of an actor.
    pub fn actor_node(&self, actor_id: u32) -> String {
        format!("ppo-actor-{actor_id}")
    }

    /// iceoryx2 node name of the learner: how an actor finds it alive.
    pub fn learner_node(&self) -> String {
        "ppo-learner".to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Invariant: two run ids give disjoint service names, prefixes and tags.
    #[test]
    fn runs_are_namespaced() {
        let a = RunNames::new("run-a").unwrap();
        let b = RunNames::new("run-b").unwrap();
        for (x, y) in [
            (a.rollouts(), b.rollouts()),
            (a.weights(), b.weights()),
            (a.control(), b.control()),
            (a.to_learner(), b.to_learner()),
            (a.to_actors(), b.to_actors()),
            (a.restore(0), b.restore(0)),
            (a.file_prefix(), b.file_prefix()),
        ] {
            assert_ne!(x, y);
            assert!(x.contains("run-a"));
        }
        assert_ne!(a.tag(), b.tag());
    }

    /// Invariant: a domain changes the files only: same services and tag, a prefix that is
    /// not an extension of the run's own (so the run's cleanup never matches its files).
    #[test]
    fn domains_change_only_the_files() {
        let run = RunNames::new("run-a").unwrap();
        let remote = run.clone().in_domain("r42").unwrap();
        assert_eq!(
            (remote.rollouts(), remote.weights(), remote.tag()),
            (run.rollouts(), run.weights(), run.tag())
        );
        assert!(!remote.file_prefix().starts_with(&run.file_prefix()));
        assert!(run.clone().in_domain("a/b").is_err());
        assert!(run.in_domain("").is_err());
    }

    /// Invariant: no run's file prefix begins another run's or a domain's file names, for the
    /// ids that extend each other (`x` and `x_y`, `x-y`, `x_`, `x__y`), and every run is read
    /// back exactly from its files' names.
    #[test]
    fn prefixes_never_match_another_runs_files() {
        let ids = ["x", "x_y", "x-y", "x_", "x__y", "x_y_z", "y"];
        let mut runs: Vec<RunNames> = ids.iter().map(|id| RunNames::new(id).unwrap()).collect();
        for id in ids {
            for domain in ["r1", "r12", "y"] {
                runs.push(RunNames::new(id).unwrap().in_domain(domain).unwrap());
            }
        }
        let file_of = |run: &RunNames| {
            format!(
                "{}9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
                run.file_prefix()
            )
        };
        for a in &runs {
            for b in &runs {
                assert_eq!(
                    file_of(b).starts_with(&a.file_prefix()),
                    a == b,
                    "{} against a file of {}",
                    a.file_prefix(),
                    b.file_prefix()
                );
            }
            assert_eq!(RunNames::of_file(&file_of(a)).as_ref(), Some(a));
            assert_eq!(
                RunNames::of_file(&format!("{}node.details", a.file_prefix())).as_ref(),
                Some(a)
            );
        }
        assert!(
            RunNames::new("x.y").is_err(),
            "'.' separates the run id in file names"
        );
        for other in [
            "iox2_other_thing",
            "iox2_ppo_nodot_here",
            "iox2_ppo_bad.dom-ain_x",
            "iox2_ppo_a/b._x",
        ] {
            assert_eq!(RunNames::of_file(other), None, "{other}");
        }
    }

    /// Invariant: ids unsafe in file names, empty or too long are refused with the field named.
    #[test]
    fn bad_run_ids_are_refused() {
        for bad in ["", "a/b", "a b", "..", &"x".repeat(MAX_RUN_ID_LEN + 1)] {
            let err = RunNames::new(bad).unwrap_err();
            assert!(err.to_string().contains("run_id"), "{err}");
        }
    }
}
