//! `[planner]`: the strategy, the convergence threshold and where the calibration comes from.

use crate::calibration::{Calibration, CalibrationError, Pair, fit_best};
use crate::plan::DecisionConfig;
use evcatch_geometry::SetupConfig;
use evcatch_geometry::calibration_pairs::{calibration_pairs, lab_heights};
use evcatch_geometry::camera_model::{Camera, LensConfig};
use evcatch_runtime::{Validate, WaitMode};
use ipc_schema::Strategy;
use serde::Deserialize;
use std::path::Path;

/// `[planner]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// conv, dec or closed-loop.
    #[serde(with = "crate::plan::strategy_name")]
    pub strategy: Strategy,
    /// Convergence threshold γ*, px/s.
    pub gamma_star_px_s: f64,
    /// Safety margin subtracted from the latest start, s.
    pub margin_s: f64,
    /// closed-loop: re-target when the target moves by more than this, m.
    pub retarget_threshold_m: f64,
    /// closed-loop: when stopping at the target would be late, pass through it at the
    /// predicted crossing and stop at most this far beyond, m (0: always stop at the target).
    pub pass_through_max_m: f64,
    /// Pixel→height calibration: a `calibration.toml` or a pairs CSV (relative to the config
    /// file), or `sim`: fitted to pairs rendered through the simulated camera of `[camera.sim]`.
    pub calibration: String,
    /// Overrides `[deployment] wait`.
    pub wait: Option<WaitMode>,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        let d = DecisionConfig::default();
        PlannerConfig {
            strategy: d.strategy,
            gamma_star_px_s: d.gamma_star_px_s,
            margin_s: d.margin_s,
            retarget_threshold_m: d.retarget_threshold_m,
            pass_through_max_m: d.pass_through_max_m,
            calibration: "sim".into(),
            wait: None,
        }
    }
}

impl PlannerConfig {
    /// The decision rules.
    pub fn decision(&self) -> DecisionConfig {
        DecisionConfig {
            strategy: self.strategy,
            gamma_star_px_s: self.gamma_star_px_s,
            margin_s: self.margin_s,
            retarget_threshold_m: self.retarget_threshold_m,
            pass_through_max_m: self.pass_through_max_m,
        }
    }
}

impl Validate for PlannerConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.calibration.trim().is_empty() {
            return Err(("calibration", "must be a file or `sim`".into()));
        }
        self.decision().validate()
    }
}

/// The calibration of the simulated camera: the lab's protocol (8 heights × 10 acquisitions,
/// 0.3 px of row noise, fixed seed) rendered through `lens` aimed at the lab `setup`, fitted
/// like real pairs.
pub fn sim_calibration(
    lens: &LensConfig,
    setup: &SetupConfig,
) -> Result<Calibration, CalibrationError> {
    let camera = Camera::new(*lens, setup);
    // Rows do not depend on the mirror; the column is found in the camera's own frame.
    let column = setup
        .direction
        .mirror_u(setup.interception_x_px, lens.width);
    let pairs: Vec<Pair> = calibration_pairs(&camera, column, &lab_heights(), 10, 0.3, 7)
        .into_iter()
        .map(|p| Pair {
            pixel_y: p.pixel_y,
            robot_z_m: p.robot_z_m,
        })
        .collect();
    fit_best(&pairs)
}

/// Loads `source` (`sim`, or a file resolved by `resolve`).
pub fn load_calibration(
    source: &str,
    lens: &LensConfig,
    setup: &SetupConfig,
    resolve: impl Fn(&Path) -> std::path::PathBuf,
) -> Result<Calibration, CalibrationError> {
    if source == "sim" {
        sim_calibration(lens, setup)
    } else {
        Calibration::load(&resolve(Path::new(source)))
    }
}
