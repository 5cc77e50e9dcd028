//! The files a deployment config names — the iceoryx2 config, the predictor's model, the
//! planner's calibration, the camera's recording — opened and checked, and the quantities that
//! must fit each other checked: the `[setup]` interception column inside the sensor, a learned
//! model's sampling the tracker's, the calibration's rows inside the sensor.
//! `evcatch config` and `evcatch run` do this before any process starts: a missing or
//! truncated file is one config error (exit 2), not a crash-looping service.

use super::CliError;
use evcatch_runtime::{ConfigError, ConfigFile, DeploymentConfig};
use std::path::{Path, PathBuf};

fn value(file: &ConfigFile, section: &str, key: &str, message: String) -> CliError {
    CliError::Config(ConfigError::Value {
        path: file.path().to_owned(),
        section: section.into(),
        key: key.into(),
        message,
    })
}

/// The sensor the camera section produces when it can be known before the camera runs: the
/// simulator's, or the recording's (opened); a live source says so only once connected.
fn sensor(file: &ConfigFile) -> Result<Option<(u16, u16)>, CliError> {
    use evcatch_camera::config::Source;
    let cam: evcatch_camera::CameraConfig = file.section("camera")?;
    match cam.source {
        Source::Sim => Ok(Some((cam.sim.lens.width, cam.sim.lens.height))),
        Source::Network(_) | Source::Usb(_) => Ok(cam.replay.sensor.map(|[w, h]| (w, h))),
        Source::Replay => {
            // Relative to the file's folder, as the camera service opens it.
            let Some(path) = cam.replay.file.as_deref().map(|p| file.resolve(p)) else {
                return Err(value(file, "camera", "replay", "needs a file".into()));
            };
            // With the service's own options: a YARP channel on another format fails here.
            let options = evcatch_camera::source::ReplayOptions {
                sensor: cam
                    .replay
                    .sensor
                    .map(|[w, h]| evcatch_camera::formats::SensorSize {
                        width: w,
                        height: h,
                    }),
                reader: evcatch_camera::formats::ReaderOptions {
                    channel: cam.replay.channel,
                },
            };
            let bad = |e: String| value(file, "camera", "replay.file", e);
            let mut src = evcatch_camera::ReplaySource::open_with(&path, &options)
                .map_err(|e| bad(e.to_string()))?;
            use evcatch_camera::EventSource;
            src.start_us().map_err(|e| bad(e.to_string()))?;
            let s = src.sensor();
            Ok(Some((s.width, s.height)))
        }
    }
}

/// How the deployment's tracker samples.
fn tracker_sampling(file: &ConfigFile) -> Result<ipc_schema::Sampling, CliError> {
    Ok(evcatch_predictor::shell::tracker_sampling(file)?)
}

/// Every model `[predictor]` names loads, and fits the sampling it would serve: `model` the
/// tracker's (unless `per_sampling` overrides it there), each `per_sampling` entry its key's.
fn check_predictor_models(file: &ConfigFile) -> Result<(), CliError> {
    let pred: evcatch_predictor::shell::PredictorConfig = file.section("predictor")?;
    let tracker = tracker_sampling(file)?;
    let default_serves = (!pred.per_sampling.contains_key(tracker.as_str())).then_some(tracker);
    let entries = pred.per_sampling.iter().map(|(k, m)| {
        (
            format!("per_sampling.{k}"),
            m,
            ipc_schema::Sampling::from_name(k),
        )
    });
    for (key, model, serves) in
        std::iter::once(("model".to_string(), &pred.model, default_serves)).chain(entries)
    {
        let spec = evcatch_predictor::spec::PredictorSpec::parse(
            model,
            pred.precision.reproducible(),
            &pred.physics,
            |p| file.resolve(p),
        );
        let evcatch_predictor::spec::PredictorSpec::Lstm { path, .. } = spec else {
            continue;
        };
        let fail = |e: String| value(file, "predictor", &key, format!("{}: {e}", path.display()));
        let m = evcatch_predictor::model::Model::load(&path).map_err(|e| fail(e.to_string()))?;
        if let Some(s) = serves {
            evcatch_predictor::compat::check_model(&m.meta, s).map_err(fail)?;
        }
    }
    Ok(())
}

/// Checks every file `file` names and the sections' agreement.
pub fn check_files(file: &ConfigFile) -> Result<(), CliError> {
    let dep: DeploymentConfig = file.section("deployment")?;
    if dep.iceoryx2_config.is_some() || dep.iceoryx2_root.is_some() {
        let key = if dep.iceoryx2_config.is_some() {
            "iceoryx2_config"
        } else {
            "iceoryx2_root"
        };
        evcatch_runtime::ipc::iceoryx2_config(file, &dep)
            .map_err(|e| value(file, "deployment", key, e.to_string()))?;
    }
    let sensor = sensor(file)?;
    let setup: evcatch_geometry::SetupConfig = file.section("setup")?;
    setup.check(sensor).map_err(|(k, m)| {
        let on = sensor.map_or(String::new(), |(w, h)| format!(" ({w}x{h} sensor)"));
        value(file, "setup", k, format!("{m}{on}"))
    })?;
    check_predictor_models(file)?;
    check_supervision(file, &dep)?;
    let plan: evcatch_planner::config::PlannerConfig = file.section("planner")?;
    if plan.calibration == "sim" {
        // Rendered through the simulator's lens as the planner will: a lens that sees no
        // calibration height would stop the planner after every service had started.
        let cam: evcatch_camera::CameraConfig = file.section("camera")?;
        evcatch_planner::config::load_calibration("sim", &cam.sim.lens, &setup, |p| {
            file.resolve(p)
        })
        .map_err(|e| value(file, "planner", "calibration", e.to_string()))?;
    } else {
        let path = file.resolve(Path::new(&plan.calibration));
        let cal = evcatch_planner::calibration::Calibration::load(&path)
            .map_err(|e| value(file, "planner", "calibration", e.to_string()))?;
        let [lo, hi] = cal.valid_pixel_range;
        let (width, height) = sensor.unwrap_or(evcatch_runtime::limits::MAX_SENSOR);
        let h = f64::from(height);
        if !(lo.is_finite() && hi.is_finite() && lo >= -0.5 && hi <= h + 0.5) {
            return Err(value(
                file,
                "planner",
                "calibration",
                format!(
                    "{}: its pairs cover rows {lo}..{hi}, outside the {width}x{height} sensor",
                    path.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Shortest heartbeat deadline accepted, ms.
const MIN_HEARTBEAT_DEADLINE_MS: u64 = 100;

/// The supervisor's settings that only make sense together with the deployment's: a deadline
/// that a healthy service's heartbeats can meet, and executables that exist.
fn check_supervision(file: &ConfigFile, dep: &DeploymentConfig) -> Result<(), CliError> {
    let sup: evcatch_supervisor::config::SupervisorConfig = file.section("supervisor")?;
    // Three periods: a heartbeat may be a period late under load without the service being
    // hung (a deadline of 1 ms killed every service of a healthy deployment).
    let least = 3 * dep.heartbeat_ms;
    if sup.heartbeat_deadline_ms < least {
        return Err(value(
            file,
            "supervisor",
            "heartbeat_deadline_ms",
            format!(
                "{} ms is less than 3 × [deployment] heartbeat_ms ({} ms): healthy services \
                 would be killed as hung",
                sup.heartbeat_deadline_ms, dep.heartbeat_ms
            ),
        ));
    }
    // And never below what a loaded machine's scheduler can delay a healthy process by: 1 ms
    // heartbeats with a 3 ms deadline had every service killed again and again.
    if sup.heartbeat_deadline_ms < MIN_HEARTBEAT_DEADLINE_MS {
        return Err(value(
            file,
            "supervisor",
            "heartbeat_deadline_ms",
            format!(
                "{} ms is less than {MIN_HEARTBEAT_DEADLINE_MS} ms: a healthy service delayed \
                 by a busy machine would be killed as hung",
                sup.heartbeat_deadline_ms
            ),
        ));
    }
    for (service, exec) in &sup.exec {
        let path = file.resolve(Path::new(exec));
        let runnable = std::fs::metadata(&path).is_ok_and(|m| {
            use std::os::unix::fs::PermissionsExt;
            m.is_file() && m.permissions().mode() & 0o111 != 0
        });
        if !runnable {
            return Err(value(
                file,
                "supervisor",
                "exec",
                format!("{service}: {} is not an executable file", path.display()),
            ));
        }
    }
    Ok(())
}

/// `evcatch swap predictor --model M`: refuses a model that does not fit the deployment's
/// track before the supervisor is asked.
pub fn check_swap_model(config: Option<PathBuf>, model: &Path) -> Result<(), CliError> {
    let args = evcatch_runtime::ServiceArgs {
        config: super::default_config(config),
        generation: 0,
    };
    let (file, _) = evcatch_runtime::service::load_config(&args)?;
    let m =
        evcatch_predictor::model::Model::load(model).map_err(|e| CliError::Usage(e.to_string()))?;
    evcatch_predictor::compat::check_model(&m.meta, tracker_sampling(&file)?)
        .map_err(|e| CliError::Usage(format!("--model {}: {e}", model.display())))
}

#[cfg(test)]
mod tests {
    /// The TOML fuzz target's seed corpus through the whole check (sections and files): an
    /// error or ok, never a panic.
    #[test]
    fn the_fuzz_seed_corpus_is_checked_without_panicking() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/config_toml");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).expect("the corpus exists") {
            let path = e.expect("entry").path();
            let text =
                String::from_utf8_lossy(&std::fs::read(&path).expect("readable")).into_owned();
            if let Ok(file) = evcatch_runtime::ConfigFile::parse(&path, &text) {
                let _ = super::super::config::check(&file);
            }
            n += 1;
        }
        assert!(n > 0);
    }
}
