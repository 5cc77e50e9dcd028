//! The supervisor's process shell: spawn, watch (exits, heartbeats), restart by policy, serve
//! the control service, report throws, and stop everything in order.

use crate::children::{Children, Slot, describe, kill, service_command, stop};
pub use crate::config::SupervisorConfig;
use crate::policy::{Decision, RestartTracker};
use crate::roster::{Roster, ServiceStatus};
use crate::throws::ThrowReport;
use evcatch_runtime::control::ControlServer;
use evcatch_runtime::{
    Flow, Ipc, ServiceContext, ServiceError, ServiceShell, monotonic_ns, signals,
};
use ipc_schema::channels::{Commands, HealthCh, Outcomes};
use ipc_schema::{ControlCommand, ControlRequest, ServiceKind};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Environment variable: stop the deployment after this many judged throws (`evcatch run
/// --throws N`).
pub const STOP_AFTER_THROWS_ENV: &str = "EVCATCH_STOP_AFTER_THROWS";

/// How often the supervisor removes the resources of dead nodes it did not spawn.
const DEAD_NODE_SWEEP: Duration = Duration::from_secs(5);

/// `evcatch-supervisor` / `evcatch service supervisor` / `evcatch run`.
#[derive(Debug)]
pub struct SupervisorShell;

/// The supervisor's state (the hot-swap code works on it too).
pub(crate) struct Supervisor {
    pub(crate) config: SupervisorConfig,
    pub(crate) config_path: Option<PathBuf>,
    pub(crate) children: Children,
    pub(crate) roster: Roster,
    iceoryx2: iceoryx2::config::Config,
    epoch: Instant,
    pub(crate) swap: crate::swap::SwapState,
    /// `run --throws N`: stop after N judged throws.
    stop_after: Option<u32>,
}

impl Supervisor {
    pub(crate) fn now_ms(&self) -> u64 {
        self.epoch.elapsed().as_millis() as u64
    }

    fn spawn(&mut self, i: usize) -> Result<(), ServiceError> {
        let now_ms = self.now_ms();
        let slot = &mut self.children.slots[i];
        let child = service_command(
            slot.kind,
            slot.exec.as_deref(),
            self.config_path.as_deref(),
            slot.generation,
        )?
        .spawn()
        .map_err(|e| ServiceError::Runtime(format!("cannot start {}: {e}", slot.kind)))?;
        tracing::info!(
            "{} started (pid {}, generation {})",
            slot.kind,
            child.id(),
            slot.generation
        );
        self.roster.spawned(slot.kind, child.id());
        slot.availability.started(now_ms);
        slot.child = Some(child);
        slot.ready = false;
        slot.restart_at = None;
        Ok(())
    }

    /// A child is gone (already reaped): clean its iceoryx2 leftovers and apply the policy.
    /// `hung_ms`: it was killed after this long without a heartbeat.
    fn went_down(
        &mut self,
        i: usize,
        cause: String,
        abnormal: bool,
        hung_ms: Option<u64>,
    ) -> Result<(), ServiceError> {
        let cleaned = Ipc::cleanup_dead_nodes(&self.iceoryx2);
        let now_ms = self.now_ms();
        let slot = &mut self.children.slots[i];
        slot.child = None;
        slot.ready = false;
        slot.down_at = Some(Instant::now());
        slot.last_cause = Some(cause.clone());
        if std::mem::take(&mut slot.requested_exit) {
            slot.generation += 1;
            slot.restart_at = Some(Instant::now());
            tracing::info!(
                dead_nodes_cleaned = cleaned,
                "{} {cause} on request: restarting now",
                slot.kind
            );
            return Ok(());
        }
        let decision = slot.tracker.exited(now_ms, abnormal);
        // Out of service until it is ready again: a failure, or an unasked clean exit its policy
        // restarts (one that exits 0 at once and is restarted in a loop never serves).
        if abnormal || matches!(decision, Decision::RestartAfter(_)) {
            slot.availability.failed(now_ms, hung_ms);
        }
        match decision {
            Decision::RestartAfter(ms) => {
                slot.generation += 1;
                slot.restarts += 1;
                slot.restart_at = Some(Instant::now() + Duration::from_millis(ms));
                tracing::warn!(
                    dead_nodes_cleaned = cleaned,
                    restart = slot.restarts,
                    "{} {cause}: restarting in {ms} ms",
                    slot.kind
                );
                Ok(())
            }
            Decision::Leave => {
                tracing::warn!(
                    "{} {cause}: its policy ({:?}) does not restart it",
                    slot.kind,
                    slot.tracker.policy().restart
                );
                // `run --throws N` waits for verdicts that need the camera's truth and the
                // Franka's referee: without them for good it would wait for ever.
                if self.stop_after.is_some()
                    && matches!(slot.kind, ServiceKind::Camera | ServiceKind::Franka)
                {
                    return Err(ServiceError::Runtime(format!(
                        "{} {cause} and its policy does not restart it: no more throws can be judged",
                        slot.kind
                    )));
                }
                Ok(())
            }
            Decision::GiveUp(reason) => Err(ServiceError::Runtime(format!(
                "{} {cause}; {reason}: giving up, stopping the deployment",
                slot.kind
            ))),
        }
    }

    /// Reaps exits, kills hung services, starts due restarts.
    fn watch(&mut self, deadline_ns: u64) -> Result<(), ServiceError> {
        let now_ns = monotonic_ns();
        for i in 0..self.children.slots.len() {
            let slot = &mut self.children.slots[i];
            let kind = slot.kind;
            let Some(child) = slot.child.as_mut() else {
                continue;
            };
            // During a hand-over the old predictor's exit is the swap's business; a hang is
            // not: it would hold the swap (and every prediction) for ever. Killed, it counts as
            // exited and the new one takes over.
            if kind == ServiceKind::Predictor && self.swap.handing_over() {
                if self.roster.status(kind, now_ns, deadline_ns) == Some(ServiceStatus::Late) {
                    tracing::warn!(
                        "predictor (pid {}) sent no heartbeat for {} ms during the hand-over (hung): killed; the new one takes over",
                        child.id(),
                        deadline_ns / 1_000_000
                    );
                    kill(child);
                    Ipc::cleanup_dead_nodes(&self.iceoryx2);
                    let now_ms = self.now_ms();
                    self.children.slots[i]
                        .availability
                        .failed(now_ms, Some(deadline_ns / 1_000_000));
                }
                continue;
            }
            // Going down before the hand-over ends a swap: its policy restarts the predictor.
            let swap_ends = kind == ServiceKind::Predictor && self.swap.in_progress();
            if let Ok(Some(status)) = child.try_wait() {
                if status.code() == Some(2) {
                    // Exit 2 is a config error (a file it names, a bad value): restarting cannot
                    // fix it, so the deployment stops with the same code instead of looping.
                    slot.child = None;
                    return Err(ServiceError::Config(evcatch_runtime::ConfigError::Section {
                        path: self.config_path.clone().unwrap_or_else(|| "<defaults>".into()),
                        section: kind.as_str().to_string(),
                        message: "the service exited with status 2, a config error (its own line is above, if it printed one); not restarted".into(),
                    }));
                }
                let (cause, abnormal) = describe(&status);
                if swap_ends {
                    crate::swap::abort(
                        self,
                        "the running predictor went down before the hand-over",
                    );
                }
                self.went_down(
                    i,
                    format!("(pid {}) {cause}", child_id(&self.children.slots[i])),
                    abnormal,
                    None,
                )?;
                continue;
            }
            if slot.ready
                && self.roster.status(kind, now_ns, deadline_ns) == Some(ServiceStatus::Late)
            {
                let pid = child.id();
                kill(child);
                if swap_ends {
                    crate::swap::abort(self, "the running predictor hung before the hand-over");
                }
                self.went_down(
                    i,
                    format!(
                        "(pid {pid}) sent no heartbeat for {} ms (hung): killed",
                        deadline_ns / 1_000_000
                    ),
                    true,
                    Some(deadline_ns / 1_000_000),
                )?;
            }
        }
        for i in 0..self.children.slots.len() {
            if self.children.slots[i]
                .restart_at
                .is_some_and(|t| Instant::now() >= t)
            {
                self.spawn(i)?;
            }
        }
        Ok(())
    }

    fn status_json(&self) -> String {
        let now_ns = monotonic_ns();
        let deadline_ns = self.config.heartbeat_deadline_ms * 1_000_000;
        let services: Vec<serde_json::Value> = self
            .children
            .slots
            .iter()
            .map(|s| {
                let entry = self.roster.entries().iter().find(|e| e.kind == s.kind);
                let last = entry.and_then(|e| e.last);
                serde_json::json!({
                    "service": s.kind.as_str(),
                    "pid": s.child.as_ref().map(|c| c.id()),
                    "generation": s.generation,
                    "status": match (&s.child, self.roster.status(s.kind, now_ns, deadline_ns)) {
                        (None, _) if s.restart_at.is_some() => "restarting".to_string(),
                        (None, _) => "stopped".to_string(),
                        (Some(_), Some(st)) => format!("{st:?}").to_lowercase(),
                        (Some(_), None) => "starting".to_string(),
                    },
                    "restarts": s.restarts,
                    "last_cause": s.last_cause,
                    "heartbeat_age_ms": entry.filter(|e| e.last.is_some()).map(|e| now_ns.saturating_sub(e.last_ns) / 1_000_000),
                    "received": last.map(|h| h.received),
                    "published": last.map(|h| h.published),
                    "dropped": last.map(|h| h.dropped),
                    "errors": last.map(|h| h.errors),
                })
            })
            .collect();
        serde_json::json!({
            "ok": true,
            "services": services,
            "swap": { "in_progress": self.swap.in_progress(), "completed": self.swap.completed, "last_result": self.swap.last_result },
        })
        .to_string()
    }

    fn control(&mut self, r: &ControlRequest) -> String {
        let fail = |m: String| serde_json::json!({ "ok": false, "error": m }).to_string();
        let Ok(cmd) = ControlCommand::try_from(r.command) else {
            return fail(format!("unknown command code {}", r.command));
        };
        match cmd {
            ControlCommand::Status => self.status_json(),
            ControlCommand::Stop => {
                tracing::info!("stop requested over the control service");
                signals::request_shutdown();
                serde_json::json!({ "ok": true, "stopping": true }).to_string()
            }
            ControlCommand::Restart => {
                let Ok(kind) = ServiceKind::try_from(r.service) else {
                    return fail(format!("unknown service code {}", r.service));
                };
                // The swap replaces this very process: a restart now would be acknowledged
                // and then lost when the standby takes over.
                if kind == ServiceKind::Predictor && self.swap.in_progress() {
                    return fail(
                        "a swap of the predictor is in progress: restart it once the swap is done"
                            .into(),
                    );
                }
                let timeout = self.children.stop_timeout;
                let Some(slot) = self.children.slot_mut(kind) else {
                    return fail(format!("{kind} is not supervised here"));
                };
                match slot.child.as_mut() {
                    Some(child) => {
                        tracing::info!("{kind} restart requested over the control service");
                        slot.requested_exit = true;
                        stop(kind, child, timeout);
                        serde_json::json!({ "ok": true, "restarting": kind.as_str() }).to_string()
                    }
                    None => {
                        slot.restart_at = Some(Instant::now());
                        serde_json::json!({ "ok": true, "starting": kind.as_str() }).to_string()
                    }
                }
            }
            ControlCommand::Swap => crate::swap::request(self, r),
        }
    }
}

fn child_id(s: &Slot) -> u32 {
    s.child.as_ref().map_or(0, |c| c.id())
}

impl ServiceShell for SupervisorShell {
    const KIND: ServiceKind = ServiceKind::Supervisor;
    type Config = SupervisorConfig;

    fn run(ctx: &mut ServiceContext, config: SupervisorConfig) -> Result<(), ServiceError> {
        // Crash detection and restarts run on the loop's tick: keep it short.
        ctx.deployment.tick_ms = ctx.deployment.tick_ms.min(5);
        // Before any channel: a second supervisor of this instance says who runs it.
        let _instance = crate::instance_lock::acquire_for(&ctx.file, &ctx.deployment)
            .map_err(ServiceError::Runtime)?;
        let mode = ctx.wait_mode(config.wait);
        let health = ctx.ipc.inbox_for::<HealthCh>(mode)?;
        let outcomes = ctx.ipc.inbox_for::<Outcomes>(mode)?;
        let commands = ctx.ipc.inbox_for::<Commands>(mode)?;
        let control = ControlServer::new(&ctx.ipc)?;
        let stop_after: Option<u32> = std::env::var(STOP_AFTER_THROWS_ENV)
            .ok()
            .and_then(|v| v.parse().ok())
            .filter(|n| *n > 0);
        let mut sup = Supervisor {
            config_path: ctx
                .file
                .path()
                .exists()
                .then(|| ctx.file.path().to_path_buf()),
            children: Children {
                slots: vec![],
                stop_timeout: Duration::from_millis(config.stop_timeout_ms),
            },
            roster: Roster::new(),
            iceoryx2: ctx.ipc.config().clone(),
            epoch: Instant::now(),
            config: config.clone(),
            swap: crate::swap::SwapState::new(&ctx.ipc)?,
            stop_after,
        };
        for name in &config.services {
            let kind = ServiceKind::from_name(name)
                .ok_or_else(|| ServiceError::Runtime(format!("unknown service {name}")))?;
            sup.children.slots.push(Slot {
                kind,
                child: None,
                generation: 0,
                tracker: RestartTracker::new(config.policy(kind)),
                restart_at: None,
                last_cause: None,
                down_at: None,
                restarts: 0,
                ready: false,
                requested_exit: false,
                availability: Default::default(),
                exec: config
                    .exec
                    .get(name)
                    .map(|p| ctx.file.resolve(std::path::Path::new(p))),
            });
            let i = sup.children.slots.len() - 1;
            sup.spawn(i)?;
        }
        let restricted = Ipc::restrict_shm_permissions(ctx.ipc.config());
        tracing::debug!(
            files = restricted,
            "shared memory made private to its owner"
        );
        let deadline_ns = config.heartbeat_deadline_ms * 1_000_000;
        let started = Instant::now();
        let mut announced = false;
        let instance = ctx.ipc.instance().to_string();
        let iceoryx2_config = ctx.ipc.config().clone();
        let ctx_config = &iceoryx2_config;
        let mut report = ThrowReport::default();
        // Nodes of processes that are not our children (a crashed probe, a killed tool) leave
        // stale resources too: sweep them now and then.
        let mut last_sweep = Instant::now();
        let result = ctx.serve(mode, &[health.listener(), outcomes.listener()], |counters| {
            let now = monotonic_ns();
            let mut swap_error = None;
            counters.received += health.drain(|h| {
                if let Err(e) = crate::swap::on_health(&mut sup, &h) {
                    swap_error = Some(e);
                }
                if sup.roster.heartbeat(&h, now)
                    && let Ok(kind) = ServiceKind::try_from(h.service)
                {
                    let now_ms = sup.now_ms();
                    if let Some(slot) = sup.children.slot_mut(kind) {
                        slot.ready = true;
                        slot.tracker.ready(now_ms);
                        slot.availability.ready(now_ms);
                        match slot.down_at.take() {
                            Some(t) => tracing::info!(
                                "{kind} back (pid {}, generation {}) {} ms after it went down: {}",
                                h.pid,
                                h.generation,
                                t.elapsed().as_millis(),
                                slot.last_cause.as_deref().unwrap_or("")
                            ),
                            None => tracing::info!("{kind} ready (pid {}, generation {})", h.pid, h.generation),
                        }
                    }
                }
            })?;
            if let Some(e) = swap_error {
                return Err(e);
            }
            counters.received += commands.drain(|c| report.command(&c))?;
            counters.received += outcomes.drain(|o| report.outcome(&o))?;
            if !announced && sup.roster.all_ready(now, deadline_ns) {
                announced = true;
                tracing::info!("deployment `{instance}` ready in {} ms", started.elapsed().as_millis());
                evcatch_runtime::notify::ready(&format!("deployment `{instance}` ready"));
            }
            if !announced && started.elapsed() > Duration::from_millis(config.ready_timeout_ms) {
                let late: Vec<&str> = sup.children.slots.iter().filter(|s| !s.ready).map(|s| s.kind.as_str()).collect();
                return Err(ServiceError::Runtime(format!("not every service was ready within {} ms: {} not ready", config.ready_timeout_ms, late.join(", "))));
            }
            crate::swap::tick(&mut sup)?;
            sup.watch(deadline_ns)?;
            if last_sweep.elapsed() >= DEAD_NODE_SWEEP {
                last_sweep = Instant::now();
                let cleaned = Ipc::cleanup_dead_nodes(ctx_config);
                if cleaned > 0 {
                    tracing::info!(dead_nodes_cleaned = cleaned, "stale resources of dead nodes removed");
                }
            }
            control.serve(|r| sup.control(r))?;
            if stop_after.is_some_and(|n| report.judged() >= n as usize) {
                tracing::info!("{} throws judged: stopping", report.judged());
                return Ok(Flow::Stop);
            }
            Ok(Flow::Continue)
        });
        let run_ms = sup.now_ms();
        // A service still starting, or silent past half its deadline, is out of service now.
        let now_ns = monotonic_ns();
        for slot in sup.children.slots.iter_mut().filter(|s| s.child.is_some()) {
            let ready = slot.ready;
            let silent_ms = sup
                .roster
                .entries()
                .iter()
                .find(|e| e.kind == slot.kind && e.last.is_some())
                .map(|e| now_ns.saturating_sub(e.last_ns) / 1_000_000)
                .filter(|ms| *ms > config.heartbeat_deadline_ms / 2);
            // Not ready within a heartbeat deadline of its start: as out of service as a
            // ready one that silent would be.
            slot.availability
                .close(run_ms, ready, silent_ms, config.heartbeat_deadline_ms);
        }
        crate::swap::abort(&mut sup, "the supervisor is stopping");
        sup.children.stop_all();
        report.summary();
        let verdict = crate::availability::degraded(
            sup.children
                .slots
                .iter()
                .map(|s| (s.kind.as_str(), &s.availability, s.last_cause.as_deref())),
            run_ms,
        );
        let cleanup = Ipc::cleanup_domain(ctx.ipc.config(), Some(ctx.ipc.node()));
        tracing::info!(
            dead_nodes = cleanup.dead_nodes,
            other_nodes_alive = cleanup.others_alive,
            segment_removed = cleanup.segment_removed,
            "shared memory cleaned"
        );
        for e in sup.roster.entries() {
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
        result?;
        // The deployment ran its course, but a service spent too much of it out of service.
        verdict.map_or(Ok(()), |line| Err(ServiceError::Runtime(line)))
    }
}
