//! The simulated Panda: a kinematic robot stepped at 1 kHz. Each command becomes a profile of
//! the gripper height, checked against the line's range and every joint limit before any
//! motion (refused with the reason otherwise); every tick solves the inverse kinematics and
//! runs the executed joints through Franka's finite-difference limit monitor.

use crate::ik::{LineIk, VerticalLine};
use crate::kinematics::Joints;
use crate::limits::{JointLimits, JointMonitor, Violation};
use crate::line_path::{LinePath, scale_joint_limits};
use crate::motion::{MotionConfig, MotionModel, MotionRequest};
use crate::profile::{AxisSample, AxisState, JerkLimited, Profile, ProfileError};
pub use evcatch_panda::capability::{CapabilityError as SimError, JOINT_HEADROOM, capability};
use ipc_schema::{CommandKind, RobotState, RobotStatus, Stamp, Strategy};

/// The control period, µs (Franka's 1 kHz).
pub const TICK_US: i64 = 1_000;

/// Why a command was refused (nothing moved).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// The motion would break a limit.
    #[error("refused: {0}")]
    Limit(Violation),
    /// No profile could be made.
    #[error("refused: {0}")]
    Profile(#[from] ProfileError),
    /// The command itself is unusable.
    #[error("refused: {0}")]
    Invalid(String),
}

#[derive(Debug, Clone)]
struct Active {
    profile: Profile,
    start_us: i64,
    trajectory: u32,
    /// When to go home after arriving (None for the homing motion itself).
    home_after_us: Option<i64>,
}

/// One control tick's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Sensor-time of the tick, µs.
    pub t_us: i64,
    /// Joint positions.
    pub q: Joints,
    /// Joint velocities (backward difference).
    pub dq: Joints,
    /// Gripper height profile state.
    pub axis: AxisSample,
    /// Idle, moving or error.
    pub status: RobotStatus,
    /// `LIMIT_*` bits seen since the last command.
    pub limit_flags: u32,
    /// Trajectory served by the motion (0 = none).
    pub trajectory: u32,
}

impl Tick {
    /// The wire state of this tick (numbered `sequence`), unstamped: the one place a tick's
    /// fields are copied, used by the driver shell and the offline chain alike.
    pub fn to_state(&self, sequence: u64) -> RobotState {
        RobotState {
            stamp: Stamp {
                data_time_us: self.t_us,
                publish_time_ns: 0,
            },
            sequence,
            q: self.q,
            dq: self.dq,
            gripper_z_m: self.axis.position,
            gripper_vz_mps: self.axis.velocity,
            status: self.status as u32,
            limit_flags: self.limit_flags,
            trajectory_id: self.trajectory,
            _pad: [0; 4],
        }
    }
}

/// The kinematic Panda.
#[derive(Debug, Clone)]
pub struct SimPanda {
    model: MotionModel,
    path: LinePath,
    ik: LineIk,
    limits: JointLimits,
    monitor: JointMonitor,
    t_us: i64,
    q: Joints,
    dq: Joints,
    axis: AxisSample,
    motion: Option<Active>,
    pending: Option<MotionRequest>,
    status: RobotStatus,
    flags: u32,
    trajectory: u32,
}

impl SimPanda {
    /// A Panda on `line`, at rest at the home height at sensor time `t_us`.
    pub fn new(line: &VerticalLine, motion: &MotionConfig, t_us: i64) -> Result<Self, SimError> {
        let (model, path) = capability(line, motion)?;
        let ik = LineIk::new(*line)?;
        let home = motion.home_height_m;
        let q = ik.solve(home, &path.joints(home))?;
        let monitor = JointMonitor::new(&JointLimits::PANDA, TICK_US as f64 * 1e-6)
            .map_err(|v| SimError::Config("tick", v.to_string()))?;
        let mut robot = SimPanda {
            model,
            path,
            ik,
            limits: JointLimits::PANDA,
            monitor,
            t_us,
            q,
            dq: [0.0; 7],
            axis: AxisSample {
                position: home,
                ..AxisSample::default()
            },
            motion: None,
            pending: None,
            status: RobotStatus::Idle,
            flags: 0,
            trajectory: 0,
        };
        robot.reset_monitor();
        Ok(robot)
    }

    fn reset_monitor(&mut self) {
        // The robot is at rest: three identical samples give zero velocity, acceleration, jerk.
        if let Ok(m) = JointMonitor::new(&self.limits, TICK_US as f64 * 1e-6) {
            self.monitor = m;
            for _ in 0..4 {
                let _ = self.monitor.push(&self.q);
            }
        }
    }

    /// The capability the planner should plan with.
    pub fn model(&self) -> &MotionModel {
        &self.model
    }

    /// The table of the line (for checks).
    pub fn path(&self) -> &LinePath {
        &self.path
    }

    /// Sensor time of the last tick, µs.
    pub fn now_us(&self) -> i64 {
        self.t_us
    }

    /// The gripper's state along the line.
    pub fn axis(&self) -> AxisState {
        self.axis.state()
    }

    /// The current tick's state.
    pub fn tick_state(&self) -> Tick {
        Tick {
            t_us: self.t_us,
            q: self.q,
            dq: self.dq,
            axis: self.axis,
            status: self.status,
            limit_flags: self.flags,
            trajectory: self.trajectory,
        }
    }

    /// Takes a command. A command timed in the future waits for its start; otherwise the
    /// motion is planned from the current state, checked against every limit and started.
    pub fn command(&mut self, r: &MotionRequest) -> Result<(), Refusal> {
        if !r.target_z_m.is_finite() {
            return Err(Refusal::Invalid(format!(
                "target {} is not finite",
                r.target_z_m
            )));
        }
        if r.start_time_us > self.t_us + TICK_US && r.kind == CommandKind::Move {
            self.pending = Some(*r);
            return Ok(());
        }
        self.start(r)
    }

    fn start(&mut self, r: &MotionRequest) -> Result<(), Refusal> {
        let from = self.axis();
        let profile = match r.kind {
            CommandKind::Move | CommandKind::Retarget => {
                let (lo, hi) = (
                    self.model.config().height_min_m,
                    self.model.config().height_max_m,
                );
                if !(lo..=hi).contains(&r.target_z_m) {
                    return Err(Refusal::Invalid(format!(
                        "target {:.3} m is outside the gripper's range {lo}–{hi} m",
                        r.target_z_m
                    )));
                }
                let strategy = if r.kind == CommandKind::Retarget {
                    Strategy::ClosedLoop
                } else {
                    r.strategy
                };
                self.model.profile(strategy, &from, r.target_z_m)?
            }
            CommandKind::Home => {
                self.model
                    .profile(Strategy::Conv, &from, self.model.config().home_height_m)?
            }
            CommandKind::Abort => {
                // Brake to a stop: the time-optimal motion to where a full-acceleration stop
                // would end.
                let a = self.model.limits().acceleration;
                let stop = from.position + from.velocity * from.velocity.abs() / (2.0 * a);
                Profile::JerkLimited(JerkLimited::plan(from, stop, &self.model.limits(), None)?)
            }
        };
        let scaled = scale_joint_limits(&self.limits, 1.0);
        self.path
            .check(&profile, TICK_US as f64 * 1e-6, &scaled)
            .map_err(Refusal::Limit)?;
        let home_after_us = match r.kind {
            CommandKind::Move | CommandKind::Retarget => Some(
                self.t_us
                    + (profile.duration() * 1e6) as i64
                    + (self.model.config().return_home_after_s * 1e6) as i64,
            ),
            _ => None,
        };
        self.pending = None;
        self.flags = 0;
        self.trajectory = if matches!(r.kind, CommandKind::Home) {
            0
        } else {
            r.trajectory
        };
        self.motion = Some(Active {
            profile,
            start_us: self.t_us,
            trajectory: self.trajectory,
            home_after_us,
        });
        self.status = RobotStatus::Moving;
        Ok(())
    }

    /// Advances one 1 ms tick.
    pub fn step(&mut self) -> Tick {
        self.t_us += TICK_US;
        if let Some(p) = self.pending
            && self.t_us >= p.start_time_us
        {
            self.pending = None;
            if self.start(&p).is_err() {
                self.status = RobotStatus::Error;
            }
        }
        if let Some(m) = &self.motion {
            let t = (self.t_us - m.start_us) as f64 * 1e-6;
            let s = m.profile.sample(t);
            let done = t >= m.profile.duration();
            let (home_after, trajectory) = (m.home_after_us, m.trajectory);
            match self.ik.solve(s.position, &self.q) {
                Ok(q) => {
                    let dt = TICK_US as f64 * 1e-6;
                    self.dq = std::array::from_fn(|i| (q[i] - self.q[i]) / dt);
                    self.q = q;
                    self.axis = s;
                    if let Err(v) = self.monitor.push(&q) {
                        self.flags |= v.flag();
                    }
                }
                Err(_) => {
                    // Unreachable height mid-motion: stop where we are.
                    self.motion = None;
                    self.status = RobotStatus::Error;
                    return self.tick_state();
                }
            }
            if done {
                self.axis = AxisSample {
                    position: s.position,
                    ..AxisSample::default()
                };
                self.dq = [0.0; 7];
                self.status = if self.flags != 0 {
                    RobotStatus::Error
                } else {
                    RobotStatus::Idle
                };
                self.motion = None;
                self.trajectory = trajectory;
                if let Some(at) = home_after {
                    self.pending = Some(MotionRequest {
                        kind: CommandKind::Home,
                        strategy: Strategy::Conv,
                        trajectory: 0,
                        target_z_m: self.model.config().home_height_m,
                        start_time_us: at,
                        arrival_time_us: at,
                    });
                }
            }
        } else {
            self.dq = [0.0; 7];
            if let Err(v) = self.monitor.push(&self.q) {
                self.flags |= v.flag();
            }
        }
        self.tick_state()
    }

    /// Steps until sensor time `t_us`, calling `on_tick` after every tick.
    pub fn advance_to(&mut self, t_us: i64, mut on_tick: impl FnMut(&Tick)) {
        while self.t_us + TICK_US <= t_us {
            let tick = self.step();
            on_tick(&tick);
        }
    }

    /// Puts the clock at `t_us` without moving (the first sample of a live stream sets it).
    pub fn set_clock(&mut self, t_us: i64) {
        self.t_us = t_us;
        if let Some(m) = &mut self.motion {
            m.start_us = t_us;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::default_line;

    fn robot() -> SimPanda {
        SimPanda::new(&default_line(), &MotionConfig::default(), 0).expect("valid in this test")
    }

    fn request(kind: CommandKind, strategy: Strategy, z: f64, start: i64) -> MotionRequest {
        MotionRequest {
            kind,
            strategy,
            trajectory: 3,
            target_z_m: z,
            start_time_us: start,
            arrival_time_us: start,
        }
    }

    #[test]
    fn a_move_reaches_its_target_in_the_planned_time_then_goes_home() {
        let mut r = robot();
        r.command(&request(CommandKind::Move, Strategy::Conv, 0.6, 0))
            .expect("valid in this test");
        let planned = r
            .model()
            .quintic(MotionConfig::default().home_height_m, 0.6)
            .expect("valid in this test")
            .duration();
        let mut arrived = None;
        r.advance_to(3_000_000, |t| {
            if arrived.is_none()
                && t.status == RobotStatus::Idle
                && (t.axis.position - 0.6).abs() < 1e-9
            {
                arrived = Some(t.t_us);
            }
        });
        let arrived = arrived.expect("arrived");
        assert!(
            (arrived as f64 * 1e-6 - planned).abs() <= 1e-3,
            "{arrived} vs {planned}"
        );
        assert_eq!(
            r.tick_state().limit_flags,
            0,
            "no limit tripped by the executed joints"
        );
        // Back home after the hold.
        assert!((r.axis().position - MotionConfig::default().home_height_m).abs() < 1e-9);
        // The gripper really is at the height: forward kinematics of the joints.
        let z = crate::kinematics::tcp(&r.tick_state().q)
            .translation
            .vector
            .z
            - default_line().table_z_m;
        assert!((z - MotionConfig::default().home_height_m).abs() < 1e-6);
    }

    #[test]
    fn closed_loop_retargets_from_the_moving_state_without_breaking_limits() {
        let stay = MotionConfig {
            return_home_after_s: 5.0,
            ..MotionConfig::default()
        };
        let mut r = SimPanda::new(&default_line(), &stay, 0).expect("valid in this test");
        r.command(&request(CommandKind::Move, Strategy::ClosedLoop, 0.05, 0))
            .expect("valid in this test");
        r.advance_to(80_000, |_| {});
        assert!(r.axis().velocity < -0.1, "moving down");
        r.command(&request(
            CommandKind::Retarget,
            Strategy::ClosedLoop,
            0.6,
            80_000,
        ))
        .expect("valid in this test");
        let mut max_flags = 0;
        r.advance_to(2_000_000, |t| max_flags |= t.limit_flags);
        assert_eq!(max_flags, 0);
        assert!((r.axis().position - 0.6).abs() < 1e-9);
    }

    #[test]
    fn out_of_range_and_too_fast_commands_are_refused_before_moving() {
        let mut r = robot();
        let e = r
            .command(&request(CommandKind::Move, Strategy::Dec, 0.9, 0))
            .expect_err("must be refused");
        assert!(e.to_string().contains("outside"), "{e}");
        assert!(
            r.command(&request(CommandKind::Move, Strategy::Dec, f64::NAN, 0))
                .is_err()
        );
        assert_eq!(r.tick_state().status, RobotStatus::Idle);
        // A motion model allowed far more than the joints can do: the joint check refuses it.
        let mut fast = robot();
        let reckless = crate::profile::AxisLimits {
            velocity: 20.0,
            acceleration: 1e4,
            jerk: 1e7,
        };
        fast.model = MotionModel::new(MotionConfig::default(), reckless);
        let e = fast
            .command(&request(CommandKind::Move, Strategy::Dec, 0.05, 0))
            .expect_err("must be refused");
        assert!(matches!(e, Refusal::Limit(_)), "{e}");
        assert_eq!(fast.tick_state().status, RobotStatus::Idle, "nothing moved");
        fast.advance_to(50_000, |_| {});
        assert!((fast.axis().position - MotionConfig::default().home_height_m).abs() < 1e-12);
    }

    #[test]
    fn a_future_move_waits_for_its_start() {
        let mut r = robot();
        r.command(&request(CommandKind::Move, Strategy::Dec, 0.5, 100_000))
            .expect("valid in this test");
        r.advance_to(99_000, |_| {});
        assert_eq!(r.tick_state().status, RobotStatus::Idle);
        r.advance_to(101_000, |_| {});
        assert_eq!(r.tick_state().status, RobotStatus::Moving);
    }
}
