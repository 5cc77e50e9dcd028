//! `evcatch-predictor`: the predictor as its own binary (for systemd and the supervisor).

evcatch_runtime::service_binary!(
    evcatch_predictor::shell::PredictorShell,
    "evcatch-predictor",
    "evcatch predictor service: track samples in, end-point predictions out."
);
