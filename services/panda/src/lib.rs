//! The Franka Panda as both the planner and the driver see it: the modified-DH kinematics, the
//! inverse kinematics on the gripper's vertical line, every joint and Cartesian limit with
//! Franka's finite-difference monitors, the gripper's motion profiles, the reference posture along a line and its search, the capability of a line
//! (the bounds both plan with) and the `[franka]` config section. A crate of its own so that
//! the planner need not depend on the driver service.

pub mod agility;
pub mod capability;
pub mod config;
pub mod ik;
pub mod kinematics;
pub mod limits;
pub mod line_path;
pub mod motion;
pub mod posture;
pub mod profile;
