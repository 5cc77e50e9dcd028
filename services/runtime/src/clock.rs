//! The monotonic clock every `Stamp::publish_time_ns` is taken from.

/// CLOCK_MONOTONIC in nanoseconds: the same clock in every process on the machine (Python's
/// `time.monotonic_ns()` reads it too), so a consumer can subtract a publisher's stamp.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The sensor's clock (the data time base, µs) estimated from received samples: each stamp
/// pairs a data time with the monotonic time it was published, so data time "now" is the
/// latest pair's data time plus the monotonic time elapsed since (sensor time runs at the
/// speed of the monotonic clock: live sensors and real-time simulation).
#[derive(Debug, Clone, Copy, Default)]
pub struct SensorClock {
    /// data_time_us − publish_time_ns / 1000 of the latest stamp.
    offset_us: Option<i64>,
}

impl SensorClock {
    /// Not yet set.
    pub fn new() -> Self {
        SensorClock::default()
    }

    /// Takes a received stamp; returns true when the clock jumped by more than a second (a
    /// replay restarted, a new simulation) so the caller can resynchronise.
    pub fn observe(&mut self, stamp: &ipc_schema::Stamp) -> bool {
        if stamp.publish_time_ns == 0 {
            return false;
        }
        let offset = stamp.data_time_us - (stamp.publish_time_ns / 1000) as i64;
        let jumped = self
            .offset_us
            .is_some_and(|o| (o - offset).abs() > 1_000_000);
        // Follow the largest offset (a sample published late after its data time gives a
        // smaller one), but let it sink slowly (50 µs per sample) so a sensor clock running a
        // little slow is followed too.
        self.offset_us = Some(match self.offset_us {
            Some(o) if !jumped => {
                if offset > o {
                    offset
                } else {
                    o - (o - offset).min(50)
                }
            }
            _ => offset,
        });
        jumped
    }

    /// The sensor time now, once a stamp was seen.
    pub fn now_us(&self) -> Option<i64> {
        self.offset_us.map(|o| (monotonic_ns() / 1000) as i64 + o)
    }
}
