//! evcatch camera service: the simulated event and frame camera, the recording readers and
//! writers, and its process shell.
//!
//! `source` is the one interface every consumer reads events through — the live service, the
//! CLI verbs and the offline replay — so they cannot disagree about what a recording contains.

pub mod config;
pub mod formats;
pub mod live;
pub mod shell;
pub mod sim;
pub mod source;
pub mod usb;

/// Whether this build reads USB cameras (cargo feature `usb`).
pub const USB_SUPPORT: bool = cfg!(feature = "usb");
pub mod truth_csv;

pub use config::CameraConfig;
pub use source::{Chunk, EventSource, ReplaySource, SimSource, open_source};
