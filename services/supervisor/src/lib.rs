//! evcatch supervisor: starts the services of a deployment as separate processes, watches their
//! heartbeats and exits, and stops them in order.
//!
//! The core (`roster`) is pure: it turns heartbeats and the clock into each service's status.
//! The shell spawns and reaps the children. Restart policies, hot-swap and the control channel
//! arrive with the "Supervisor" issue; today a service that dies stops the deployment loudly.

pub mod roster;
pub mod shell;

pub use roster::{Roster, ServiceStatus};
