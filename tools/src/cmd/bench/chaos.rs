//! `evcatch bench chaos`: a supervised simulated deployment with a random service killed
//! (SIGKILL) every few seconds; reports throws lost per kill, crash-to-ready time and the
//! /dev/shm entries before and after.

use super::super::CliError;
use super::stats::summarize;
use super::supervised::status;
use evcatch_runtime::control::ControlClient;
use evcatch_runtime::{ConfigFile, DeploymentConfig, Ipc};
use ipc_schema::TRUTH_CROSSING_KNOWN;
use ipc_schema::channels::{Outcomes, TruthCh};
use rand::{Rng, SeedableRng};
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// Options of `evcatch bench chaos`.
#[derive(clap::Args)]
pub struct ChaosArgs {
    /// Simulated throws to run.
    #[arg(long, default_value_t = 100)]
    throws: u32,
    /// Kill a random service this often, s.
    #[arg(long, default_value_t = 5.0)]
    kill_every: f64,
    /// Seed of the choice of victims.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

const SERVICES: [&str; 5] = ["camera", "tracker", "predictor", "planner", "franka"];

fn shm_count(prefix: &str) -> usize {
    std::fs::read_dir("/dev/shm").map_or(0, |d| {
        d.flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
            .count()
    })
}

fn pid_and_ready(v: &serde_json::Value, service: &str) -> Option<(u64, bool)> {
    v["services"]
        .as_array()?
        .iter()
        .find(|s| s["service"] == service)
        .map(|s| (s["pid"].as_u64().unwrap_or(0), s["status"] == "ready"))
}

/// Runs the chaos benchmark.
pub fn run(a: ChaosArgs) -> Result<(), CliError> {
    if a.throws == 0 || !(a.kill_every.is_finite() && a.kill_every >= 0.5) {
        return Err(CliError::Usage(
            "--throws must be ≥ 1 and --kill-every ≥ 0.5 s".into(),
        ));
    }
    let dir = std::env::temp_dir().join(format!("evcatch-chaos-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .map_err(|e| CliError::Other(format!("{}: {e}", dir.display())))?;
    let prefix = format!("evchaos{}_", std::process::id());
    let config = dir.join("chaos.toml");
    let text = format!(
        "[deployment]\ninstance = \"chaos{pid}\"\niceoryx2_prefix = \"{prefix}\"\niceoryx2_root = \"{root}/\"\n\
         [predictor]\nmodel = \"physics\"\n[planner]\nstrategy = \"closed-loop\"\n[franka]\nstate_every_ticks = 10\n",
        pid = std::process::id(),
        root = dir.join("iox2").display()
    );
    std::fs::write(&config, text).map_err(|e| CliError::Other(e.to_string()))?;
    let shm_before = shm_count(&prefix);
    let log =
        std::fs::File::create(dir.join("run.err")).map_err(|e| CliError::Other(e.to_string()))?;
    let exe = std::env::current_exe().map_err(|e| CliError::Other(e.to_string()))?;
    let mut run = std::process::Command::new(exe)
        .args(["run", "--config"])
        .arg(&config)
        .stdout(std::process::Stdio::null())
        .stderr(log)
        .spawn()
        .map_err(|e| CliError::Other(format!("cannot start the deployment: {e}")))?;
    let result = drive(&a, &config);
    // Stop the deployment whatever happened, then count what is left.
    // SAFETY: our own unreaped child.
    unsafe { libc::kill(run.id() as libc::pid_t, libc::SIGTERM) };
    let _ = run.wait();
    let shm_after = shm_count(&prefix);
    let report = result?;
    let kills = report.kills.len().max(1) as f64;
    let lost = report.thrown.saturating_sub(report.hits);
    let mut ready_ms: Vec<f64> = report.kills.iter().filter_map(|k| k.1).collect();
    let ready = summarize(&mut ready_ms);
    println!(
        "chaos: {} throws, {} kills (one every {} s), seed {}",
        report.thrown,
        report.kills.len(),
        a.kill_every,
        a.seed
    );
    for s in SERVICES {
        let n = report.kills.iter().filter(|k| k.0 == s).count();
        println!("  {s:<9} killed {n}×");
    }
    println!(
        "throws judged {} / hits {} / not caught {} → {:.2} throws lost per kill (target ≤ 1; includes the usual misses)",
        report.judged,
        report.hits,
        lost,
        lost as f64 / kills
    );
    if !ready_ms.is_empty() {
        println!(
            "crash-to-ready: p50 {:.0} ms, p99 {:.0} ms, max {:.0} ms (target ≤ 250 ms); {} of {} kills came back",
            ready.p50_ns,
            ready.p99_ns,
            ready_ms.last().copied().unwrap_or(0.0),
            ready_ms.len(),
            report.kills.len()
        );
    }
    println!(
        "/dev/shm entries of the deployment: before {shm_before}, after {shm_after} (target: equal)"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

struct Report {
    thrown: usize,
    judged: usize,
    hits: usize,
    kills: Vec<(&'static str, Option<f64>)>,
}

fn drive(a: &ChaosArgs, config: &std::path::Path) -> Result<Report, CliError> {
    let file = ConfigFile::load(config)?;
    let dep: DeploymentConfig = file.section("deployment")?;
    let ipc = Ipc::new(&file, &dep, &format!("chaos-{}", std::process::id()))?;
    let client = ControlClient::new(&ipc)?;
    let truth = ipc.inbox::<TruthCh>()?;
    let outcomes = ipc.inbox::<Outcomes>()?;
    let start = Instant::now();
    while status(&client).is_none_or(|v| {
        SERVICES
            .iter()
            .any(|s| pid_and_ready(&v, s).is_none_or(|p| !p.1))
    }) {
        if start.elapsed() > Duration::from_secs(30) {
            return Err(CliError::Other(
                "the deployment was not ready within 30 s".into(),
            ));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut rng = rand_pcg::Pcg64::seed_from_u64(a.seed);
    let (mut thrown, mut judged, mut hits) = (BTreeSet::new(), BTreeSet::new(), 0usize);
    let mut kills = vec![];
    let kill_every =
        crate::cmd::seconds_arg("--kill-every", a.kill_every).map_err(CliError::Usage)?;
    let mut next_kill = Instant::now() + kill_every;
    let mut last_progress = Instant::now();
    let mut last_judged = 0;
    while judged.len() < a.throws as usize {
        truth.drain(|t| {
            if t.flags & TRUTH_CROSSING_KNOWN != 0 {
                thrown.insert(t.throw_id);
            }
        })?;
        outcomes.drain(|o| {
            if judged.insert(o.throw_id) && o.hit == 1 {
                hits += 1;
            }
        })?;
        if judged.len() != last_judged {
            last_judged = judged.len();
            last_progress = Instant::now();
        } else if last_progress.elapsed() > Duration::from_secs(30) {
            return Err(CliError::Other(format!(
                "no throw judged for 30 s ({} so far): the deployment is stuck",
                judged.len()
            )));
        }
        if Instant::now() >= next_kill {
            next_kill += kill_every;
            let victim = SERVICES[rng.random_range(0..SERVICES.len())];
            let Some((pid, _)) = status(&client).and_then(|v| pid_and_ready(&v, victim)) else {
                continue;
            };
            // SAFETY: kill(2) on the pid the supervisor reports for its live child.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            let killed = Instant::now();
            let mut back = None;
            while killed.elapsed() < Duration::from_secs(5) {
                if let Some((p, true)) = status(&client).and_then(|v| pid_and_ready(&v, victim))
                    && p != pid
                {
                    back = Some(killed.elapsed().as_secs_f64() * 1e3);
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            eprintln!(
                "chaos: killed {victim} (pid {pid}); back after {}",
                back.map_or("—".into(), |b| format!("{b:.0} ms"))
            );
            kills.push((victim, back));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(Report {
        thrown: thrown.len().max(judged.len()),
        judged: judged.len(),
        hits,
        kills,
    })
}
