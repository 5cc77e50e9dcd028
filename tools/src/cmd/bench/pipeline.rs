//! `evcatch bench pipeline`: latency per hop and end to end with every process live, in
//! busy-poll and WaitSet modes, and each service's CPU and resident memory during the run.
//!
//! Hops are measured from the publish stamps (one CLOCK_MONOTONIC for all processes): a track
//! sample is matched to the last event batch published before it (the one that triggered it),
//! a prediction to its track sample (`track_sequence`), a robot command to the prediction of
//! the same data time.

use super::super::CliError;
use super::report::{Row, Section};
use super::stats::{Summary, summarize};
use super::supervised::{ready_pids, status};
use evcatch_runtime::control::ControlClient;
use evcatch_runtime::{ConfigFile, DeploymentConfig, Ipc, WaitMode};
use ipc_schema::channels::{Commands, Predictions, Track};
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

/// Options of `evcatch bench pipeline`.
#[derive(clap::Args)]
pub struct PipelineArgs {
    /// Seconds of throws per mode.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Print one JSON object per mode as well.
    #[arg(long)]
    json: bool,
}

impl PipelineArgs {
    /// The settings of `bench all`: `seconds` per mode. Robot commands are the scarce
    /// sample (≈ 8 per second of throws), so this sets how many values the command hops'
    /// p99 rests on.
    pub(super) fn quick(seconds: f64) -> Self {
        PipelineArgs {
            seconds,
            json: false,
        }
    }
}

const SERVICES: [&str; 5] = ["camera", "tracker", "predictor", "planner", "franka"];

/// Clock ticks per second of /proc's CPU times.
fn clk_tck() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 { t as f64 } else { 100.0 }
}

/// (CPU seconds, resident MiB) of a process.
fn usage(pid: u64) -> Option<(f64, f64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let cpu = (f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / clk_tck();
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss_kb: f64 = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some((cpu, rss_kb / 1024.0))
}

fn pids(client: &ControlClient) -> BTreeMap<String, u64> {
    status(client).map(|v| ready_pids(&v)).unwrap_or_default()
}

/// One mode's measurement.
struct ModeResult {
    /// "busy-poll" or "waitset".
    mode: &'static str,
    /// Hop name → latency summary, µs (the summary's fields are in the unit pushed).
    hops: Vec<(&'static str, Summary)>,
    /// Service → (CPU % of one core over the run, resident MiB at its end).
    services: Vec<(&'static str, f64, f64)>,
}

/// The end-to-end targets of the track sample → robot command hop, µs.
const TARGET_P50_US: f64 = 150.0;
const TARGET_P99_US: f64 = 1000.0;

fn check(a: &PipelineArgs) -> Result<(), CliError> {
    if !(a.seconds.is_finite() && a.seconds >= 2.0) {
        return Err(CliError::Usage("--seconds must be at least 2".into()));
    }
    Ok(())
}

/// Runs both modes and prints the tables.
pub fn run(a: PipelineArgs) -> Result<(), CliError> {
    check(&a)?;
    println!(
        "{:<10} {:<28} {:>7} {:>10} {:>10}",
        "mode", "hop", "n", "p50 µs", "p99 µs"
    );
    for mode in [WaitMode::BusyPoll, WaitMode::Waitset] {
        let r = one_mode(&a, mode)?;
        print_mode(&r, a.json);
    }
    println!("targets: track → command p50 ≤ 150 µs, p99 ≤ 1 ms");
    Ok(())
}

/// Runs both modes and returns the rows of the combined report: every hop's p50 / p99, end to
/// end track sample → robot command (against the targets) and camera batch → robot command,
/// and each service's CPU and resident memory, per mode.
pub(super) fn collect(a: &PipelineArgs) -> Result<Section, CliError> {
    check(a)?;
    let mut rows = vec![];
    for mode in [WaitMode::BusyPoll, WaitMode::Waitset] {
        let r = one_mode(a, mode)?;
        let m = if r.mode == "waitset" {
            "WaitSet"
        } else {
            "busy-poll"
        };
        for (hop, s) in &r.hops {
            let (label, targets) = match *hop {
                "track → command" => ("track sample → robot command".to_string(), true),
                "camera batch → command" => ("camera batch → robot command".to_string(), false),
                other => (format!("hop {other}"), false),
            };
            let p50 = Row::new(
                "Pipeline",
                format!("{label}, {m}, n = {}: p50", s.n),
                s.p50_ns,
                "µs",
            );
            let p99 = Row::new(
                "Pipeline",
                format!("{label}, {m}, n = {}: p99", s.n),
                s.p99_ns,
                "µs",
            );
            if targets {
                rows.push(
                    p50.ratio(s.p50_ns / TARGET_P50_US)
                        .target(format!("≤ {TARGET_P50_US} µs"), s.p50_ns <= TARGET_P50_US),
                );
                rows.push(
                    p99.ratio(s.p99_ns / TARGET_P99_US)
                        .target("≤ 1 ms", s.p99_ns <= TARGET_P99_US),
                );
            } else {
                rows.extend([p50, p99]);
            }
        }
        for (service, cpu, rss) in &r.services {
            rows.push(Row::new(
                "Pipeline",
                format!("{service} process CPU, {m}"),
                *cpu,
                "% of a core",
            ));
            rows.push(Row::new(
                "Pipeline",
                format!("{service} process RSS, {m}"),
                *rss,
                "MiB",
            ));
        }
    }
    Ok(Section {
        rows,
        skipped: vec![],
    })
}

/// Prints one mode's lines of the `bench pipeline` table (and its JSON object with --json).
fn print_mode(r: &ModeResult, json_too: bool) {
    let mode = r.mode;
    let mut json = serde_json::Map::new();
    for (hop, s) in &r.hops {
        println!(
            "{mode:<10} {hop:<28} {:>7} {:>10.1} {:>10.1}",
            s.n, s.p50_ns, s.p99_ns
        );
        json.insert(
            (*hop).into(),
            serde_json::json!({ "n": s.n, "p50_us": s.p50_ns, "p99_us": s.p99_ns }),
        );
    }
    for (s, cpu, rss) in &r.services {
        println!(
            "{mode:<10} {:<28} cpu {cpu:5.1} %  rss {rss:6.1} MiB",
            format!("{s} process")
        );
        json.insert(format!("{s}_cpu_percent"), serde_json::json!(cpu));
        json.insert(format!("{s}_rss_mib"), serde_json::json!(rss));
    }
    if json_too {
        json.insert("mode".into(), serde_json::json!(mode));
        println!("{}", serde_json::Value::Object(json));
    }
}

fn one_mode(a: &PipelineArgs, mode: WaitMode) -> Result<ModeResult, CliError> {
    let name = match mode {
        WaitMode::BusyPoll => "busy-poll",
        WaitMode::Waitset => "waitset",
    };
    let dir = std::env::temp_dir().join(format!("evcatch-benchpipe-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| CliError::Other(e.to_string()))?;
    let config = dir.join("bench.toml");
    let text = format!(
        "[deployment]\ninstance = \"bp{pid}{name}\"\niceoryx2_prefix = \"evbp{pid}_\"\niceoryx2_root = \"{root}/\"\nwait = \"{name}\"\n\
         [predictor]\nmodel = \"physics\"\n[planner]\nstrategy = \"closed-loop\"\n[franka]\nstate_every_ticks = 10\n[camera.sim]\nfirst_throw_s = 0.3\n",
        pid = std::process::id(),
        root = dir.join("iox2").display()
    );
    std::fs::write(&config, text).map_err(|e| CliError::Other(e.to_string()))?;
    let exe = std::env::current_exe().map_err(|e| CliError::Other(e.to_string()))?;
    let mut run = std::process::Command::new(exe)
        .args(["run", "--config"])
        .arg(&config)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|e| CliError::Other(format!("cannot start the deployment: {e}")))?;
    let result = measure(a, &config, name);
    // SAFETY: our own unreaped child.
    unsafe { libc::kill(run.id() as libc::pid_t, libc::SIGTERM) };
    let _ = run.wait();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn measure(
    a: &PipelineArgs,
    config: &std::path::Path,
    mode: &'static str,
) -> Result<ModeResult, CliError> {
    let file = ConfigFile::load(config)?;
    let dep: DeploymentConfig = file.section("deployment")?;
    let ipc = Ipc::new(&file, &dep, &format!("benchpipe-{}", std::process::id()))?;
    let client = ControlClient::new(&ipc)?;
    let start = Instant::now();
    while pids(&client).len() < SERVICES.len() {
        if start.elapsed() > Duration::from_secs(30) {
            return Err(CliError::Other(
                "the deployment was not ready within 30 s".into(),
            ));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let procs = pids(&client);
    let before: BTreeMap<String, (f64, f64)> = procs
        .iter()
        .filter_map(|(k, p)| Some((k.clone(), usage(*p)?)))
        .collect();
    let usage_from = Instant::now();
    let events = ipc.events_inbox_for(WaitMode::BusyPoll)?;
    let track = ipc.inbox_for::<Track>(WaitMode::BusyPoll)?;
    let predictions = ipc.inbox_for::<Predictions>(WaitMode::BusyPoll)?;
    let commands = ipc.inbox_for::<Commands>(WaitMode::BusyPoll)?;
    let mut batches: VecDeque<(i64, i64, u64)> = VecDeque::new();
    let mut track_pub: BTreeMap<u64, (i64, u64, u64)> = BTreeMap::new(); // seq → (t_us, publish, batch publish)
    let mut by_time: BTreeMap<i64, (u64, u64)> = BTreeMap::new(); // t_us → (track publish, batch publish)
    let (mut batch_track, mut track_pred, mut pred_cmd, mut track_cmd, mut batch_cmd) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut pred_pub: BTreeMap<i64, u64> = BTreeMap::new();
    let run_for = crate::cmd::seconds_arg("--seconds", a.seconds).map_err(CliError::Usage)?;
    let t0 = Instant::now();
    while t0.elapsed() < run_for {
        while let Some(()) = events.receive_batch(|h, _| {
            batches.push_back((h.first_time_us, h.last_time_us, h.stamp.publish_time_ns))
        })? {}
        while batches.len() > 4096 {
            batches.pop_front();
        }
        while let Some(s) = track.receive()? {
            // The batch that triggered the sample: the last one published before it.
            let batch = batches
                .iter()
                .rev()
                .find(|b| b.2 <= s.stamp.publish_time_ns)
                .map(|b| b.2);
            if let Some(bp) = batch {
                batch_track.push(s.stamp.publish_time_ns.saturating_sub(bp) as f64 * 1e-3);
            }
            track_pub.insert(
                s.sequence,
                (s.t_us, s.stamp.publish_time_ns, batch.unwrap_or(0)),
            );
            by_time.insert(s.t_us, (s.stamp.publish_time_ns, batch.unwrap_or(0)));
        }
        while let Some(p) = predictions.receive()? {
            if let Some((t, tp, _)) = track_pub.get(&p.track_sequence) {
                track_pred.push(p.stamp.publish_time_ns.saturating_sub(*tp) as f64 * 1e-3);
                pred_pub.insert(*t, p.stamp.publish_time_ns);
            }
        }
        while let Some(c) = commands.receive()? {
            let t = c.stamp.data_time_us;
            if let (Some(pp), Some((tp, bp))) = (pred_pub.get(&t), by_time.get(&t)) {
                let cp = c.stamp.publish_time_ns;
                pred_cmd.push(cp.saturating_sub(*pp) as f64 * 1e-3);
                track_cmd.push(cp.saturating_sub(*tp) as f64 * 1e-3);
                if *bp > 0 {
                    batch_cmd.push(cp.saturating_sub(*bp) as f64 * 1e-3);
                }
            }
        }
        while track_pub.len() > 20_000 {
            track_pub.pop_first();
        }
        while by_time.len() > 20_000 {
            by_time.pop_first();
        }
        while pred_pub.len() > 20_000 {
            pred_pub.pop_first();
        }
        // Hops come from the publishers' stamps, not from when this probe reads: it may sleep
        // (and must not steal a core from the deployment).
        std::thread::sleep(Duration::from_micros(200));
    }
    let after: BTreeMap<String, (f64, f64)> = procs
        .iter()
        .filter_map(|(k, p)| Some((k.clone(), usage(*p)?)))
        .collect();
    // CPU over the time actually between the two readings (the loop overruns `seconds` by
    // its last sleep, more on a loaded machine).
    let secs = usage_from.elapsed().as_secs_f64();
    let mut hops = vec![];
    for (hop, v) in [
        ("camera batch → track", &mut batch_track),
        ("track → prediction", &mut track_pred),
        ("prediction → command", &mut pred_cmd),
        ("track → command", &mut track_cmd),
        ("camera batch → command", &mut batch_cmd),
    ] {
        hops.push((hop, summarize(v)));
    }
    let mut services = vec![];
    for s in SERVICES {
        if let (Some(b), Some(e)) = (before.get(s), after.get(s)) {
            services.push((s, 100.0 * (e.0 - b.0) / secs, e.1));
        }
    }
    Ok(ModeResult {
        mode,
        hops,
        services,
    })
}
