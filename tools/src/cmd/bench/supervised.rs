//! What the benchmarks that run a whole deployment ask its supervisor.

use evcatch_runtime::control::ControlClient;
use ipc_schema::{ControlCommand, ControlRequest};
use std::collections::BTreeMap;
use std::time::Duration;

/// The supervisor's status document, if it answers within 2 s.
pub fn status(client: &ControlClient) -> Option<serde_json::Value> {
    let r = ControlRequest {
        command: ControlCommand::Status as u8,
        ..ControlRequest::default()
    };
    client
        .call(r, Duration::from_secs(2))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
}

/// Service name → pid of every service the status reports ready.
pub fn ready_pids(v: &serde_json::Value) -> BTreeMap<String, u64> {
    v["services"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter(|s| s["status"] == "ready")
                .filter_map(|s| Some((s["service"].as_str()?.to_string(), s["pid"].as_u64()?)))
                .collect()
        })
        .unwrap_or_default()
}
