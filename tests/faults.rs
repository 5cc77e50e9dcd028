//! Fault tests of a whole supervised deployment (`evcatch run`): every service killed with
//! SIGKILL in turn comes back and the next throw is judged; 20 predictor hot-swaps during
//! throws lose and duplicate no prediction; shared memory is private to its user; nothing is
//! left behind.

use crate::harness::Sandbox;
use ipc_schema::channels::{Outcomes, Predictions, Track};
use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The two deployments of this file would fight for the 2 cores: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

// A generous heartbeat deadline: debug builds of three test binaries share 2 cores, and a
// late heartbeat would count as a hang (an extra restart this test did not cause).
const DEPLOYMENT: &str = "[predictor]\nmodel = \"physics\"\n[planner]\nstrategy = \"closed-loop\"\n[franka]\nstate_every_ticks = 10\n[camera.sim]\nfirst_throw_s = 0.3\nseed = 21\n[supervisor]\nheartbeat_deadline_ms = 3000\n";

fn try_ctl(sb: &Sandbox, args: &[&str]) -> Option<serde_json::Value> {
    let out = sb
        .evcatch()
        .arg("ctl")
        .args(args)
        .arg("--config")
        .arg(&sb.config)
        .output()
        .expect("run ctl");
    if !out.status.success() {
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

fn ctl(sb: &Sandbox, args: &[&str]) -> serde_json::Value {
    try_ctl(sb, args).unwrap_or_else(|| {
        panic!(
            "ctl {args:?} failed; supervisor log:\n{}",
            sb.log("run", "err")
        )
    })
}

type Services = BTreeMap<String, (u64, u64, String)>;

/// Service name → (pid, generation, status), if the supervisor answers.
fn try_services(sb: &Sandbox) -> Option<Services> {
    let v = try_ctl(sb, &["status"])?;
    Some(
        v["services"]
            .as_array()?
            .iter()
            .map(|s| {
                let name = s["service"].as_str().expect("name").to_string();
                (
                    name,
                    (
                        s["pid"].as_u64().unwrap_or(0),
                        s["generation"].as_u64().unwrap_or(0),
                        s["status"].as_str().unwrap_or("").to_string(),
                    ),
                )
            })
            .collect(),
    )
}

fn services(sb: &Sandbox) -> Services {
    try_services(sb).unwrap_or_else(|| {
        panic!(
            "ctl status failed; supervisor log:\n{}",
            sb.log("run", "err")
        )
    })
}

fn wait_all_ready(sb: &Sandbox, timeout: Duration) -> Services {
    let start = Instant::now();
    loop {
        if let Some(s) =
            try_services(sb).filter(|s| s.len() == 5 && s.values().all(|v| v.2 == "ready"))
        {
            return s;
        }
        assert!(
            start.elapsed() < timeout,
            "deployment not ready within {timeout:?}; supervisor log:\n{}",
            sb.log("run", "err")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn start(sb: &mut Sandbox) -> usize {
    let mut cmd = sb.evcatch();
    cmd.args(["run", "--config"]).arg(&sb.config);
    sb.spawn_logged(cmd, "run")
}

fn stop(sb: &mut Sandbox, run: usize) {
    ctl(sb, &["stop"]);
    let status = sb.wait_logged(run, Duration::from_secs(20));
    assert!(
        status.success(),
        "run exit {status}; stderr:\n{}",
        sb.log("run", "err")
    );
    // The supervisor itself cleaned up: nothing of the deployment is left before the harness
    // does its own check.
    assert!(
        sb.shm_entries().is_empty(),
        "left in /dev/shm after a clean stop: {:?}",
        sb.shm_entries()
    );
}

#[test]
fn every_service_killed_in_turn_comes_back_and_the_next_throw_is_judged() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(DEPLOYMENT);
    let run = start(&mut sb);
    let mut before = wait_all_ready(&sb, Duration::from_secs(20));
    // Shared memory is readable and writable by its owner only.
    let entries = sb.shm_entries();
    assert!(!entries.is_empty());
    for e in &entries {
        let mode = std::fs::metadata(format!("/dev/shm/{e}"))
            .expect("shm entry")
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "{e} is accessible to others: {mode:o}");
    }
    let ipc = sb.ipc("test-faults");
    let outcomes = ipc.inbox::<Outcomes>().expect("outcomes");
    let mut next_hits = vec![];
    for service in ["camera", "tracker", "predictor", "planner", "franka"] {
        let (pid, generation, _) = before[service].clone();
        // SAFETY: kill(2) with a pid the supervisor reported for its live child.
        assert_eq!(
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) },
            0,
            "kill {service}"
        );
        let killed = Instant::now();
        let after = loop {
            let s = wait_all_ready(&sb, Duration::from_secs(10));
            if s[service].0 != pid {
                break s;
            }
            assert!(
                killed.elapsed() < Duration::from_secs(10),
                "{service} not restarted"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        assert_eq!(
            after[service].1,
            generation + 1,
            "{service} restarted as the next generation"
        );
        // The next throw thrown after the restart is judged (a throw already in the air during
        // the kill crosses within 1.2 s: its verdict is skipped).
        let _ = outcomes.drain(|_| {});
        let wait = Instant::now();
        let verdict = loop {
            if let Some(o) = outcomes.receive().expect("outcome") {
                if wait.elapsed() < Duration::from_millis(1300) {
                    continue;
                }
                break o;
            }
            assert!(
                wait.elapsed() < Duration::from_secs(12),
                "no throw judged after {service} came back"
            );
            std::thread::sleep(Duration::from_millis(5));
        };
        next_hits.push((service, verdict.hit == 1, verdict.error_z_m));
        before = after;
    }
    drop(outcomes);
    drop(ipc);
    let hits = next_hits.iter().filter(|h| h.1).count();
    // The physics predictor with closed-loop catches ~97 % of simulated throws: allow one miss.
    assert!(hits >= 4, "throws after each restart: {next_hits:?}");
    let status = ctl(&sb, &["status"]);
    for s in status["services"].as_array().expect("services") {
        // Each was killed once; a late heartbeat on the loaded machine may add a restart.
        assert!(s["restarts"].as_u64().is_some_and(|r| r >= 1), "{s}");
    }
    stop(&mut sb, run);
    sb.finish();
}

#[test]
fn twenty_hot_swaps_during_throws_answer_every_sample_exactly_once() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(DEPLOYMENT);
    let run = start(&mut sb);
    wait_all_ready(&sb, Duration::from_secs(20));
    let ipc = sb.ipc("test-swaps");
    let track = ipc.inbox::<Track>().expect("track");
    let predictions = ipc.inbox::<Predictions>().expect("predictions");
    let mut tracked: Vec<u64> = vec![];
    let mut answered: BTreeMap<u64, Vec<(u32, f32)>> = BTreeMap::new();
    let drain = |tracked: &mut Vec<u64>, answered: &mut BTreeMap<u64, Vec<(u32, f32)>>| {
        track.drain(|s| tracked.push(s.sequence)).expect("track");
        predictions
            .drain(|p| {
                answered
                    .entry(p.track_sequence)
                    .or_default()
                    .push((p.generation, p.y_f_px))
            })
            .expect("predictions");
    };
    let mut generations = vec![];
    for _ in 0..20 {
        let mut cmd = sb.evcatch();
        cmd.args(["swap", "predictor", "--config"]).arg(&sb.config);
        let mut child = cmd
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("swap");
        let t = Instant::now();
        let status = loop {
            drain(&mut tracked, &mut answered);
            if let Some(s) = child.try_wait().expect("wait") {
                break s;
            }
            assert!(t.elapsed() < Duration::from_secs(30), "swap hangs");
            std::thread::sleep(Duration::from_millis(2));
        };
        assert!(status.success(), "swap failed");
        // Read the status without pausing the drain: a retired predictor's last answers are
        // freed with its process, so a reader that stops reading for long would miss them
        // (the planner reads at once).
        let mut cmd = sb.evcatch();
        cmd.args(["ctl", "status", "--config"]).arg(&sb.config);
        let mut child = cmd
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("ctl");
        let t = Instant::now();
        loop {
            drain(&mut tracked, &mut answered);
            if child.try_wait().expect("wait").is_some() {
                break;
            }
            assert!(t.elapsed() < Duration::from_secs(30), "ctl hangs");
            std::thread::sleep(Duration::from_millis(2));
        }
        let out = child.wait_with_output().expect("ctl output");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("ctl JSON");
        let generation = v["services"]
            .as_array()
            .and_then(|a| a.iter().find(|s| s["service"] == "predictor"))
            .and_then(|s| s["generation"].as_u64());
        generations.push(generation.expect("predictor generation"));
        // Let some samples through between swaps (throws come every 2–3 s).
        let pause = Instant::now();
        while pause.elapsed() < Duration::from_millis(300) {
            drain(&mut tracked, &mut answered);
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_millis(500) {
        drain(&mut tracked, &mut answered);
        std::thread::sleep(Duration::from_millis(2));
    }
    drop((track, predictions));
    drop(ipc);
    assert_eq!(
        generations,
        (1..=20).collect::<Vec<u64>>(),
        "one generation per swap"
    );
    // Every track sample seen live (after the first answer we saw) has exactly one answer.
    let first = *answered.keys().next().expect("predictions seen");
    // The tail after the last answer read is still in flight when the test stops reading.
    let last = *answered.keys().next_back().expect("predictions seen");
    let live: Vec<u64> = tracked
        .iter()
        .copied()
        .filter(|s| *s >= first && *s <= last)
        .collect();
    assert!(
        live.len() > 200,
        "enough samples during the swaps: {}",
        live.len()
    );
    let lost: Vec<u64> = live
        .iter()
        .copied()
        .filter(|s| !answered.contains_key(s))
        .collect();
    let duplicated: Vec<(u64, usize)> = answered
        .iter()
        .filter(|(_, v)| v.len() > 1)
        .map(|(k, v)| (*k, v.len()))
        .collect();
    let around: Vec<String> = lost
        .iter()
        .map(|s| {
            format!(
                "{s}: before {:?} after {:?}",
                answered.get(&(s - 1)),
                answered.get(&(s + 1))
            )
        })
        .collect();
    assert!(
        lost.is_empty(),
        "track samples without a prediction: {around:?}; supervisor log:\n{}",
        sb.log("run", "err")
            .lines()
            .filter(|l| l.contains("swap") || l.contains("hand"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    // The two-phase hand-over: the new predictor takes over from the first sample the old one
    // did not answer, so no sample is answered twice, even when an order reaches the old one late.
    assert!(
        duplicated.is_empty(),
        "{} samples answered twice, e.g. {:?} (generation, ŷ); supervisor log:\n{}",
        duplicated.len(),
        duplicated
            .iter()
            .take(5)
            .map(|(k, _)| (*k, answered[k].clone()))
            .collect::<Vec<_>>(),
        sb.log("run", "err")
            .lines()
            .filter(|l| ["swap", "hand", "restart", "exit", "predictor"]
                .iter()
                .any(|w| l.contains(w)))
            .collect::<Vec<_>>()
            .join("\n")
    );
    eprintln!("{} samples during 20 swaps, each answered once", live.len());
    // Answers came from many generations: the swaps happened while samples flowed.
    let gens: std::collections::BTreeSet<u32> = answered.values().map(|v| v[0].0).collect();
    assert!(gens.len() >= 3, "answers from generations {gens:?}");
    // Every swapped-in predictor took the predictor's name over from the one it replaced.
    assert!(
        !sb.log("run", "err").contains("already running"),
        "{}",
        sb.log("run", "err")
    );
    stop(&mut sb, run);
    sb.finish();
}

#[test]
fn a_replacement_that_cannot_start_leaves_the_old_predictor_running() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(DEPLOYMENT);
    let run = start(&mut sb);
    let before = wait_all_ready(&sb, Duration::from_secs(20));
    let broken = sb.write(
        "broken-predictor.sh",
        "#!/bin/sh\necho 'cannot load the model' >&2\nexit 1\n",
    );
    std::fs::set_permissions(&broken, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let out = sb
        .evcatch()
        .args(["swap", "predictor", "--exec"])
        .arg(&broken)
        .arg("--config")
        .arg(&sb.config)
        .output()
        .expect("swap");
    assert!(!out.status.success(), "the swap must fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("old one keeps running"), "{err}");
    let after = services(&sb);
    assert_eq!(
        after["predictor"].0, before["predictor"].0,
        "the old predictor still serves"
    );
    assert_eq!(after["predictor"].2, "ready");
    stop(&mut sb, run);
    sb.finish();
}

/// Waits until `service` is ready under a pid other than `not`, and returns that pid (None once
/// the supervisor no longer answers: the run ended).
fn next_ready_pid(sb: &Sandbox, service: &str, not: u64) -> Option<u64> {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        match try_services(sb) {
            Some(s) => {
                if let Some((pid, _, st)) = s.get(service)
                    && *pid != not
                    && *pid != 0
                    && st == "ready"
                {
                    return Some(*pid);
                }
            }
            None if start.elapsed() > Duration::from_secs(1) => return None,
            None => {}
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

fn signal_pid(pid: u64, signal: libc::c_int) {
    // SAFETY: the pid was read from the supervisor a moment ago; the worst a recycled pid can
    // get is a signal the test's own user may send.
    unsafe { libc::kill(pid as libc::pid_t, signal) };
}

/// Waits for the run, which must end 1; returns its last stderr line and the whole log.
fn failed_run(sb: &mut Sandbox, run: usize) -> (String, String) {
    let status = sb.wait_logged(run, Duration::from_secs(30));
    let err = sb.log("run", "err");
    assert_eq!(status.code(), Some(1), "{err}");
    (err.lines().last().unwrap_or("").to_string(), err)
}

/// A service killed as hung again and again used to end the run with 0, as if the deployment
/// had worked (the restart intensity only stops a crash loop once a whole period has seen it).
/// The run now ends 1, naming the service and its hangs.
#[test]
fn a_run_whose_tracker_hangs_again_and_again_ends_with_an_error() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(&DEPLOYMENT.replace(
        "heartbeat_deadline_ms = 3000",
        "heartbeat_deadline_ms = 400",
    ));
    let run = start(&mut sb);
    let ready = wait_all_ready(&sb, Duration::from_secs(20));
    // SIGSTOP three trackers, each as soon as it is ready: each is killed as hung, replaced.
    let mut pid = ready["tracker"].0;
    for _ in 0..3 {
        signal_pid(pid, libc::SIGSTOP);
        pid = next_ready_pid(&sb, "tracker", pid)
            .unwrap_or_else(|| panic!("no new tracker; supervisor log:\n{}", sb.log("run", "err")));
    }
    ctl(&sb, &["stop"]);
    let (last, err) = failed_run(&mut sb, run);
    assert!(
        last.contains("the deployment was degraded: tracker was out of service"),
        "{err}"
    );
    // Three hangs at least (a loaded machine may add a late heartbeat of its own).
    assert!(last.contains(" of them hangs"), "{err}");
    sb.finish();
}

/// A service its policy does not restart (`temporary`) that crashed stays down for the rest of
/// the run: the run ends 1 instead of 0.
#[test]
fn a_run_with_a_crashed_service_left_down_ends_with_an_error() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(&format!(
        "{DEPLOYMENT}[supervisor.restart_overrides.planner]\nrestart = \"temporary\"\n"
    ));
    let mut cmd = sb.evcatch();
    cmd.args(["run", "--duration", "5", "--config"])
        .arg(&sb.config);
    let run = sb.spawn_logged(cmd, "run");
    let ready = wait_all_ready(&sb, Duration::from_secs(20));
    signal_pid(ready["planner"].0, libc::SIGKILL);
    let (last, err) = failed_run(&mut sb, run);
    assert!(last.contains("planner was out of service"), "{err}");
    assert!(last.contains("still down at the end"), "{err}");
    sb.finish();
}

/// A swap ordered while the running predictor hangs used to wait for it for ever: its hang
/// was not checked during the hand-over, so nothing answered the track and no restart or
/// second swap was allowed. It is now killed at the heartbeat deadline and the new one takes
/// over.
#[test]
fn a_swap_replaces_a_hung_predictor() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(&DEPLOYMENT.replace(
        "heartbeat_deadline_ms = 3000",
        "heartbeat_deadline_ms = 500",
    ));
    let run = start(&mut sb);
    let ready = wait_all_ready(&sb, Duration::from_secs(20));
    let old = ready["predictor"].0;
    signal_pid(old, libc::SIGSTOP);
    let out = sb
        .evcatch()
        // The baseline by its name, as the config takes it (it was refused: "no such file").
        .args([
            "swap",
            "predictor",
            "--model",
            "physics",
            "--timeout",
            "20",
            "--config",
        ])
        .arg(&sb.config)
        .output()
        .expect("swap");
    assert!(
        out.status.success(),
        "swap failed: {}\nsupervisor log:\n{}",
        String::from_utf8_lossy(&out.stderr),
        sb.log("run", "err")
    );
    let new = next_ready_pid(&sb, "predictor", old).expect("a new predictor");
    assert_ne!(new, old);
    assert!(
        !crate::harness::process_exists(old as u32),
        "the hung predictor is still there"
    );
    // One process per service: a second tracker used to join the deployment and publish
    // beside the first; the swapped-in predictor holds its name too.
    for service in ["tracker", "predictor"] {
        let out = sb
            .evcatch()
            .args(["service", service, "--config"])
            .arg(&sb.config)
            .output()
            .expect("service");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{service}: {err}");
        assert!(
            err.contains(&format!("a {service} of deployment")) && err.contains("already running"),
            "{service}: {err}"
        );
    }
    ctl(&sb, &["stop"]);
    sb.wait_logged(run, Duration::from_secs(30));
    sb.finish();
}

/// `ctl stop` during a swap used to leave the standby predictor running after `run` ended
/// (here one that ignores SIGTERM and never gets ready).
#[test]
fn stopping_during_a_swap_stops_the_standby_too() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(DEPLOYMENT);
    let sleeper = sb.write(
        "standby.sh",
        // Written whole, then renamed: the test must never read a half-written pid. It ends
        // with its parent, so a failed test leaves no orphan.
        "#!/bin/sh\ntrap '' TERM INT\nd=\"$(dirname \"$0\")\"\necho $$ > \"$d/standby.tmp\"\nmv \"$d/standby.tmp\" \"$d/standby.pid\"\nwhile kill -0 $PPID 2>/dev/null; do sleep 0.2; done\n",
    );
    std::fs::set_permissions(&sleeper, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let run = start(&mut sb);
    wait_all_ready(&sb, Duration::from_secs(20));
    let mut swap = sb.evcatch();
    swap.args(["swap", "predictor", "--exec"])
        .arg(&sleeper)
        .arg("--config")
        .arg(&sb.config);
    let swap = sb.spawn_logged(swap, "swap");
    let pid_file = sb.dir.join("standby.pid");
    let start = Instant::now();
    while !pid_file.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the standby never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let standby: u32 = std::fs::read_to_string(&pid_file)
        .expect("pid")
        .trim()
        .parse()
        .expect("a pid");
    ctl(&sb, &["stop"]);
    sb.wait_logged(run, Duration::from_secs(30));
    assert!(
        !crate::harness::process_exists(standby),
        "the standby outlived the run"
    );
    sb.wait_logged(swap, Duration::from_secs(30));
    sb.finish();
}

/// A service that never got ready, in a run shorter than `ready_timeout_ms`, used to end the
/// run 0 without a word.
#[test]
fn a_run_whose_tracker_never_gets_ready_ends_with_an_error() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new("");
    let silent = sb.write("silent.sh", "#!/bin/sh\nexec sleep 100\n");
    std::fs::set_permissions(&silent, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let config = sb.write(
        "silent.toml",
        &format!(
            "{}{}[supervisor.exec]\ntracker = \"{}\"\n",
            std::fs::read_to_string(&sb.config).expect("config"),
            // Not ready within a deadline of its start counts as out of service.
            DEPLOYMENT.replace(
                "heartbeat_deadline_ms = 3000",
                "heartbeat_deadline_ms = 1000"
            ),
            silent.display()
        ),
    );
    let mut cmd = sb.evcatch();
    cmd.args(["run", "--duration", "3", "--config"])
        .arg(&config);
    let run = sb.spawn_logged(cmd, "run");
    let (last, err) = failed_run(&mut sb, run);
    assert!(last.contains("tracker was out of service"), "{err}");
    assert!(last.contains("not ready since it started"), "{err}");
    sb.finish();
}

/// `run --throws N` with the camera down for good (its policy does not restart it) waited for
/// ever for throws nothing could judge.
#[test]
fn run_throws_stops_when_the_camera_is_down_for_good() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sb = Sandbox::new(&format!(
        "{DEPLOYMENT}[supervisor.restart_overrides.camera]\nrestart = \"temporary\"\n"
    ));
    let mut cmd = sb.evcatch();
    cmd.args(["run", "--throws", "50", "--config"])
        .arg(&sb.config);
    let run = sb.spawn_logged(cmd, "run");
    let ready = wait_all_ready(&sb, Duration::from_secs(20));
    signal_pid(ready["camera"].0, libc::SIGKILL);
    let status = sb.wait_logged(run, Duration::from_secs(30));
    let err = sb.log("run", "err");
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("no more throws can be judged"), "{err}");
    sb.finish();
}
