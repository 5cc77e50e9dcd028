//! The planner's core: from predictions (and the robot's state) to motion commands, by one of
//! three strategies, with a report per throw.
//!
//! - `conv` (seed): at t_conv, move to the converged ŷ_F with the seed's quintic; ignore later
//!   predictions. A throw that never converges is not attempted.
//! - `dec` (seed): wait for the latest start t̂_dec = t̂_F − T_min − margin, where T_min is the
//!   time-optimal motion from the robot's current state; then move time-optimally; ignore later
//!   predictions. The planner starts on the last prediction before t̂_dec would pass (the next
//!   one is expected one sample period later). Only predictions that carry a γ (the predictor
//!   has seen its N samples) set t̂_dec.
//! - `closed-loop` (the seed's proposed future work): start at t_conv (or at t̂_dec if that comes
//!   first) and re-target on every later prediction that moves the target by more than a
//!   threshold, time-optimally from the current state; the driver checks every limit. When
//!   stopping at the target would be late, the move passes through it at t̂_F and stops beyond
//!   (`intercept`).
//!
//! Heights come from ŷ_F through the pixel→height calibration; a target outside the gripper's
//! range is clamped and reported as infeasible.

use crate::calibration::CalibrationModel;
use crate::convergence::ConvergenceTest;
use crate::intercept::intercept;
use evcatch_panda::motion::MotionModel;
use evcatch_panda::profile::{AxisState, Profile};
use ipc_schema::{CommandKind, Prediction, RobotState, Strategy};
use serde::Deserialize;

/// A plan is feasible when the gripper is this close to its target at t̂_F, m.
pub const REACH_TOLERANCE_M: f64 = 0.01;

/// A closed-loop move is re-planned when t̂_F moves by more than this, µs: a move passing
/// through its target is timed to t̂_F (1 ms at the arm's 0.9 m/s is under a millimetre).
pub const RETIME_US: i64 = 1_000;

/// … within this of the predicted crossing, µs (t̂_F keeps moving by a few ms early on, and
/// re-timing then would multiply the commands for moves that mostly stop at their target; a
/// move passing through earlier is re-timed once inside it).
pub const RETIME_HORIZON_US: i64 = 300_000;

/// `[planner]` settings of the decision rules.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DecisionConfig {
    /// conv, dec or closed-loop.
    #[serde(with = "strategy_name")]
    pub strategy: Strategy,
    /// Convergence threshold γ*, px/s.
    pub gamma_star_px_s: f64,
    /// Safety margin subtracted from the latest start, s.
    pub margin_s: f64,
    /// closed-loop: re-target when the target moves by more than this, m.
    pub retarget_threshold_m: f64,
    /// closed-loop: when stopping at the target would be late, pass through it and stop at
    /// most this far beyond, m (0: always stop at the target).
    pub pass_through_max_m: f64,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        DecisionConfig {
            strategy: Strategy::ClosedLoop,
            gamma_star_px_s: 100.0,
            margin_s: 0.02,
            retarget_threshold_m: 0.002,
            pass_through_max_m: 0.1,
        }
    }
}

impl DecisionConfig {
    /// Returns `(key, problem)` for the first bad value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.gamma_star_px_s.is_finite() && self.gamma_star_px_s > 0.0) {
            return Err((
                "gamma_star_px_s",
                format!("{} must be a positive number", self.gamma_star_px_s),
            ));
        }
        if !(self.margin_s.is_finite() && (0.0..=1.0).contains(&self.margin_s)) {
            return Err((
                "margin_s",
                format!("{} must be within 0–1 s", self.margin_s),
            ));
        }
        if !(self.pass_through_max_m.is_finite() && (0.0..=1.0).contains(&self.pass_through_max_m))
        {
            return Err((
                "pass_through_max_m",
                format!("{} must be within 0–1 m", self.pass_through_max_m),
            ));
        }
        if !(self.retarget_threshold_m.is_finite() && self.retarget_threshold_m >= 0.0) {
            return Err((
                "retarget_threshold_m",
                format!("{} must be ≥ 0", self.retarget_threshold_m),
            ));
        }
        Ok(())
    }
}

/// serde for a `Strategy` written by name.
pub mod strategy_name {
    use ipc_schema::Strategy;
    use serde::{Deserialize, Deserializer};

    /// Parses `conv`, `dec` or `closed-loop`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Strategy, D::Error> {
        let s = String::deserialize(d)?;
        Strategy::from_name(&s).ok_or_else(|| {
            serde::de::Error::custom(format!("unknown strategy {s:?} (conv, dec, closed-loop)"))
        })
    }
}

/// One prediction as the planner sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictionIn {
    /// Trajectory id.
    pub trajectory: u32,
    /// Data time of the track sample it answers, µs.
    pub t_us: i64,
    /// Predicted crossing row, px.
    pub y_f_px: f64,
    /// Predicted crossing time, µs.
    pub t_f_us: i64,
    /// γ, px/s (NaN until known).
    pub gamma: f64,
}

impl From<&Prediction> for PredictionIn {
    /// The wire prediction as the planner sees it (f32 ŷ_F and γ widened): the one place its
    /// fields are copied, used by the planner shell and the offline chain alike.
    fn from(p: &Prediction) -> Self {
        PredictionIn {
            trajectory: p.trajectory_id,
            t_us: p.stamp.data_time_us,
            y_f_px: p.y_f_px as f64,
            t_f_us: p.t_f_us,
            gamma: p.gamma as f64,
        }
    }
}

/// The robot as the planner knows it from the driver's state: height and vertical velocity.
/// The wire state carries no acceleration, so the planner plans from zero acceleration — live
/// and in the offline chain alike. None when either value is not finite.
pub fn planning_state(s: &RobotState) -> Option<AxisState> {
    (s.gripper_z_m.is_finite() && s.gripper_vz_mps.is_finite()).then_some(AxisState {
        position: s.gripper_z_m,
        velocity: s.gripper_vz_mps,
        acceleration: 0.0,
    })
}

/// A motion command: the driver's own request type, so both sides agree on its meaning.
pub use evcatch_panda::motion::MotionRequest as Command;

/// What the planner did for one throw (`evcatch replay --json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ThrowReport {
    /// Trajectory id.
    pub trajectory: u32,
    /// First prediction, µs.
    pub t_first_us: i64,
    /// Convergence time, µs (None if never).
    pub t_conv_us: Option<i64>,
    /// When the planner committed to moving, µs (None if it never moved).
    pub t_decision_us: Option<i64>,
    /// The latest start t̂_dec = t̂_F − T_min − margin as estimated from the last prediction
    /// with a γ before the robot committed (the last one, if it never did), µs: the seed's
    /// decision time, which t_conv must precede for the throw to converge in time.
    pub t_dec_us: Option<i64>,
    /// ŷ_F of the prediction used (the last one, for closed-loop), px.
    pub y_f_px: Option<f64>,
    /// t̂_F of the prediction used, µs.
    pub t_f_us: Option<i64>,
    /// Final gripper target (the height the gripper must be at at t̂_F), m.
    pub z_target_m: Option<f64>,
    /// When the gripper comes to rest (at its target, or beyond it when passing through), µs.
    pub t_arrive_us: Option<i64>,
    /// Whether the last command passes the target at t̂_F in motion and stops beyond it
    /// (closed-loop, when stopping at the target would be late).
    pub through: bool,
    /// Whether the planned motion is inside the range and within 1 cm of its target at t̂_F.
    pub feasible: bool,
    /// Why not, when not feasible.
    pub reason: String,
    /// Commands sent.
    pub commands: u32,
}

#[derive(Debug, Clone)]
struct Throw {
    report: ThrowReport,
    last_t_us: i64,
    last_gap_us: i64,
    committed: bool,
}

/// The planner's decision state.
#[derive(Debug, Clone)]
pub struct Planner {
    config: DecisionConfig,
    model: MotionModel,
    calibration: CalibrationModel,
    convergence: ConvergenceTest,
    throw: Option<Throw>,
    finished: Vec<ThrowReport>,
}

impl Planner {
    /// A planner deciding with `config`, moving with `model`, mapping rows to heights with
    /// `calibration`.
    pub fn new(config: DecisionConfig, model: MotionModel, calibration: CalibrationModel) -> Self {
        Planner {
            config,
            model,
            calibration,
            convergence: ConvergenceTest::new(config.gamma_star_px_s),
            throw: None,
            finished: vec![],
        }
    }

    /// The strategy.
    pub fn strategy(&self) -> Strategy {
        self.config.strategy
    }

    /// Takes one prediction and the robot's current state; returns the command to send, if any.
    pub fn on_prediction(&mut self, p: &PredictionIn, robot: &AxisState) -> Option<Command> {
        if !(p.y_f_px.is_finite()) {
            return None;
        }
        if self
            .throw
            .as_ref()
            .is_none_or(|t| t.report.trajectory != p.trajectory)
        {
            self.finish();
            self.convergence.reset();
            self.throw = Some(Throw {
                report: ThrowReport {
                    trajectory: p.trajectory,
                    t_first_us: p.t_us,
                    t_conv_us: None,
                    t_decision_us: None,
                    t_dec_us: None,
                    y_f_px: None,
                    t_f_us: None,
                    z_target_m: None,
                    t_arrive_us: None,
                    through: false,
                    feasible: false,
                    reason: "no decision".into(),
                    commands: 0,
                },
                last_t_us: p.t_us,
                last_gap_us: 0,
                committed: false,
            });
        }
        let converged_now = self.convergence.observe(p.t_us, p.gamma);
        let strategy = self.config.strategy;
        let (target, inside) = self.model.clamp(self.calibration.height_m(p.y_f_px));
        let throw = self.throw.as_mut()?;
        if p.t_us > throw.last_t_us {
            throw.last_gap_us = p.t_us - throw.last_t_us;
        }
        throw.last_t_us = p.t_us;
        if converged_now {
            throw.report.t_conv_us = Some(p.t_us);
        }
        // The latest start is judged with the same yardstick as feasibility: the gripper must be
        // within REACH_TOLERANCE_M of the target at t̂_F. The time-optimal move creeps over its
        // last centimetre (~90 ms at this robot's deceleration), so it may start that much later.
        let latest_start = |model: &MotionModel, margin: f64| -> Option<i64> {
            let t_reach = time_within(
                &Profile::JerkLimited(model.fastest(robot, target).ok()?),
                target,
                REACH_TOLERANCE_M,
            );
            Some(p.t_f_us - ((t_reach + margin) * 1e6).round() as i64)
        };
        // A prediction without γ comes before the predictor has seen N samples: nothing says
        // yet whether it is settling, and the first ones (two or three points of a parabola)
        // can put the crossing in the past. It cannot set the latest start.
        let t_dec = if throw.committed || !p.gamma.is_finite() {
            None
        } else {
            latest_start(&self.model, self.config.margin_s)
        };
        if t_dec.is_some() {
            throw.report.t_dec_us = t_dec;
        }
        let due = t_dec.is_some_and(|t_dec| p.t_us + throw.last_gap_us >= t_dec);
        let kind = if !throw.committed {
            let go = match strategy {
                Strategy::Conv => converged_now,
                Strategy::Dec => due,
                Strategy::ClosedLoop => converged_now || due,
            };
            if !go {
                return None;
            }
            throw.committed = true;
            throw.report.t_decision_us = Some(p.t_us);
            CommandKind::Move
        } else if strategy == Strategy::ClosedLoop && p.t_us < p.t_f_us {
            let current = throw.report.z_target_m.unwrap_or(robot.position);
            // A move passing through is timed to t̂_F (a later crossing would find the gripper
            // past the target), so a new t̂_F re-plans it too. Any move is re-planned then, not
            // only one passing through: whether a move passes through depends on the robot's
            // state, and the planner decides when to send from predictions alone, so a live
            // deployment sends the commands `evcatch replay` computes. (A move to rest at the
            // target re-planned from its own state goes on as it was.)
            let retimed = p.t_f_us - p.t_us <= RETIME_HORIZON_US
                && throw
                    .report
                    .t_f_us
                    .is_some_and(|t| (p.t_f_us - t).abs() > RETIME_US);
            if (target - current).abs() <= self.config.retarget_threshold_m && !retimed {
                return None;
            }
            CommandKind::Retarget
        } else {
            return None;
        };
        let t_go_s = (p.t_f_us - p.t_us) as f64 * 1e-6;
        let (profile, stop_z_m, through) =
            plan_move(&self.config, &self.model, robot, target, t_go_s)?;
        let arrival = p.t_us + (profile.duration() * 1e6).round() as i64;
        // Feasible: inside the range, and the gripper within 1 cm of the target at t̂_F (a
        // late re-target by a millimetre "arrives" after t̂_F but is already there).
        let at_crossing = profile.sample(t_go_s).position;
        let short_m = (at_crossing - target).abs();
        let r = &mut throw.report;
        r.y_f_px = Some(p.y_f_px);
        r.t_f_us = Some(p.t_f_us);
        r.z_target_m = Some(target);
        r.t_arrive_us = Some(arrival);
        r.through = through;
        r.commands += 1;
        r.feasible = inside && short_m <= REACH_TOLERANCE_M;
        r.reason = if !inside {
            format!(
                "target {:.3} m outside the gripper's range (clamped)",
                self.calibration.height_m(p.y_f_px)
            )
        } else if short_m > REACH_TOLERANCE_M && through {
            format!(
                "{:.1} cm short of the target at the predicted crossing, even passing through it",
                short_m * 100.0
            )
        } else if short_m > REACH_TOLERANCE_M {
            format!(
                "{:.1} cm short of the target at the predicted crossing (arrives {:.1} ms late)",
                short_m * 100.0,
                (arrival - p.t_f_us) as f64 * 1e-3
            )
        } else {
            String::new()
        };
        Some(Command {
            kind,
            strategy,
            trajectory: p.trajectory,
            target_z_m: stop_z_m,
            start_time_us: p.t_us,
            arrival_time_us: arrival,
        })
    }

    /// The height a command answering `p` sends the gripper to from `robot` (ŷ_F's height,
    /// or beyond it when passing through), without changing the planner: for checks that
    /// replay a live planner's decisions from the robot states it saw.
    pub fn command_target(&self, p: &PredictionIn, robot: &AxisState) -> Option<f64> {
        let (target, _) = self.model.clamp(self.calibration.height_m(p.y_f_px));
        let t_go_s = (p.t_f_us - p.t_us) as f64 * 1e-6;
        plan_move(&self.config, &self.model, robot, target, t_go_s).map(|(_, stop, _)| stop)
    }

    /// Closes the throw in progress (its report joins `take_finished`).
    pub fn finish(&mut self) {
        if let Some(mut t) = self.throw.take() {
            if t.report.t_decision_us.is_none() {
                t.report.reason = match self.config.strategy {
                    Strategy::Conv => "never converged".into(),
                    _ => "no prediction reached the decision time".into(),
                };
            }
            self.finished.push(t.report);
        }
    }

    /// Reports of the throws closed so far, oldest first.
    pub fn take_finished(&mut self) -> Vec<ThrowReport> {
        std::mem::take(&mut self.finished)
    }

    /// The trajectory in progress, if any.
    pub fn current(&self) -> Option<&ThrowReport> {
        self.throw.as_ref().map(|t| &t.report)
    }

    /// The profile a command makes from `robot` (what the driver will execute), for callers
    /// that simulate the robot themselves.
    pub fn profile_for(&self, c: &Command, robot: &AxisState) -> Option<Profile> {
        self.model.profile(c.strategy, robot, c.target_z_m).ok()
    }
}

/// The move to `target` from `robot`, `t_go_s` before the crossing: the profile, the height it
/// stops at and whether it passes through the target on the way. closed-loop passes through
/// when stopping at the target would be late; the seed's strategies move to rest at the target,
/// as the seed did.
fn plan_move(
    config: &DecisionConfig,
    model: &MotionModel,
    robot: &AxisState,
    target: f64,
    t_go_s: f64,
) -> Option<(Profile, f64, bool)> {
    if config.strategy == Strategy::ClosedLoop {
        let i = intercept(model, robot, target, t_go_s, config.pass_through_max_m).ok()?;
        Some((Profile::JerkLimited(i.profile), i.stop_z_m, i.through))
    } else {
        let profile = model.profile(config.strategy, robot, target).ok()?;
        Some((profile, target, false))
    }
}

/// The first time `profile` comes within `tol` of `target` and stays there: bisection over
/// the profile's duration, assuming one approach (true of the time-optimal rest-to-rest and
/// state-to-rest moves planned here).
fn time_within(profile: &Profile, target: f64, tol: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, profile.duration());
    if (profile.sample(0.0).position - target).abs() <= tol {
        return 0.0;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if (profile.sample(mid).position - target).abs() <= tol {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_panda::motion::MotionConfig;

    /// Rows map to heights as z = (222 − y) / 200 (the sim camera's scale, level).
    fn calib() -> CalibrationModel {
        CalibrationModel::Quadratic {
            a: 0.0,
            b: -1.0 / 200.0,
            c: 222.0 / 200.0,
        }
    }

    fn planner(strategy: Strategy) -> Planner {
        planner_with(DecisionConfig {
            strategy,
            gamma_star_px_s: 50.0,
            ..DecisionConfig::default()
        })
    }

    /// A planner deciding with `cfg`, on the unbounded line's limits and `calib`.
    fn planner_with(cfg: DecisionConfig) -> Planner {
        let mc = MotionConfig::default();
        Planner::new(cfg, MotionModel::new(mc, mc.limits()), calib())
    }

    /// A throw predicted every 10 ms from t = 0 to 750 ms, crossing at 800 ms; ŷ_F settles from
    /// 60 px off onto row 142 (0.4 m) with γ given.
    fn throw(traj: u32) -> Vec<PredictionIn> {
        (0..=75)
            .map(|i| {
                let t = i as i64 * 10_000;
                let y = 142.0 + 60.0 * (-(i as f64) / 8.0).exp();
                let gamma = if i < 2 {
                    f64::NAN
                } else {
                    60.0 * (-(i as f64) / 8.0).exp() / 8.0 * 100.0
                };
                PredictionIn {
                    trajectory: traj,
                    t_us: t,
                    y_f_px: y,
                    t_f_us: 800_000,
                    gamma,
                }
            })
            .collect()
    }

    fn run(p: &mut Planner, preds: &[PredictionIn]) -> Vec<Command> {
        let home = AxisState::at_rest(0.325);
        preds
            .iter()
            .filter_map(|x| p.on_prediction(x, &home))
            .collect()
    }

    #[test]
    fn conv_moves_once_at_the_first_prediction_below_gamma_star() {
        let mut p = planner(Strategy::Conv);
        let cmds = run(&mut p, &throw(1));
        assert_eq!(cmds.len(), 1);
        // γ = 750·e^(−i/8) < 50 first at i = 22 (e^(−22/8) = 0.0639 → 47.9).
        assert_eq!(cmds[0].start_time_us, 220_000);
        let y = 142.0 + 60.0 * (-22.0f64 / 8.0).exp();
        assert!((cmds[0].target_z_m - (222.0 - y) / 200.0).abs() < 1e-12);
        p.finish();
        let r = &p.take_finished()[0];
        assert_eq!(r.t_conv_us, Some(220_000));
        assert!(r.feasible, "{r:?}");
    }

    #[test]
    fn dec_starts_at_the_last_prediction_before_the_latest_start() {
        let mut p = planner(Strategy::Dec);
        let cmds = run(&mut p, &throw(1));
        assert_eq!(cmds.len(), 1);
        let c = cmds[0];
        // Independent check: the latest start from rest at home for the gripper to be within
        // 1 cm of the target at the crossing. The time-optimal move ends decelerating at
        // a_max, so its last centimetre takes √(2 · 0.01 / a_max) (jerk ramps of 2 ms aside).
        let mc = MotionConfig::default();
        let m = MotionModel::new(mc, mc.limits());
        let profile = m
            .fastest(&AxisState::at_rest(0.325), c.target_z_m)
            .expect("valid in this test");
        let last_cm = (2.0 * REACH_TOLERANCE_M / mc.max_acceleration_mps2).sqrt();
        let t_dec = 800_000.0 - (profile.duration() - last_cm + 0.02) * 1e6;
        let start = c.start_time_us as f64;
        assert!(
            start <= t_dec + 5_000.0 && start > t_dec - 25_000.0,
            "{c:?} t_dec {t_dec}"
        );
        let at_crossing = profile
            .sample((800_000 - c.start_time_us) as f64 * 1e-6)
            .position;
        assert!(
            (at_crossing - c.target_z_m).abs() <= REACH_TOLERANCE_M,
            "within 1 cm at the crossing: {at_crossing}"
        );
        assert!(
            c.arrival_time_us > 800_000 - 25_000,
            "it starts later than a full arrival by t_F would allow"
        );
    }

    #[test]
    fn a_prediction_without_gamma_never_sets_the_latest_start() {
        // Two early points of a parabola can put the crossing "now": without γ that must not
        // make dec or closed-loop commit, and no t̂_dec is reported from it.
        for strategy in [Strategy::Dec, Strategy::ClosedLoop] {
            let mut p = planner(strategy);
            let early = PredictionIn {
                trajectory: 1,
                t_us: 0,
                y_f_px: 30.0,
                t_f_us: 5_000,
                gamma: f64::NAN,
            };
            assert!(
                run(
                    &mut p,
                    &[
                        early,
                        PredictionIn {
                            t_us: 1_000,
                            ..early
                        }
                    ]
                )
                .is_empty(),
                "{strategy:?}"
            );
            assert_eq!(p.current().and_then(|r| r.t_dec_us), None);
            let judged = PredictionIn {
                t_us: 2_000,
                gamma: 1e4,
                ..early
            };
            assert_eq!(
                run(&mut p, &[judged]).len(),
                1,
                "{strategy:?} commits once γ exists and t̂_dec has passed"
            );
            assert!(
                p.current()
                    .and_then(|r| r.t_dec_us)
                    .is_some_and(|t| t < 2_000)
            );
        }
    }

    #[test]
    fn closed_loop_starts_at_convergence_and_retargets() {
        let mut p = planner(Strategy::ClosedLoop);
        let cmds = run(&mut p, &throw(1));
        assert_eq!(cmds[0].kind, CommandKind::Move);
        assert_eq!(cmds[0].start_time_us, 220_000);
        assert!(cmds.len() > 1 && cmds[1..].iter().all(|c| c.kind == CommandKind::Retarget));
        // Every re-target moved the goal by more than the threshold.
        for w in cmds.windows(2) {
            assert!((w[1].target_z_m - w[0].target_z_m).abs() > 0.002);
        }
    }

    #[test]
    fn a_late_closed_loop_move_passes_through_and_is_retimed_with_the_crossing() {
        // 100 ms before the crossing the target is 5 cm above the gripper at rest. At this
        // planner's 13 m/s² a move to rest takes 2·√(0.05/13) = 124 ms, so it must pass through
        // (accelerating throughout covers 13·0.1²/2 = 6.5 cm).
        let aim_row = 222.0 - 200.0 * 0.375;
        let late = PredictionIn {
            trajectory: 1,
            t_us: 700_000,
            y_f_px: aim_row,
            t_f_us: 800_000,
            gamma: 1.0,
        };
        let mut p = planner(Strategy::ClosedLoop);
        let first = run(&mut p, &[late]);
        assert_eq!(first.len(), 1);
        let stop = first[0].target_z_m;
        assert!(
            stop > 0.375 + 1e-4 && stop <= 0.375 + 0.1 + 1e-9,
            "stop {stop}"
        );
        let r = p.current().expect("a throw").clone();
        assert!(r.through && r.feasible, "{r:?}");
        assert_eq!(
            p.command_target(&late, &AxisState::at_rest(0.325)),
            Some(stop),
            "what a replay of the live decision computes"
        );
        assert!((r.z_target_m.expect("aimed") - 0.375).abs() < 1e-12);
        // The same aim with the same crossing sends nothing; a crossing 5 ms later re-plans.
        let same = PredictionIn {
            t_us: 702_000,
            ..late
        };
        assert!(run(&mut p, &[same]).is_empty());
        let later = PredictionIn {
            t_us: 704_000,
            t_f_us: 805_000,
            ..late
        };
        assert_eq!(run(&mut p, &[later]).len(), 1);
        // Without passing through, the move stops at the target, late (a·(0.124 − 0.1)²/2 =
        // 3.7 mm short at the crossing, within the 1 cm of feasibility).
        let mut stopping = planner_with(DecisionConfig {
            strategy: Strategy::ClosedLoop,
            gamma_star_px_s: 50.0,
            pass_through_max_m: 0.0,
            ..DecisionConfig::default()
        });
        let c = run(&mut stopping, &[late]);
        assert!((c[0].target_z_m - 0.375).abs() < 1e-12);
        let r = stopping.current().expect("a throw");
        assert!(!r.through && r.t_arrive_us > Some(800_000), "{r:?}");
    }

    #[test]
    fn a_new_crossing_time_re_plans_only_near_the_crossing() {
        // Decided from predictions alone: 0.5 s out a 5 ms later t̂_F changes nothing; inside
        // the last 0.3 s it re-plans, whether or not the move passes through.
        let first = PredictionIn {
            trajectory: 1,
            t_us: 300_000,
            y_f_px: 222.0 - 200.0 * 0.30,
            t_f_us: 800_000,
            gamma: 1.0,
        };
        let mut p = planner(Strategy::ClosedLoop);
        assert_eq!(run(&mut p, &[first]).len(), 1);
        let early = PredictionIn {
            t_us: 310_000,
            t_f_us: 805_000,
            ..first
        };
        assert!(run(&mut p, &[early]).is_empty());
        let late = PredictionIn {
            t_us: 600_000,
            t_f_us: 812_000,
            ..first
        };
        let c = run(&mut p, &[late]);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].kind, CommandKind::Retarget);
        assert!(!p.current().expect("a throw").through);
    }

    #[test]
    fn conv_without_convergence_reports_why_and_a_new_trajectory_closes_the_old() {
        let mut p = planner(Strategy::Conv);
        let mut preds = throw(1);
        for x in &mut preds {
            x.gamma = 1e3;
        }
        assert!(run(&mut p, &preds).is_empty());
        run(&mut p, &throw(2));
        let done = p.take_finished();
        assert_eq!(done.len(), 1);
        assert_eq!(done[0].reason, "never converged");
        assert!(!done[0].feasible);
    }

    #[test]
    fn a_target_outside_the_range_is_clamped_and_infeasible() {
        let mut p = planner(Strategy::Conv);
        let mut preds = throw(1);
        for x in &mut preds {
            x.y_f_px -= 200.0; // 1 m higher
        }
        let cmds = run(&mut p, &preds);
        assert_eq!(cmds[0].target_z_m, MotionConfig::default().height_max_m);
        assert!(
            p.current()
                .is_some_and(|r| !r.feasible && r.reason.contains("outside"))
        );
    }
}
