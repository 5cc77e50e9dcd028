//! evcatch tracker service: the event-driven centre-of-mass tracker (core arrives with the
//! "Tracker service" issue) and its process shell.
//!
//! What is here now is the part of the core every event consumer needs first: validation of
//! incoming event batches against the sensor and the clock, so bad input is counted and
//! skipped, never trusted.

pub mod batch_check;
pub mod com;
pub mod shell;

pub use batch_check::{BatchCheck, BatchVerdict};
