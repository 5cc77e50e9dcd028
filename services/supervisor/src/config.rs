//! `[supervisor]`: which services, how long they may take, and how they are restarted.

use crate::policy::RestartPolicy;
use evcatch_runtime::{Validate, WaitMode};
use ipc_schema::ServiceKind;
use serde::Deserialize;
use std::collections::BTreeMap;

/// `[supervisor]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// The services to start, in start order (stopped in reverse).
    pub services: Vec<String>,
    /// How long every service may take to report `Ready` at start, ms.
    pub ready_timeout_ms: u64,
    /// A ready service whose last heartbeat is older than this is hung: killed and restarted, ms.
    pub heartbeat_deadline_ms: u64,
    /// How long a service may take to exit after SIGTERM before it is killed, ms.
    pub stop_timeout_ms: u64,
    /// How long a new predictor may take to be ready for a hot-swap, ms.
    pub swap_timeout_ms: u64,
    /// Restart policy of every service.
    pub restart: RestartPolicy,
    /// Per-service policies (`[supervisor.restart_overrides.camera]`), replacing `restart`.
    pub restart_overrides: BTreeMap<String, RestartPolicy>,
    /// Executable per service instead of `<this binary> service <name>` (`[supervisor.exec]
    /// predictor = "/opt/evcatch/bin/evcatch-predictor"`); it gets `--config FILE`.
    pub exec: BTreeMap<String, String>,
    /// Overrides `[deployment] wait` for the supervisor.
    pub wait: Option<WaitMode>,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            services: ["camera", "tracker", "predictor", "planner", "franka"]
                .map(String::from)
                .to_vec(),
            ready_timeout_ms: 10_000,
            heartbeat_deadline_ms: 1_000,
            stop_timeout_ms: 3_000,
            swap_timeout_ms: 5_000,
            restart: RestartPolicy::default(),
            restart_overrides: BTreeMap::new(),
            exec: BTreeMap::new(),
            wait: None,
        }
    }
}

impl SupervisorConfig {
    /// The policy of `kind`.
    pub fn policy(&self, kind: ServiceKind) -> RestartPolicy {
        self.restart_overrides
            .get(kind.as_str())
            .copied()
            .unwrap_or(self.restart)
    }
}

fn known_service(s: &str) -> Result<ServiceKind, String> {
    match ServiceKind::from_name(s) {
        Some(ServiceKind::Supervisor) => Err("the supervisor cannot supervise itself".into()),
        Some(k) => Ok(k),
        None => Err(format!(
            "unknown service `{s}` (camera, tracker, predictor, planner, franka)"
        )),
    }
}

impl Validate for SupervisorConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.services.is_empty() {
            return Err((
                "services",
                "no service to start (camera, tracker, predictor, planner, franka)".into(),
            ));
        }
        let mut seen = vec![];
        for s in &self.services {
            let k = known_service(s).map_err(|m| ("services", m))?;
            if seen.contains(&k) {
                return Err(("services", format!("`{s}` is listed twice")));
            }
            seen.push(k);
        }
        for (key, v) in [
            ("ready_timeout_ms", self.ready_timeout_ms),
            ("heartbeat_deadline_ms", self.heartbeat_deadline_ms),
            ("stop_timeout_ms", self.stop_timeout_ms),
            ("swap_timeout_ms", self.swap_timeout_ms),
        ] {
            if !(1..=600_000).contains(&v) {
                return Err((key, format!("{v} is outside 1..=600000")));
            }
        }
        self.restart
            .validate()
            .map_err(|(k, m)| ("restart", format!("{k}: {m}")))?;
        for (name, p) in &self.restart_overrides {
            known_service(name).map_err(|m| ("restart_overrides", m))?;
            p.validate()
                .map_err(|(k, m)| ("restart_overrides", format!("{name}.{k}: {m}")))?;
        }
        for (name, path) in &self.exec {
            known_service(name).map_err(|m| ("exec", m))?;
            if path.trim().is_empty() {
                return Err(("exec", format!("{name}: empty path")));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_supervisor_with_nothing_to_start_is_refused() {
        assert!(SupervisorConfig::default().validate().is_ok());
        let none = SupervisorConfig {
            services: vec![],
            ..SupervisorConfig::default()
        };
        let (key, m) = none.validate().expect_err("empty");
        assert_eq!(key, "services");
        assert!(m.contains("no service to start"), "{m}");
    }
}
