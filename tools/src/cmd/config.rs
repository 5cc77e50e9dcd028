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
    "setup",
    "camera",
    "tracker",
    "predictor",
    "planner",
    "franka",
    "supervisor",
];

/// Checks every section the way the services will parse it, and every file it names.
pub fn check(file: &ConfigFile) -> Result<(), CliError> {
    check_sections(file)?;
    // Every file the config names is opened and checked, and the sections agree.
    super::config_files::check_files(file)
}

/// Checks every section the way the services will parse it (not the files it names: for a
/// verb such as `simulate` that writes the recording the config will replay).
pub fn check_sections(file: &ConfigFile) -> Result<(), CliError> {
    file.check_sections(SECTIONS)?;
    file.section::<DeploymentConfig>("deployment")?;
    file.section::<evcatch_geometry::SetupConfig>("setup")?;
    file.section::<evcatch_camera::CameraConfig>("camera")?;
    file.section::<evcatch_tracker::TrackerConfig>("tracker")?;
    file.section::<evcatch_predictor::shell::PredictorConfig>("predictor")?;
    file.section::<evcatch_planner::config::PlannerConfig>("planner")?;
    file.section::<evcatch_franka::config::FrankaConfig>("franka")?;
    file.section::<evcatch_supervisor::shell::SupervisorConfig>("supervisor")?;
    Ok(())
}

/// Runs the check and says so.
pub fn run(a: ConfigArgs) -> Result<(), CliError> {
    let file = ConfigFile::load(&a.file)?;
    check(&file)?;
    println!("{}: ok", a.file.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::de::DeserializeOwned;

    fn same<T>(file: &ConfigFile, name: &str) -> Option<String>
    where
        T: DeserializeOwned + Default + evcatch_runtime::Validate + PartialEq + std::fmt::Debug,
    {
        let from_file: T = file.section(name).expect("deploy/evcatch.toml parses");
        let built_in = T::default();
        (from_file != built_in)
            .then(|| format!("[{name}]\n  file:     {from_file:?}\n  built-in: {built_in:?}"))
    }

    /// `deploy/evcatch.toml` says every key it shows has its default value, and the verbs run
    /// from outside the checkout use the built-in defaults: the two must be one system.
    #[test]
    fn the_built_in_defaults_equal_deploy_evcatch_toml_section_by_section() {
        let path = PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../deploy/evcatch.toml"
        ));
        let file = ConfigFile::load(&path).expect("deploy/evcatch.toml reads");
        check(&file).expect("deploy/evcatch.toml is valid");
        let mut deployment: DeploymentConfig = file.section("deployment").expect("parses");
        // The one key that names a file: the iceoryx2 settings shared with the stock `iox2`
        // CLI live beside the config; built in, a deployment uses iceoryx2's own settings
        // (a file cannot be a built-in default). Nothing in it changes what the cores compute.
        assert_eq!(
            deployment.iceoryx2_config.as_deref(),
            Some(std::path::Path::new("iceoryx2.toml"))
        );
        deployment.iceoryx2_config = None;
        let mut differ: Vec<String> = vec![];
        if deployment != DeploymentConfig::default() {
            differ.push(format!("[deployment] {deployment:?}"));
        }
        differ.extend(same::<evcatch_geometry::SetupConfig>(&file, "setup"));
        differ.extend(same::<evcatch_camera::CameraConfig>(&file, "camera"));
        differ.extend(same::<evcatch_tracker::TrackerConfig>(&file, "tracker"));
        // The other key that names files: the models of samplings other than the default
        // tracker's. Built in there are none (the verbs run outside the checkout, without
        // the models), so the default run (`events`) computes the same with either.
        let mut predictor: evcatch_predictor::shell::PredictorConfig =
            file.section("predictor").expect("parses");
        assert!(!predictor.per_sampling.contains_key("events"));
        for m in predictor.per_sampling.values() {
            assert!(m.starts_with("../models/"), "a shipped model: {m}");
        }
        predictor.per_sampling.clear();
        if predictor != Default::default() {
            differ.push(format!("[predictor] {predictor:?}"));
        }
        differ.extend(same::<evcatch_planner::config::PlannerConfig>(
            &file, "planner",
        ));
        differ.extend(same::<evcatch_franka::config::FrankaConfig>(
            &file, "franka",
        ));
        differ.extend(same::<evcatch_supervisor::shell::SupervisorConfig>(
            &file,
            "supervisor",
        ));
        assert!(
            differ.is_empty(),
            "sections that differ:\n{}",
            differ.join("\n")
        );
    }
}
