//! The supervised processes: one slot per service, spawned, reaped, stopped in order.

use crate::availability::Availability;
use crate::policy::RestartTracker;
use evcatch_runtime::ServiceError;
use ipc_schema::ServiceKind;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// One service under supervision.
#[derive(Debug)]
pub struct Slot {
    /// Which service.
    pub kind: ServiceKind,
    /// The running process, if any.
    pub child: Option<Child>,
    /// Generation of the current (or next) process.
    pub generation: u32,
    /// Restart history under the service's policy.
    pub tracker: RestartTracker,
    /// When to start it again.
    pub restart_at: Option<Instant>,
    /// Why it went down last.
    pub last_cause: Option<String>,
    /// When it went down last (for the crash-to-ready time).
    pub down_at: Option<Instant>,
    /// Restarts so far.
    pub restarts: u32,
    /// Reported `Ready` since its last start.
    pub ready: bool,
    /// An operator asked for this exit (`ctl restart`, swap): not counted as a failure.
    pub requested_exit: bool,
    /// Executable override.
    pub exec: Option<PathBuf>,
    /// Time out of service after failures, for the run's verdict.
    pub availability: Availability,
}

/// The command that starts `kind`: `exec --config FILE`, or `<this exe> service <kind>` when
/// this is the `evcatch` multi-call binary, else the sibling `evcatch-<kind>` binary.
pub fn service_command(
    kind: ServiceKind,
    exec: Option<&Path>,
    config: Option<&Path>,
    generation: u32,
) -> Result<Command, ServiceError> {
    let mut cmd = match exec {
        Some(e) => Command::new(e),
        None => {
            let exe = std::env::current_exe()
                .map_err(|e| ServiceError::Runtime(format!("cannot find own executable: {e}")))?;
            if exe.file_stem().is_some_and(|n| n == "evcatch") {
                let mut c = Command::new(&exe);
                c.arg("service").arg(kind.as_str());
                c
            } else {
                Command::new(exe.with_file_name(format!("evcatch-{kind}")))
            }
        }
    };
    if let Some(p) = config {
        cmd.arg("--config").arg(p);
    }
    cmd.env(
        evcatch_runtime::service::GENERATION_ENV,
        generation.to_string(),
    );
    // A child must not outlive a supervisor that was killed (SIGKILL gives it no chance to
    // stop them): the kernel sends it SIGTERM when the supervisor dies.
    // SAFETY: prctl is async-signal-safe and touches only the child being started.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut cmd, || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    // Children must not talk to the supervisor's systemd notify socket.
    cmd.env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .env_remove("WATCHDOG_PID");
    Ok(cmd)
}

/// Describes an exit status for the log.
pub fn describe(status: &ExitStatus) -> (String, bool) {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(0), _) => ("exited cleanly (0)".into(), false),
        (Some(c), _) => (format!("exited with status {c}"), true),
        (None, Some(s)) => (format!("killed by signal {s}"), true),
        _ => (format!("ended ({status})"), true),
    }
}

/// Sends SIGTERM, waits up to `timeout`, then kills; always reaps.
pub fn stop(kind: ServiceKind, child: &mut Child, timeout: Duration) {
    if matches!(child.try_wait(), Ok(Some(_))) {
        return;
    }
    let pid = child.id() as libc::pid_t;
    // SAFETY: `pid` is our own unreaped child, so it cannot have been recycled.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let deadline = Instant::now() + timeout;
    loop {
        match child.try_wait() {
            Ok(Some(s)) => {
                tracing::info!("{kind} stopped ({s})");
                return;
            }
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(2)),
            _ => break,
        }
    }
    tracing::warn!("{kind} did not stop within {timeout:?}; killing it");
    let _ = child.kill();
    let _ = child.wait();
}

/// Kills at once (a hung process) and reaps.
pub fn kill(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// Every slot; dropping it stops and reaps all children in reverse start order.
#[derive(Debug)]
pub struct Children {
    /// In start order.
    pub slots: Vec<Slot>,
    /// SIGTERM → SIGKILL delay.
    pub stop_timeout: Duration,
}

impl Children {
    /// Stops every child, sinks first.
    pub fn stop_all(&mut self) {
        for slot in self.slots.iter_mut().rev() {
            slot.restart_at = None;
            if let Some(mut c) = slot.child.take() {
                stop(slot.kind, &mut c, self.stop_timeout);
            }
        }
    }

    /// The slot of `kind`.
    pub fn slot_mut(&mut self, kind: ServiceKind) -> Option<&mut Slot> {
        self.slots.iter_mut().find(|s| s.kind == kind)
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.stop_all();
    }
}
