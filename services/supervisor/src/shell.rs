//! The supervisor's process shell: spawn, watch, reap, stop in order.

use crate::roster::Roster;
use evcatch_runtime::{Flow, ServiceContext, ServiceError, ServiceShell, Validate, WaitMode, monotonic_ns};
use ipc_schema::ServiceKind;
use ipc_schema::channels::HealthCh;
use serde::Deserialize;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// `[supervisor]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// The services to start, in start order (stopped in reverse).
    pub services: Vec<String>,
    /// How long every service may take to report `Ready`, ms.
    pub ready_timeout_ms: u64,
    /// A service whose last heartbeat is older than this is reported late, ms.
    pub heartbeat_deadline_ms: u64,
    /// How long a service may take to exit after SIGTERM before it is killed, ms.
    pub stop_timeout_ms: u64,
    /// Overrides `[deployment] wait` for the supervisor.
    pub wait: Option<WaitMode>,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            services: ["camera", "tracker", "predictor", "planner", "franka"].map(String::from).to_vec(),
            ready_timeout_ms: 10_000,
            heartbeat_deadline_ms: 1_000,
            stop_timeout_ms: 3_000,
            wait: None,
        }
    }
}

impl Validate for SupervisorConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        let mut seen = vec![];
        for s in &self.services {
            match ServiceKind::from_name(s) {
                Some(ServiceKind::Supervisor) => return Err(("services", "the supervisor cannot supervise itself".into())),
                Some(k) if seen.contains(&k) => return Err(("services", format!("`{s}` is listed twice"))),
                Some(k) => seen.push(k),
                None => return Err(("services", format!("unknown service `{s}` (camera, tracker, predictor, planner, franka)"))),
            }
        }
        for (key, v) in [
            ("ready_timeout_ms", self.ready_timeout_ms),
            ("heartbeat_deadline_ms", self.heartbeat_deadline_ms),
            ("stop_timeout_ms", self.stop_timeout_ms),
        ] {
            if !(1..=600_000).contains(&v) {
                return Err((key, format!("{v} is outside 1..=600000")));
            }
        }
        Ok(())
    }
}

/// `evcatch-supervisor` / `evcatch service supervisor` / `evcatch run`.
#[derive(Debug)]
pub struct SupervisorShell;

/// The children of this supervisor; dropping it stops and reaps them all.
struct Children {
    procs: Vec<(ServiceKind, Child)>,
    stop_timeout: Duration,
}

impl Children {
    fn stop_all(&mut self) {
        // Reverse start order: sinks first, so no producer outlives its readers' shutdown by much.
        while let Some((kind, mut child)) = self.procs.pop() {
            let pid = child.id() as libc::pid_t;
            if matches!(child.try_wait(), Ok(Some(_))) {
                continue;
            }
            // SAFETY: `pid` is our own unreaped child, so it cannot have been recycled.
            unsafe { libc::kill(pid, libc::SIGTERM) };
            let deadline = Instant::now() + self.stop_timeout;
            let status = loop {
                match child.try_wait() {
                    Ok(Some(s)) => break Some(s),
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                    _ => break None,
                }
            };
            match status {
                Some(s) => tracing::info!("{kind} stopped ({s})"),
                None => {
                    tracing::warn!("{kind} did not stop within {:?}; killing it", self.stop_timeout);
                    let _ = child.kill();
                    let _ = child.wait();
                }
            }
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop_all();
    }
}

/// The command that starts service `kind`: `<this exe> service <kind>` when this is the
/// `evcatch` multi-call binary, else the sibling `evcatch-<kind>` binary.
fn service_command(kind: ServiceKind, config: Option<&std::path::Path>, generation: u32) -> Result<Command, ServiceError> {
    let exe = std::env::current_exe().map_err(|e| ServiceError::Runtime(format!("cannot find own executable: {e}")))?;
    let mut cmd = if exe.file_stem().is_some_and(|n| n == "evcatch") {
        let mut c = Command::new(&exe);
        c.arg("service").arg(kind.as_str());
        c
    } else {
        Command::new(exe.with_file_name(format!("evcatch-{kind}")))
    };
    if let Some(p) = config {
        cmd.arg("--config").arg(p);
    }
    cmd.env(evcatch_runtime::service::GENERATION_ENV, generation.to_string());
    Ok(cmd)
}

impl ServiceShell for SupervisorShell {
    const KIND: ServiceKind = ServiceKind::Supervisor;
    type Config = SupervisorConfig;

    fn run(ctx: &mut ServiceContext, config: SupervisorConfig) -> Result<(), ServiceError> {
        let mode = ctx.wait_mode(config.wait);
        let health = ctx.ipc.inbox_for::<HealthCh>(mode)?;
        let config_path = ctx.file.path().exists().then(|| ctx.file.path().to_path_buf());
        let mut roster = Roster::new();
        let mut children = Children { procs: vec![], stop_timeout: Duration::from_millis(config.stop_timeout_ms) };
        for name in &config.services {
            let kind = ServiceKind::from_name(name).ok_or_else(|| ServiceError::Runtime(format!("unknown service {name}")))?;
            let child = service_command(kind, config_path.as_deref(), 0)?
                .spawn()
                .map_err(|e| ServiceError::Runtime(format!("cannot start {kind}: {e}")))?;
            tracing::info!("{kind} started (pid {})", child.id());
            roster.spawned(kind, child.id());
            children.procs.push((kind, child));
        }
        let deadline_ns = config.heartbeat_deadline_ms * 1_000_000;
        let started = Instant::now();
        let mut announced = false;
        let ctx_instance = ctx.ipc.instance().to_string();
        let result = ctx.serve(mode, &[health.listener()], |counters| {
            let now = monotonic_ns();
            counters.received += health.drain(|h| {
                if roster.heartbeat(&h, now)
                    && let Ok(kind) = ServiceKind::try_from(h.service)
                {
                    tracing::info!("{kind} ready (pid {}, generation {})", h.pid, h.generation);
                }
            })?;
            if !announced && roster.all_ready(now, deadline_ns) {
                announced = true;
                tracing::info!("deployment `{}` ready in {} ms", ctx_instance, started.elapsed().as_millis());
            }
            if !announced && started.elapsed() > Duration::from_millis(config.ready_timeout_ms) {
                return Err(ServiceError::Runtime(format!(
                    "not every service was ready within {} ms",
                    config.ready_timeout_ms
                )));
            }
            for (kind, child) in children.procs.iter_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    return Err(ServiceError::Runtime(format!(
                        "{kind} (pid {}) exited unexpectedly ({status}); stopping the deployment",
                        child.id()
                    )));
                }
            }
            Ok(Flow::Continue)
        });
        children.stop_all();
        let cleanup = evcatch_runtime::Ipc::cleanup_domain(ctx.ipc.config(), Some(ctx.ipc.node()));
        tracing::info!(
            dead_nodes = cleanup.dead_nodes,
            other_nodes_alive = cleanup.others_alive,
            segment_removed = cleanup.segment_removed,
            "shared memory cleaned"
        );
        for e in roster.entries() {
            if let Some(h) = e.last {
                tracing::info!(
                    received = h.received,
                    published = h.published,
                    dropped = h.dropped,
                    errors = h.errors,
                    "{} summary",
                    e.kind
                );
            }
        }
        result.map(|_| ())
    }
}
