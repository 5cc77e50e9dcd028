//! The capability of a gripper line: what the planner and the driver both plan with — the
//! motion model whose bounds are tightened until the hardest moves of the configured range fit
//! every joint limit.

use crate::agility::Agility;
use crate::ik::{IkError, VerticalLine};
use crate::limits::JointLimits;
use crate::line_path::LinePath;
use crate::motion::{MotionConfig, MotionModel};

/// Share of each joint derivative limit the planned motions may use (the rest absorbs the
/// finite-difference noise of the executed joints).
pub const JOINT_HEADROOM: f64 = 0.9;

/// Why a gripper line has no capability (and so no robot can be built on it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CapabilityError {
    /// The line is unreachable.
    #[error("gripper line: {0}")]
    Ik(#[from] IkError),
    /// The motion settings are bad.
    #[error("[franka.motion] {0}: {1}")]
    Config(&'static str, String),
}

/// The capability of a gripper line: the motion model with limits tightened until the
/// hardest full-range moves fit every joint limit (what the planner and the driver share).
pub fn capability(
    line: &VerticalLine,
    motion: &MotionConfig,
) -> Result<(MotionModel, LinePath), CapabilityError> {
    motion
        .validate()
        .map_err(|(k, m)| CapabilityError::Config(k, m))?;
    let path = LinePath::new(line)?;
    let limits = path.joint_safe_limits(&motion.limits(), &JointLimits::PANDA, JOINT_HEADROOM);
    let mut model = MotionModel::new(*motion, limits);
    if motion.per_move_limits {
        model = model.with_agility(Agility::new(
            &path,
            &JointLimits::PANDA,
            JOINT_HEADROOM,
            motion.limits(),
            limits,
            motion.height_min_m,
            motion.height_max_m,
        ));
    }
    Ok((model, path))
}
