//! How often an actor id may be replaced: a rate, not a lifetime count. At most `burst`
//! restarts of one id within any `window` (systemd's StartLimitBurst within StartLimitIntervalSec),
//! so a week-long run survives an occasionally failing host while a crash loop still ends the
//! run; and each replacement waits a backoff that doubles with every restart of the id inside the
//! window (capped at [`MAX_BACKOFF`]), so a loop does not spend the burst in a second.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The longest a replacement waits, however many restarts came before it in the window.
pub const MAX_BACKOFF: Duration = Duration::from_secs(60);

/// The restart rule of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartPolicy {
    /// Restarts of one actor id allowed within `window`.
    pub burst: u32,
    pub window: Duration,
    /// The wait before the first replacement within the window; doubled for each further one.
    pub backoff: Duration,
}

/// A restart the policy allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Admitted {
    /// Restarts of the id within the window, this one included.
    pub in_window: u32,
    /// How long to wait before starting the replacement.
    pub delay: Duration,
}

/// A restart the policy refuses: the id already restarted `in_window` times within the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refused {
    pub in_window: u32,
}

/// When each actor id restarted, as far back as the window reaches.
#[derive(Debug, Clone, Default)]
pub struct RestartLog {
    times: Vec<VecDeque<Instant>>,
}

impl RestartLog {
    pub fn new(actors: usize) -> Self {
        Self {
            times: vec![VecDeque::new(); actors],
        }
    }

    /// Records a restart of `id` at `now` if `policy` allows one, with the wait before it.
    pub fn admit(
        &mut self,
        policy: &RestartPolicy,
        id: u32,
        now: Instant,
    ) -> Result<Admitted, Refused> {
        let log = &mut self.times[id as usize];
        while log
            .front()
            .is_some_and(|&t| now.saturating_duration_since(t) >= policy.window)
        {
            log.pop_front();
        }
        let before = log.len() as u32;
        if before >= policy.burst {
            return Err(Refused { in_window: before });
        }
        log.push_back(now);
        let doublings = before.min(31);
        let delay = policy
            .backoff
            .checked_mul(1u32 << doublings)
            .map_or(MAX_BACKOFF, |d| d.min(MAX_BACKOFF));
        Ok(Admitted {
            in_window: before + 1,
            delay,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POLICY: RestartPolicy = RestartPolicy {
        burst: 3,
        window: Duration::from_secs(100),
        backoff: Duration::from_millis(500),
    };

    /// Within one window the fourth restart of an id is refused, after waits of 0.5, 1 and 2 s;
    /// another id has its own count.
    #[test]
    fn the_burst_is_counted_within_the_window() {
        let start = Instant::now();
        let mut log = RestartLog::new(2);
        let at = |s: u64| start + Duration::from_secs(s);
        let delays: Vec<Duration> = [0, 10, 20]
            .map(|s| log.admit(&POLICY, 0, at(s)).unwrap().delay)
            .into();
        assert_eq!(delays, [500, 1000, 2000].map(Duration::from_millis));
        assert_eq!(log.admit(&POLICY, 0, at(30)), Err(Refused { in_window: 3 }));
        assert_eq!(
            log.admit(&POLICY, 1, at(30)),
            Ok(Admitted {
                in_window: 1,
                delay: Duration::from_millis(500)
            })
        );
    }

    /// Restarts older than the window no longer count: a restart every 60 s goes on forever
    /// under a burst of 3 per 100 s, its wait back to the shortest as the window empties.
    #[test]
    fn restarts_spread_out_never_spend_the_burst() {
        let start = Instant::now();
        let mut log = RestartLog::new(1);
        for k in 0..50u64 {
            let admitted = log
                .admit(&POLICY, 0, start + Duration::from_secs(60 * k))
                .unwrap_or_else(|e| panic!("restart {k} refused: {e:?}"));
            assert!(admitted.in_window <= 2, "{admitted:?}");
        }
        // A refused restart is not recorded: once the window has moved on, one is allowed.
        let mut log = RestartLog::new(1);
        for s in [0, 1, 2] {
            log.admit(&POLICY, 0, start + Duration::from_secs(s))
                .unwrap();
        }
        assert!(log
            .admit(&POLICY, 0, start + Duration::from_secs(99))
            .is_err());
        let later = log
            .admit(&POLICY, 0, start + Duration::from_secs(100))
            .unwrap();
        assert_eq!(
            later.in_window, 3,
            "the restart at 0 s left the window at 100 s"
        );
    }

    /// The wait doubles and stops at the cap, without overflow for any count.
    #[test]
    fn the_backoff_is_capped() {
        let policy = RestartPolicy {
            burst: u32::MAX,
            window: Duration::from_secs(1_000_000),
            backoff: Duration::from_secs(1),
        };
        let start = Instant::now();
        let mut log = RestartLog::new(1);
        let delays: Vec<u64> = (0..40)
            .map(|k| {
                log.admit(&policy, 0, start + Duration::from_millis(k))
                    .unwrap()
                    .delay
                    .as_secs()
            })
            .collect();
        assert_eq!(&delays[..8], [1, 2, 4, 8, 16, 32, 60, 60]);
        assert!(delays.iter().all(|&d| d <= 60));
        let none = RestartPolicy {
            backoff: Duration::ZERO,
            ..policy
        };
        assert_eq!(log.admit(&none, 0, start).unwrap().delay, Duration::ZERO);
    }
}
