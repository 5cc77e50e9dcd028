//! `evcatch-planner`: the planner as its own binary (for systemd and the supervisor).

evcatch_runtime::service_binary!(
    evcatch_planner::shell::PlannerShell,
    "evcatch-planner",
    "evcatch planner service: predictions and robot state in, robot commands out."
);
