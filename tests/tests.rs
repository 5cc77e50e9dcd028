//! The cross-process tests, one binary (ripgrep's `tests/tests.rs` shape): each module spawns
//! the real `evcatch` binary in its own iceoryx2 prefix, root and instance, reaps every child,
//! and checks that nothing is left in /dev/shm or on disk. One binary links the harness once.

mod harness;

mod camera;
mod catch;
mod channels;
mod cli;
mod config_errors;
mod deployment;
mod faults;
mod hostile;
mod hostile_files;
mod hostile_reads;
mod live;
mod offline_live;
mod pipeline;
mod predictor;
mod probes;
mod recordings;
mod setup;
mod systemd;
