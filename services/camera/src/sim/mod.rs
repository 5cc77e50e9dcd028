//! The simulated world and sensors: ball flight, camera projection, ESIM-style events, the
//! frame camera, and ground truth.

pub mod ball;
pub mod camera_model;
pub mod esim;
pub mod frames;
pub mod simulator;
pub mod throws;

pub use simulator::{SimConfig, Simulator, ThrowRecord};
pub mod calibration_pairs;
