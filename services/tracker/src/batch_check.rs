//! Validation of event batches: sensor bounds, time order, header consistency.

use ipc_schema::{Event, EventBatchHeader};

/// Largest sensor the events channel supports.
pub const MAX_WIDTH: u16 = 1280;
/// Largest sensor height.
pub const MAX_HEIGHT: u16 = 720;

/// What one batch contained.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchVerdict {
    /// Events inside the sensor, in time order: usable.
    pub valid: u64,
    /// Events outside the sensor the header declares.
    pub out_of_range: u64,
    /// Events older than the newest event seen so far.
    pub backwards: u64,
    /// Batches lost before this one (sequence gap).
    pub lost_batches: u64,
    /// The whole batch was refused (bad header): every event counts as dropped.
    pub refused: bool,
}

/// Checks consecutive batches of one stream.
#[derive(Debug, Clone, Default)]
pub struct BatchCheck {
    last_sequence: Option<u64>,
    newest_us: Option<i64>,
}

impl BatchCheck {
    /// A checker that has seen nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Checks one batch; calls `keep` for every usable event, in order.
    pub fn check(
        &mut self,
        header: &EventBatchHeader,
        events: &[Event],
        mut keep: impl FnMut(&Event),
    ) -> BatchVerdict {
        let mut v = BatchVerdict::default();
        if let Some(last) = self.last_sequence {
            v.lost_batches = header.sequence.saturating_sub(last + 1);
        }
        self.last_sequence = Some(header.sequence);
        let bad_sensor = header.width == 0
            || header.height == 0
            || header.width > MAX_WIDTH
            || header.height > MAX_HEIGHT;
        if bad_sensor || header.count as usize != events.len() {
            v.refused = true;
            v.out_of_range = events.len() as u64;
            return v;
        }
        for e in events {
            if e.x >= header.width || e.y >= header.height || e.polarity > 1 {
                v.out_of_range += 1;
            } else if self.newest_us.is_some_and(|n| e.t_us < n) {
                v.backwards += 1;
            } else {
                self.newest_us = Some(e.t_us);
                v.valid += 1;
                keep(e);
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_us: i64, x: u16, y: u16) -> Event {
        Event {
            t_us,
            x,
            y,
            polarity: 1,
            _pad: [0; 3],
        }
    }

    fn header(sequence: u64, count: usize) -> EventBatchHeader {
        EventBatchHeader {
            sequence,
            width: 304,
            height: 240,
            count: count as u32,
            ..Default::default()
        }
    }

    #[test]
    fn counts_out_of_sensor_and_backwards_events() {
        let mut c = BatchCheck::new();
        let events = [
            ev(10, 0, 0),
            ev(11, 304, 5),
            ev(12, 5, 240),
            ev(9, 1, 1),
            ev(12, 303, 239),
        ];
        let mut kept = vec![];
        let v = c.check(&header(0, events.len()), &events, |e| kept.push(e.t_us));
        assert_eq!((v.valid, v.out_of_range, v.backwards), (2, 2, 1));
        assert_eq!(kept, vec![10, 12]);
        // Time order is tracked across batches.
        let v = c.check(&header(1, 1), &[ev(11, 1, 1)], |_| {});
        assert_eq!(v.backwards, 1);
    }

    #[test]
    fn refuses_inconsistent_headers_and_counts_lost_batches() {
        let mut c = BatchCheck::new();
        let v = c.check(&header(5, 3), &[ev(1, 1, 1)], |_| panic!("nothing kept"));
        assert!(v.refused);
        let mut h = header(9, 1);
        h.width = 5000;
        let v = c.check(&h, &[ev(2, 1, 1)], |_| panic!("nothing kept"));
        assert!(v.refused);
        assert_eq!(v.lost_batches, 3);
    }
}
