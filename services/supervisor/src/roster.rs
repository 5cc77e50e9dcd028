//! What the supervisor knows about each service, from heartbeats and the clock alone.

use ipc_schema::{Health, HealthState, ServiceKind};

/// The supervisor's view of one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceStatus {
    /// Spawned, no `Ready` heartbeat yet.
    Starting,
    /// Heartbeats arrive within the deadline.
    Ready,
    /// The last heartbeat is older than the deadline.
    Late,
    /// Said `Stopping`.
    Stopping,
}

/// One service's last heartbeat.
#[derive(Debug, Clone, Copy)]
pub struct Entry {
    /// Which service.
    pub kind: ServiceKind,
    /// The process the supervisor spawned for it.
    pub pid: u32,
    /// The last heartbeat from that process, if any.
    pub last: Option<Health>,
    /// When it arrived (CLOCK_MONOTONIC ns).
    pub last_ns: u64,
}

/// Every supervised service, keyed by kind.
#[derive(Debug, Clone, Default)]
pub struct Roster {
    entries: Vec<Entry>,
}

impl Roster {
    /// An empty roster.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers (or re-registers) `kind` as process `pid`; older heartbeats are forgotten.
    pub fn spawned(&mut self, kind: ServiceKind, pid: u32) {
        self.entries.retain(|e| e.kind != kind);
        self.entries.push(Entry {
            kind,
            pid,
            last: None,
            last_ns: 0,
        });
    }

    /// Takes a heartbeat; heartbeats of processes the roster did not spawn are ignored
    /// (a probe, a second deployment's stray, a replaced process). Returns true when it made
    /// the service `Ready` for the first time.
    pub fn heartbeat(&mut self, h: &Health, now_ns: u64) -> bool {
        let Ok(kind) = ServiceKind::try_from(h.service) else {
            return false;
        };
        let Some(e) = self
            .entries
            .iter_mut()
            .find(|e| e.kind == kind && e.pid == h.pid)
        else {
            return false;
        };
        let was_ready = e.last.is_some_and(|l| l.state == HealthState::Ready as u8);
        e.last = Some(*h);
        e.last_ns = now_ns;
        !was_ready && h.state == HealthState::Ready as u8
    }

    /// The status of `kind` at `now_ns` with heartbeat deadline `deadline_ns`.
    pub fn status(
        &self,
        kind: ServiceKind,
        now_ns: u64,
        deadline_ns: u64,
    ) -> Option<ServiceStatus> {
        let e = self.entries.iter().find(|e| e.kind == kind)?;
        Some(match e.last {
            None => ServiceStatus::Starting,
            Some(h) if h.state == HealthState::Stopping as u8 => ServiceStatus::Stopping,
            Some(h) if h.state == HealthState::Starting as u8 => ServiceStatus::Starting,
            Some(_) if now_ns.saturating_sub(e.last_ns) > deadline_ns => ServiceStatus::Late,
            Some(_) => ServiceStatus::Ready,
        })
    }

    /// True when every registered service is `Ready`.
    pub fn all_ready(&self, now_ns: u64, deadline_ns: u64) -> bool {
        !self.entries.is_empty()
            && self
                .entries
                .iter()
                .all(|e| self.status(e.kind, now_ns, deadline_ns) == Some(ServiceStatus::Ready))
    }

    /// Every entry, in spawn order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn beat(kind: ServiceKind, pid: u32, state: HealthState) -> Health {
        Health {
            service: kind as u8,
            pid,
            state: state as u8,
            ..Default::default()
        }
    }

    #[test]
    fn a_service_is_ready_after_its_ready_beat_and_late_after_the_deadline() {
        let mut r = Roster::new();
        r.spawned(ServiceKind::Tracker, 10);
        assert_eq!(
            r.status(ServiceKind::Tracker, 0, 100),
            Some(ServiceStatus::Starting)
        );
        assert!(!r.heartbeat(&beat(ServiceKind::Tracker, 10, HealthState::Starting), 5));
        assert_eq!(
            r.status(ServiceKind::Tracker, 5, 100),
            Some(ServiceStatus::Starting)
        );
        assert!(r.heartbeat(&beat(ServiceKind::Tracker, 10, HealthState::Ready), 10));
        assert!(
            !r.heartbeat(&beat(ServiceKind::Tracker, 10, HealthState::Ready), 20),
            "ready only once"
        );
        assert_eq!(
            r.status(ServiceKind::Tracker, 120, 100),
            Some(ServiceStatus::Ready)
        );
        assert_eq!(
            r.status(ServiceKind::Tracker, 121, 100),
            Some(ServiceStatus::Late)
        );
        assert!(r.all_ready(50, 100));
    }

    #[test]
    fn heartbeats_of_other_processes_are_ignored() {
        let mut r = Roster::new();
        r.spawned(ServiceKind::Predictor, 7);
        assert!(!r.heartbeat(&beat(ServiceKind::Predictor, 8, HealthState::Ready), 1));
        assert!(!r.heartbeat(
            &Health {
                service: 200,
                ..Default::default()
            },
            1
        ));
        assert_eq!(
            r.status(ServiceKind::Predictor, 1, 100),
            Some(ServiceStatus::Starting)
        );
        // A respawn forgets the old process.
        r.spawned(ServiceKind::Predictor, 9);
        assert!(r.heartbeat(&beat(ServiceKind::Predictor, 9, HealthState::Ready), 2));
        assert_eq!(r.entries().len(), 1);
    }
}
