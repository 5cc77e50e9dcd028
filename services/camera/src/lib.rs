//! evcatch camera service: the simulated event and frame camera and the recording readers
//! (cores arrive with the "Camera service" issue), and its process shell.

pub mod shell;
