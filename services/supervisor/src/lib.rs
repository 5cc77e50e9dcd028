//! evcatch supervisor: starts the services of a deployment as separate processes, watches their
//! exits and heartbeats, restarts them by policy (OTP-style intensity and back-off), serves the
//! control service (`evcatch ctl`), hot-swaps the predictor, and stops everything in order.
//!
//! The cores (`roster`, `policy`, `availability`) are pure; the shell spawns, reaps and signals the children.

pub mod availability;
pub mod children;
pub mod config;
pub mod instance_lock;
pub mod policy;
pub mod roster;
pub mod shell;
pub mod swap;
pub mod throws;

pub use roster::{Roster, ServiceStatus};
