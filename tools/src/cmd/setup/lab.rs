//! The lab as `evcatch setup` fits it from some of a session's throws (all of them for the
//! deployment, all but a fold's to measure the candidates).

use super::CliError;
use evcatch_geometry::{Direction, SetupConfig};
use evcatch_pipeline::session_fit::{SessionFit, TrackPoint3, fit_session};
use evcatch_predictor::physics::PhysicsConfig;

/// The lab as fitted from some of the session's throws.
pub(super) struct Lab {
    /// What the fit found.
    pub(super) fitted: SessionFit,
    /// The geometry.
    pub(super) setup: SetupConfig,
    /// The physics baseline's fitted priors.
    pub(super) physics: PhysicsConfig,
}

/// Fits the geometry and the physics priors to `tracks` (`what` names them in errors).
pub(super) fn fit_lab(
    tracks: &[Vec<TrackPoint3>],
    column: f64,
    direction: Direction,
    (base_setup, base_physics): (&SetupConfig, &PhysicsConfig),
    sensor: Option<(u16, u16)>,
    what: &str,
) -> Result<Lab, CliError> {
    let fitted: SessionFit =
        fit_session(tracks).map_err(|e| CliError::Usage(format!("{what}: {e}")))?;
    let setup = SetupConfig {
        interception_x_px: column,
        direction,
        table_row_px: fitted.bounce_row_px + base_setup.ball_radius_m * fitted.px_per_m,
        px_per_m: fitted.px_per_m,
        ball_radius_m: base_setup.ball_radius_m,
    };
    setup
        .check(sensor)
        .map_err(|(k, m)| CliError::Usage(format!("{what}: inferred {k}: {m}")))?;
    let physics = PhysicsConfig {
        gravity_px_s2: Some(fitted.gravity_px_s2),
        bounce_row_px: Some(fitted.bounce_row_px),
        restitution: fitted.restitution.mean.clamp(0.05, 1.0),
        restitution_sigma: fitted.restitution.sd.max(0.03),
        tangential_loss: fitted.tangential_loss.mean.clamp(0.0, 0.9),
        tangential_loss_sigma: fitted.tangential_loss.sd.max(0.02),
        ..base_physics.clone()
    };
    physics
        .validate()
        .map_err(|(k, m)| CliError::Other(format!("{what}: fitted physics {k}: {m}")))?;
    Ok(Lab {
        fitted,
        setup,
        physics,
    })
}

/// "1st", "2nd", "3rd", "4th", …
pub(super) fn ordinal(n: usize) -> String {
    let suffix = match (n % 10, n % 100) {
        (1, 11) | (2, 12) | (3, 13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{n}{suffix}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ordinals_read_as_english() {
        assert_eq!(
            [1, 2, 3, 4, 11, 12, 13, 21, 22, 23].map(ordinal).join(" "),
            "1st 2nd 3rd 4th 11th 12th 13th 21st 22nd 23rd"
        );
    }
}
