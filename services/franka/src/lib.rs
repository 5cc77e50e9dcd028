//! evcatch Franka driver service: the simulated Panda with its limits and referee, and the FCI
//! backend (cores arrive with the "Planner and Franka driver" issue), and its process shell.

pub mod shell;
