//! The monotonic clock every `Stamp::publish_time_ns` is taken from.

/// CLOCK_MONOTONIC in nanoseconds: the same clock in every process on the machine (Python's
/// `time.monotonic_ns()` reads it too), so a consumer can subtract a publisher's stamp.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
