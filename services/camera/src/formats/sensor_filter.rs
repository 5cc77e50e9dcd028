//! Drops (and counts) events outside the sensor, whatever format they came from.

use super::SensorSize;
use ipc_schema::Event;

/// Keeps events inside `sensor` with polarity 0/1; counts the rest.
#[derive(Debug, Clone)]
pub struct SensorFilter {
    sensor: SensorSize,
    dropped: u64,
}

impl SensorFilter {
    /// A filter for `sensor`.
    pub fn new(sensor: SensorSize) -> Self {
        SensorFilter { sensor, dropped: 0 }
    }

    /// Removes invalid events from `events` in place; returns how many were removed.
    pub fn apply(&mut self, events: &mut Vec<Event>) -> u64 {
        let before = events.len();
        let (w, h) = (self.sensor.width, self.sensor.height);
        events.retain(|e| e.x < w && e.y < h && e.polarity <= 1);
        let removed = (before - events.len()) as u64;
        self.dropped += removed;
        removed
    }

    /// Events dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_and_counts_events_outside_the_sensor() {
        let mut f = SensorFilter::new(SensorSize {
            width: 304,
            height: 240,
        });
        let e = |x, y, p| Event {
            t_us: 0,
            x,
            y,
            polarity: p,
            _pad: [0; 3],
        };
        let mut v = vec![
            e(0, 0, 1),
            e(304, 0, 0),
            e(303, 239, 0),
            e(0, 240, 1),
            e(1, 1, 7),
        ];
        assert_eq!(f.apply(&mut v), 3);
        assert_eq!(v.len(), 2);
        assert_eq!(f.dropped(), 3);
    }
}
