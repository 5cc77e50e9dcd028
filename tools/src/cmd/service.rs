//! `evcatch service <name>`: any service in this one binary.

use evcatch_runtime::{ServiceArgs, service_main};
use std::process::ExitCode;

/// Which service to run, and its arguments.
#[derive(clap::Args)]
pub struct ServiceCmd {
    /// camera, tracker, predictor, planner, franka or supervisor.
    #[arg(value_parser = ["camera", "tracker", "predictor", "planner", "franka", "supervisor"])]
    name: String,
    #[command(flatten)]
    args: ServiceArgs,
}

/// Runs the named service until SIGINT/SIGTERM, once its config passed what `evcatch config`
/// checks: a service started by hand, by a per-service systemd unit or by a swap's `--exec`
/// script with a config `run` would refuse (a model of another sampling, a column outside the
/// sensor) used to run with it, and a swapped-in predictor then answered nothing.
pub fn run(cmd: ServiceCmd) -> ExitCode {
    let a = &cmd.args;
    let checked = evcatch_runtime::service::load_config(a)
        .map_err(super::CliError::from)
        .and_then(|(file, _)| super::config::check(&file));
    if let Err(e) = checked {
        return super::report(Err(e));
    }
    match cmd.name.as_str() {
        "camera" => service_main::<evcatch_camera::shell::CameraShell>(a),
        "tracker" => service_main::<evcatch_tracker::shell::TrackerShell>(a),
        "predictor" => service_main::<evcatch_predictor::shell::PredictorShell>(a),
        "planner" => service_main::<evcatch_planner::shell::PlannerShell>(a),
        "franka" => service_main::<evcatch_franka::shell::FrankaShell>(a),
        _ => service_main::<evcatch_supervisor::shell::SupervisorShell>(a),
    }
}
