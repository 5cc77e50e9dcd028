//! What the gripper can do along its line: the range, the limits along the line, and the
//! profile each strategy moves with. The planner uses the same model to compute t̂_dec, so its
//! "latest start" is the robot's real capability from its current state.

use crate::agility::Agility;
use crate::profile::{AxisLimits, AxisState, JerkLimited, Profile, ProfileError, Quintic};
use ipc_schema::{CommandKind, RobotCommand, Stamp, Strategy};
use serde::Deserialize;
use std::sync::Arc;

/// The gripper's heights stay within this of the table, m: the Panda reaches 0.855 m, so a
/// range beyond it is a typo (and its tables would grow with it).
const HEIGHT_REACH_M: f64 = 2.0;
/// Longest full-range quintic, s.
const MAX_QUINTIC_S: f64 = 60.0;

/// The motion settings of the gripper line (`[franka.motion]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionConfig {
    /// Lowest gripper height above the table, m (the default range 2–63 cm holds every
    /// accepted crossing, 3–62.5 cm; near the line's ends the joints move fastest per metre).
    pub height_min_m: f64,
    /// Highest gripper height above the table, m.
    pub height_max_m: f64,
    /// Where the gripper waits between throws, m.
    pub home_height_m: f64,
    /// The seed's quintic: the time a full 60 cm move takes, s (shorter moves take
    /// 1.1 s · √(d / 0.6 m): the same peak acceleration).
    pub quintic_60cm_s: f64,
    /// Velocity bound along the line, m/s (Franka's Cartesian limit: 1.7).
    pub max_velocity_mps: f64,
    /// Acceleration bound along the line, m/s² (Franka: 13).
    pub max_acceleration_mps2: f64,
    /// Jerk bound along the line, m/s³ (Franka: 6500).
    pub max_jerk_mps3: f64,
    /// After a motion, wait this long at the target, then go home, s.
    pub return_home_after_s: f64,
    /// Plan each move with the fastest bounds its own joints allow (tabulated at start, every
    /// move checked), instead of only the bounds of the range's hardest moves.
    pub per_move_limits: bool,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            height_min_m: 0.02,
            height_max_m: 0.63,
            home_height_m: 0.28,
            quintic_60cm_s: 1.1,
            max_velocity_mps: 1.7,
            max_acceleration_mps2: 13.0,
            max_jerk_mps3: 6500.0,
            return_home_after_s: 0.3,
            per_move_limits: true,
        }
    }
}

impl MotionConfig {
    /// Returns `(key, problem)` for the first bad value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let positive = [
            ("quintic_60cm_s", self.quintic_60cm_s),
            ("max_velocity_mps", self.max_velocity_mps),
            ("max_acceleration_mps2", self.max_acceleration_mps2),
            ("max_jerk_mps3", self.max_jerk_mps3),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err((k, format!("{v} must be a positive number")));
            }
        }
        // Floors far below any arm that could catch a ball: slower settings only make every
        // move's plan and simulation take hours.
        if self.quintic_60cm_s > MAX_QUINTIC_S {
            return Err((
                "quintic_60cm_s",
                format!("{} must be at most {MAX_QUINTIC_S} s", self.quintic_60cm_s),
            ));
        }
        let floors = [
            ("max_velocity_mps", self.max_velocity_mps, 0.01),
            ("max_acceleration_mps2", self.max_acceleration_mps2, 0.1),
            ("max_jerk_mps3", self.max_jerk_mps3, 1.0),
        ];
        for (k, v, floor) in floors {
            if v < floor {
                return Err((k, format!("{v} must be at least {floor}")));
            }
        }
        let limits = [
            ("max_velocity_mps", self.max_velocity_mps, 1.7),
            ("max_acceleration_mps2", self.max_acceleration_mps2, 13.0),
            ("max_jerk_mps3", self.max_jerk_mps3, 6500.0),
        ];
        for (k, v, franka) in limits {
            if v > franka {
                return Err((
                    k,
                    format!("{v} exceeds the Panda's Cartesian limit {franka}"),
                ));
            }
        }
        if !(self.height_min_m.is_finite()
            && self.height_max_m.is_finite()
            && self.height_min_m < self.height_max_m)
        {
            return Err((
                "height_max_m",
                format!(
                    "range {}–{} m is empty or not finite",
                    self.height_min_m, self.height_max_m
                ),
            ));
        }
        if self.height_min_m < -HEIGHT_REACH_M || self.height_max_m > HEIGHT_REACH_M {
            return Err((
                "height_max_m",
                format!(
                    "range {}–{} m leaves ±{HEIGHT_REACH_M} m of the table: beyond the arm's reach",
                    self.height_min_m, self.height_max_m
                ),
            ));
        }
        if !(self.home_height_m >= self.height_min_m && self.home_height_m <= self.height_max_m) {
            return Err((
                "home_height_m",
                format!(
                    "{} m is outside {}–{} m",
                    self.home_height_m, self.height_min_m, self.height_max_m
                ),
            ));
        }
        if !(self.return_home_after_s.is_finite() && self.return_home_after_s >= 0.0) {
            return Err((
                "return_home_after_s",
                format!("{} must be ≥ 0", self.return_home_after_s),
            ));
        }
        Ok(())
    }

    /// The bounds along the line.
    pub fn limits(&self) -> AxisLimits {
        AxisLimits {
            velocity: self.max_velocity_mps,
            acceleration: self.max_acceleration_mps2,
            jerk: self.max_jerk_mps3,
        }
    }
}

/// The gripper line's capability: which profile a strategy moves with, and how long it takes.
#[derive(Debug, Clone)]
pub struct MotionModel {
    config: MotionConfig,
    limits: AxisLimits,
    /// Per-move bounds, when the line's joints are known (`capability`).
    agility: Option<Arc<Agility>>,
}

impl MotionModel {
    /// The model of `config`, moving within `limits` (the config's bounds, possibly tightened
    /// to what the joints allow along the line).
    pub fn new(config: MotionConfig, limits: AxisLimits) -> Self {
        MotionModel {
            config,
            limits,
            agility: None,
        }
    }

    /// This model, planning each move with the bounds of `agility` where they are faster.
    pub fn with_agility(mut self, agility: Agility) -> Self {
        self.agility = Some(Arc::new(agility));
        self
    }

    /// The config.
    pub fn config(&self) -> &MotionConfig {
        &self.config
    }

    /// The line's uniform bounds: every move respects them, or its own faster joint-checked
    /// bounds with per-move limits (and the seed's quintic, the brake of an abort, always these).
    pub fn limits(&self) -> AxisLimits {
        self.limits
    }

    /// Clamps a height into the line's range; returns it and whether it was inside.
    pub fn clamp(&self, height_m: f64) -> (f64, bool) {
        let c = height_m.clamp(self.config.height_min_m, self.config.height_max_m);
        (c, c == height_m)
    }

    /// The seed's quintic from rest at `from` to `to`: 1.1 s · √(d / 0.6), never faster than
    /// the limits allow.
    pub fn quintic(&self, from: f64, to: f64) -> Result<Quintic, ProfileError> {
        let d = (to - from).abs();
        let seed = self.config.quintic_60cm_s * (d / 0.6).sqrt();
        let shortest = Quintic::shortest(from, to, &self.limits)?.duration();
        Quintic::rest_to_rest(from, to, seed.max(shortest).max(1e-3))
    }

    /// The time-optimal jerk-limited motion from `from` to rest at `to`: with the move's own
    /// bounds when per-move limits are on and that move passes the joint check, else with the
    /// line's uniform bounds.
    pub fn fastest(&self, from: &AxisState, to: f64) -> Result<JerkLimited, ProfileError> {
        if let Some(p) = self.agility.as_ref().and_then(|a| a.fastest(from, to)) {
            return Ok(p);
        }
        JerkLimited::plan(*from, to, &self.limits, None)
    }

    /// The motion a strategy makes from `from` to `to`. `conv` moves with the seed's quintic
    /// (from rest; a gripper still moving gets the jerk-limited profile of the same duration
    /// instead, since a quintic cannot start in motion); `dec` and `closed-loop` move
    /// time-optimally.
    pub fn profile(
        &self,
        strategy: Strategy,
        from: &AxisState,
        to: f64,
    ) -> Result<Profile, ProfileError> {
        match strategy {
            Strategy::Conv => {
                let q = self.quintic(from.position, to)?;
                if from.velocity.abs() < 1e-6 && from.acceleration.abs() < 1e-6 {
                    Ok(Profile::Quintic(q))
                } else {
                    Ok(Profile::JerkLimited(JerkLimited::plan(
                        *from,
                        to,
                        &self.limits,
                        Some(q.duration()),
                    )?))
                }
            }
            Strategy::Dec | Strategy::ClosedLoop => {
                Ok(Profile::JerkLimited(self.fastest(from, to)?))
            }
        }
    }
}

/// A motion command as the driver executes it (the decoded `RobotCommand`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionRequest {
    /// Move, Retarget, Home or Abort.
    pub kind: CommandKind,
    /// The strategy that decided it (chooses the profile).
    pub strategy: Strategy,
    /// Trajectory served.
    pub trajectory: u32,
    /// Gripper height target, m.
    pub target_z_m: f64,
    /// Start time, µs (sensor time base).
    pub start_time_us: i64,
    /// Expected arrival, µs.
    pub arrival_time_us: i64,
}

impl MotionRequest {
    /// The wire form.
    pub fn to_payload(&self, sequence: u64) -> RobotCommand {
        RobotCommand {
            stamp: Stamp {
                data_time_us: self.start_time_us,
                publish_time_ns: 0,
            },
            sequence,
            trajectory_id: self.trajectory,
            strategy: self.strategy as u8,
            kind: self.kind as u8,
            _pad: [0; 2],
            target_z_m: self.target_z_m,
            start_time_us: self.start_time_us,
            arrival_time_us: self.arrival_time_us,
        }
    }

    /// Decodes and checks a received command (unknown codes or a non-finite target are refused).
    pub fn from_payload(c: &RobotCommand) -> Result<Self, String> {
        let kind = CommandKind::try_from(c.kind).map_err(|e| e.to_string())?;
        let strategy = Strategy::try_from(c.strategy).map_err(|e| e.to_string())?;
        if !c.target_z_m.is_finite() {
            return Err(format!("target height {} is not finite", c.target_z_m));
        }
        Ok(MotionRequest {
            kind,
            strategy,
            trajectory: c.trajectory_id,
            target_z_m: c.target_z_m,
            start_time_us: c.start_time_us,
            arrival_time_us: c.arrival_time_us,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_no_arm_could_have_are_refused_by_name() {
        let bad = |f: fn(&mut MotionConfig)| {
            let mut c = MotionConfig::default();
            f(&mut c);
            c.validate().err().map(|(k, _)| k)
        };
        assert_eq!(bad(|_| {}), None);
        assert_eq!(bad(|c| c.height_max_m = 1e17), Some("height_max_m"));
        assert_eq!(bad(|c| c.height_min_m = -5.0), Some("height_max_m"));
        assert_eq!(bad(|c| c.quintic_60cm_s = 1e10), Some("quintic_60cm_s"));
        assert_eq!(bad(|c| c.max_velocity_mps = 1e-9), Some("max_velocity_mps"));
        assert_eq!(
            bad(|c| c.max_acceleration_mps2 = 1e-9),
            Some("max_acceleration_mps2")
        );
        assert_eq!(bad(|c| c.max_jerk_mps3 = 1e-9), Some("max_jerk_mps3"));
    }

    #[test]
    fn the_seed_quintic_takes_1_1_s_for_60_cm_and_less_for_shorter_moves() {
        let m = MotionModel::new(MotionConfig::default(), MotionConfig::default().limits());
        assert!(
            (m.quintic(0.025, 0.625)
                .expect("valid in this test")
                .duration()
                - 1.1)
                .abs()
                < 1e-12
        );
        assert!(
            (m.quintic(0.3, 0.45).expect("valid in this test").duration() - 0.55).abs() < 1e-12
        );
        // The time-optimal profile is much faster than the seed's quintic over 60 cm.
        let fast = m
            .fastest(&AxisState::at_rest(0.025), 0.625)
            .expect("valid in this test")
            .duration();
        assert!(fast < 0.6, "{fast}");
    }

    #[test]
    fn conv_moves_with_the_quintic_from_rest_and_the_others_time_optimally() {
        let m = MotionModel::new(MotionConfig::default(), MotionConfig::default().limits());
        let rest = AxisState::at_rest(0.325);
        assert!(matches!(
            m.profile(Strategy::Conv, &rest, 0.1)
                .expect("valid in this test"),
            Profile::Quintic(_)
        ));
        assert!(matches!(
            m.profile(Strategy::Dec, &rest, 0.1)
                .expect("valid in this test"),
            Profile::JerkLimited(_)
        ));
        let moving = AxisState {
            position: 0.3,
            velocity: 0.2,
            acceleration: 0.0,
        };
        let p = m
            .profile(Strategy::Conv, &moving, 0.1)
            .expect("valid in this test");
        assert!(matches!(p, Profile::JerkLimited(_)));
        assert!((p.target() - 0.1).abs() < 1e-9);
    }

    #[test]
    fn config_errors_name_the_key() {
        let bad = MotionConfig {
            max_velocity_mps: 2.0,
            ..MotionConfig::default()
        };
        assert_eq!(
            bad.validate().expect_err("must be refused").0,
            "max_velocity_mps"
        );
        let bad = MotionConfig {
            home_height_m: 0.9,
            ..MotionConfig::default()
        };
        assert_eq!(
            bad.validate().expect_err("must be refused").0,
            "home_height_m"
        );
        let bad = MotionConfig {
            quintic_60cm_s: f64::NAN,
            ..MotionConfig::default()
        };
        assert_eq!(
            bad.validate().expect_err("must be refused").0,
            "quintic_60cm_s"
        );
        assert!(MotionConfig::default().validate().is_ok());
    }
}
