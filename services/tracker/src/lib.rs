//! evcatch tracker service: the seed's event-driven centre-of-mass tracker, its samplings, the
//! frame baseline, and the process shell.

pub mod batch_check;
pub mod com;
pub mod config;
pub mod core;
pub mod eval;
pub mod frame_tracker;
pub mod prefilter;
pub mod sampling;
pub mod shell;
pub mod track_csv;

pub use batch_check::{BatchCheck, BatchVerdict};
pub use config::TrackerConfig;
pub use core::TrackerCore;
pub use sampling::TrackPoint;
