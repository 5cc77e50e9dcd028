//! `[franka]`: which robot, where its gripper line is, and how it moves.

use crate::ik::{VerticalLine, default_line};
use crate::kinematics::Joints;
use crate::motion::MotionConfig;
use evcatch_runtime::{Validate, WaitMode};
use serde::Deserialize;

/// Which robot the driver talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The kinematic Panda with its referee (default).
    Sim,
    /// A real Panda through the Franka Control Interface (build with `--features fci`).
    Fci,
}

/// `[franka.line]`: the vertical line of the gripper in the robot's base frame.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LineConfig {
    /// Base-frame x of the line, m.
    pub x_m: f64,
    /// Base-frame y of the line, m.
    pub y_m: f64,
    /// Base-frame z of the table top, m.
    pub table_z_m: f64,
    /// The arm's reference posture along the line, joints 1–7, rad: the IK takes the joints
    /// nearest it, which sets how fast the gripper can move (a line placed elsewhere may want
    /// another; see `DEFAULT_REFERENCE` in `panda/src/ik.rs` for how the default was found).
    pub reference_rad: Joints,
}

impl Default for LineConfig {
    fn default() -> Self {
        let l = default_line();
        LineConfig {
            x_m: l.x_m,
            y_m: l.y_m,
            table_z_m: l.table_z_m,
            reference_rad: l.reference,
        }
    }
}

/// `[franka.fci]`: the real robot.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FciConfig {
    /// The robot's FCI address.
    pub robot_ip: String,
}

impl Default for FciConfig {
    fn default() -> Self {
        FciConfig {
            robot_ip: "172.16.0.2".into(),
        }
    }
}

/// `[franka]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrankaConfig {
    /// `sim` or `fci`.
    pub backend: Backend,
    /// The gripper line.
    pub line: LineConfig,
    /// Range, limits and profiles along the line.
    pub motion: MotionConfig,
    /// The real robot.
    pub fci: FciConfig,
    /// Publish the robot state every this many control ticks (1 = 1 kHz).
    pub state_every_ticks: u32,
    /// Overrides `[deployment] wait` for the command and truth inputs.
    pub wait: Option<WaitMode>,
}

impl Default for FrankaConfig {
    fn default() -> Self {
        FrankaConfig {
            backend: Backend::Sim,
            line: LineConfig::default(),
            motion: MotionConfig::default(),
            fci: FciConfig::default(),
            state_every_ticks: 1,
            wait: None,
        }
    }
}

impl FrankaConfig {
    /// The gripper line with the motion's height range.
    pub fn line(&self) -> VerticalLine {
        VerticalLine {
            x_m: self.line.x_m,
            y_m: self.line.y_m,
            table_z_m: self.line.table_z_m,
            height_min_m: self.motion.height_min_m,
            height_max_m: self.motion.height_max_m,
            reference: self.line.reference_rad,
        }
    }
}

impl Validate for FrankaConfig {
    fn validate(&self) -> Result<(), (&'static str, String)> {
        self.motion
            .validate()
            .map_err(|(k, m)| ("motion", format!("{k}: {m}")))?;
        self.line()
            .validate()
            .map_err(|e| ("line", e.to_string()))?;
        // The whole range must be reachable inside the joint limits (a millisecond of IK).
        crate::line_path::LinePath::new(&self.line()).map_err(|e| {
            (
                "line",
                format!("not reachable along the whole height range: {e}"),
            )
        })?;
        if !(1..=1000).contains(&self.state_every_ticks) {
            return Err((
                "state_every_ticks",
                format!("{} is outside 1..=1000", self.state_every_ticks),
            ));
        }
        if self.backend == Backend::Fci && !cfg!(feature = "fci") {
            return Err((
                "backend",
                "`fci` needs a build with `--features fci` (evcatch-franka)".into(),
            ));
        }
        Ok(())
    }
}
