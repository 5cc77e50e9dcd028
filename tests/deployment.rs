//! `evcatch run` as users start it: every service a separate process, a clean stop on SIGTERM
//! or SIGINT, a loud stop when a service dies, and nothing left behind either way.

use crate::harness::{Sandbox, process_exists};
use ipc_schema::channels::HealthCh;
use ipc_schema::{HealthState, ServiceKind};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Waits until every service (supervisor included) has published a `Ready` heartbeat; returns
/// each service's pid.
fn wait_until_ready(sb: &Sandbox, timeout: Duration) -> BTreeMap<String, u32> {
    let ipc = sb.ipc("test-watch");
    let health = ipc.inbox::<HealthCh>().expect("health inbox");
    let mut ready = BTreeMap::new();
    let start = Instant::now();
    while ready.len() < ServiceKind::ALL.len() {
        assert!(
            start.elapsed() < timeout,
            "not every service became ready: {ready:?}"
        );
        health
            .drain(|h| {
                if h.state == HealthState::Ready as u8 {
                    let kind = ServiceKind::try_from(h.service).expect("known service code");
                    ready.insert(kind.to_string(), h.pid);
                }
            })
            .expect("receive health");
        std::thread::sleep(Duration::from_millis(5));
    }
    ready
}

fn start_run(sb: &mut Sandbox) -> usize {
    let mut cmd = sb.evcatch();
    cmd.arg("run").arg("--config").arg(&sb.config);
    sb.spawn(cmd)
}

fn stops_cleanly_on(signal: libc::c_int) {
    let mut sb = Sandbox::new("");
    let run = start_run(&mut sb);
    let pids = wait_until_ready(&sb, Duration::from_secs(30));
    assert_eq!(pids.len(), 6, "{pids:?}");
    assert_eq!(
        pids["supervisor"],
        sb.pid(run),
        "the supervisor runs inside `evcatch run`"
    );
    let distinct: std::collections::BTreeSet<_> = pids.values().collect();
    assert_eq!(
        distinct.len(),
        6,
        "every service is its own process: {pids:?}"
    );

    sb.signal(run, signal);
    let done = sb.wait(run, Duration::from_secs(20));
    assert!(
        done.status.success(),
        "exit {:?}; stderr:\n{}",
        done.status,
        done.stderr
    );
    for (name, pid) in &pids {
        assert!(
            !process_exists(*pid),
            "{name} (pid {pid}) still runs after the stop"
        );
    }
    assert!(
        sb.shm_entries().is_empty(),
        "the supervisor left {:?}",
        sb.shm_entries()
    );
    for name in ["camera", "tracker", "predictor", "planner", "franka"] {
        assert!(
            done.stderr
                .contains(&format!("{name} stopped (exit status: 0)")),
            "{name}: {}",
            done.stderr
        );
    }
    sb.finish();
}

#[test]
fn run_starts_every_service_as_a_process_and_stops_cleanly_on_sigterm() {
    stops_cleanly_on(libc::SIGTERM);
}

#[test]
fn run_stops_cleanly_on_ctrl_c() {
    stops_cleanly_on(libc::SIGINT);
}

#[test]
fn a_service_dying_past_its_restart_intensity_stops_the_deployment_loudly_and_leaks_nothing() {
    // Intensity 0: the first death is one too many.
    let mut sb = Sandbox::new("[supervisor.restart]\nintensity = 0\n");
    let run = start_run(&mut sb);
    let pids = wait_until_ready(&sb, Duration::from_secs(30));
    // SAFETY: the pid was just reported alive by its own heartbeat.
    unsafe { libc::kill(pids["tracker"] as libc::pid_t, libc::SIGKILL) };
    let done = sb.wait(run, Duration::from_secs(20));
    assert_eq!(done.status.code(), Some(1), "stderr:\n{}", done.stderr);
    let last = done
        .stderr_lines()
        .last()
        .map(|s| s.to_string())
        .unwrap_or_default();
    assert!(
        last.contains("tracker")
            && last.contains("killed by signal 9")
            && last.contains("giving up"),
        "{last}"
    );
    for (name, pid) in &pids {
        assert!(!process_exists(*pid), "{name} (pid {pid}) still runs");
    }
    // The supervisor itself cleaned the dead tracker's resources and the domain segment.
    assert!(
        sb.shm_entries().is_empty(),
        "the supervisor left {:?}",
        sb.shm_entries()
    );
    sb.finish();
}

#[test]
fn run_stops_by_itself_after_duration() {
    let mut sb = Sandbox::new("");
    let mut cmd = sb.evcatch();
    cmd.args(["run", "--duration", "1.5", "--config"])
        .arg(&sb.config);
    let t = Instant::now();
    let done = sb.run(cmd, Duration::from_secs(30));
    assert!(done.status.success(), "{}", done.stderr);
    assert!(t.elapsed() >= Duration::from_millis(1500));
    assert!(done.stderr.contains("ready in"), "{}", done.stderr);
    sb.finish();
}

/// A service run on its own (a per-service systemd unit) used to leave iceoryx2's per-domain
/// segment in /dev/shm on every exit; the last node of a domain now removes it.
#[test]
fn a_service_run_on_its_own_leaves_nothing_in_shared_memory() {
    let mut sb = Sandbox::new("");
    let mut cmd = sb.evcatch();
    cmd.args(["service", "tracker", "--config"]).arg(&sb.config);
    let tracker = sb.spawn_logged(cmd, "tracker");
    let start = Instant::now();
    while !sb.log("tracker", "err").contains("tracker ready") {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the tracker never got ready: {}",
            sb.log("tracker", "err")
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        !sb.shm_entries().is_empty(),
        "a live service has its domain in /dev/shm"
    );
    sb.signal(tracker, libc::SIGTERM);
    assert!(sb.wait_logged(tracker, Duration::from_secs(20)).success());
    assert!(
        sb.shm_entries().is_empty(),
        "left in /dev/shm: {:?}",
        sb.shm_entries()
    );
    sb.finish();
}
