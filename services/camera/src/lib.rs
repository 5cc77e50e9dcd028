//! evcatch camera service: the simulated event and frame camera and the recording readers and
//! writers, and its process shell.

pub mod formats;
pub mod shell;
