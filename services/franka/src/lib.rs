//! evcatch Franka driver service: the simulated Panda with its referee, the FCI backend
//! (`--features fci`), and the process shell. The robot's model (kinematics, limits, profiles,
//! the `[franka]` section) lives in `evcatch-panda`, shared with the planner, and is re-exported
//! here under its old paths.

pub use evcatch_panda::{config, ik, kinematics, limits, line_path, motion, profile};
pub mod fci;
pub mod referee;
pub mod shell;
pub mod sim_robot;
