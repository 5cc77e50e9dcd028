//! Live input against the real peer: dv-processing's own `NetworkWriter` (PyPI package
//! `dv-processing`, installed by .ci/run) serves a recording in two halves with a disconnect
//! between them; `evcatch convert tcp://…` and the camera service must receive every event
//! exactly once, in order, with the sensor's timestamps, across the reconnection.

use crate::harness::Sandbox;
use evcatch_camera::formats::open_reader;
use ipc_schema::Event;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// What the server says it sent (as dv-processing read the file).
#[derive(Debug, PartialEq, Eq)]
struct Sums {
    events: u64,
    first_t_us: i64,
    last_t_us: i64,
    sum_t: i128,
    sum_x: u64,
    sum_y: u64,
    sum_p: u64,
}

fn sums(events: &[Event]) -> Sums {
    Sums {
        events: events.len() as u64,
        first_t_us: events.first().map_or(0, |e| e.t_us),
        last_t_us: events.last().map_or(0, |e| e.t_us),
        sum_t: events.iter().map(|e| e.t_us as i128).sum(),
        sum_x: events.iter().map(|e| e.x as u64).sum(),
        sum_y: events.iter().map(|e| e.y as u64).sum(),
        sum_p: events.iter().map(|e| e.polarity as u64).sum(),
    }
}

fn parse_sent(stdout: &str) -> Sums {
    let j: serde_json::Value = serde_json::from_str(stdout.trim()).expect("server JSON line");
    let i = |k: &str| j[k].as_i64().unwrap_or_else(|| panic!("{k} in {j}"));
    Sums {
        events: i("events") as u64,
        first_t_us: i("first_t_us"),
        last_t_us: i("last_t_us"),
        sum_t: j["sum_t"].as_i64().map(i128::from).expect("sum_t"),
        sum_x: i("sum_x") as u64,
        sum_y: i("sum_y") as u64,
        sum_p: i("sum_p") as u64,
    }
}

fn read_file(path: &Path) -> Vec<Event> {
    let mut r = open_reader(path).expect("opens");
    let mut out = Vec::new();
    while r.read_events(&mut out, 1 << 16).expect("reads") > 0 {}
    out
}

/// The server script, or `None` (with the reason printed) when Python cannot import
/// dv-processing here; .ci/run installs it, so CI always runs these tests.
fn server_script() -> Option<PathBuf> {
    let ok = Command::new("python3")
        .args(["-c", "import dv_processing"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!(
            "SKIPPED: python3 cannot import dv_processing (pip install dv-processing; .ci/run does)"
        );
        return None;
    }
    Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/live/serve_aedat4.py"))
}

/// A port that was free a moment ago on loopback.
fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

/// A known recording: one simulated throw written as AEDAT 4.0 by evcatch (dv-processing reads
/// it back in the server, so the file itself is checked by the other implementation too).
fn recording(sb: &mut Sandbox) -> PathBuf {
    sb.simulate("rec.aedat4", (1, 11), &[])
}

fn serve(sb: &mut Sandbox, script: &Path, rec: &Path, port: u16) -> usize {
    let mut py = Command::new("python3");
    py.arg(script).arg(rec).arg(port.to_string()).arg("40");
    sb.spawn(py)
}

#[test]
fn convert_records_a_network_stream_exactly_through_a_reconnect() {
    let Some(script) = server_script() else {
        return;
    };
    let mut sb = Sandbox::new("");
    let rec = recording(&mut sb);
    let expected = read_file(&rec);
    let port = free_port();
    let out = sb.dir.join("live.aedat4");
    let mut conv = sb.evcatch();
    conv.args(["convert", &format!("tcp://127.0.0.1:{port}")])
        .arg(&out)
        .args(["--duration", "60"]);
    let conv = sb.spawn(conv);
    let server = serve(&mut sb, &script, &rec, port);
    let served = sb.wait(server, Duration::from_secs(50));
    assert!(served.status.success(), "server: {}", served.stderr);
    let sent = parse_sent(&served.stdout);
    assert_eq!(
        sent,
        sums(&expected),
        "the server sent the file as evcatch reads it"
    );
    // Everything has left the server; give the last packets a moment, then stop recording.
    std::thread::sleep(Duration::from_millis(500));
    sb.signal(conv, libc::SIGINT);
    let done = sb.wait(conv, Duration::from_secs(10));
    assert!(done.status.success(), "convert: {}", done.stderr);
    assert!(
        done.stderr.contains("reconnecting"),
        "the disconnect was seen: {}",
        done.stderr
    );
    let got = read_file(&out);
    assert_eq!(
        sums(&got),
        sent,
        "every event exactly once: {}",
        done.stderr
    );
    assert!(got == expected, "the recorded file equals the served one");
    sb.finish();
}

#[test]
fn the_camera_service_publishes_a_network_stream_exactly_through_a_reconnect() {
    let Some(script) = server_script() else {
        return;
    };
    let mut sb = Sandbox::new("");
    let rec = recording(&mut sb);
    let expected = read_file(&rec);
    let port = free_port();
    let base = std::fs::read_to_string(&sb.config).expect("config");
    let cfg = sb.write(
        "live.toml",
        &format!(
            // 20 ms batches: a loaded test machine polling every few ms still drains them all.
            "{base}[camera]\nsource = \"tcp://127.0.0.1:{port}\"\nbatch_us = 20000\n[camera.network]\nreconnect_min_ms = 50\nreconnect_max_ms = 400\n"
        ),
    );
    let ipc = sb.ipc("test-live");
    let inbox = ipc.events_inbox().expect("inbox");
    let mut cam = sb.evcatch();
    cam.args(["service", "camera", "--config"]).arg(&cfg);
    let cam = sb.spawn_logged(cam, "camera");
    let server = serve(&mut sb, &script, &rec, port);
    let mut got: Vec<Event> = Vec::new();
    let mut last_seq = None::<u64>;
    let start = Instant::now();
    while got.len() < expected.len() && start.elapsed() < Duration::from_secs(45) {
        while let Some(()) = inbox
            .receive_batch(|h, ev| {
                if let Some(l) = last_seq {
                    assert_eq!(h.sequence, l + 1, "batches in order without gaps");
                }
                last_seq = Some(h.sequence);
                assert!(h.width == 304 && h.height == 240, "the stream's sensor");
                assert!(
                    ev.iter()
                        .all(|e| e.t_us >= h.first_time_us && e.t_us <= h.last_time_us),
                    "events inside their batch's time range"
                );
                got.extend_from_slice(ev);
            })
            .expect("rx")
        {}
        std::thread::sleep(Duration::from_millis(1));
    }
    let served = sb.wait(server, Duration::from_secs(30));
    assert!(served.status.success(), "server: {}", served.stderr);
    let sent = parse_sent(&served.stdout);
    // The server is gone for good now: the service keeps running, reconnecting.
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        crate::harness::process_exists(sb.pid(cam)),
        "the camera never exits for a lost server"
    );
    sb.signal(cam, libc::SIGTERM);
    let status = sb.wait_logged(cam, Duration::from_secs(10));
    let log = sb.log("camera", "err");
    assert!(status.success(), "{log}");
    assert!(log.contains("live stream"), "the loss is logged: {log}");
    assert_eq!(sums(&got), sent, "every event exactly once");
    assert!(got == expected, "the published stream equals the file");
    drop(inbox);
    drop(ipc);
    sb.finish();
}
