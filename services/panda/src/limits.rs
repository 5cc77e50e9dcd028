//! The Panda's motion limits, and monitors that hold sampled motions to them.
//!
//! Franka's controller differentiates the commanded samples by backward differences and stops
//! the arm when any joint or the TCP goes past a limit; the monitors here do the same, so a plan
//! can be checked whole before it runs ([`check_motion`]) and the simulator can referee it live,
//! sample by sample ([`MotionMonitor::push`]), with the same code. Nothing is assumed about the
//! motion before the first sample: derivatives start once there are enough samples.

use std::fmt;
use std::ops::{Div, Sub};

use ipc_schema::codes::{
    LIMIT_CARTESIAN_ACCELERATION, LIMIT_CARTESIAN_JERK, LIMIT_CARTESIAN_VELOCITY,
    LIMIT_JOINT_ACCELERATION, LIMIT_JOINT_JERK, LIMIT_JOINT_POSITION, LIMIT_JOINT_VELOCITY,
    LIMIT_WORKSPACE,
};
use nalgebra::{SVector, Vector3};

use crate::kinematics::{Joints, chain};

/// Per-joint limits, in rad and its time derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position bounds, rad.
    pub q_min: Joints,
    /// Upper position bounds, rad.
    pub q_max: Joints,
    /// Speed bounds, rad/s.
    pub dq_max: Joints,
    /// Acceleration bounds, rad/s².
    pub ddq_max: Joints,
    /// Jerk bounds, rad/s³.
    pub dddq_max: Joints,
}

impl JointLimits {
    /// Franka's "Robot and interface specifications" for the Panda.
    pub const PANDA: Self = Self {
        q_min: [
            -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
        ],
        q_max: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
        dq_max: [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100],
        ddq_max: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0],
        dddq_max: [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0],
    };

    /// Whether every joint of `q` lies within its position bounds (false for NaN).
    pub fn contains(&self, q: &Joints) -> bool {
        self.first_outside(q).is_none()
    }

    /// The first joint of `q` outside its position bounds or not a number, if any.
    pub fn first_outside(&self, q: &Joints) -> Option<usize> {
        (0..7).find(|&i| !(self.q_min[i]..=self.q_max[i]).contains(&q[i]))
    }
}

/// Limits on the TCP's translation (the Panda's rotation and elbow limits are not modelled:
/// the evcatch gripper keeps a fixed orientation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartesianLimits {
    /// Speed bound, m/s.
    pub velocity: f64,
    /// Acceleration bound, m/s².
    pub acceleration: f64,
    /// Jerk bound, m/s³.
    pub jerk: f64,
}

impl CartesianLimits {
    /// Franka's translation limits for the Panda.
    pub const PANDA: Self = Self {
        velocity: 1.7,
        acceleration: 13.0,
        jerk: 6500.0,
    };
}

/// Which Cartesian quantity a TCP check looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// The vertical component only (signed).
    Z,
    /// The norm of the 3-D translation, as Franka bounds it.
    Translation,
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Z => "TCP z",
            Self::Translation => "TCP translation",
        })
    }
}

/// The first limit a motion breaks. `joint` is the 0-based index into [`Joints`]; messages
/// name joints 1..=7 as Franka does. `t_s` counts from the first sample of the motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Violation {
    /// A joint outside its position bounds (or not a finite number); `limit` is the bound crossed.
    JointPosition {
        /// 0-based joint index.
        joint: usize,
        /// Position, rad.
        value: f64,
        /// The bound crossed, rad.
        limit: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// A joint moving faster than its bound.
    JointVelocity {
        /// 0-based joint index.
        joint: usize,
        /// Signed velocity, rad/s.
        value: f64,
        /// Speed bound, rad/s.
        limit: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// A joint accelerating harder than its bound.
    JointAcceleration {
        /// 0-based joint index.
        joint: usize,
        /// Signed acceleration, rad/s².
        value: f64,
        /// Bound, rad/s².
        limit: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// A joint jerk above its bound.
    JointJerk {
        /// 0-based joint index.
        joint: usize,
        /// Signed jerk, rad/s³.
        value: f64,
        /// Bound, rad/s³.
        limit: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// A TCP position that is not a finite number: it cannot be on the workspace line.
    CartesianPosition {
        /// The checked quantity.
        axis: Axis,
        /// The offending coordinate, m.
        value: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// The TCP moving faster than the bound.
    CartesianVelocity {
        /// The checked quantity.
        axis: Axis,
        /// Signed for [`Axis::Z`], the norm for [`Axis::Translation`], m/s.
        value: f64,
        /// Bound, m/s.
        limit: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// The TCP accelerating harder than the bound.
    CartesianAcceleration {
        /// The checked quantity.
        axis: Axis,
        /// Signed for [`Axis::Z`], the norm for [`Axis::Translation`], m/s².
        value: f64,
        /// Bound, m/s².
        limit: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// A TCP jerk above the bound.
    CartesianJerk {
        /// The checked quantity.
        axis: Axis,
        /// Signed for [`Axis::Z`], the norm for [`Axis::Translation`], m/s³.
        value: f64,
        /// Bound, m/s³.
        limit: f64,
        /// Time of the sample, s.
        t_s: f64,
    },
    /// The sample period is not a positive finite number, so no derivative means anything.
    InvalidPeriod {
        /// The period given, s.
        dt_s: f64,
    },
}

impl Violation {
    /// The `RobotState::limit_flags` bit for this violation. [`Violation::InvalidPeriod`] is a
    /// caller's mistake, not something the robot did, and has no bit (0).
    pub fn flag(&self) -> u32 {
        match self {
            Self::JointPosition { .. } => LIMIT_JOINT_POSITION,
            Self::JointVelocity { .. } => LIMIT_JOINT_VELOCITY,
            Self::JointAcceleration { .. } => LIMIT_JOINT_ACCELERATION,
            Self::JointJerk { .. } => LIMIT_JOINT_JERK,
            Self::CartesianPosition { .. } => LIMIT_WORKSPACE,
            Self::CartesianVelocity { .. } => LIMIT_CARTESIAN_VELOCITY,
            Self::CartesianAcceleration { .. } => LIMIT_CARTESIAN_ACCELERATION,
            Self::CartesianJerk { .. } => LIMIT_CARTESIAN_JERK,
            Self::InvalidPeriod { .. } => 0,
        }
    }
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::JointPosition {
                joint,
                value,
                limit,
                t_s,
            } => {
                let n = joint + 1;
                if !value.is_finite() {
                    write!(f, "joint {n} position {value} is not a finite number")?;
                } else if value < limit {
                    write!(
                        f,
                        "joint {n} position {value:.4} rad is below its lower bound {limit} rad"
                    )?;
                } else {
                    write!(
                        f,
                        "joint {n} position {value:.4} rad is above its upper bound {limit} rad"
                    )?;
                }
                write!(f, " at t = {t_s:.3} s")
            }
            Self::JointVelocity {
                joint,
                value,
                limit,
                t_s,
            } => joint_rate(f, joint, "velocity", value, limit, "rad/s", t_s),
            Self::JointAcceleration {
                joint,
                value,
                limit,
                t_s,
            } => joint_rate(f, joint, "acceleration", value, limit, "rad/s²", t_s),
            Self::JointJerk {
                joint,
                value,
                limit,
                t_s,
            } => joint_rate(f, joint, "jerk", value, limit, "rad/s³", t_s),
            Self::CartesianPosition { axis, value, t_s } => {
                write!(
                    f,
                    "{axis} position {value} is not a finite number at t = {t_s:.3} s"
                )
            }
            Self::CartesianVelocity {
                axis,
                value,
                limit,
                t_s,
            } => cartesian_rate(f, axis, "velocity", value, limit, "m/s", t_s),
            Self::CartesianAcceleration {
                axis,
                value,
                limit,
                t_s,
            } => cartesian_rate(f, axis, "acceleration", value, limit, "m/s²", t_s),
            Self::CartesianJerk {
                axis,
                value,
                limit,
                t_s,
            } => cartesian_rate(f, axis, "jerk", value, limit, "m/s³", t_s),
            Self::InvalidPeriod { dt_s } => {
                write!(f, "sample period {dt_s} s is not a positive finite number")
            }
        }
    }
}

fn joint_rate(
    f: &mut fmt::Formatter<'_>,
    joint: usize,
    what: &str,
    value: f64,
    limit: f64,
    unit: &str,
    t_s: f64,
) -> fmt::Result {
    let n = joint + 1;
    write!(
        f,
        "joint {n} {what} {value:.4} {unit} exceeds ±{limit} {unit} at t = {t_s:.3} s"
    )
}

fn cartesian_rate(
    f: &mut fmt::Formatter<'_>,
    axis: Axis,
    what: &str,
    value: f64,
    limit: f64,
    unit: &str,
    t_s: f64,
) -> fmt::Result {
    let sign = if axis == Axis::Z { "±" } else { "" };
    write!(
        f,
        "{axis} {what} {value:.4} {unit} exceeds {sign}{limit} {unit} at t = {t_s:.3} s"
    )
}

/// How much of the joint limits a motion used: the closest approach to a position bound, and
/// the largest `|derivative| / bound` over all joints and samples (above 1 means broken).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointUsage {
    /// Smallest distance of any joint to either of its bounds, rad (negative when outside;
    /// infinite before the first sample).
    pub position_margin_rad: f64,
    /// Largest `|dq| / dq_max`.
    pub velocity: f64,
    /// Largest `|ddq| / ddq_max`.
    pub acceleration: f64,
    /// Largest `|dddq| / dddq_max`.
    pub jerk: f64,
}

impl JointUsage {
    /// Nothing used yet.
    pub const NONE: Self = Self {
        position_margin_rad: f64::INFINITY,
        velocity: 0.0,
        acceleration: 0.0,
        jerk: 0.0,
    };

    /// The largest of the derivative fractions.
    pub fn max_fraction(&self) -> f64 {
        self.velocity.max(self.acceleration).max(self.jerk)
    }
}

impl fmt::Display for JointUsage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "joint position margin {:.3} rad, velocity {:.1} %, acceleration {:.1} %, jerk {:.1} %",
            self.position_margin_rad,
            self.velocity * 100.0,
            self.acceleration * 100.0,
            self.jerk * 100.0
        )
    }
}

/// How much of the TCP translation limits a motion used, as fractions of each bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartesianUsage {
    /// Largest speed / bound.
    pub velocity: f64,
    /// Largest acceleration / bound.
    pub acceleration: f64,
    /// Largest jerk / bound.
    pub jerk: f64,
}

impl CartesianUsage {
    /// Nothing used yet.
    pub const NONE: Self = Self {
        velocity: 0.0,
        acceleration: 0.0,
        jerk: 0.0,
    };

    /// The largest of the fractions.
    pub fn max_fraction(&self) -> f64 {
        self.velocity.max(self.acceleration).max(self.jerk)
    }
}

impl fmt::Display for CartesianUsage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "TCP velocity {:.1} %, acceleration {:.1} %, jerk {:.1} %",
            self.velocity * 100.0,
            self.acceleration * 100.0,
            self.jerk * 100.0
        )
    }
}

/// Joint and TCP usage of one motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Usage {
    /// The joint part.
    pub joint: JointUsage,
    /// The TCP part.
    pub cartesian: CartesianUsage,
}

impl fmt::Display for Usage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}; {}", self.joint, self.cartesian)
    }
}

fn check_period(dt_s: f64) -> Result<(), Violation> {
    if dt_s.is_finite() && dt_s > 0.0 {
        Ok(())
    } else {
        Err(Violation::InvalidPeriod { dt_s })
    }
}

/// Backward differences of a sample stream, kept as the latest sample and its first two
/// derivatives.
#[derive(Debug, Clone, Copy)]
struct Differences<T> {
    count: usize,
    value: T,
    rate: T,
    rate2: T,
}

impl<T: Copy + Sub<Output = T> + Div<f64, Output = T>> Differences<T> {
    fn new(zero: T) -> Self {
        Self {
            count: 0,
            value: zero,
            rate: zero,
            rate2: zero,
        }
    }

    /// Takes the next sample and returns its velocity, acceleration and jerk; the n-th
    /// derivative exists from the (n+1)-th sample on. Before that the stored differences are
    /// meaningless, but they are never returned.
    fn push(&mut self, value: T, dt_s: f64) -> [Option<T>; 3] {
        let rate = (value - self.value) / dt_s;
        let rate2 = (rate - self.rate) / dt_s;
        let rate3 = (rate2 - self.rate2) / dt_s;
        let n = self.count;
        *self = Self {
            count: n + 1,
            value,
            rate,
            rate2,
        };
        [
            (n >= 1).then_some(rate),
            (n >= 2).then_some(rate2),
            (n >= 3).then_some(rate3),
        ]
    }
}

/// Keeps the earliest violation and reports this sample's.
fn record(first: &mut Option<Violation>, found: Option<Violation>) -> Result<(), Violation> {
    match found {
        Some(violation) => {
            first.get_or_insert(violation);
            Err(violation)
        }
        None => Ok(()),
    }
}

type JointViolation = fn(usize, f64, f64, f64) -> Violation;
type CartesianViolation = fn(Axis, f64, f64, f64) -> Violation;

/// Checks joint samples taken at a fixed period against [`JointLimits`], one at a time.
#[derive(Debug, Clone)]
pub struct JointMonitor {
    limits: JointLimits,
    dt_s: f64,
    history: Differences<SVector<f64, 7>>,
    usage: JointUsage,
    first: Option<Violation>,
}

impl JointMonitor {
    /// A monitor for samples `dt_s` apart (1e-3 for the 1 kHz simulator).
    pub fn new(limits: &JointLimits, dt_s: f64) -> Result<Self, Violation> {
        check_period(dt_s)?;
        Ok(Self {
            limits: *limits,
            dt_s,
            history: Differences::new(SVector::zeros()),
            usage: JointUsage::NONE,
            first: None,
        })
    }

    /// Takes the next sample. Usage is updated even when the sample breaks a limit, so a caller
    /// can keep pushing to measure how far a bad motion goes; the error is this sample's first
    /// broken limit (position before velocity before acceleration before jerk, lowest joint first).
    pub fn push(&mut self, q: &Joints) -> Result<(), Violation> {
        let t_s = self.history.count as f64 * self.dt_s;
        let l = &self.limits;
        let mut found = None;
        for (joint, &value) in q.iter().enumerate() {
            let (min, max) = (l.q_min[joint], l.q_max[joint]);
            // NaN would slip past `min`; the margin must not claim such a motion was fine.
            let margin = if value.is_nan() {
                f64::NEG_INFINITY
            } else {
                (value - min).min(max - value)
            };
            self.usage.position_margin_rad = self.usage.position_margin_rad.min(margin);
            if !(min..=max).contains(&value) {
                let limit = if value < min { min } else { max };
                found.get_or_insert(Violation::JointPosition {
                    joint,
                    value,
                    limit,
                    t_s,
                });
            }
        }
        let kinds: [(&Joints, &mut f64, JointViolation); 3] = [
            (
                &l.dq_max,
                &mut self.usage.velocity,
                |joint, value, limit, t_s| Violation::JointVelocity {
                    joint,
                    value,
                    limit,
                    t_s,
                },
            ),
            (
                &l.ddq_max,
                &mut self.usage.acceleration,
                |joint, value, limit, t_s| Violation::JointAcceleration {
                    joint,
                    value,
                    limit,
                    t_s,
                },
            ),
            (
                &l.dddq_max,
                &mut self.usage.jerk,
                |joint, value, limit, t_s| Violation::JointJerk {
                    joint,
                    value,
                    limit,
                    t_s,
                },
            ),
        ];
        let derivatives = self.history.push(SVector::from(*q), self.dt_s);
        for (derivative, (bounds, used, violation)) in derivatives.iter().zip(kinds) {
            let Some(derivative) = derivative else { break };
            for joint in 0..7 {
                let (value, limit) = (derivative[joint], bounds[joint]);
                *used = used.max(value.abs() / limit);
                if value.is_nan() || value.abs() > limit {
                    found.get_or_insert(violation(joint, value, limit, t_s));
                }
            }
        }
        record(&mut self.first, found)
    }

    /// Usage over every sample pushed so far.
    pub fn usage(&self) -> JointUsage {
        self.usage
    }

    /// The earliest violation pushed so far.
    pub fn first_violation(&self) -> Option<Violation> {
        self.first
    }

    /// How many samples were pushed.
    pub fn samples(&self) -> usize {
        self.history.count
    }
}

/// Checks TCP positions taken at a fixed period against [`CartesianLimits`], one at a time.
#[derive(Debug, Clone)]
pub struct CartesianMonitor {
    limits: CartesianLimits,
    dt_s: f64,
    axis: Axis,
    history: Differences<Vector3<f64>>,
    usage: CartesianUsage,
    first: Option<Violation>,
}

impl CartesianMonitor {
    /// A monitor for samples `dt_s` apart that bounds `axis` (the vertical component, or the
    /// translation's norm).
    pub fn new(limits: &CartesianLimits, dt_s: f64, axis: Axis) -> Result<Self, Violation> {
        check_period(dt_s)?;
        Ok(Self {
            limits: *limits,
            dt_s,
            axis,
            history: Differences::new(Vector3::zeros()),
            usage: CartesianUsage::NONE,
            first: None,
        })
    }

    /// Takes the next TCP position (m, base frame; only `z` matters for [`Axis::Z`]). As with
    /// [`JointMonitor::push`], usage is updated whatever the outcome.
    pub fn push(&mut self, position: &Vector3<f64>) -> Result<(), Violation> {
        let axis = self.axis;
        let t_s = self.history.count as f64 * self.dt_s;
        let p = match axis {
            Axis::Z => Vector3::new(0.0, 0.0, position.z),
            Axis::Translation => *position,
        };
        let mut found = p
            .iter()
            .find(|v| !v.is_finite())
            .map(|&value| Violation::CartesianPosition { axis, value, t_s });
        let l = &self.limits;
        let kinds: [(f64, &mut f64, CartesianViolation); 3] = [
            (
                l.velocity,
                &mut self.usage.velocity,
                |axis, value, limit, t_s| Violation::CartesianVelocity {
                    axis,
                    value,
                    limit,
                    t_s,
                },
            ),
            (
                l.acceleration,
                &mut self.usage.acceleration,
                |axis, value, limit, t_s| Violation::CartesianAcceleration {
                    axis,
                    value,
                    limit,
                    t_s,
                },
            ),
            (l.jerk, &mut self.usage.jerk, |axis, value, limit, t_s| {
                Violation::CartesianJerk {
                    axis,
                    value,
                    limit,
                    t_s,
                }
            }),
        ];
        let derivatives = self.history.push(p, self.dt_s);
        for (derivative, (limit, used, violation)) in derivatives.iter().zip(kinds) {
            let Some(derivative) = derivative else { break };
            let value = match axis {
                Axis::Z => derivative.z,
                Axis::Translation => derivative.norm(),
            };
            *used = used.max(value.abs() / limit);
            if value.is_nan() || value.abs() > limit {
                found.get_or_insert(violation(axis, value, limit, t_s));
            }
        }
        record(&mut self.first, found)
    }

    /// Usage over every sample pushed so far.
    pub fn usage(&self) -> CartesianUsage {
        self.usage
    }

    /// The earliest violation pushed so far.
    pub fn first_violation(&self) -> Option<Violation> {
        self.first
    }
}

/// Referees a joint motion against both the joint limits and the TCP translation limits (the
/// TCP path comes from the forward kinematics of each sample).
#[derive(Debug, Clone)]
pub struct MotionMonitor {
    joints: JointMonitor,
    cartesian: CartesianMonitor,
}

impl MotionMonitor {
    /// A monitor for samples `dt_s` apart.
    pub fn new(
        joint_limits: &JointLimits,
        cartesian_limits: &CartesianLimits,
        dt_s: f64,
    ) -> Result<Self, Violation> {
        Ok(Self {
            joints: JointMonitor::new(joint_limits, dt_s)?,
            cartesian: CartesianMonitor::new(cartesian_limits, dt_s, Axis::Translation)?,
        })
    }

    /// Takes the next sample; joint violations are reported before TCP ones of the same sample.
    pub fn push(&mut self, q: &Joints) -> Result<(), Violation> {
        let joints = self.joints.push(q);
        let cartesian = self.cartesian.push(&chain(q).tcp.origin);
        joints.and(cartesian)
    }

    /// Usage over every sample pushed so far.
    pub fn usage(&self) -> Usage {
        Usage {
            joint: self.joints.usage(),
            cartesian: self.cartesian.usage(),
        }
    }

    /// The earliest violation pushed so far.
    pub fn first_violation(&self) -> Option<Violation> {
        match (
            self.joints.first_violation(),
            self.cartesian.first_violation(),
        ) {
            (Some(j), Some(c)) => Some(if time_of(&c) < time_of(&j) { c } else { j }),
            (j, c) => j.or(c),
        }
    }
}

fn time_of(violation: &Violation) -> f64 {
    match *violation {
        Violation::JointPosition { t_s, .. }
        | Violation::JointVelocity { t_s, .. }
        | Violation::JointAcceleration { t_s, .. }
        | Violation::JointJerk { t_s, .. }
        | Violation::CartesianPosition { t_s, .. }
        | Violation::CartesianVelocity { t_s, .. }
        | Violation::CartesianAcceleration { t_s, .. }
        | Violation::CartesianJerk { t_s, .. } => t_s,
        Violation::InvalidPeriod { .. } => 0.0,
    }
}

/// Checks joint samples `dt_s` apart against the joint limits; the first violation in time wins.
pub fn check_joint_samples(
    q: &[Joints],
    dt_s: f64,
    limits: &JointLimits,
) -> Result<JointUsage, Violation> {
    let mut monitor = JointMonitor::new(limits, dt_s)?;
    for sample in q {
        monitor.push(sample)?;
    }
    Ok(monitor.usage())
}

/// Checks TCP heights `dt_s` apart (base-frame z, m) against the translation limits.
pub fn check_cartesian_samples(
    z: &[f64],
    dt_s: f64,
    limits: &CartesianLimits,
) -> Result<CartesianUsage, Violation> {
    let mut monitor = CartesianMonitor::new(limits, dt_s, Axis::Z)?;
    for &height in z {
        monitor.push(&Vector3::new(0.0, 0.0, height))?;
    }
    Ok(monitor.usage())
}

/// Checks a whole planned joint motion, samples `dt_s` apart, against the joint limits and the
/// TCP translation limits before it is executed.
pub fn check_motion(
    q: &[Joints],
    dt_s: f64,
    joint_limits: &JointLimits,
    cartesian_limits: &CartesianLimits,
) -> Result<Usage, Violation> {
    let mut monitor = MotionMonitor::new(joint_limits, cartesian_limits, dt_s)?;
    for sample in q {
        monitor.push(sample)?;
    }
    Ok(monitor.usage())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::Q_READY;

    const DT: f64 = 1e-3;

    /// Joint `joint` following `f(t)` from `Q_READY`, sampled at 1 kHz for `n` samples.
    fn joint_path(joint: usize, n: usize, f: impl Fn(f64) -> f64) -> Vec<Joints> {
        (0..n)
            .map(|k| {
                let mut q = Q_READY;
                q[joint] += f(k as f64 * DT);
                q
            })
            .collect()
    }

    #[test]
    fn a_gentle_motion_passes() {
        let q = joint_path(3, 1000, |t| 0.3 * (1.0 - (std::f64::consts::PI * t).cos()));
        let usage = check_joint_samples(&q, DT, &JointLimits::PANDA).expect("safe");
        assert!(usage.velocity > 0.1 && usage.velocity < 0.9, "{usage}");
        assert!(usage.position_margin_rad > 0.0);
        let usage =
            check_motion(&q, DT, &JointLimits::PANDA, &CartesianLimits::PANDA).expect("safe");
        assert!(usage.cartesian.velocity > 0.0 && usage.cartesian.velocity < 1.0);
    }

    #[test]
    fn a_single_sample_and_nothing_pass() {
        assert!(check_joint_samples(&[], DT, &JointLimits::PANDA).is_ok());
        // A lone sample says nothing about its velocity: rest before it is not assumed.
        let usage = check_joint_samples(&[Q_READY], DT, &JointLimits::PANDA).expect("safe");
        assert_eq!(usage.velocity, 0.0);
        assert!(check_cartesian_samples(&[0.5, 0.5], DT, &CartesianLimits::PANDA).is_ok());
    }

    #[test]
    fn position_limit() {
        let mut q = Q_READY;
        q[3] = -0.05;
        let v = check_joint_samples(&[Q_READY, q], DT, &JointLimits::PANDA).expect_err("must fail");
        assert!(
            matches!(v, Violation::JointPosition { joint: 3, limit, t_s, .. }
                if limit == -0.0698 && (t_s - DT).abs() < 1e-12),
            "{v:?}"
        );
        assert_eq!(v.flag(), LIMIT_JOINT_POSITION);
        assert!(
            v.to_string()
                .starts_with("joint 4 position -0.0500 rad is above its upper bound -0.0698 rad")
        );
    }

    #[test]
    fn velocity_limit() {
        // 2.3 rad/s on joint 4 (index 3), constant: no acceleration after the second sample.
        let q = joint_path(3, 10, |t| -2.3 * t);
        let v = check_joint_samples(&q, DT, &JointLimits::PANDA).expect_err("must fail");
        assert!(
            matches!(v, Violation::JointVelocity { joint: 3, .. }),
            "{v:?}"
        );
        assert_eq!(v.flag(), LIMIT_JOINT_VELOCITY);
        assert_eq!(
            v.to_string(),
            "joint 4 velocity -2.3000 rad/s exceeds ±2.175 rad/s at t = 0.001 s"
        );
    }

    #[test]
    fn acceleration_limit() {
        // 16 rad/s² on joint 1 (bound 15) from rest, stopped before reaching the speed bound.
        let q = joint_path(0, 50, |t| 0.5 * 16.0 * t * t);
        let v = check_joint_samples(&q, DT, &JointLimits::PANDA).expect_err("must fail");
        assert!(
            matches!(v, Violation::JointAcceleration { joint: 0, .. }),
            "{v:?}"
        );
        assert_eq!(v.flag(), LIMIT_JOINT_ACCELERATION);
    }

    #[test]
    fn jerk_limit() {
        // One step of 4000 rad/s³ after rest on joint 2 (bound 3750): it reaches only 4 rad/s²
        // and 4 mrad/s, so the jerk is the only thing broken.
        let step = |joint: usize| {
            let mut q = [Q_READY; 4];
            q[3][joint] += 4000.0 * DT * DT * DT;
            q
        };
        let v = check_joint_samples(&step(1), DT, &JointLimits::PANDA).expect_err("must fail");
        assert!(matches!(v, Violation::JointJerk { joint: 1, .. }), "{v:?}");
        assert_eq!(v.flag(), LIMIT_JOINT_JERK);
        // The same step on joint 6 (bound 10000) is fine.
        assert!(check_joint_samples(&step(5), DT, &JointLimits::PANDA).is_ok());
    }

    #[test]
    fn cartesian_limits() {
        let z = |f: &dyn Fn(f64) -> f64, n: usize| -> Vec<f64> {
            (0..n).map(|k| 0.5 + f(k as f64 * DT)).collect()
        };
        let limits = CartesianLimits::PANDA;
        let v = check_cartesian_samples(&z(&|t| -1.8 * t, 10), DT, &limits).expect_err("must fail");
        assert!(
            matches!(v, Violation::CartesianVelocity { axis: Axis::Z, .. }),
            "{v:?}"
        );
        assert_eq!(v.flag(), LIMIT_CARTESIAN_VELOCITY);
        let v =
            check_cartesian_samples(&z(&|t| 7.0 * t * t, 50), DT, &limits).expect_err("must fail");
        assert!(
            matches!(v, Violation::CartesianAcceleration { .. }),
            "{v:?}"
        );
        assert_eq!(v.flag(), LIMIT_CARTESIAN_ACCELERATION);
        let jerk_step = [0.5, 0.5, 0.5, 0.5 + 7000.0 * DT * DT * DT];
        let v = check_cartesian_samples(&jerk_step, DT, &limits).expect_err("must fail");
        assert!(matches!(v, Violation::CartesianJerk { .. }), "{v:?}");
        assert_eq!(v.flag(), LIMIT_CARTESIAN_JERK);
        let usage = check_cartesian_samples(&z(&|t| 0.2 * t * t, 100), DT, &limits).expect("safe");
        assert!(
            usage.acceleration > 0.0 && usage.acceleration < 0.1,
            "{usage}"
        );
    }

    #[test]
    fn non_finite_samples_and_periods_are_errors() {
        let mut q = Q_READY;
        q[2] = f64::NAN;
        let v = check_joint_samples(&[q], DT, &JointLimits::PANDA).expect_err("must fail");
        assert!(
            matches!(v, Violation::JointPosition { joint: 2, .. }),
            "{v:?}"
        );
        assert!(v.to_string().contains("not a finite number"));
        q[2] = f64::INFINITY;
        assert!(check_joint_samples(&[Q_READY, q], DT, &JointLimits::PANDA).is_err());
        let v = check_cartesian_samples(&[f64::NAN], DT, &CartesianLimits::PANDA)
            .expect_err("must fail");
        assert_eq!(v.flag(), LIMIT_WORKSPACE);
        for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
            let v =
                check_joint_samples(&[Q_READY], dt, &JointLimits::PANDA).expect_err("must fail");
            assert!(matches!(v, Violation::InvalidPeriod { .. }));
            assert!(check_cartesian_samples(&[], dt, &CartesianLimits::PANDA).is_err());
        }
    }

    #[test]
    fn monitor_keeps_measuring_after_a_violation() {
        let q = joint_path(3, 20, |t| -3.0 * t);
        let mut monitor =
            MotionMonitor::new(&JointLimits::PANDA, &CartesianLimits::PANDA, DT).expect("period");
        let errors = q.iter().filter(|s| monitor.push(s).is_err()).count();
        assert_eq!(errors, 19);
        let usage = monitor.usage();
        assert!((usage.joint.velocity - 3.0 / 2.175).abs() < 1e-9, "{usage}");
        let first = monitor.first_violation().expect("broken");
        assert!(matches!(first, Violation::JointVelocity { t_s, .. } if (t_s - DT).abs() < 1e-12));
    }
}
