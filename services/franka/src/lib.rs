//! evcatch Franka driver service: the Panda's kinematics and limits, the gripper's motion
//! profiles, the simulated Panda with its referee, the FCI backend (`--features fci`), and the
//! process shell.

pub mod config;
pub mod fci;
pub mod ik;
pub mod kinematics;
pub mod limits;
pub mod line_path;
pub mod motion;
pub mod profile;
pub mod referee;
pub mod shell;
pub mod sim_robot;
