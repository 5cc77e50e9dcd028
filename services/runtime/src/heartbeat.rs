//! The heartbeat every service publishes on the `health` channel.

use crate::clock::monotonic_ns;
use crate::ipc::{IpcError, Outbox};
use ipc_schema::channels::HealthCh;
use ipc_schema::{Health, HealthState, ServiceKind};
use std::time::Duration;

/// The counters a service keeps about its own traffic; reported in every heartbeat.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Samples received on all inputs.
    pub received: u64,
    /// Samples published on all outputs.
    pub published: u64,
    /// Input samples dropped (out of range, NaN, time going backwards, sequence gaps).
    pub dropped: u64,
    /// Errors handled without stopping.
    pub errors: u64,
}

/// Publishes `Health` at a fixed period.
#[derive(Debug)]
pub struct Heartbeat {
    outbox: Outbox<HealthCh>,
    kind: ServiceKind,
    generation: u32,
    period_ns: u64,
    next_due_ns: u64,
    beats: u64,
}

impl Heartbeat {
    /// A heartbeat for `kind` at `period`; the first beat is due at once.
    pub fn new(
        outbox: Outbox<HealthCh>,
        kind: ServiceKind,
        generation: u32,
        period: Duration,
    ) -> Self {
        Heartbeat {
            outbox,
            kind,
            generation,
            period_ns: period.as_nanos() as u64,
            next_due_ns: 0,
            beats: 0,
        }
    }

    /// Publishes now, whatever the period says (state changes).
    pub fn beat(&mut self, state: HealthState, counters: &Counters) -> Result<(), IpcError> {
        self.beats += 1;
        let now = monotonic_ns();
        self.next_due_ns = now + self.period_ns;
        self.outbox.publish(Health {
            stamp: ipc_schema::Stamp {
                data_time_us: (now / 1000) as i64,
                publish_time_ns: 0,
            },
            pid: std::process::id(),
            generation: self.generation,
            service: self.kind as u8,
            state: state as u8,
            _pad: [0; 6],
            received: counters.received,
            published: counters.published,
            dropped: counters.dropped,
            errors: counters.errors,
            beats: self.beats,
        })?;
        // systemd's READY/WATCHDOG/STOPPING/STATUS ride on the heartbeat (no-op outside systemd).
        crate::notify::on_beat(self.kind, state, counters);
        Ok(())
    }

    /// Publishes if a period has passed since the last beat.
    pub fn beat_if_due(&mut self, state: HealthState, counters: &Counters) -> Result<(), IpcError> {
        if monotonic_ns() >= self.next_due_ns {
            self.beat(state, counters)?;
        }
        Ok(())
    }

    /// How long until the next beat is due.
    pub fn time_to_next(&self) -> Duration {
        Duration::from_nanos(self.next_due_ns.saturating_sub(monotonic_ns()))
    }
}
