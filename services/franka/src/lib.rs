//! evcatch Franka driver service: the Panda's kinematics and limits, the gripper's motion
//! profiles, the simulated Panda with its referee, the FCI backend (`--features fci`), and the
//! process shell.

pub mod shell;
pub mod ik;
pub mod kinematics;
pub mod limits;
pub mod profile;
pub mod line_path;
pub mod motion;
pub mod referee;
pub mod sim_robot;
pub mod config;
pub mod fci;
