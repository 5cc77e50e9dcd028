//! `evcatch-franka`: the franka as its own binary (for systemd and the supervisor).

evcatch_runtime::service_binary!(
    evcatch_franka::shell::FrankaShell,
    "evcatch-franka",
    "evcatch Franka driver service: commands in, robot state and outcomes out."
);
