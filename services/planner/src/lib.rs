//! evcatch planner service: convergence test, strategies and calibration (core arrives with the
//! "Planner and Franka driver" issue) and its process shell.

pub mod shell;
