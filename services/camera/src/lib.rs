//! evcatch camera service: the simulated event and frame camera, the recording readers and
//! writers, and its process shell.
//!
//! `source` is the one interface every consumer reads events through — the live service, the
//! CLI verbs and the offline replay — so they cannot disagree about what a recording contains.

pub mod config;
pub mod formats;
pub mod shell;
pub mod sim;
pub mod source;
pub mod truth_csv;

pub use config::CameraConfig;
pub use source::{Chunk, EventSource, ReplaySource, SimSource, open_source};
