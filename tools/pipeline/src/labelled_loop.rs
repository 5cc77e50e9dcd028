//! The closed loop on throws already tracked and labelled (what `evcatch setup` holds of a
//! lab's session): the throws one after another through a predictor session, the planner and
//! the simulated Panda, each judged by the referee at its labelled crossing (the height from
//! the lab's calibration). Setup ranks its candidate predictors by these catches — the goal —
//! before their end-point errors.
//!
//! The throws may come from several recordings whose clocks overlap, so each is moved in time
//! to start a gap after the previous one's crossing: the chain skips the gap as it skips one in
//! a recording, with the robot settled at home, and the predictor meets the throws in order as
//! a live one does.

use crate::replay::{Chain, FrontEnd, ReplayOutcome};
use crate::truth::TruthThrow;
use evcatch_franka::sim_robot::SimPanda;
use evcatch_planner::calibration::CalibrationModel;
use evcatch_planner::plan::Planner;
use evcatch_predictor::endpoint::EndPointPredictor;
use evcatch_predictor::labelled::Labelled;
use evcatch_predictor::session::Session;
use evcatch_tracker::sampling::TrackPoint;
use ipc_schema::Sampling;

/// Time from one throw's crossing to the next throw's first sample, µs: more than the replay
/// chain's gap, so the robot settles and the clock jumps.
const BETWEEN_THROWS_US: i64 = 5_000_000;

/// What the closed loop made of a set of throws.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Catches {
    /// Throws the gripper touched.
    pub caught: usize,
    /// Throws the referee judged (every throw with a sample).
    pub judged: usize,
    /// Mean |gripper − ball| height at the crossings judged, m.
    pub mean_abs_error_z_m: f64,
    /// Per throw given, in order: caught (a throw not judged counts as missed), so that two
    /// predictors can be compared throw by throw.
    #[serde(skip)]
    pub hits: Vec<bool>,
}

impl Catches {
    /// Both sets of throws together (setup's folds).
    pub fn plus(&self, o: &Catches) -> Catches {
        let judged = self.judged + o.judged;
        let sum = |c: &Catches| {
            if c.judged == 0 {
                0.0
            } else {
                c.mean_abs_error_z_m * c.judged as f64
            }
        };
        Catches {
            caught: self.caught + o.caught,
            judged,
            mean_abs_error_z_m: if judged == 0 {
                f64::NAN
            } else {
                (sum(self) + sum(o)) / judged as f64
            },
            hits: [&self.hits[..], &o.hits[..]].concat(),
        }
    }
}

/// Everything of the chain but the predictor.
#[derive(Debug, Clone)]
pub struct LoopParts {
    /// A fresh planner (cloned per run).
    pub planner: Planner,
    /// The simulated Panda at rest at home (cloned per run).
    pub robot: SimPanda,
    /// The lab's pixel → height calibration (the referee's ball height at the crossing).
    pub calibration: CalibrationModel,
}

/// Runs `items` (labelled at `sampling`, in the predictor's own frame) through `predictor`,
/// the planner and the robot of `parts`, and counts the catches.
pub fn catches(
    parts: &LoopParts,
    sampling: Sampling,
    predictor: Box<dyn EndPointPredictor + Send>,
    gamma_n: Option<usize>,
    items: &[Labelled],
) -> Catches {
    let outcome = run(parts, sampling, predictor, gamma_n, items);
    // The truth throws are numbered by their index in `items`.
    let mut hits = vec![false; items.len()];
    let mut errors = vec![];
    for t in &outcome.throws {
        if let (Some(i), Some(hit), Some(e)) = (t.throw, t.hit, t.error_z_m)
            && let Some(h) = hits.get_mut(i as usize)
        {
            *h = hit;
            errors.push(e.abs());
        }
    }
    let n = errors.len();
    Catches {
        caught: hits.iter().filter(|h| **h).count(),
        judged: n,
        mean_abs_error_z_m: if n == 0 {
            f64::NAN
        } else {
            errors.iter().sum::<f64>() / n as f64
        },
        hits,
    }
}

/// The replay behind [`catches`]: one outcome row per throw with a sample.
fn run(
    parts: &LoopParts,
    sampling: Sampling,
    predictor: Box<dyn EndPointPredictor + Send>,
    gamma_n: Option<usize>,
    items: &[Labelled],
) -> ReplayOutcome {
    // Each throw's samples as track points, moved to start after the previous crossing.
    let mut throws: Vec<(Vec<TrackPoint>, TruthThrow)> = vec![];
    let mut next_start_us = 0i64;
    for (i, l) in items.iter().enumerate() {
        let Some(first) = l.samples.first() else {
            continue;
        };
        let shift = next_start_us - first.t_us;
        let points = l
            .samples
            .iter()
            .enumerate()
            .map(|(k, s)| TrackPoint {
                trajectory: l.trajectory,
                t_us: s.t_us + shift,
                dt_us: if k == 0 { 0 } else { s.dt_us },
                x: s.x_px,
                y: s.y_px,
                first: k == 0,
                end: false,
            })
            .collect();
        let truth = TruthThrow {
            throw: i as u32,
            t_cross_us: l.t_f_us + shift,
            y_cross_px: l.y_f_px,
            z_cross_m: None,
        };
        next_start_us = truth
            .t_cross_us
            .max(l.samples.last().map_or(0, |s| s.t_us + shift))
            + BETWEEN_THROWS_US;
        throws.push((points, truth));
    }
    let truths: Vec<TruthThrow> = throws.iter().map(|(_, t)| *t).collect();
    let chain = Chain {
        front: FrontEnd::Recorded(sampling),
        session: Session::new(predictor, gamma_n),
        planner: parts.planner.clone(),
        robot: parts.robot.clone(),
        calibration: parts.calibration,
    };
    let t0 = throws.first().map_or(0, |(p, _)| p[0].t_us) - 1_000;
    let mut running = chain.start(t0);
    for t in &truths {
        running.expect(t);
    }
    for (points, _) in &throws {
        // Each sample is answered, and its command executed, when it exists.
        for p in points {
            running.feed_track(std::slice::from_ref(p), p.t_us + 1);
        }
    }
    running.finish(&truths)
}
