//! Fuzz target: parsing a deployment config and every section of it must never panic or hang,
//! whatever the text (errors are fine).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let path = std::path::Path::new("fuzz.toml");
    let Ok(file) = evcatch_runtime::ConfigFile::parse(path, &text) else {
        return;
    };
    let _ = file.section::<evcatch_runtime::DeploymentConfig>("deployment");
    let _ = file.section::<evcatch_camera::CameraConfig>("camera");
    let _ = file.section::<evcatch_tracker::TrackerConfig>("tracker");
    let _ = file.section::<evcatch_predictor::shell::PredictorConfig>("predictor");
    let _ = file.section::<evcatch_planner::config::PlannerConfig>("planner");
    let _ = file.section::<evcatch_franka::config::FrankaConfig>("franka");
    let _ = file.section::<evcatch_supervisor::shell::SupervisorConfig>("supervisor");
});
