//! systemd's service notifications (sd_notify(3)): `READY=1`, `WATCHDOG=1`, `STOPPING=1` and a
//! human `STATUS=` line, sent only when systemd asked for them through `$NOTIFY_SOCKET`.
//!
//! Written by hand over std's `UnixDatagram` rather than with the `sd-notify` crate. The crate
//! would cost nothing worth counting (0.5.0 needs only `libc`, which the runtime links anyway;
//! it compiles in 1.9 s; a clean `cargo build -p evcatch-runtime --release` takes 578 s wall,
//! 192 s CPU, on the 2-core "Intel(R) Xeon(R) Processor" (AVX-512, KVM) under a load of 10–13
//! from other builds), but it would serve users worse, because 0.5.0:
//! - cannot reach an abstract socket: it `connect`s to `$NOTIFY_SOCKET` as a path, so `@name`
//!   (sd_notify(3)'s abstract namespace, which older systemd versions used for every unit) is
//!   taken for a relative file `@name`, `READY=1` never arrives and systemd kills the unit at
//!   `TimeoutStartSec=`; std reaches it through `SocketAddrExt::from_abstract_name`;
//! - takes `WATCHDOG_USEC=0` for a zero-length watchdog and an unreadable `WATCHDOG_PID` for
//!   this process, where sd_watchdog_enabled(3) reports no watchdog ([`watchdog_timeout`]);
//! - blocks without a bound if systemd's socket queue is full, where a notification here gives
//!   up after 20 ms so the service loop never stalls on it;
//! - passes a status with a newline on as is, which starts a new `KEY=` line;
//! - reads `$NOTIFY_SOCKET` on every call, so tests would have to set environment variables in
//!   a multi-threaded test process (`set_var` is `unsafe` in edition 2024 for exactly that
//!   reason) instead of handing [`Notifier::new`] the socket they bound.
//!
//! The protocol itself is one datagram of newline-separated `KEY=VALUE` lines sent to the
//! socket `$NOTIFY_SOCKET` names (a path, or `@name` for Linux's abstract namespace): a few
//! dozen lines.
//!
//! When notifications go out:
//! - `READY=1` with the first `Ready` heartbeat: where `serve`/`run_timed` (or the FCI loop)
//!   enter their loop. Not for the supervisor: it is ready when its whole deployment is, and
//!   its shell calls [`ready`] then.
//! - `WATCHDOG=1` with every heartbeat after `READY=1`, when `$WATCHDOG_USEC` is set for this
//!   process. Never before: systemd arms the watchdog on the first ping even while the unit is
//!   still starting, and a service may take longer than the watchdog to load its model;
//!   `TimeoutStartSec=` guards the start instead.
//! - `STOPPING=1` once, when the service loop ends (before the supervisor stops its children,
//!   which takes longer than the watchdog; systemd disarms the watchdog on `STOPPING=1`).
//! - `STATUS=` with `READY`/`STOPPING` and at most once a second with the heartbeats
//!   (`systemctl status` shows it).
//!
//! A failed send never fails the service: it is logged at debug level and the service goes on.

use crate::clock::monotonic_ns;
use crate::heartbeat::Counters;
use ipc_schema::{HealthState, ServiceKind};
use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// The socket systemd listens on for this unit's notifications.
pub const NOTIFY_SOCKET_ENV: &str = "NOTIFY_SOCKET";
/// The watchdog timeout systemd expects pings within, µs (`WatchdogSec=`).
pub const WATCHDOG_USEC_ENV: &str = "WATCHDOG_USEC";
/// The pid the watchdog applies to (systemd sets it to the unit's main process).
pub const WATCHDOG_PID_ENV: &str = "WATCHDOG_PID";
/// What a process that starts other services must remove from their environment: the
/// children are not the unit's main process, and with `NotifyAccess=main` systemd would only
/// log and drop their messages (or worse, with `NotifyAccess=all`, take a child's `READY=1`
/// for the deployment's).
pub const CHILD_ENV_REMOVE: [&str; 3] = [NOTIFY_SOCKET_ENV, WATCHDOG_USEC_ENV, WATCHDOG_PID_ENV];

/// How often heartbeats refresh `STATUS=` at most.
const STATUS_EVERY_NS: u64 = 1_000_000_000;
/// The longest a notification may block the service loop (PID 1 reads its socket promptly;
/// this only bounds a pathological stall).
const SEND_TIMEOUT: Duration = Duration::from_millis(20);

/// The socket address `$NOTIFY_SOCKET` names: `/path` or `@abstract-name`.
pub fn parse_address(value: &OsStr) -> Result<SocketAddr, String> {
    let bytes = value.as_bytes();
    match bytes.first() {
        Some(b'/') => {
            SocketAddr::from_pathname(value).map_err(|e| format!("{}: {e}", value.display()))
        }
        Some(b'@') if bytes.len() > 1 => {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(&bytes[1..])
                .map_err(|e| format!("{}: {e}", value.display()))
        }
        // systemd ≥ 254 may also pass `vsock:…` (to a VM's host); nothing here runs in one.
        _ => Err(format!(
            "`{}` is neither an absolute path nor an @abstract name",
            value.display()
        )),
    }
}

/// The watchdog timeout for process `pid`, from `$WATCHDOG_USEC` and `$WATCHDOG_PID` (None:
/// not set, not a positive number, or meant for another process).
pub fn watchdog_timeout(
    usec: Option<&OsStr>,
    watchdog_pid: Option<&OsStr>,
    pid: u32,
) -> Option<Duration> {
    let usec: u64 = usec?.to_str()?.parse().ok().filter(|&u| u > 0)?;
    if let Some(p) = watchdog_pid
        && p.to_str().and_then(|s| s.parse::<u32>().ok()) != Some(pid)
    {
        return None;
    }
    Some(Duration::from_micros(usec))
}

/// The one-line status shown by `systemctl status`.
pub fn status_line(state: HealthState, counters: &Counters) -> String {
    format!(
        "{state}: {} received, {} published, {} dropped, {} errors",
        counters.received, counters.published, counters.dropped, counters.errors
    )
}

/// A connection to systemd's notification socket.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    address: SocketAddr,
    label: String,
    watchdog: Option<Duration>,
    ready: AtomicBool,
    stopping: AtomicBool,
    failing: AtomicBool,
    next_status_ns: AtomicU64,
}

impl Notifier {
    /// A notifier sending to `address` (`/path` or `@abstract`); `watchdog` is the timeout
    /// systemd enforces (None: send no `WATCHDOG=1`).
    pub fn new(address: &OsStr, watchdog: Option<Duration>) -> Result<Notifier, String> {
        let parsed = parse_address(address)?;
        let socket = UnixDatagram::unbound()
            .map_err(|e| format!("cannot create a unix datagram socket: {e}"))?;
        // A stall here would stall the service loop; std's sockets are close-on-exec already.
        let _ = socket.set_write_timeout(Some(SEND_TIMEOUT));
        Ok(Notifier {
            socket,
            address: parsed,
            label: address.display().to_string(),
            watchdog,
            ready: AtomicBool::new(false),
            stopping: AtomicBool::new(false),
            failing: AtomicBool::new(false),
            next_status_ns: AtomicU64::new(0),
        })
    }

    /// The notifier systemd asked for in this process's environment, if any.
    pub fn from_env() -> Option<Notifier> {
        let address = std::env::var_os(NOTIFY_SOCKET_ENV)?;
        let watchdog = watchdog_timeout(
            std::env::var_os(WATCHDOG_USEC_ENV).as_deref(),
            std::env::var_os(WATCHDOG_PID_ENV).as_deref(),
            std::process::id(),
        );
        match Notifier::new(&address, watchdog) {
            Ok(n) => {
                tracing::debug!(socket = %n.label, ?watchdog, "systemd notifications enabled");
                Some(n)
            }
            Err(e) => {
                tracing::debug!("systemd notifications disabled: ${NOTIFY_SOCKET_ENV}: {e}");
                None
            }
        }
    }

    /// The watchdog timeout systemd enforces, if it asked for pings.
    pub fn watchdog(&self) -> Option<Duration> {
        self.watchdog
    }

    /// True once `READY=1` was sent.
    pub fn is_ready(&self) -> bool {
        self.ready.load(Ordering::SeqCst)
    }

    /// Sends one datagram; a failure is logged at debug level (once until a send succeeds).
    pub fn send(&self, message: &str) -> bool {
        match self.socket.send_to_addr(message.as_bytes(), &self.address) {
            Ok(_) => {
                if self.failing.swap(false, Ordering::SeqCst) {
                    tracing::debug!(socket = %self.label, "systemd notifications work again");
                }
                true
            }
            Err(e) => {
                if !self.failing.swap(true, Ordering::SeqCst) {
                    tracing::debug!(socket = %self.label, "systemd notification failed: {e}");
                }
                false
            }
        }
    }

    /// `READY=1` with `status`, once; later calls do nothing.
    pub fn ready(&self, status: &str) {
        if !self.ready.swap(true, Ordering::SeqCst) {
            self.send(&format!("READY=1\nSTATUS={}", one_line(status)));
            self.next_status_ns
                .store(monotonic_ns() + STATUS_EVERY_NS, Ordering::SeqCst);
        }
    }

    /// `STOPPING=1` with `status`, once; later calls do nothing.
    pub fn stopping(&self, status: &str) {
        if !self.stopping.swap(true, Ordering::SeqCst) {
            self.send(&format!("STOPPING=1\nSTATUS={}", one_line(status)));
        }
    }

    /// `STATUS=` alone.
    pub fn status(&self, status: &str) {
        self.send(&format!("STATUS={}", one_line(status)));
    }

    /// What one heartbeat of service `kind` in `state` tells systemd: `READY=1` with the first
    /// `Ready` (except for the supervisor, see the module doc), `STOPPING=1` with `Stopping`,
    /// and in between `WATCHDOG=1` (if enabled) plus a `STATUS=` at most once a second.
    pub fn beat(&self, kind: ServiceKind, state: HealthState, counters: &Counters) {
        if self.stopping.load(Ordering::SeqCst) {
            return;
        }
        match state {
            HealthState::Stopping => {
                self.stopping(&status_line(state, counters));
                return;
            }
            HealthState::Ready if kind != ServiceKind::Supervisor && !self.is_ready() => {
                self.ready(&status_line(state, counters));
                return;
            }
            _ => {}
        }
        let ping = self.watchdog.is_some() && self.is_ready();
        let now = monotonic_ns();
        let status_due = now >= self.next_status_ns.load(Ordering::SeqCst);
        if status_due {
            self.next_status_ns
                .store(now + STATUS_EVERY_NS, Ordering::SeqCst);
        }
        // Before READY the supervisor's heartbeats say `Ready` (its own loop runs) while systemd
        // still waits for the deployment: show "starting" until then.
        let shown = if self.is_ready() {
            state
        } else {
            HealthState::Starting
        };
        let message = match (ping, status_due) {
            (true, true) => format!("WATCHDOG=1\nSTATUS={}", status_line(shown, counters)),
            (true, false) => "WATCHDOG=1".to_string(),
            (false, true) => format!("STATUS={}", status_line(shown, counters)),
            (false, false) => return,
        };
        self.send(&message);
    }
}

/// A status value must stay on its line: a newline would start a new `KEY=`.
fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

static GLOBAL: OnceLock<Option<Notifier>> = OnceLock::new();

/// This process's notifier (read from the environment on first use), if systemd asked for one.
pub fn global() -> Option<&'static Notifier> {
    GLOBAL.get_or_init(Notifier::from_env).as_ref()
}

/// Tells systemd this process is ready (`READY=1`), once. The supervisor calls it when every
/// service of its deployment is ready; other services need not (their first `Ready` heartbeat
/// does it).
pub fn ready(status: &str) {
    if let Some(n) = global() {
        n.ready(status);
    }
}

/// Tells systemd this process is shutting down (`STOPPING=1`), once.
pub fn stopping(status: &str) {
    if let Some(n) = global() {
        n.stopping(status);
    }
}

/// Sets the status `systemctl status` shows.
pub fn status(status: &str) {
    if let Some(n) = global() {
        n.status(status);
    }
}

/// Warns if heartbeats of `period` are too slow for systemd's watchdog (they must come at
/// least twice per timeout, so one late beat is not a kill).
pub fn check_heartbeat_period(period: Duration) {
    if let Some(watchdog) = global().and_then(Notifier::watchdog)
        && period * 2 > watchdog
    {
        tracing::warn!(
            "the heartbeat period ({period:?}, [deployment] heartbeat_ms) is longer than half the systemd watchdog \
             ({watchdog:?}, WatchdogSec=): raise WatchdogSec= or lower heartbeat_ms"
        );
    }
}

/// The heartbeat's hook (see [`Notifier::beat`]).
pub(crate) fn on_beat(kind: ServiceKind, state: HealthState, counters: &Counters) {
    if let Some(n) = global() {
        n.beat(kind, state, counters);
    }
}

/// The service loop has ended: `STOPPING=1` (before the slow part of a shutdown).
pub(crate) fn on_loop_exit(counters: &Counters) {
    stopping(&status_line(HealthState::Stopping, counters));
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::ffi::OsStrExt;
    use std::path::PathBuf;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("evcatch-notify-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create a scratch dir");
        dir
    }

    /// Every datagram waiting on `rx` (none left after a short wait).
    fn drain(rx: &UnixDatagram) -> Vec<String> {
        rx.set_read_timeout(Some(Duration::from_millis(100)))
            .expect("set a read timeout");
        let mut out = vec![];
        let mut buf = [0u8; 4096];
        while let Ok(n) = rx.recv(&mut buf) {
            out.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        out
    }

    fn counters() -> Counters {
        Counters {
            received: 1234,
            published: 1230,
            dropped: 4,
            errors: 0,
        }
    }

    /// The life of a tracker as systemd sees it, on an already bound receiver.
    fn lifecycle(rx: &UnixDatagram, address: &OsStr) {
        let n = Notifier::new(address, Some(Duration::from_secs(2))).expect("notifier");
        let c = counters();
        n.beat(ServiceKind::Tracker, HealthState::Starting, &c);
        let starting = drain(rx);
        assert!(
            starting
                .iter()
                .all(|m| !m.contains("READY=1") && !m.contains("WATCHDOG=1")),
            "{starting:?}"
        );
        n.beat(ServiceKind::Tracker, HealthState::Ready, &c);
        assert_eq!(
            drain(rx),
            ["READY=1\nSTATUS=ready: 1234 received, 1230 published, 4 dropped, 0 errors"]
        );
        n.beat(ServiceKind::Tracker, HealthState::Ready, &c);
        n.beat(ServiceKind::Tracker, HealthState::Ready, &c);
        assert_eq!(
            drain(rx),
            ["WATCHDOG=1", "WATCHDOG=1"],
            "a ping per heartbeat, status at most once a second"
        );
        n.ready("again");
        assert!(drain(rx).is_empty(), "READY=1 is sent once");
        n.beat(ServiceKind::Tracker, HealthState::Stopping, &c);
        n.beat(ServiceKind::Tracker, HealthState::Ready, &c);
        n.stopping("again");
        assert_eq!(
            drain(rx),
            ["STOPPING=1\nSTATUS=stopping: 1234 received, 1230 published, 4 dropped, 0 errors"]
        );
    }

    #[test]
    fn a_path_socket_gets_ready_watchdog_and_stopping() {
        let dir = scratch("path");
        let path = dir.join("notify.sock");
        let rx = UnixDatagram::bind(&path).expect("bind a path socket");
        lifecycle(&rx, path.as_os_str());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_abstract_socket_gets_ready_watchdog_and_stopping() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("evcatch-notify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).expect("abstract address");
        let rx = UnixDatagram::bind_addr(&addr).expect("bind an abstract socket");
        lifecycle(&rx, OsStr::new(&format!("@{name}")));
    }

    #[test]
    fn the_supervisor_is_ready_only_when_told_and_pings_only_after() {
        let dir = scratch("supervisor");
        let path = dir.join("notify.sock");
        let rx = UnixDatagram::bind(&path).expect("bind");
        let n = Notifier::new(path.as_os_str(), Some(Duration::from_secs(2))).expect("notifier");
        let c = counters();
        n.beat(ServiceKind::Supervisor, HealthState::Ready, &c);
        n.beat(ServiceKind::Supervisor, HealthState::Ready, &c);
        let before = drain(&rx);
        assert!(
            before.iter().all(|m| m.starts_with("STATUS=starting")),
            "{before:?}"
        );
        n.ready("deployment `evcatch` ready");
        n.beat(ServiceKind::Supervisor, HealthState::Ready, &c);
        assert_eq!(
            drain(&rx),
            ["READY=1\nSTATUS=deployment `evcatch` ready", "WATCHDOG=1"]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn without_a_watchdog_no_pings_are_sent() {
        let dir = scratch("nowatchdog");
        let path = dir.join("notify.sock");
        let rx = UnixDatagram::bind(&path).expect("bind");
        let n = Notifier::new(path.as_os_str(), None).expect("notifier");
        let c = counters();
        for _ in 0..3 {
            n.beat(ServiceKind::Camera, HealthState::Ready, &c);
        }
        let got = drain(&rx);
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].starts_with("READY=1\n"), "{got:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_socket_never_fails_the_caller() {
        let dir = scratch("missing");
        let n = Notifier::new(
            dir.join("nobody.sock").as_os_str(),
            Some(Duration::from_secs(1)),
        )
        .expect("notifier");
        assert!(!n.send("READY=1"));
        n.ready("ready");
        n.beat(ServiceKind::Tracker, HealthState::Ready, &counters());
        n.stopping("stopping");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn addresses_are_paths_or_abstract_names() {
        use std::os::linux::net::SocketAddrExt;
        let p = parse_address(OsStr::new("/run/systemd/notify")).expect("path");
        assert_eq!(
            p.as_pathname(),
            Some(std::path::Path::new("/run/systemd/notify"))
        );
        let a = parse_address(OsStr::new("@/org/freedesktop/systemd1/notify/1")).expect("abstract");
        assert_eq!(
            a.as_abstract_name(),
            Some(b"/org/freedesktop/systemd1/notify/1".as_slice())
        );
        for bad in ["", "@", "relative.sock", "vsock:2:1234"] {
            assert!(parse_address(OsStr::new(bad)).is_err(), "{bad:?} accepted");
        }
        assert!(
            parse_address(OsStr::from_bytes(b"/a\0b")).is_err(),
            "NUL in a path"
        );
    }

    #[test]
    fn the_watchdog_is_for_this_process_only() {
        let s = |v: &'static str| Some(OsStr::new(v));
        assert_eq!(
            watchdog_timeout(s("2000000"), None, 7),
            Some(Duration::from_secs(2))
        );
        assert_eq!(
            watchdog_timeout(s("2000000"), s("7"), 7),
            Some(Duration::from_secs(2))
        );
        assert_eq!(
            watchdog_timeout(s("2000000"), s("8"), 7),
            None,
            "another process's watchdog"
        );
        assert_eq!(watchdog_timeout(s("0"), None, 7), None);
        assert_eq!(watchdog_timeout(s("soon"), None, 7), None);
        assert_eq!(watchdog_timeout(None, s("7"), 7), None);
    }

    #[test]
    fn a_status_stays_on_one_line() {
        assert_eq!(one_line("a\nb\rc"), "a b c");
    }
}
