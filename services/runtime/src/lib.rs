//! `evcatch-runtime`: the one helper every evcatch service shell is built from.
//!
//! It owns what would otherwise be copied into six binaries: the deployment config file and its
//! validation, `tracing` logging, the iceoryx2 node with instance-prefixed channel names and
//! schema-fixed QoS, signal handling, the heartbeat, and the wait loop. Service libraries stay
//! pure; their shells call `service_main`.

pub mod clock;
pub mod config;
pub mod config_paths;
pub mod control;
pub mod heartbeat;
pub mod input;
pub mod ipc;
pub mod limits;
pub mod logging;
pub mod notify;
pub mod section;
pub mod service;
pub mod service_lock;
pub mod signals;
pub mod wait_loop;

pub use clock::monotonic_ns;
pub use config::{ConfigError, ConfigFile, DeploymentConfig, Validate, WaitMode};
pub use heartbeat::{Counters, Heartbeat};
pub use ipc::{Inbox, Ipc, IpcError, Outbox};
pub use section::ShellSection;
pub use service::{ServiceArgs, ServiceContext, ServiceError, ServiceShell, service_main};
pub use wait_loop::{Flow, LoopExit};

#[cfg(test)]
mod config_tests;
