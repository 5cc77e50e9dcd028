//! `evcatch bench live`: the live camera hop. dv-processing's own `NetworkWriter` (PyPI
//! `dv-processing`) serves a simulated recording on loopback at real time; the camera service
//! reads it (`source = "tcp://…"`) and the tracker turns it into track samples. Latencies come
//! from CLOCK_MONOTONIC stamps, the same clock in Python and every service: the server's just
//! before a packet is handed to the writer, the camera's publish stamp of the batch holding that
//! packet's last event, the tracker's publish stamp of the sample the batch triggered. Beside
//! it, the same recording replayed from the file (`source = "replay"`) gives the camera batch →
//! track sample hop without the network.

use super::super::CliError;
use super::stats::{Summary, summarize};
use evcatch_runtime::{ConfigFile, DeploymentConfig, Ipc, WaitMode};
use ipc_schema::channels::Track;
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The server (the test's own script, so the bench and `tests/live.rs` drive the same peer).
const SERVER: &str = include_str!("../../../../tests/live/serve_aedat4.py");

/// Options of `evcatch bench live`.
#[derive(clap::Args)]
pub struct LiveArgs {
    /// Simulated throws in the served recording (about 3 s of data each).
    #[arg(long, default_value_t = 4)]
    throws: u32,
    /// Print one JSON object as well.
    #[arg(long)]
    json: bool,
}

fn other(e: impl std::fmt::Display) -> CliError {
    CliError::Other(e.to_string())
}

/// Runs the file replay and the live stream and prints their hops side by side.
pub fn run(a: LiveArgs) -> Result<(), CliError> {
    if !(1..=50).contains(&a.throws) {
        return Err(CliError::Usage("--throws must be within 1..=50".into()));
    }
    let ok = std::process::Command::new("python3")
        .args(["-c", "import dv_processing"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        return Err(CliError::Other(
            "python3 cannot import dv_processing (pip install dv-processing)".into(),
        ));
    }
    let dir = std::env::temp_dir().join(format!("evcatch-benchlive-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(other)?;
    let result = run_in(&a, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let (replay, live) = result?;
    println!("CPU: {}", cpu_model());
    println!("{:<36} {:>7} {:>10} {:>10}", "hop", "n", "p50 µs", "p99 µs");
    let rows = [
        ("file replay: camera batch → track", &replay.batch_track),
        ("live: camera batch → track", &live.batch_track),
        ("live: NetworkWriter → camera batch", &live.server_batch),
        ("live: NetworkWriter → track sample", &live.server_track),
    ];
    let mut json = serde_json::Map::new();
    for (name, s) in rows {
        println!(
            "{name:<36} {:>7} {:>10.1} {:>10.1}",
            s.n, s.p50_ns, s.p99_ns
        );
        json.insert(
            name.into(),
            serde_json::json!({"n": s.n, "p50_us": s.p50_ns, "p99_us": s.p99_ns}),
        );
    }
    let ratio = live.batch_track.p50_ns / replay.batch_track.p50_ns;
    println!("live / replay, camera batch → track p50: {ratio:.2}");
    if a.json {
        println!("{}", serde_json::Value::Object(json));
    }
    Ok(())
}

/// The CPU model (`model name` of /proc/cpuinfo), printed beside every figure.
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// One run's hops, µs.
struct Hops {
    batch_track: Summary,
    server_batch: Summary,
    server_track: Summary,
}

fn run_in(a: &LiveArgs, dir: &Path) -> Result<(Hops, Hops), CliError> {
    let exe = std::env::current_exe().map_err(other)?;
    let rec = dir.join("rec.aedat4");
    let made = std::process::Command::new(&exe)
        .args([
            "simulate",
            "--throws",
            &a.throws.to_string(),
            "--seed",
            "3",
            "--out",
        ])
        .arg(&rec)
        .output()
        .map_err(other)?;
    if !made.status.success() {
        return Err(CliError::Other(format!(
            "simulate: {}",
            String::from_utf8_lossy(&made.stderr)
        )));
    }
    let data_s = a.throws as f64 * 3.2 + 1.0;
    let replay = deployment(
        dir,
        "replay",
        &format!(
            "[camera]\nsource = \"replay\"\n[camera.replay]\nfile = \"{}\"\n",
            rec.display()
        ),
        data_s,
        None,
    )?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(other)?
        .port();
    let script = dir.join("serve_aedat4.py");
    std::fs::write(&script, SERVER).map_err(other)?;
    let log = dir.join("server.log");
    let server = std::process::Command::new("python3")
        .arg(&script)
        .arg(&rec)
        .arg(port.to_string())
        .arg(format!("{}", data_s * 2.0 + 30.0))
        .args(["--parts=1", "--speed=1"])
        .arg(format!("--log={}", log.display()))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|e| CliError::Other(format!("cannot start the server: {e}")))?;
    let live = deployment(
        dir,
        "live",
        &format!("[camera]\nsource = \"tcp://127.0.0.1:{port}\"\n"),
        data_s,
        Some((server, log)),
    )?;
    Ok((replay, live))
}

/// Starts camera + tracker with `camera` config, measures for `seconds` (after the first batch),
/// stops it. With a server: reaps it and matches its packet log.
fn deployment(
    dir: &Path,
    name: &str,
    camera: &str,
    seconds: f64,
    server: Option<(std::process::Child, PathBuf)>,
) -> Result<Hops, CliError> {
    let config = dir.join(format!("{name}.toml"));
    let text = format!(
        "[deployment]\ninstance = \"bl{pid}{name}\"\niceoryx2_prefix = \"evbl{pid}{name}_\"\niceoryx2_root = \"{root}/\"\nwait = \"busy-poll\"\n\
         [supervisor]\nservices = [\"camera\", \"tracker\"]\n{camera}",
        pid = std::process::id(),
        root = dir.join(format!("iox2-{name}")).display()
    );
    std::fs::write(&config, text).map_err(other)?;
    let exe = std::env::current_exe().map_err(other)?;
    // Subscribe before the deployment starts, so the first batches are seen.
    let file = ConfigFile::load(&config)?;
    let dep: DeploymentConfig = file.section("deployment")?;
    let ipc = Ipc::new(&file, &dep, &format!("benchlive-{}", std::process::id()))?;
    let events = ipc.events_inbox_for(WaitMode::BusyPoll)?;
    let track = ipc.inbox_for::<Track>(WaitMode::BusyPoll)?;
    let mut run = std::process::Command::new(exe)
        .args(["run", "--config"])
        .arg(&config)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|e| CliError::Other(format!("cannot start the deployment: {e}")))?;
    let measured = measure(&events, &track, seconds);
    // SAFETY: our own unreaped child.
    unsafe { libc::kill(run.id() as libc::pid_t, libc::SIGTERM) };
    let _ = run.wait();
    let (batches, samples) = measured?;
    let mut batch_track: Vec<f64> = samples.iter().map(|s| (s.0 - s.1) as f64 * 1e-3).collect();
    let (mut server_batch, mut server_track) = (vec![], vec![]);
    if let Some((mut child, log)) = server {
        let _ = child.kill();
        let _ = child.wait();
        // Packet's last event time → when the server handed it over.
        let written: BTreeMap<i64, u64> = std::fs::read_to_string(&log)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| {
                let (ns, t) = l.split_once(' ')?;
                Some((t.trim().parse().ok()?, ns.trim().parse().ok()?))
            })
            .collect();
        let by_last: BTreeMap<i64, u64> = batches.iter().map(|b| (b.0, b.1)).collect();
        for (t, w) in &written {
            if let Some(p) = by_last.get(t) {
                server_batch.push(p.saturating_sub(*w) as f64 * 1e-3);
            }
        }
        for s in &samples {
            if let Some(w) = written.get(&s.2) {
                server_track.push(s.0.saturating_sub(*w) as f64 * 1e-3);
            }
        }
    }
    Ok(Hops {
        batch_track: summarize(&mut batch_track),
        server_batch: summarize(&mut server_batch),
        server_track: summarize(&mut server_track),
    })
}

/// Batches as (last_time_us, publish ns) and track samples as (publish ns, triggering batch
/// publish ns, that batch's last_time_us).
type Measured = (Vec<(i64, u64)>, Vec<(u64, u64, i64)>);

fn measure(
    events: &evcatch_runtime::Inbox<ipc_schema::channels::Events>,
    track: &evcatch_runtime::Inbox<Track>,
    seconds: f64,
) -> Result<Measured, CliError> {
    let mut recent: VecDeque<(i64, u64)> = VecDeque::new();
    let (mut all, mut samples) = (vec![], vec![]);
    let start = Instant::now();
    let mut first: Option<Instant> = None;
    while first.is_none_or(|f| f.elapsed() < Duration::from_secs_f64(seconds)) {
        if first.is_none() && start.elapsed() > Duration::from_secs(30) {
            return Err(CliError::Other("no event batch within 30 s".into()));
        }
        while let Some(()) = events.receive_batch(|h, ev| {
            if !ev.is_empty() {
                first.get_or_insert_with(Instant::now);
                recent.push_back((h.last_time_us, h.stamp.publish_time_ns));
                all.push((h.last_time_us, h.stamp.publish_time_ns));
            }
        })? {}
        while recent.len() > 4096 {
            recent.pop_front();
        }
        while let Some(s) = track.receive()? {
            // The batch that triggered the sample: the last one published before it.
            if let Some(b) = recent.iter().rev().find(|b| b.1 <= s.stamp.publish_time_ns) {
                samples.push((s.stamp.publish_time_ns, b.1, b.0));
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    Ok((all, samples))
}
