//! `evcatch config FILE`: validates every section of a deployment config.

use super::CliError;
use evcatch_runtime::{ConfigFile, DeploymentConfig};
use std::path::PathBuf;

/// Options of `evcatch config`.
#[derive(clap::Args)]
pub struct ConfigArgs {
    /// The file to check.
    file: PathBuf,
}

/// The sections a deployment config may have.
pub const SECTIONS: &[&str] = &[
    "deployment",
    "camera",
    "tracker",
    "predictor",
    "planner",
    "franka",
    "supervisor",
];

/// Checks every section the way the services will parse it.
pub fn check(file: &ConfigFile) -> Result<(), CliError> {
    file.check_sections(SECTIONS)?;
    file.section::<DeploymentConfig>("deployment")?;
    file.section::<evcatch_camera::CameraConfig>("camera")?;
    file.section::<evcatch_tracker::TrackerConfig>("tracker")?;
    file.section::<evcatch_predictor::shell::PredictorConfig>("predictor")?;
    file.section::<evcatch_planner::config::PlannerConfig>("planner")?;
    file.section::<evcatch_franka::config::FrankaConfig>("franka")?;
    file.section::<evcatch_supervisor::shell::SupervisorConfig>("supervisor")?;
    // Every file the config names is opened and checked, and the sections agree.
    super::config_files::check_files(file)
}

/// Runs the check and says so.
pub fn run(a: ConfigArgs) -> Result<(), CliError> {
    let file = ConfigFile::load(&a.file)?;
    check(&file)?;
    println!("{}: ok", a.file.display());
    Ok(())
}
