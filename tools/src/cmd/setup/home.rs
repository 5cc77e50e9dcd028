//! Where the gripper waits between throws, chosen for the lab: the closed loop's catches
//! depend on it as much as on the predictor (lab A's field sessions: 79 % waiting at 0.20 m,
//! 93.5 % at 0.28 m), and a lab's throws cross at their own heights. Setup tries the
//! configured height and a few around it with the chosen predictor on every held-out throw,
//! and moves away from the configured one only when another catches significantly more.

use super::choice::{Candidate, catches_significantly_more};
use super::folds::Folds;
use super::lab::Lab;
use super::{CliError, other};
use evcatch_franka::config::FrankaConfig;
use evcatch_franka::sim_robot::{SimPanda, capability};
use evcatch_pipeline::labelled_loop::{Catches, LoopParts, catches};
use evcatch_planner::calibration::CalibrationModel;
use evcatch_planner::config::PlannerConfig;
use evcatch_planner::plan::Planner;
use evcatch_predictor::labelled::Labelled;
use ipc_schema::Sampling;

/// Offsets from the configured waiting height that are tried, m.
const OFFSETS_M: [f64; 5] = [-0.10, -0.05, 0.0, 0.05, 0.10];

/// What the closed loop is built from: the base config's planner and robot, and the lab's
/// calibration.
pub(super) struct LoopSource<'a> {
    /// The base deployment config (its `[planner]`).
    pub(super) base: &'a evcatch_runtime::ConfigFile,
    /// Its `[franka]`.
    pub(super) franka: &'a FrankaConfig,
    /// The lab's pixel → height calibration.
    pub(super) calibration: CalibrationModel,
}

impl LoopSource<'_> {
    /// The configured waiting height, m.
    pub(super) fn home_m(&self) -> f64 {
        self.franka.motion.home_height_m
    }

    /// The planner and simulated robot with the gripper waiting at `home_m`.
    pub(super) fn parts(&self, home_m: f64) -> Result<LoopParts, CliError> {
        let mut franka = self.franka.clone();
        franka.motion.home_height_m = home_m;
        let planner: PlannerConfig = self.base.section("planner")?;
        let (model, _) = capability(&franka.line(), &franka.motion).map_err(other)?;
        Ok(LoopParts {
            planner: Planner::new(planner.decision(), model, self.calibration),
            robot: SimPanda::new(&franka.line(), &franka.motion, 0).map_err(other)?,
            calibration: self.calibration,
        })
    }
}

/// One waiting height tried.
#[derive(Debug, serde::Serialize)]
pub(super) struct Tried {
    /// Height above the table, m.
    pub(super) home_height_m: f64,
    /// The chosen predictor's catches of every held-out throw waiting there.
    pub(super) catches: Catches,
}

/// The waiting height setup chose, and what it tried.
#[derive(Debug, serde::Serialize)]
pub(super) struct Home {
    /// The base config's, m.
    pub(super) configured_m: f64,
    /// The one written, m.
    pub(super) chosen_m: f64,
    /// Every height tried.
    pub(super) tried: Vec<Tried>,
}

/// Tries the waiting heights with `chosen` (measured in `folds`, each fold's predictor on
/// that fold's held-out throws of `items`, labelled at `sampling`).
pub(super) fn choose_home(
    source: &LoopSource,
    chosen: &Candidate,
    (sampling, items): (&'static str, &[Labelled]),
    (folds, split): (&[Lab], &Folds),
    gamma_n: Option<usize>,
) -> Result<Home, CliError> {
    let configured_m = source.home_m();
    let motion = &source.franka.motion;
    let mut tried = vec![];
    let Some(s) = Sampling::from_name(sampling) else {
        return Ok(Home {
            configured_m,
            chosen_m: configured_m,
            tried,
        });
    };
    for home_height_m in OFFSETS_M
        .map(|d| configured_m + d)
        .into_iter()
        .filter(|h| (motion.height_min_m..=motion.height_max_m).contains(h))
    {
        let parts = source.parts(home_height_m)?;
        let mut all: Option<Catches> = None;
        for (f, (lab, spec)) in folds.iter().zip(&chosen.fold_specs).enumerate() {
            let held = split.split(items, |l| l.trajectory, f).1;
            let p = spec.build(&lab.setup).map_err(other)?.predictor;
            let got = catches(&parts, s, p, gamma_n, &held);
            all = Some(all.map_or_else(|| got.clone(), |a| a.plus(&got)));
        }
        if let Some(catches) = all {
            tried.push(Tried {
                home_height_m,
                catches,
            });
        }
    }
    Ok(Home {
        configured_m,
        chosen_m: pick(&tried, configured_m),
        tried,
    })
}

/// The height with the most catches (the nearest to the configured one among equals), taken
/// only when it catches significantly more than the configured height.
fn pick(tried: &[Tried], configured_m: f64) -> f64 {
    let best = tried.iter().max_by(|a, b| {
        a.catches.caught.cmp(&b.catches.caught).then(
            (b.home_height_m - configured_m)
                .abs()
                .total_cmp(&(a.home_height_m - configured_m).abs()),
        )
    });
    let configured = tried.iter().find(|t| t.home_height_m == configured_m);
    match (best, configured) {
        (Some(b), Some(c)) if catches_significantly_more(&b.catches.hits, &c.catches.hits) => {
            b.home_height_m
        }
        _ => configured_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tried(home_height_m: f64, caught: impl Fn(usize) -> bool) -> Tried {
        let hits: Vec<bool> = (0..40).map(caught).collect();
        Tried {
            home_height_m,
            catches: Catches {
                caught: hits.iter().filter(|h| **h).count(),
                judged: 40,
                mean_abs_error_z_m: 0.01,
                hits,
            },
        }
    }

    #[test]
    fn the_configured_height_stays_unless_another_catches_significantly_more() {
        // 0.18 m misses 10 throws the others catch; 0.33 m catches one more than 0.28 m.
        let lab = [
            tried(0.18, |i| i >= 10),
            tried(0.28, |i| i != 0),
            tried(0.33, |_| true),
        ];
        assert_eq!(pick(&lab, 0.28), 0.28);
        // Configured at 0.18 m, 0.33 m catches 10 more of the same throws: it moves, to the
        // most catches.
        assert_eq!(pick(&lab, 0.18), 0.33);
        // Equal catches: the nearest to the configured height; nothing tried: the configured.
        let flat = [
            tried(0.23, |i| i > 5),
            tried(0.38, |i| i > 5),
            tried(0.48, |_| false),
        ];
        assert_eq!(pick(&flat, 0.48), 0.38);
        assert_eq!(pick(&[], 0.28), 0.28);
    }
}
