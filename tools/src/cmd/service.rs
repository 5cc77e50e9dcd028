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

/// Runs the named service until SIGINT/SIGTERM.
pub fn run(cmd: ServiceCmd) -> ExitCode {
    let a = &cmd.args;
    match cmd.name.as_str() {
        "camera" => service_main::<evcatch_camera::shell::CameraShell>(a),
        "tracker" => service_main::<evcatch_tracker::shell::TrackerShell>(a),
        "predictor" => service_main::<evcatch_predictor::shell::PredictorShell>(a),
        "planner" => service_main::<evcatch_planner::shell::PlannerShell>(a),
        "franka" => service_main::<evcatch_franka::shell::FrankaShell>(a),
        _ => service_main::<evcatch_supervisor::shell::SupervisorShell>(a),
    }
}
