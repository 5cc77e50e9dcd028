//! `evcatch-tracker`: the tracker as its own binary (for systemd and the supervisor).

evcatch_runtime::service_binary!(
    evcatch_tracker::shell::TrackerShell,
    "evcatch-tracker",
    "evcatch tracker service: events in, track samples out."
);
