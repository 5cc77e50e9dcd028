//! `evcatch-camera`: the camera as its own binary (for systemd and the supervisor).

evcatch_runtime::service_binary!(
    evcatch_camera::shell::CameraShell,
    "evcatch-camera",
    "evcatch camera service: event batches, frames and (in simulation) truth out."
);
