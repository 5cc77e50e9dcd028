//! The lab as `evcatch setup` fits it from some of a session's throws (all of them for the
//! deployment, all but a fold's to measure the candidates), and the folds.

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

/// Fold `f` of `k`: (the rest, every k-th item from the f-th).
pub(super) fn split_fold<T: Clone>(items: &[T], k: usize, f: usize) -> (Vec<T>, Vec<T>) {
    let (mut rest, mut fold) = (vec![], vec![]);
    for (i, l) in items.iter().enumerate() {
        if i % k == f {
            fold.push(l.clone())
        } else {
            rest.push(l.clone())
        }
    }
    (rest, fold)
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
    fn every_item_is_held_out_in_exactly_one_fold() {
        let items: Vec<u32> = (0..10).collect();
        let mut seen = vec![];
        for f in 0..4 {
            let (rest, fold) = split_fold(&items, 4, f);
            assert_eq!(rest.len() + fold.len(), 10);
            assert!(fold.iter().all(|i| !rest.contains(i)));
            seen.extend(fold);
        }
        seen.sort();
        assert_eq!(seen, items);
        assert_eq!(split_fold(&items, 4, 1).1, vec![1, 5, 9]);
        assert_eq!(
            [1, 2, 3, 4, 11, 12, 13, 21, 22, 23].map(ordinal).join(" "),
            "1st 2nd 3rd 4th 11th 12th 13th 21st 22nd 23rd"
        );
    }
}
