//! `evcatch-supervisor`: the supervisor as its own binary (for systemd and the supervisor).

evcatch_runtime::service_binary!(
    evcatch_supervisor::shell::SupervisorShell,
    "evcatch-supervisor",
    "evcatch supervisor: starts the services of a deployment and watches their heartbeats."
);
