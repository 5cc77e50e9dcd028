//! How long each service was out of service during a run, and whether that fails the run.
//!
//! The restart policy's intensity (more than N restarts within a period) stops a deployment
//! that crash-loops, but only once the period has seen N failures: a run shorter than that, in
//! which a service was killed as hung again and again, or a crashed service its policy leaves
//! down, used to end 0 as if it had worked. A run now ends with an error when any service was
//! out of service for more than [`MAX_DOWN_FRACTION`] of it. Out of service counts from a
//! failure (a crash, a non-zero exit, an unasked clean exit its policy restarts, or the last
//! heartbeat of a service killed as hung) until the service is ready again, or the end of the
//! run. Exits an operator asked for (`ctl restart`, a swap) and a clean exit its policy leaves
//! are not failures.

/// The largest share of a run any one service may spend out of service for the run to count as
/// a success. One crash recovered in half a second in a run of tens of seconds (what the fault
/// tests and `bench chaos` inject) stays far below; a service hung over and over, or left down,
/// is far above.
pub const MAX_DOWN_FRACTION: f64 = 0.1;

/// One service's out-of-service time, on the supervisor's clock (ms since it started).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Availability {
    down_since_ms: Option<u64>,
    down_ms: u64,
    failures: u32,
    hangs: u32,
    /// When the current process started.
    started_ms: Option<u64>,
}

impl Availability {
    /// A process of the service started at `now_ms`.
    pub fn started(&mut self, now_ms: u64) {
        self.started_ms = Some(now_ms);
    }

    /// At the end of the run (`now_ms`): a process that has not been `ready` since it started
    /// more than `grace_ms` ago (a run shorter than `ready_timeout_ms` never said so) has been
    /// out of service since its start; a ready one silent for `silent_ms`, not yet killed as
    /// hung, since its last heartbeat. Within the grace it is just starting (a run stopped
    /// during start-up is no failure).
    pub fn close(&mut self, now_ms: u64, ready: bool, silent_ms: Option<u64>, grace_ms: u64) {
        if self.is_down() {
            return;
        }
        let since = match (self.started_ms, ready) {
            (Some(t), false) if now_ms.saturating_sub(t) > grace_ms => t,
            (Some(_), false) => return,
            (Some(_), true) => match silent_ms {
                Some(s) => now_ms.saturating_sub(s),
                None => return,
            },
            (None, _) => return,
        };
        self.down_since_ms = Some(since);
    }

    /// The service failed at `now_ms`; a hung one (`silent_ms` without a heartbeat before it was
    /// killed) has been out of service since its last heartbeat. A failure while it is already
    /// down (a crash before it came back) extends the same outage.
    pub fn failed(&mut self, now_ms: u64, silent_ms: Option<u64>) {
        self.failures += 1;
        if silent_ms.is_some() {
            self.hangs += 1;
        }
        let since = now_ms.saturating_sub(silent_ms.unwrap_or(0));
        self.down_since_ms.get_or_insert(since);
    }

    /// The service reported ready at `now_ms`: an outage, if any, ends.
    pub fn ready(&mut self, now_ms: u64) {
        if let Some(since) = self.down_since_ms.take() {
            self.down_ms += now_ms.saturating_sub(since);
        }
    }

    /// Out-of-service time up to `now_ms`, an outage still going on included, ms.
    pub fn down_ms(&self, now_ms: u64) -> u64 {
        self.down_ms
            + self
                .down_since_ms
                .map_or(0, |since| now_ms.saturating_sub(since))
    }

    /// Failures so far (crashes, non-zero exits and hangs).
    pub fn failures(&self) -> u32 {
        self.failures
    }

    /// Of [`Availability::failures`], the services killed as hung.
    pub fn hangs(&self) -> u32 {
        self.hangs
    }

    /// Whether the service is out of service now.
    pub fn is_down(&self) -> bool {
        self.down_since_ms.is_some()
    }
}

/// The run's verdict at `end_ms` (its length on the supervisor's clock): `None` when every
/// service was in service for all but [`MAX_DOWN_FRACTION`] of it, else one line naming the
/// service out of service the longest, and why it last went down.
pub fn degraded<'a>(
    services: impl IntoIterator<Item = (&'a str, &'a Availability, Option<&'a str>)>,
    end_ms: u64,
) -> Option<String> {
    let end = end_ms.max(1);
    let (name, a, cause) = services
        .into_iter()
        .filter(|(_, a, _)| a.down_ms(end) > 0)
        .max_by_key(|(_, a, _)| a.down_ms(end))?;
    let down = a.down_ms(end);
    let fraction = down as f64 / end as f64;
    if fraction <= MAX_DOWN_FRACTION {
        return None;
    }
    let state = if a.is_down() {
        "still down at the end"
    } else {
        "back at the end"
    };
    Some(format!(
        "the deployment was degraded: {name} was out of service {:.1} s of the {:.1} s run ({:.0} %, over {} % allowed; {}, {} of them hangs; {state}; last: {})",
        down as f64 / 1e3,
        end as f64 / 1e3,
        fraction * 100.0,
        MAX_DOWN_FRACTION * 100.0,
        match a.failures {
            1 => "1 failure".to_string(),
            n => format!("{n} failures"),
        },
        a.hangs,
        match (a.failures, cause) {
            (0, _) => "not ready since it started, or silent at the end",
            (_, Some(c)) => c,
            (_, None) => "unknown",
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hang_counts_from_the_last_heartbeat_and_ends_when_the_service_is_ready_again() {
        let mut a = Availability::default();
        a.failed(5_000, Some(1_000));
        assert!(a.is_down());
        assert_eq!(a.down_ms(5_500), 1_500);
        a.ready(5_300);
        assert_eq!(a.down_ms(9_000), 1_300);
        assert_eq!((a.failures(), a.hangs()), (1, 1));
    }

    #[test]
    fn a_second_failure_before_the_service_is_back_extends_the_same_outage() {
        let mut a = Availability::default();
        a.failed(1_000, None);
        a.failed(1_400, None);
        a.ready(2_000);
        a.failed(3_000, None);
        a.ready(3_100);
        assert_eq!(a.down_ms(10_000), 1_100);
        assert_eq!((a.failures(), a.hangs()), (3, 0));
    }

    #[test]
    fn one_recovered_crash_passes_and_a_service_left_down_or_hung_again_and_again_fails() {
        let mut recovered = Availability::default();
        recovered.failed(10_000, None);
        recovered.ready(10_400);
        let healthy = Availability::default();
        assert_eq!(
            degraded(
                [
                    ("tracker", &recovered, Some("killed")),
                    ("camera", &healthy, None)
                ],
                20_000
            ),
            None
        );

        let mut left = Availability::default();
        left.failed(2_000, None);
        let line = degraded(
            [("tracker", &left, Some("(pid 7) killed by signal 9"))],
            5_000,
        )
        .expect("degraded");
        assert!(
            line.contains("tracker was out of service 3.0 s of the 5.0 s run (60 %"),
            "{line}"
        );
        assert!(
            line.contains("still down at the end; last: (pid 7) killed by signal 9"),
            "{line}"
        );

        let mut hung = Availability::default();
        for k in 0..4 {
            let t = 1_000 + k * 1_000;
            hung.failed(t + 1_000, Some(1_000));
            hung.ready(t + 1_200);
        }
        let line = degraded(
            [
                ("camera", &hung, Some("hung")),
                ("tracker", &recovered, None),
            ],
            6_000,
        )
        .expect("degraded");
        assert!(line.contains("camera"), "{line}");
        assert!(
            line.contains("4 failures, 4 of them hangs; back at the end"),
            "{line}"
        );
    }

    #[test]
    fn at_the_end_a_process_never_ready_or_silent_counts_and_a_healthy_one_does_not() {
        let mut never = Availability::default();
        never.started(100);
        never.close(5_000, false, None, 1_000);
        let mut starting = Availability::default();
        starting.started(0);
        starting.close(900, false, None, 1_000);
        assert_eq!(starting.down_ms(900), 0, "a run stopped during start-up");
        let line = degraded([("tracker", &never, None)], 5_000).expect("degraded");
        assert!(line.contains("tracker was out of service 4.9 s"), "{line}");
        assert!(line.contains("0 failures, 0 of them hangs; still down at the end; last: not ready since it started"), "{line}");

        let mut silent = Availability::default();
        silent.started(0);
        silent.ready(400);
        silent.close(6_000, true, Some(5_000), 1_000);
        assert_eq!(silent.down_ms(6_000), 5_000);

        let mut healthy = Availability::default();
        healthy.started(0);
        healthy.ready(400);
        healthy.close(2_000, true, None, 1_000);
        assert_eq!(healthy.down_ms(2_000), 0);
        assert_eq!(degraded([("camera", &healthy, None)], 2_000), None);

        // An outage already open keeps its start.
        let mut down = Availability::default();
        down.started(0);
        down.ready(100);
        down.failed(1_000, None);
        down.started(1_000);
        down.close(3_000, false, None, 1_000);
        assert_eq!(down.down_ms(3_000), 2_000);
    }

    #[test]
    fn the_share_allowed_is_a_bound_not_a_strict_one_and_a_zero_length_run_does_not_divide_by_zero()
    {
        let mut a = Availability::default();
        a.failed(1_000, None);
        a.ready(2_000);
        assert_eq!(degraded([("planner", &a, None)], 10_000), None);
        assert!(degraded([("planner", &a, None)], 9_999).is_some());
        let mut b = Availability::default();
        b.failed(0, None);
        assert!(degraded([("planner", &b, None)], 0).is_some());
    }
}
