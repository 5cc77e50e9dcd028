//! The systemd deployment: every unit file in deploy/systemd passes `systemd-analyze verify`,
//! the units agree with deploy/evcatch.toml and with each other, and the services speak
//! sd_notify to the socket systemd names: READY=1 when their loop runs, WATCHDOG=1 with the
//! heartbeats, STOPPING=1 on shutdown, and under `evcatch run` only the supervisor, once the
//! whole deployment is ready.

use crate::harness::Sandbox;
use std::collections::BTreeMap;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

const UNIT_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/systemd");
const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/evcatch.toml");
/// Where the units expect the binary (README.md's install step).
const INSTALLED_BINARY: &str = "/usr/local/bin/evcatch";
/// The services of the deployment, in the supervisor's start order.
const SERVICES: [&str; 5] = ["camera", "tracker", "predictor", "planner", "franka"];

static NEXT: AtomicU32 = AtomicU32::new(0);

/// A fresh scratch folder (removed on drop).
struct Scratch(PathBuf);

impl Scratch {
    fn new(what: &str) -> Scratch {
        let n = NEXT.fetch_add(1, Ordering::SeqCst);
        let dir =
            std::env::temp_dir().join(format!("evcatch-systemd-{}-{n}-{what}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create a scratch folder");
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs a systemd tool; a missing tool fails the test with the package to install.
fn systemd_tool(tool: &str, args: &[&str], cwd: &Path) -> Output {
    Command::new(tool)
        .args(args)
        .current_dir(cwd)
        .env("SYSTEMD_LOG_COLOR", "0")
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run `{tool}` ({e}): install the Debian package `systemd` \
                 (apt-get install -y --no-install-recommends systemd); .ci/run does"
            )
        })
}

/// Copies deploy/systemd (files and drop-in folders) into `to`, with every ExecStart= pointing
/// at the binary under test: `verify` fails a unit whose command does not exist.
fn copy_units(to: &Path) {
    fn copy(from: &Path, to: &Path) {
        for entry in std::fs::read_dir(from).expect("read deploy/systemd") {
            let path = entry.expect("a folder entry").path();
            let target = to.join(path.file_name().expect("a file name"));
            if path.is_dir() {
                std::fs::create_dir_all(&target).expect("create a drop-in folder");
                copy(&path, &target);
            } else {
                let text = std::fs::read_to_string(&path).expect("read a unit file");
                std::fs::write(
                    &target,
                    text.replace(INSTALLED_BINARY, env!("CARGO_BIN_EXE_evcatch")),
                )
                .expect("write a unit copy");
            }
        }
    }
    copy(Path::new(UNIT_DIR), to);
}

/// What `systemd-analyze verify` says about `units` (paths, or unit names looked up in
/// `dir`): its exit status and its findings.
///
/// What is checked and what is not, so the test verifies syntax and not this machine:
/// - `verify` parses every line of the unit, its drop-ins and the units it names, and warns
///   about unknown keys, bad values and missing commands. Unknown keys and bad values are
///   only warnings (exit status 0), so any output line that names one of our units or the
///   scratch folder counts as a finding, not just the exit status.
/// - It does not resolve `User=`/`Group=` (the evcatch user need not exist here), does not
///   create the paths of `ReadWritePaths=`, and needs no running systemd (a container is fine).
/// - `--man=no`: `Documentation=man:` pages would otherwise be looked up with man(1), which a
///   CI machine need not have. Output lines about other units of the machine (none are
///   expected) are shown but not counted: the machine's own units are not ours to fix.
fn verify(dir: &Path, units: &[String]) -> (bool, Vec<String>, String) {
    let mut args = vec!["verify", "--man=no"];
    args.extend(units.iter().map(String::as_str));
    let out = systemd_tool("systemd-analyze", &args, dir);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let dir_text = dir.display().to_string();
    let findings = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter(|l| l.contains(&dir_text) || l.contains("evcatch"))
        .map(str::to_string)
        .collect();
    (out.status.success(), findings, text)
}

/// The unit files (and template instances) to verify, as paths in `dir`.
fn units_to_verify(dir: &Path) -> Vec<String> {
    let mut units = vec![];
    for entry in std::fs::read_dir(dir).expect("read the unit copies") {
        let name = entry
            .expect("a folder entry")
            .file_name()
            .to_string_lossy()
            .into_owned();
        if !(name.ends_with(".service") || name.ends_with(".target")) {
            continue;
        }
        if name.ends_with("@.service") {
            // A template is verified through its instances: that expands %i and reads the
            // instance's drop-ins (the start order).
            let stem = name.trim_end_matches("@.service");
            units.extend(SERVICES.iter().map(|s| {
                dir.join(format!("{stem}@{s}.service"))
                    .display()
                    .to_string()
            }));
        }
        units.push(dir.join(&name).display().to_string());
    }
    units.sort();
    units
}

#[test]
fn every_unit_file_passes_systemd_analyze_verify() {
    let scratch = Scratch::new("verify");
    copy_units(&scratch.0);
    let units = units_to_verify(&scratch.0);
    for expected in [
        "evcatch.service",
        "evcatch.target",
        "evcatch-service@.service",
        "evcatch-service@camera.service",
    ] {
        assert!(
            units.iter().any(|u| u.ends_with(&format!("/{expected}"))),
            "{expected} not verified: {units:?}"
        );
    }
    for unit in &units {
        let (ok, findings, text) = verify(&scratch.0, std::slice::from_ref(unit));
        assert!(
            ok && findings.is_empty(),
            "systemd-analyze verify {unit}:\n{text}"
        );
        if !text.trim().is_empty() {
            eprintln!("systemd-analyze verify {unit} (not about our units):\n{text}");
        }
    }
}

#[test]
fn verify_reports_broken_units() {
    let scratch = Scratch::new("broken");
    copy_units(&scratch.0);
    // A fatal problem: the command does not exist (exit status non-zero).
    let broken = scratch.0.join("evcatch-broken.service");
    std::fs::write(
        &broken,
        "[Service]\nType=notfy\nExecStart=/nonexistent/evcatch run\nWatchdogSecs=2s\n",
    )
    .expect("write");
    let (ok, findings, text) = verify(&scratch.0, &[broken.display().to_string()]);
    assert!(
        !ok,
        "verify accepted a unit whose command is missing:\n{text}"
    );
    for what in ["notfy", "WatchdogSecs", "/nonexistent/evcatch"] {
        assert!(
            findings.iter().any(|l| l.contains(what)),
            "{what} not reported: {findings:?}"
        );
    }
    // Only warnings (exit status 0): a typo in one of our real units must still fail the check.
    let unit = scratch.0.join("evcatch.service");
    let text = std::fs::read_to_string(&unit).expect("read");
    std::fs::write(&unit, text.replace("NotifyAccess=main", "NotifyAcess=main")).expect("write");
    let (_, findings, text) = verify(&scratch.0, &[unit.display().to_string()]);
    assert!(
        findings.iter().any(|l| l.contains("NotifyAcess")),
        "a typo went unnoticed:\n{text}"
    );
    // And a broken drop-in of a template instance.
    let dropin = scratch
        .0
        .join("evcatch-service@tracker.service.d/order.conf");
    std::fs::write(
        &dropin,
        "[Unit]\nAfter=evcatch-service@camera.service\nAftr=evcatch.service\n",
    )
    .expect("write");
    let instance = scratch
        .0
        .join("evcatch-service@tracker.service")
        .display()
        .to_string();
    let (_, findings, text) = verify(&scratch.0, &[instance]);
    assert!(
        findings.iter().any(|l| l.contains("Aftr")),
        "a broken drop-in went unnoticed:\n{text}"
    );
}

#[test]
fn the_tmpfiles_entry_creates_the_iceoryx2_root_for_the_service_user() {
    let scratch = Scratch::new("tmpfiles");
    let root = scratch.0.join("root");
    std::fs::create_dir_all(root.join("etc")).expect("mkdir etc");
    std::fs::create_dir_all(root.join("tmp")).expect("mkdir tmp");
    // `--root` resolves users in the root's own /etc/passwd: an `evcatch` with our own ids, so
    // the chown works without privileges.
    // SAFETY: geteuid/getegid cannot fail.
    let (uid, gid) = unsafe { (libc::geteuid(), libc::getegid()) };
    std::fs::write(
        root.join("etc/passwd"),
        format!("evcatch:x:{uid}:{gid}::/nonexistent:/usr/sbin/nologin\n"),
    )
    .expect("passwd");
    std::fs::write(root.join("etc/group"), format!("evcatch:x:{gid}:\n")).expect("group");
    let entry = std::fs::read_to_string(Path::new(UNIT_DIR).join("evcatch.tmpfiles"))
        .expect("read evcatch.tmpfiles");
    let mut child = Command::new("systemd-tmpfiles")
        .arg("--create")
        .arg(format!("--root={}", root.display()))
        .arg("-")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| {
            panic!("cannot run systemd-tmpfiles ({e}): install the Debian package `systemd`")
        });
    std::io::Write::write_all(&mut child.stdin.take().expect("stdin"), entry.as_bytes())
        .expect("feed the entry");
    let out = child.wait_with_output().expect("systemd-tmpfiles");
    assert!(
        out.status.success() && out.stderr.is_empty(),
        "systemd-tmpfiles: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta = std::fs::metadata(root.join("tmp/iceoryx2")).expect("the iceoryx2 root was created");
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    assert!(meta.is_dir());
    assert_eq!(meta.permissions().mode() & 0o7777, 0o750);
    assert_eq!((meta.uid(), meta.gid()), (uid, gid));
    // The units' writable paths name the same folder as iceoryx2.toml's root.
    let iceoryx2 = std::fs::read_to_string(Path::new(UNIT_DIR).join("../iceoryx2.toml"))
        .expect("read iceoryx2.toml");
    assert!(
        iceoryx2.contains("root-path = \"/tmp/iceoryx2/\""),
        "iceoryx2.toml's root-path moved: update the units"
    );
}

/// `[Section]` → key → values (a key may repeat) of a unit file; comments dropped.
fn parse_unit(path: &Path) -> BTreeMap<String, BTreeMap<String, Vec<String>>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    let mut section = String::new();
    for line in text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#') && !l.starts_with(';'))
    {
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = s.to_string();
        } else if let Some((k, v)) = line.split_once('=') {
            out.entry(section.clone())
                .or_default()
                .entry(k.trim().to_string())
                .or_default()
                .push(v.trim().to_string());
        }
    }
    out
}

/// A systemd time span of the forms the units use: `2s`, `100ms`, `1min`.
fn span(v: &str) -> Duration {
    let split = v.find(|c: char| !c.is_ascii_digit()).unwrap_or(v.len());
    let (n, unit) = v.split_at(split);
    let n: u64 = n.parse().unwrap_or_else(|_| panic!("time span {v}"));
    match unit {
        "ms" => Duration::from_millis(n),
        "" | "s" => Duration::from_secs(n),
        "min" => Duration::from_secs(60 * n),
        _ => panic!("time span {v}: unit {unit} not handled here"),
    }
}

/// `key = N` of `[section]` in deploy/evcatch.toml.
fn config_ms(section: &str, key: &str) -> u64 {
    let text = std::fs::read_to_string(CONFIG).expect("read deploy/evcatch.toml");
    let mut current = "";
    for line in text.lines().map(str::trim) {
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = s;
        } else if current == section
            && let Some((k, v)) = line.split_once('=')
            && k.trim() == key
        {
            let v = v.split('#').next().unwrap_or("").trim();
            return v
                .parse()
                .unwrap_or_else(|_| panic!("[{section}] {key} = {v} is not a number"));
        }
    }
    panic!("deploy/evcatch.toml has no [{section}] {key}: the units' timeouts are derived from it");
}

#[test]
fn the_units_agree_with_the_config_and_with_each_other() {
    let dir = Path::new(UNIT_DIR);
    let supervised = parse_unit(&dir.join("evcatch.service"));
    let template = parse_unit(&dir.join("evcatch-service@.service"));
    let one = |u: &BTreeMap<String, BTreeMap<String, Vec<String>>>, key: &str| -> String {
        let v = u
            .get("Service")
            .and_then(|s| s.get(key))
            .unwrap_or_else(|| panic!("[Service] {key} missing"));
        assert_eq!(v.len(), 1, "{key} given {} times", v.len());
        v[0].clone()
    };
    for u in [&supervised, &template] {
        assert_eq!(one(u, "Type"), "notify");
        assert_eq!(one(u, "NotifyAccess"), "main");
        assert_eq!(one(u, "Restart"), "on-failure");
    }
    assert!(one(&supervised, "ExecStart").starts_with(&format!(
        "{INSTALLED_BINARY} run --config /etc/evcatch/evcatch.toml"
    )));
    assert!(one(&template, "ExecStart").starts_with(&format!(
        "{INSTALLED_BINARY} service %i --config /etc/evcatch/evcatch.toml"
    )));
    assert_eq!(
        one(&supervised, "KillMode"),
        "mixed",
        "the supervisor stops its children itself, in order"
    );

    // The watchdog must allow at least two heartbeats (the services warn otherwise).
    let heartbeat = Duration::from_millis(config_ms("deployment", "heartbeat_ms"));
    for u in [&supervised, &template] {
        let watchdog = span(&one(u, "WatchdogSec"));
        assert!(
            watchdog >= 2 * heartbeat,
            "WatchdogSec={watchdog:?} < 2 × heartbeat_ms ({heartbeat:?})"
        );
    }
    // The supervisor must get to stop every child (one after the other) and to wait for
    // every service's readiness before systemd gives up.
    let stop_timeout = Duration::from_millis(config_ms("supervisor", "stop_timeout_ms"));
    let ready_timeout = Duration::from_millis(config_ms("supervisor", "ready_timeout_ms"));
    assert!(span(&one(&supervised, "TimeoutStopSec")) > stop_timeout * SERVICES.len() as u32);
    assert!(span(&one(&supervised, "TimeoutStartSec")) > ready_timeout);
    assert!(span(&one(&template, "TimeoutStopSec")) > stop_timeout);

    // The same hardening in both units (everything from User= on in [Service]).
    let hardening = [
        "User",
        "Group",
        "UMask",
        "RemoveIPC",
        "PrivateTmp",
        "ProtectSystem",
        "ReadWritePaths",
        "ProtectHome",
        "NoNewPrivileges",
        "CapabilityBoundingSet",
        "RestrictSUIDSGID",
        "RestrictRealtime",
        "LimitRTPRIO",
        "LimitMEMLOCK",
        "ProtectKernelTunables",
        "ProtectKernelModules",
        "ProtectKernelLogs",
        "ProtectControlGroups",
        "ProtectClock",
        "ProtectHostname",
        "ProtectProc",
        "LockPersonality",
        "MemoryDenyWriteExecute",
        "RestrictNamespaces",
        "RestrictAddressFamilies",
        "SystemCallArchitectures",
        "SystemCallFilter",
        "SystemCallErrorNumber",
    ];
    for key in hardening {
        assert_eq!(
            one(&supervised, key),
            one(&template, key),
            "{key} differs between the two units"
        );
    }
    for (key, value) in [
        ("RemoveIPC", "no"),
        ("PrivateTmp", "no"),
        ("UMask", "0007"),
        ("ProtectSystem", "strict"),
    ] {
        assert_eq!(one(&supervised, key), value, "{key}");
    }
    let rw = one(&supervised, "ReadWritePaths");
    assert!(
        rw.split_whitespace().any(|p| p == "/tmp/iceoryx2")
            && rw.split_whitespace().any(|p| p == "/dev/shm"),
        "{rw}"
    );
    let allow = one(&supervised, "RestrictAddressFamilies");
    assert!(
        allow.split_whitespace().any(|f| f == "AF_UNIX"),
        "notify, journal and iceoryx2 events need AF_UNIX: {allow}"
    );

    // The target starts the five in the supervisor's order: each instance after the one before.
    let target = parse_unit(&dir.join("evcatch.target"));
    let wants: Vec<String> = target["Unit"]["Wants"]
        .iter()
        .flat_map(|v| v.split_whitespace().map(String::from))
        .collect();
    let instances: Vec<String> = SERVICES
        .iter()
        .map(|s| format!("evcatch-service@{s}.service"))
        .collect();
    assert_eq!(wants, instances);
    for pair in SERVICES.windows(2) {
        let dropin =
            parse_unit(&dir.join(format!("evcatch-service@{}.service.d/order.conf", pair[1])));
        assert_eq!(
            dropin["Unit"]["After"],
            [format!("evcatch-service@{}.service", pair[0])],
            "{} starts after {}",
            pair[1],
            pair[0]
        );
    }
}

/// A notification socket bound by the test, as systemd would bind it for a unit.
struct NotifySocket {
    socket: UnixDatagram,
    /// Every datagram so far, in order.
    got: Vec<String>,
    /// The value for `$NOTIFY_SOCKET`.
    env: String,
}

impl NotifySocket {
    fn abstract_socket() -> NotifySocket {
        use std::os::linux::net::SocketAddrExt;
        let name = format!(
            "evcatch-test-notify-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::SeqCst)
        );
        let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes())
            .expect("an abstract address");
        let socket = UnixDatagram::bind_addr(&addr).expect("bind the abstract notify socket");
        NotifySocket::with(socket, format!("@{name}"))
    }

    fn path_socket(path: &Path) -> NotifySocket {
        let socket = UnixDatagram::bind(path).expect("bind the notify socket");
        NotifySocket::with(socket, path.display().to_string())
    }

    fn with(socket: UnixDatagram, env: String) -> NotifySocket {
        socket
            .set_read_timeout(Some(Duration::from_millis(20)))
            .expect("set a read timeout");
        NotifySocket {
            socket,
            got: vec![],
            env,
        }
    }

    /// Receives until a datagram has the line `line` (true) or `timeout` passes (false).
    fn wait_for(&mut self, line: &str, timeout: Duration) -> bool {
        let start = Instant::now();
        let mut buf = [0u8; 4096];
        loop {
            if let Ok(n) = self.socket.recv(&mut buf) {
                let msg = String::from_utf8_lossy(&buf[..n]).into_owned();
                let found = msg.lines().any(|l| l == line);
                self.got.push(msg);
                if found {
                    return true;
                }
            } else if start.elapsed() > timeout {
                return false;
            }
        }
    }

    /// Receives what is still queued.
    fn drain(&mut self) {
        let mut buf = [0u8; 4096];
        while let Ok(n) = self.socket.recv(&mut buf) {
            self.got
                .push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    }

    /// How many datagrams had the line `line`.
    fn count(&self, line: &str) -> usize {
        self.got
            .iter()
            .filter(|m| m.lines().any(|l| l == line))
            .count()
    }

    /// Index of the first datagram with the line `line`.
    fn first(&self, line: &str) -> Option<usize> {
        self.got.iter().position(|m| m.lines().any(|l| l == line))
    }
}

/// Runs `evcatch <args> --config <sandbox>` as a systemd unit's main process would be run.
fn start_notified(
    sb: &mut Sandbox,
    args: &[&str],
    notify: &NotifySocket,
    watchdog_usec: &str,
) -> usize {
    let mut cmd = sb.evcatch();
    cmd.args(args).arg("--config").arg(&sb.config);
    cmd.env("NOTIFY_SOCKET", &notify.env)
        .env("WATCHDOG_USEC", watchdog_usec)
        .env_remove("WATCHDOG_PID");
    sb.spawn(cmd)
}

#[test]
fn a_service_notifies_ready_then_watchdog_then_stopping() {
    let mut sb = Sandbox::new("");
    let mut notify = NotifySocket::abstract_socket();
    let tracker = start_notified(&mut sb, &["service", "tracker"], &notify, "2000000");
    assert!(
        notify.wait_for("READY=1", Duration::from_secs(30)),
        "no READY=1: {:?}",
        notify.got
    );
    let ready = notify.first("READY=1").expect("READY=1");
    assert!(
        notify.got[ready].contains("STATUS=ready: "),
        "{:?}",
        notify.got[ready]
    );
    assert!(
        notify.wait_for("WATCHDOG=1", Duration::from_secs(5)),
        "no WATCHDOG=1 after READY=1: {:?}",
        notify.got
    );
    sb.signal(tracker, libc::SIGTERM);
    assert!(
        notify.wait_for("STOPPING=1", Duration::from_secs(10)),
        "no STOPPING=1 after SIGTERM: {:?}",
        notify.got
    );
    let done = sb.wait(tracker, Duration::from_secs(10));
    assert!(done.status.success(), "{}", done.stderr);
    notify.drain();
    assert_eq!(notify.count("READY=1"), 1, "{:?}", notify.got);
    assert_eq!(notify.count("STOPPING=1"), 1, "{:?}", notify.got);
    let first_ping = notify.first("WATCHDOG=1").expect("a ping");
    assert!(
        first_ping > ready,
        "a ping before READY=1 would arm the watchdog during start: {:?}",
        notify.got
    );
    let stopping = notify.first("STOPPING=1").expect("STOPPING=1");
    assert_eq!(
        stopping,
        notify.got.len() - 1,
        "nothing after STOPPING=1: {:?}",
        notify.got
    );
    assert!(
        !done.stderr.contains("watchdog"),
        "no watchdog warning at 2 s: {}",
        done.stderr
    );
    sb.finish();
}

#[test]
fn a_heartbeat_too_slow_for_the_watchdog_is_warned_about() {
    let mut sb = Sandbox::new("");
    let mut notify = NotifySocket::abstract_socket();
    // The sandbox beats every 20 ms; a 30 ms watchdog leaves no room for one late beat.
    let tracker = start_notified(&mut sb, &["service", "tracker"], &notify, "30000");
    assert!(
        notify.wait_for("READY=1", Duration::from_secs(30)),
        "no READY=1: {:?}",
        notify.got
    );
    sb.signal(tracker, libc::SIGTERM);
    let done = sb.wait(tracker, Duration::from_secs(10));
    assert!(done.status.success(), "{}", done.stderr);
    assert!(
        done.stderr
            .contains("longer than half the systemd watchdog"),
        "{}",
        done.stderr
    );
    sb.finish();
}

#[test]
fn under_evcatch_run_only_the_supervisor_notifies_once_the_deployment_is_ready() {
    let mut sb = Sandbox::new("");
    let mut notify = NotifySocket::path_socket(&sb.dir.join("notify.sock"));
    let run = start_notified(&mut sb, &["run"], &notify, "2000000");
    assert!(
        notify.wait_for("READY=1", Duration::from_secs(60)),
        "no READY=1: {:?}",
        notify.got
    );
    let ready = notify.first("READY=1").expect("READY=1");
    assert!(
        notify.got[ready].contains("STATUS=deployment `"),
        "READY=1 must be the deployment's: {:?}",
        notify.got[ready]
    );
    assert!(
        notify.wait_for("WATCHDOG=1", Duration::from_secs(5)),
        "no WATCHDOG=1: {:?}",
        notify.got
    );
    // Children that inherited NOTIFY_SOCKET would each send their own READY=1 by now.
    std::thread::sleep(Duration::from_millis(300));
    sb.signal(run, libc::SIGTERM);
    assert!(
        notify.wait_for("STOPPING=1", Duration::from_secs(20)),
        "no STOPPING=1: {:?}",
        notify.got
    );
    let done = sb.wait(run, Duration::from_secs(30));
    assert!(done.status.success(), "{}", done.stderr);
    notify.drain();
    assert_eq!(
        notify.count("READY=1"),
        1,
        "only the supervisor may notify: {:?}",
        notify.got
    );
    assert_eq!(notify.count("STOPPING=1"), 1, "{:?}", notify.got);
    assert!(
        notify.first("WATCHDOG=1").expect("a ping") > ready,
        "{:?}",
        notify.got
    );
    assert!(
        done.stderr.contains("ready in"),
        "the supervisor logs the deployment's readiness: {}",
        done.stderr
    );
    sb.finish();
}
