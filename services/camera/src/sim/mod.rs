//! The simulated world and sensors: ball flight, camera projection, ESIM-style events, the
//! frame camera, and ground truth.

pub mod ball;
pub mod esim;
pub mod frames;
pub mod simulator;
pub mod throws;

/// The lens model and calibration pairs are image geometry shared with the planner.
pub use evcatch_geometry::{calibration_pairs, camera_model};
pub use simulator::{SimConfig, Simulator, ThrowRecord};
