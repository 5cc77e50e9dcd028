//! `evcatch run`: the main job — a supervised deployment of every service.

use evcatch_runtime::{ServiceArgs, service_main};
use std::path::PathBuf;
use std::process::ExitCode;

/// Options of `evcatch run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Deployment config; default `deploy/evcatch.toml` when present, else built-in defaults.
    #[arg(long, short = 'c', value_name = "FILE")]
    config: Option<PathBuf>,
    /// Stop by itself after this many seconds (default: run until Ctrl-C or SIGTERM).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Stop after this many throws have been judged.
    #[arg(long, value_name = "N")]
    throws: Option<u32>,
}

/// `--throws N` on a simulated camera that draws fewer would wait for ever on sensor noise.
fn check_throws_to_come(file: &evcatch_runtime::ConfigFile, n: u32) -> Result<(), super::CliError> {
    let cam: evcatch_camera::CameraConfig = file.section("camera")?;
    let sup: evcatch_supervisor::config::SupervisorConfig = file.section("supervisor")?;
    let franka: evcatch_panda::config::FrankaConfig = file.section("franka")?;
    // A throw is judged by the simulated Franka's referee against the simulated camera's
    // ground truth: without either, `--throws` would wait for ever.
    let runs = |s: &str| sup.services.iter().any(|x| x == s);
    let missing = if !matches!(cam.source, evcatch_camera::config::Source::Sim) {
        Some("the camera is not the simulator ([camera] source), so no ground truth comes")
    } else if !runs("camera") {
        Some("no camera runs ([supervisor] services)")
    } else if !runs("franka") {
        Some("no franka runs ([supervisor] services), so no referee")
    } else if franka.backend != evcatch_panda::config::Backend::Sim {
        Some("the franka backend is not `sim`, whose referee judges throws")
    } else {
        None
    };
    if let Some(why) = missing {
        return Err(super::CliError::Usage(format!(
            "--throws {n}: nothing in this deployment judges throws: {why}; use --duration"
        )));
    }
    if cam.sim.throws != 0 && n > cam.sim.throws {
        return Err(super::CliError::Usage(format!(
            "--throws {n}: the simulated camera draws only {} ([camera.sim] throws)",
            cam.sim.throws
        )));
    }
    Ok(())
}

/// Runs the supervisor in this process; it starts the services as child processes.
pub fn run(a: RunArgs) -> ExitCode {
    if let Some(n) = a.throws {
        if n == 0 {
            eprintln!("evcatch: error: --throws must be at least 1");
            return ExitCode::from(2);
        }
        // SAFETY: set before this process starts any other thread.
        unsafe {
            std::env::set_var(
                evcatch_supervisor::shell::STOP_AFTER_THROWS_ENV,
                n.to_string(),
            )
        };
    }
    if let Some(d) = a.duration {
        let d = match super::seconds_arg("--duration", d) {
            Ok(d) if !d.is_zero() => d,
            Ok(_) => {
                eprintln!("evcatch: error: --duration must be more than 0 seconds, got 0");
                return ExitCode::from(2);
            }
            Err(e) => {
                eprintln!("evcatch: error: {e}");
                return ExitCode::from(2);
            }
        };
        std::thread::spawn(move || {
            std::thread::sleep(d);
            evcatch_runtime::signals::request_shutdown();
        });
    }
    let args = ServiceArgs {
        config: super::default_config(a.config),
        generation: 0,
    };
    // Every section is checked before any process starts: a typo fails here, not in a child.
    let lock = match evcatch_runtime::service::load_config(&args)
        .map_err(super::CliError::from)
        .and_then(|(file, dep)| {
            super::config::check(&file)?;
            if let Some(n) = a.throws {
                check_throws_to_come(&file, n)?;
            }
            // A second `run` of the instance: one line, before anything is logged.
            evcatch_supervisor::instance_lock::acquire_for(&file, &dep)
                .map_err(super::CliError::Other)
        }) {
        Ok(lock) => lock,
        Err(e) => return super::report(Err(e)),
    };
    let code = service_main::<evcatch_supervisor::shell::SupervisorShell>(&args);
    drop(lock);
    code
}
