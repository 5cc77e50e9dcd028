//! Image geometry every service may need without depending on another service: the lab's
//! `[setup]` (direction of travel, interception column, table row, scale), the camera's lens
//! (pinhole, pose, radial distortion) and its projection onto the throw plane, and the
//! calibration pairs (marker row ↔ robot height) that a lens renders. The camera's simulator
//! renders through it; the planner fits its simulated calibration from it.

pub mod calibration_pairs;
pub mod camera_model;
pub mod setup;

pub use setup::{Direction, InterceptionLine, SetupConfig};

impl evcatch_runtime::Validate for camera_model::LensConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        camera_model::LensConfig::validate(self)
    }
}
