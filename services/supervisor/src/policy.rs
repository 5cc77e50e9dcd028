//! Restart policies, OTP-style: which exits restart a service, how fast, and when the
//! supervisor gives up. Pure: times are milliseconds on the caller's clock.

use serde::Deserialize;
use std::collections::VecDeque;

/// Which exits restart a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Restart {
    /// Always (the deployment needs it running).
    Permanent,
    /// Only after an abnormal exit (non-zero status, a signal, a missed heartbeat).
    Transient,
    /// Never.
    Temporary,
}

/// `[supervisor.restart]` (and per-service overrides in `[supervisor.restart_overrides.<name>]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestartPolicy {
    /// permanent, transient or temporary.
    pub restart: Restart,
    /// At most this many restarts …
    pub intensity: u32,
    /// … within this period, ms; one more and the supervisor stops the deployment.
    pub period_ms: u64,
    /// Delay of the second restart in a row, ms (the first is immediate); doubles each time.
    pub backoff_initial_ms: u64,
    /// Cap of the delay, ms.
    pub backoff_max_ms: u64,
    /// A service up this long is stable again: its next restart is immediate, ms.
    pub stable_after_ms: u64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            restart: Restart::Permanent,
            intensity: 10,
            period_ms: 30_000,
            backoff_initial_ms: 50,
            backoff_max_ms: 2_000,
            stable_after_ms: 2_000,
        }
    }
}

impl RestartPolicy {
    /// Returns `(key, problem)` for the first bad value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.intensity > 10_000 {
            return Err((
                "intensity",
                format!("{} is more than 10000", self.intensity),
            ));
        }
        if !(1..=86_400_000).contains(&self.period_ms) {
            return Err((
                "period_ms",
                format!("{} is outside 1..=86400000", self.period_ms),
            ));
        }
        if self.backoff_initial_ms > self.backoff_max_ms {
            return Err((
                "backoff_initial_ms",
                format!(
                    "{} exceeds backoff_max_ms {}",
                    self.backoff_initial_ms, self.backoff_max_ms
                ),
            ));
        }
        if self.stable_after_ms > 86_400_000 {
            return Err((
                "stable_after_ms",
                format!("{} is more than a day", self.stable_after_ms),
            ));
        }
        if self.backoff_max_ms > 600_000 {
            return Err((
                "backoff_max_ms",
                format!("{} is more than 600000", self.backoff_max_ms),
            ));
        }
        Ok(())
    }
}

/// What to do about an exit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Decision {
    /// Start it again after this many ms.
    RestartAfter(u64),
    /// Leave it stopped (the policy does not restart this kind of exit).
    Leave,
    /// Too many restarts: stop the deployment, with this reason.
    GiveUp(String),
}

/// One service's restart history under a policy.
#[derive(Debug, Clone)]
pub struct RestartTracker {
    policy: RestartPolicy,
    restarts_ms: VecDeque<u64>,
    /// Restarts since the service last stayed up for a whole period.
    streak: u32,
    up_since_ms: Option<u64>,
}

impl RestartTracker {
    /// A service that has not restarted yet.
    pub fn new(policy: RestartPolicy) -> Self {
        RestartTracker {
            policy,
            restarts_ms: VecDeque::new(),
            streak: 0,
            up_since_ms: None,
        }
    }

    /// The policy.
    pub fn policy(&self) -> &RestartPolicy {
        &self.policy
    }

    /// Restarts within the current period.
    pub fn recent(&self) -> usize {
        self.restarts_ms.len()
    }

    /// The service reported ready at `now_ms`.
    pub fn ready(&mut self, now_ms: u64) {
        self.up_since_ms.get_or_insert(now_ms);
    }

    /// The service exited at `now_ms`; `abnormal` for a failure (not a clean exit 0).
    pub fn exited(&mut self, now_ms: u64, abnormal: bool) -> Decision {
        // A service that stayed up long enough is not crash-looping: a fresh back-off streak.
        if self
            .up_since_ms
            .is_some_and(|t| now_ms.saturating_sub(t) >= self.policy.stable_after_ms)
        {
            self.streak = 0;
        }
        self.up_since_ms = None;
        match self.policy.restart {
            Restart::Temporary => return Decision::Leave,
            Restart::Transient if !abnormal => return Decision::Leave,
            _ => {}
        }
        while self
            .restarts_ms
            .front()
            .is_some_and(|t| now_ms.saturating_sub(*t) >= self.policy.period_ms)
        {
            self.restarts_ms.pop_front();
        }
        if self.restarts_ms.len() as u32 >= self.policy.intensity {
            return Decision::GiveUp(format!(
                "restart intensity exceeded: {} restarts within {} ms (limit {})",
                self.restarts_ms.len() + 1,
                self.policy.period_ms,
                self.policy.intensity
            ));
        }
        self.restarts_ms.push_back(now_ms);
        let delay = match self.streak {
            0 => 0,
            n => self
                .policy
                .backoff_initial_ms
                .saturating_mul(1u64 << (n - 1).min(32))
                .min(self.policy.backoff_max_ms),
        };
        self.streak += 1;
        Decision::RestartAfter(delay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(restart: Restart) -> RestartPolicy {
        RestartPolicy {
            restart,
            intensity: 4,
            period_ms: 1_000,
            backoff_initial_ms: 10,
            backoff_max_ms: 35,
            stable_after_ms: 500,
        }
    }

    #[test]
    fn first_restart_is_immediate_then_backoff_doubles_up_to_the_cap() {
        let mut t = RestartTracker::new(policy(Restart::Permanent));
        let delays: Vec<Decision> = (0..4).map(|i| t.exited(i * 10, true)).collect();
        assert_eq!(
            delays,
            vec![
                Decision::RestartAfter(0),
                Decision::RestartAfter(10),
                Decision::RestartAfter(20),
                Decision::RestartAfter(35)
            ]
        );
    }

    #[test]
    fn one_restart_over_the_intensity_within_the_period_gives_up() {
        let mut t = RestartTracker::new(policy(Restart::Permanent));
        for i in 0..4 {
            assert!(matches!(t.exited(i * 100, true), Decision::RestartAfter(_)));
        }
        let d = t.exited(450, true);
        assert!(
            matches!(&d, Decision::GiveUp(r) if r.contains("5 restarts within 1000 ms")),
            "{d:?}"
        );
    }

    #[test]
    fn restarts_older_than_the_period_no_longer_count_and_a_stable_run_resets_the_backoff() {
        let mut t = RestartTracker::new(policy(Restart::Permanent));
        for i in 0..4 {
            t.exited(i * 100, true);
        }
        // 1.2 s later the first restarts have left the window.
        t.ready(1_250);
        assert_eq!(
            t.exited(1_260, true),
            Decision::RestartAfter(35),
            "still a streak: up only 10 ms"
        );
        t.ready(1_300);
        assert_eq!(
            t.exited(2_400, true),
            Decision::RestartAfter(0),
            "up longer than stable_after_ms: fresh streak"
        );
        assert!(t.recent() <= 2);
    }

    #[test]
    fn transient_restarts_only_failures_and_temporary_never() {
        let mut t = RestartTracker::new(policy(Restart::Transient));
        assert_eq!(t.exited(0, false), Decision::Leave);
        assert_eq!(t.exited(0, true), Decision::RestartAfter(0));
        let mut t = RestartTracker::new(policy(Restart::Temporary));
        assert_eq!(t.exited(0, true), Decision::Leave);
    }

    #[test]
    fn bad_policies_name_their_key() {
        let p = RestartPolicy {
            backoff_initial_ms: 10,
            backoff_max_ms: 5,
            ..RestartPolicy::default()
        };
        assert_eq!(p.validate().expect_err("refused").0, "backoff_initial_ms");
        let p = RestartPolicy {
            period_ms: 0,
            ..RestartPolicy::default()
        };
        assert_eq!(p.validate().expect_err("refused").0, "period_ms");
    }
}
