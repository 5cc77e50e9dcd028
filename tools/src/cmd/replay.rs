//! `evcatch replay`: a recording through decoder → tracker → predictor → planner → simulated
//! Panda (+ referee) in one process, on the live services' cores.

mod dump;

use super::CliError;
use evcatch_camera::source::{EventSource, ReplaySource};
use evcatch_franka::config::FrankaConfig;
use evcatch_franka::sim_robot::SimPanda;
use evcatch_pipeline::replay::{Chain, ReplayOutcome};
use evcatch_pipeline::truth::read_truth;
use evcatch_planner::config::PlannerConfig;
use evcatch_planner::shell::planner_for;
use evcatch_predictor::session::Session;
use evcatch_predictor::shell::PredictorConfig;
use evcatch_tracker::TrackerConfig;
use evcatch_tracker::config::SamplingName;
use ipc_schema::{Sampling, Strategy};
use std::path::{Path, PathBuf};

/// Options of `evcatch replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The recording (AEDAT4, EVT 2.0/3.0, ECD, YARP).
    recording: PathBuf,
    /// conv, dec or closed-loop (default: `[planner] strategy`).
    #[arg(long)]
    strategy: Option<String>,
    /// events, events33hz or events10hz (default: the model's own).
    #[arg(long)]
    sampling: Option<String>,
    /// A model (.safetensors) or `physics` (default: `[predictor] model`).
    #[arg(long)]
    model: Option<String>,
    /// A calibration.toml or a pairs CSV `pixel_y,robot_z_m` (default: RECORDING's
    /// `<stem>.calib.csv` when present, else `[planner] calibration`).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// The interception column, px (default: `[setup] interception_x_px`).
    #[arg(long)]
    interception_x: Option<f64>,
    /// Truth CSV (default: `<stem>.truth.csv` beside the recording, when present).
    #[arg(long)]
    truth: Option<PathBuf>,
    /// One JSON object per throw, then a summary object.
    #[arg(long)]
    json: bool,
    /// Deployment config (default: built-in defaults).
    #[arg(long, short = 'c')]
    config: Option<PathBuf>,
    /// Sensor size for formats without a header (ECD, YARP), e.g. 304x240.
    #[arg(long, value_name = "WxH")]
    sensor: Option<String>,
    /// Writes every track sample, prediction and robot command the chain computes to FILE,
    /// one JSON object a line: `channel` (track, prediction, command) and the fields the live
    /// channel carries, decoded from the published layout as `probe echo --json` does.
    #[arg(long, value_name = "FILE.jsonl")]
    dump_samples: Option<PathBuf>,
}

/// `dir/field-00.aedat4` → `dir/field-00<suffix>`.
fn beside(recording: &Path, suffix: &str) -> PathBuf {
    let stem = recording
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    recording.with_file_name(format!("{stem}{suffix}"))
}

/// Runs one replay and prints its throws and summary.
pub fn run(a: ReplayArgs) -> Result<(), CliError> {
    let file = super::load_config(a.config.clone())?;
    let mut tracker: TrackerConfig = file.section("tracker")?;
    let mut planner_cfg: PlannerConfig = file.section("planner")?;
    let franka: FrankaConfig = file.section("franka")?;
    let predictor_cfg: PredictorConfig = file.section("predictor")?;
    if let Some(s) = &a.strategy {
        planner_cfg.strategy = Strategy::from_name(s).ok_or_else(|| {
            CliError::Usage(format!("unknown strategy {s:?} (conv, dec, closed-loop)"))
        })?;
    }
    let calibration = a
        .calibration
        .clone()
        .or_else(|| Some(beside(&a.recording, ".calib.csv")).filter(|p| p.exists()));
    if let Some(c) = &calibration {
        // Read here first so that its errors name the file given (or found), not the config's
        // `[planner] calibration` it replaces.
        evcatch_planner::calibration::Calibration::load(c)
            .map_err(|e| CliError::Other(e.to_string()))?;
        planner_cfg.calibration = std::path::absolute(c)
            .map_err(|e| CliError::Other(format!("{}: {e}", c.display())))?
            .to_string_lossy()
            .into_owned();
    }
    let setup = super::learn::setup_from(&file, a.interception_x)?;
    // The config's predictor for the sampling asked, else for the tracker's.
    let asked = match &a.sampling {
        Some(s) => {
            SamplingName::try_from(s.clone())
                .map_err(CliError::Usage)?
                .0
        }
        None => tracker.sampling.0,
    };
    let spec = super::learn::spec_from(&file, a.model.as_deref(), None, asked)?;
    let built = super::learn::predictor(&spec, &setup)?;
    let model = spec.label();
    // The baseline answers whatever the tracker samples; a learned model gets its own.
    let sampling_name = a.sampling.clone().unwrap_or(match built.sampling {
        Some(s) => s.as_str().to_string(),
        None => tracker.sampling.0.as_str().to_string(),
    });
    let sampling = SamplingName::try_from(sampling_name.clone()).map_err(CliError::Usage)?;
    // `--sampling S --model M`: a model answers only the sampling it was trained for.
    if let Some(s) = built.sampling.filter(|&s| s != sampling.0) {
        return Err(CliError::Usage(format!(
            "{model} was trained for `{}` samples, not the `{sampling_name}` asked",
            s.as_str()
        )));
    }
    if !matches!(
        sampling.0,
        Sampling::Events | Sampling::Events33Hz | Sampling::Events10Hz | Sampling::Full
    ) {
        return Err(CliError::Usage(format!(
            "replay tracks events: sampling `{sampling_name}` needs frames"
        )));
    }
    tracker.sampling = sampling;
    let truth_path = a
        .truth
        .clone()
        .or_else(|| Some(beside(&a.recording, ".truth.csv")).filter(|p| p.exists()));
    crate::output::note_input(&a.recording);
    for p in truth_path.iter().chain(&calibration) {
        crate::output::note_input(p);
    }
    if planner_cfg.calibration != "sim" {
        crate::output::note_input(&file.resolve(std::path::Path::new(&planner_cfg.calibration)));
    }
    let truth = match &truth_path {
        Some(p) => read_truth(p).map_err(CliError::Other)?,
        None => vec![],
    };
    let sensor = match &a.sensor {
        Some(s) => Some(super::recording::parse_sensor(s)?),
        None => None,
    };
    let mut src =
        ReplaySource::open(&a.recording, sensor).map_err(|e| CliError::Other(e.to_string()))?;
    let size = src.sensor();
    // The column is checked against the sensor before any work, like `evcatch config` does.
    evcatch_runtime::limits::check_interception_x(setup.interception_x_px, Some(size.width))
        .map_err(|m| {
            CliError::Usage(format!(
                "interception column {m} ({}x{} sensor of {})",
                size.width,
                size.height,
                a.recording.display()
            ))
        })?;
    let (planner, calibration) =
        planner_for(&file, &planner_cfg, &setup).map_err(CliError::from)?;
    let robot = SimPanda::new(&franka.line(), &franka.motion, 0)
        .map_err(|e| CliError::Other(e.to_string()))?;
    let chain = Chain {
        front: evcatch_pipeline::replay::FrontEnd::Events(Box::new(
            evcatch_tracker::TrackerCore::new(&tracker, setup.line(), size.width, size.height),
        )),
        session: Session::new(built.predictor, predictor_cfg.gamma_n),
        planner,
        robot,
        calibration: calibration.model,
    };
    let started = std::time::Instant::now();
    let outcome = match &a.dump_samples {
        None => chain.run(&mut src, &truth),
        Some(path) => {
            let mut dump = dump::Dump::create(path, &a.recording)?;
            let outcome = chain.run_observed(&mut src, &truth, &mut |s| dump.write(s));
            dump.finish(outcome.is_ok())?;
            outcome
        }
    }
    .map_err(|e| {
        // A read error already names the recording; others get its name once.
        let (name, e) = (a.recording.display().to_string(), e.to_string());
        CliError::Other(if e.starts_with(&name) {
            e
        } else {
            format!("{name}: {e}")
        })
    })?;
    print(
        &a,
        &outcome,
        &model,
        &sampling_name,
        planner_cfg.strategy,
        !truth.is_empty(),
        started.elapsed().as_secs_f64(),
    )
}

fn print(
    a: &ReplayArgs,
    o: &ReplayOutcome,
    model: &str,
    sampling: &str,
    strategy: Strategy,
    has_truth: bool,
    wall_s: f64,
) -> Result<(), CliError> {
    let judged: Vec<bool> = o.throws.iter().filter_map(|t| t.hit).collect();
    let hits = judged.iter().filter(|h| **h).count();
    let converged = o
        .throws
        .iter()
        .filter(|t| t.plan.as_ref().is_some_and(|p| p.t_conv_us.is_some()))
        .count();
    let feasible = o
        .throws
        .iter()
        .filter(|t| t.plan.as_ref().is_some_and(|p| p.feasible))
        .count();
    let summary = serde_json::json!({
        "summary": true,
        "recording": a.recording.display().to_string(),
        "model": model,
        "sampling": sampling,
        "strategy": strategy.as_str(),
        "throws": if has_truth { serde_json::json!(judged.len()) } else { serde_json::Value::Null },
        "trajectories": o.throws.iter().filter(|t| t.plan.is_some()).count(),
        "converged": converged,
        "feasible": feasible,
        "hits": if has_truth { serde_json::json!(hits) } else { serde_json::Value::Null },
        "success": if has_truth && !judged.is_empty() { serde_json::json!(hits as f64 / judged.len() as f64) } else { serde_json::Value::Null },
        "refused": o.refused,
        "samples": o.samples,
        "wall_s": (wall_s * 1000.0).round() / 1000.0,
    });
    if a.json {
        for t in &o.throws {
            println!(
                "{}",
                serde_json::to_string(t).map_err(|e| CliError::Other(e.to_string()))?
            );
        }
        println!("{summary}");
        return Ok(());
    }
    println!(
        "{:>5} {:>5} {:>9} {:>9} {:>8} {:>7} {:>9} {:>5} {:>8}  reason",
        "throw", "traj", "t_conv", "t_dec", "y_f px", "z m", "arrive", "hit", "err cm"
    );
    let ms = |v: Option<i64>| v.map_or("-".to_string(), |t| format!("{:.1}", t as f64 * 1e-3));
    for t in &o.throws {
        let p = t.plan.as_ref();
        println!(
            "{:>5} {:>5} {:>9} {:>9} {:>8} {:>7} {:>9} {:>5} {:>8}  {}",
            t.throw.map_or("-".into(), |v| v.to_string()),
            p.map_or("-".into(), |p| p.trajectory.to_string()),
            ms(p.and_then(|p| p.t_conv_us)),
            ms(p.and_then(|p| p.t_decision_us)),
            p.and_then(|p| p.y_f_px)
                .map_or("-".into(), |v| format!("{v:.1}")),
            p.and_then(|p| p.z_target_m)
                .map_or("-".into(), |v| format!("{v:.3}")),
            ms(p.and_then(|p| p.t_arrive_us)),
            t.hit.map_or("-", |h| if h { "hit" } else { "miss" }),
            t.error_z_m
                .map_or("-".into(), |e| format!("{:+.1}", e * 100.0)),
            p.map_or("not tracked", |p| p.reason.as_str()),
        );
    }
    println!("{summary}");
    Ok(())
}
