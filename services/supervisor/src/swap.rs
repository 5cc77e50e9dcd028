//! Hot-swap of the predictor, the supervisor's side.
//!
//! 1. `ctl swap` starts a new predictor (generation g+1) in standby: it receives the track
//!    channel's history (the trajectory in flight), runs every sample through its session like
//!    the running one, and publishes nothing.
//! 2. When it reports `Ready`, the supervisor publishes a `SwapOrder` with the hand-over
//!    sequence H: the next track sample (H = last + 1) when no throw is in flight, else a few
//!    samples ahead (H = last + 16), so the order usually reaches both predictors before H.
//! 3. The old predictor answers every sample before H and exits; the new one keeps holding.
//! 4. When the old one has exited, the supervisor publishes the second order (`retired`): the
//!    new one publishes its held answers from the first sample the old one did not answer (an
//!    order that reached the old one late lets it answer a few past H), and takes its slot.
//!    Every sample is answered once; the ones around the hand-over are published late by the
//!    time the old process takes to exit.
//!
//! If the new process dies or is not ready within `swap_timeout_ms`, it is stopped and the old
//! one, which never saw an order, keeps running. If the old one goes down before the
//! hand-over, the swap is given up and the restart policy brings a predictor back; if it hangs
//! after the order (no heartbeat for the deadline), it is killed and the new one takes over.
//! A supervisor that stops during a swap stops the standby too.

use crate::children::{service_command, stop};
use crate::shell::Supervisor;
use evcatch_runtime::{Inbox, Ipc, IpcError, Outbox, ServiceError, WaitMode};
use ipc_schema::channels::{SwapOrders, Track};
use ipc_schema::{
    ControlRequest, Health, HealthState, SWAP_PHASE_HAND_OVER, SWAP_PHASE_RETIRED, ServiceKind,
    Stamp, SwapOrder,
};
use std::process::Child;
use std::time::{Duration, Instant};

use evcatch_runtime::control::{PREDICTOR_MODEL_ENV as MODEL_ENV, SWAP_STANDBY_ENV as STANDBY_ENV};

/// Samples of look-ahead when a throw is in flight.
const AHEAD: u64 = 16;
/// A track sample younger than this means a throw is in flight.
const IN_FLIGHT: Duration = Duration::from_millis(200);
/// SIGTERM → SIGKILL delay for an old predictor that never reached the hand-over.
const RETIRE_TIMEOUT: Duration = Duration::from_millis(200);

#[derive(Debug)]
struct Pending {
    child: Child,
    generation: u32,
    deadline: Instant,
    handover: Option<u64>,
    started: Instant,
    /// When the hand-over was ordered.
    ordered_at: Option<Instant>,
    /// The standby's newest heartbeat: the roster starts watching it from there when it takes
    /// the slot (a hang right at the takeover was never detected).
    last_health: Option<Health>,
}

/// The swap in progress and the track position.
pub struct SwapState {
    orders: Outbox<SwapOrders>,
    track: Inbox<Track>,
    last_track: Option<(u64, Instant)>,
    pending: Option<Pending>,
    /// The last swap's result, for `ctl status`.
    pub last_result: Option<String>,
    /// Swaps completed.
    pub completed: u32,
}

impl std::fmt::Debug for SwapState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SwapState")
            .field("pending", &self.pending)
            .field("last_result", &self.last_result)
            .finish()
    }
}

impl SwapState {
    /// Opens the order channel and a busy-poll reader of the track channel.
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        Ok(SwapState {
            orders: ipc.outbox::<SwapOrders>()?,
            track: ipc.inbox_for::<Track>(WaitMode::BusyPoll)?,
            last_track: None,
            pending: None,
            last_result: None,
            completed: 0,
        })
    }

    /// Whether a swap is under way.
    pub fn in_progress(&self) -> bool {
        self.pending.is_some()
    }

    /// Whether the hand-over was ordered (the old predictor is about to exit).
    pub fn handing_over(&self) -> bool {
        self.pending.as_ref().is_some_and(|p| p.handover.is_some())
    }
}

fn json(ok: bool, fields: serde_json::Value) -> String {
    let mut v = fields;
    v["ok"] = serde_json::json!(ok);
    v.to_string()
}

/// `ctl swap predictor [model=…] [exec=…]`: starts the standby predictor.
pub(crate) fn request(sup: &mut Supervisor, r: &ControlRequest) -> String {
    if ServiceKind::try_from(r.service) != Ok(ServiceKind::Predictor) {
        return json(
            false,
            serde_json::json!({ "error": "only the predictor can be hot-swapped" }),
        );
    }
    if sup.swap.pending.is_some() {
        return json(
            false,
            serde_json::json!({ "error": "a swap is already in progress" }),
        );
    }
    let Some(text) = r.arg_text() else {
        return json(
            false,
            serde_json::json!({ "error": "argument is not UTF-8" }),
        );
    };
    let (mut model, mut exec) = (None, None);
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        match line.split_once('=') {
            Some(("model", v)) => model = Some(v.to_string()),
            Some(("exec", v)) => exec = Some(std::path::PathBuf::from(v)),
            _ => {
                return json(
                    false,
                    serde_json::json!({ "error": format!("bad argument `{line}` (model=PATH, exec=PATH)") }),
                );
            }
        }
    }
    let config_path = sup.config_path.clone();
    let Some(slot) = sup.children.slot_mut(ServiceKind::Predictor) else {
        return json(
            false,
            serde_json::json!({ "error": "no predictor is supervised here" }),
        );
    };
    if slot.child.is_none() || !slot.ready {
        return json(
            false,
            serde_json::json!({ "error": "the predictor is not running and ready" }),
        );
    }
    let generation = slot.generation + 1;
    let exec = exec.or_else(|| slot.exec.clone());
    let mut cmd = match service_command(
        ServiceKind::Predictor,
        exec.as_deref(),
        config_path.as_deref(),
        generation,
    ) {
        Ok(c) => c,
        Err(e) => return json(false, serde_json::json!({ "error": e.to_string() })),
    };
    cmd.env(STANDBY_ENV, "1");
    if let Some(m) = &model {
        cmd.env(MODEL_ENV, m);
    }
    match cmd.spawn() {
        Ok(child) => {
            tracing::info!(generation, model = ?model, "swap: predictor (pid {}) starting in standby", child.id());
            let deadline = Instant::now() + Duration::from_millis(sup.config.swap_timeout_ms);
            sup.swap.pending = Some(Pending {
                child,
                generation,
                deadline,
                handover: None,
                started: Instant::now(),
                last_health: None,
                ordered_at: None,
            });
            json(
                true,
                serde_json::json!({ "swap": "started", "generation": generation }),
            )
        }
        Err(e) => json(
            false,
            serde_json::json!({ "error": format!("cannot start the new predictor: {e}") }),
        ),
    }
}

/// One of the two orders of a hot-swap.
fn order(
    old_generation: u32,
    new_generation: u32,
    handover_sequence: u64,
    phase: u32,
) -> SwapOrder {
    SwapOrder {
        stamp: Stamp::default(),
        old_generation,
        new_generation,
        handover_sequence,
        phase,
        _pad: [0; 4],
    }
}

/// Every heartbeat: the standby predictor's `Ready` triggers the hand-over order.
pub(crate) fn on_health(sup: &mut Supervisor, h: &Health) -> Result<(), ServiceError> {
    let Some(p) = sup.swap.pending.as_mut() else {
        return Ok(());
    };
    if h.pid == p.child.id() {
        p.last_health = Some(*h);
    }
    if p.handover.is_some() || h.pid != p.child.id() || h.state != HealthState::Ready as u8 {
        return Ok(());
    }
    let old = sup
        .children
        .slot_mut(ServiceKind::Predictor)
        .map_or(0, |s| s.generation);
    let handover = match sup.swap.last_track {
        Some((seq, at)) if at.elapsed() < IN_FLIGHT => seq + AHEAD,
        Some((seq, _)) => seq + 1,
        None => 0,
    };
    sup.swap
        .orders
        .publish(order(old, p.generation, handover, SWAP_PHASE_HAND_OVER))?;
    p.handover = Some(handover);
    p.ordered_at = Some(Instant::now());
    tracing::info!(
        old,
        new = p.generation,
        handover,
        "swap: standby ready after {} ms; hand-over ordered",
        p.started.elapsed().as_millis()
    );
    Ok(())
}

/// Gives a swap in progress up: its standby is stopped (the supervisor stops, or the running
/// predictor went down before the hand-over and its restart policy takes over); nothing
/// without one.
pub(crate) fn abort(sup: &mut Supervisor, why: &str) {
    let Some(mut p) = sup.swap.pending.take() else {
        return;
    };
    // Short: the supervisor loop (heartbeats of every other service) waits meanwhile.
    stop(
        ServiceKind::Predictor,
        &mut p.child,
        Duration::from_millis(500),
    );
    let msg = format!(
        "failed: {why} (the new predictor, generation {}, was stopped)",
        p.generation
    );
    tracing::error!("swap {msg}");
    sup.swap.last_result = Some(msg);
}

/// Every loop: follow the track, time out a standby, commit when the old predictor has exited.
pub(crate) fn tick(sup: &mut Supervisor) -> Result<(), ServiceError> {
    while let Some(s) = sup.swap.track.receive()? {
        sup.swap.last_track = Some((s.sequence, Instant::now()));
    }
    let now_ms = sup.now_ms();
    let Some(p) = sup.swap.pending.as_mut() else {
        return Ok(());
    };
    if let Ok(Some(status)) = p.child.try_wait() {
        let msg = format!("failed: the new predictor exited ({status}); the old one keeps running");
        tracing::error!("swap {msg}");
        sup.swap.last_result = Some(msg);
        sup.swap.pending = None;
        return Ok(());
    }
    match p.handover {
        None if Instant::now() > p.deadline => {
            let why = format!(
                "the new predictor was not ready within {} ms; the old one keeps running",
                sup.config.swap_timeout_ms
            );
            abort(sup, &why);
        }
        None => {}
        Some(handover) => {
            let stop_timeout = sup.children.stop_timeout;
            let Some(slot) = sup.children.slot_mut(ServiceKind::Predictor) else {
                return Ok(());
            };
            let old_done = match slot.child.as_mut() {
                Some(c) => matches!(c.try_wait(), Ok(Some(_))),
                None => true,
            };
            // The old one exits at the hand-over sample; a throw that ended before it leaves
            // it waiting for the next throw (2.7 s seen, up to the 30 s fallback once the
            // simulated throws are done). Once the track has been quiet since the order, no
            // sample before the hand-over can still come, and every answer of the old one
            // was read by the new one long ago: retire it now.
            let quiet = |at: Instant| at.elapsed() >= IN_FLIGHT;
            let idle = p.ordered_at.is_some_and(quiet)
                && sup.swap.last_track.is_none_or(|(_, at)| quiet(at));
            if !old_done && (idle || Instant::now() > p.deadline + Duration::from_secs(30)) {
                // Briefly: the supervisor loop, every other service's heartbeat, waits
                // meanwhile.
                if let Some(c) = slot.child.as_mut() {
                    stop(ServiceKind::Predictor, c, stop_timeout.min(RETIRE_TIMEOUT));
                }
            } else if !old_done {
                return Ok(());
            }
            let old_generation = slot.generation;
            let p = sup.swap.pending.take().expect("checked above");
            sup.swap.orders.publish(order(
                old_generation,
                p.generation,
                handover,
                SWAP_PHASE_RETIRED,
            ))?;
            let took = p.started.elapsed().as_millis();
            slot.generation = p.generation;
            slot.ready = true;
            slot.availability.ready(now_ms);
            slot.last_cause = Some("replaced by hot-swap".into());
            let pid = p.child.id();
            slot.child = Some(p.child);
            sup.roster.spawned(ServiceKind::Predictor, pid);
            if let Some(h) = &p.last_health {
                // Ready since its standby start: watched for hangs from now on.
                sup.roster.heartbeat(h, evcatch_runtime::monotonic_ns());
            }
            sup.swap.completed += 1;
            let msg = format!(
                "done: generation {} (pid {pid}) answers from track sample {handover}, {took} ms after the request",
                slot.generation
            );
            tracing::info!("swap {msg}");
            sup.swap.last_result = Some(msg);
        }
    }
    Ok(())
}
