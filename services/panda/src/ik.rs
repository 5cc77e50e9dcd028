//! Inverse kinematics for the gripper riding a vertical line with the hand pointing down.
//!
//! The arm has one redundant degree of freedom (7 joints, 6-D pose), so a pose alone does not
//! pick the joints. [`LineIk`] picks, among the joints that reach the pose, the ones closest to a
//! reference posture: that makes the answer a function of the height alone, smooth along the
//! line, whatever the seed, which is what a 1 kHz trajectory through it needs.

use nalgebra::{Matrix3, Matrix6, Rotation3, SVector, UnitQuaternion, Vector3, Vector6};

use crate::kinematics::{Joints, Q_READY, chain, jacobian_at};
use crate::limits::JointLimits;

type Vector7 = SVector<f64, 7>;

/// The line the TCP moves on, in the robot base frame. A height is measured from the table top:
/// base-frame z = `table_z_m + height`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalLine {
    /// Base-frame x of the line, m.
    pub x_m: f64,
    /// Base-frame y of the line, m.
    pub y_m: f64,
    /// Base-frame z of the table top, m.
    pub table_z_m: f64,
    /// Lowest TCP height above the table, m.
    pub height_min_m: f64,
    /// Highest TCP height above the table, m.
    pub height_max_m: f64,
    /// The arm's posture along the line, rad: of the joints that put the hand on the line
    /// (one redundant degree of freedom), the IK takes those closest to it. It decides how
    /// the vertical motion is shared among the joints, and so how fast the gripper can move.
    pub reference: Joints,
}

/// Why a [`VerticalLine`] is unusable.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LineError {
    /// A parameter is NaN or infinite.
    #[error("vertical line {name} = {value} is not a finite number")]
    NonFinite {
        /// Field name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The height range holds no height.
    #[error("vertical line height range [{min_m}, {max_m}] m is empty")]
    EmptyRange {
        /// `height_min_m`.
        min_m: f64,
        /// `height_max_m`.
        max_m: f64,
    },
    /// The reference posture is not finite or outside the joint limits.
    #[error("reference posture joint {} = {value} rad is not finite or outside its limits", joint + 1)]
    Reference {
        /// 0-based joint index.
        joint: usize,
        /// Its value, rad.
        value: f64,
    },
}

impl VerticalLine {
    /// The TCP position for `height_m` above the table, base frame, m.
    pub fn point(&self, height_m: f64) -> Vector3<f64> {
        Vector3::new(self.x_m, self.y_m, self.table_z_m + height_m)
    }

    /// Whether `height_m` is within the line's range (false for NaN).
    pub fn contains(&self, height_m: f64) -> bool {
        height_m >= self.height_min_m && height_m <= self.height_max_m
    }

    /// Checks that every parameter is finite, the height range is not empty and the reference
    /// posture lies within the joint limits.
    pub fn validate(&self) -> Result<(), LineError> {
        let fields = [
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("table_z_m", self.table_z_m),
            ("height_min_m", self.height_min_m),
            ("height_max_m", self.height_max_m),
        ];
        if let Some(&(name, value)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err(LineError::NonFinite { name, value });
        }
        if self.height_min_m > self.height_max_m {
            return Err(LineError::EmptyRange {
                min_m: self.height_min_m,
                max_m: self.height_max_m,
            });
        }
        if let Some(joint) = JointLimits::PANDA.first_outside(&self.reference) {
            return Err(LineError::Reference {
                joint,
                value: self.reference[joint],
            });
        }
        Ok(())
    }
}

/// The evcatch line: 0.0–0.65 m above a table whose top is 0.175 m below the robot base (the
/// base stands on a pedestal beside it), at x = 0.65 m, y = −0.15 m. Use it with
/// [`DEFAULT_REFERENCE`] ([`default_ik`]).
///
/// Chosen by the `search_default_line` test (`cargo test --release -p evcatch-panda --lib --
/// --ignored --nocapture search_default_line`) over x 0.55–0.70 m, y −0.15/0/0.15 m, table z
/// −0.25…−0.05 m and reference swivels 0–2 rad: among the candidates whose whole line keeps
/// 0.2 rad from every position bound, it leaves the most headroom to the worst joint
/// derivative limit in the 0.025 → 0.625 m quintic move (s = 10τ³ − 15τ⁴ + 6τ⁵) sampled at
/// 1 kHz. Its reference posture was then searched on its own ([`DEFAULT_REFERENCE`]).
/// Measured with backward differences (`default_line_quintic_moves`):
/// - in 1.1 s: joint position margin 0.310 rad, velocity 70.2 %, acceleration 68.0 %, jerk
///   1.5 % of the limits; TCP velocity 60.2 %, acceleration 22.0 %, jerk 0.4 %.
/// - in 0.5 s the quintic is out of the Panda's reach: velocity 154.5 %, acceleration 329.3 %,
///   jerk 16.1 %; TCP velocity 132.4 %, acceleration 106.6 % (faster moves need a profile
///   bounded in velocity and acceleration).
///
/// With [`Q_READY`] as the reference the best line of that grid uses 94 % of joint 2's
/// acceleration limit in 1.1 s: swinging the elbow sideways lets joints 3 and 5 share the
/// vertical motion that joints 2, 4 and 6 carry alone when the arm stays in a vertical plane.
pub fn default_line() -> VerticalLine {
    VerticalLine {
        x_m: 0.65,
        y_m: -0.15,
        table_z_m: -0.175,
        height_min_m: 0.0,
        height_max_m: 0.65,
        reference: DEFAULT_REFERENCE,
    }
}

/// The reference posture for [`default_line`]: what [`crate::posture::search`] finds on the
/// configured range (0.02–0.63 m) from the ready posture with the elbow swung sideways (joint
/// 1 +1.6 rad, joint 3 −1.6 rad, the posture found with the line), the unit test
/// `the_search_reproduces_the_default_posture_and_it_moves_faster` checks it. Joint 2 binds
/// less: 5.5 m/s² from rest over the crossing heights instead of 4.6, the line's ends 3.3
/// instead of 3.1, every joint at least 0.3 rad inside its bounds; the shoulder pitches back
/// and the wrist takes part of the vertical motion, the elbow stays above the base. Seeds far
/// from it (even [`Q_READY`]) still converge to the same joints, in more iterations.
pub const DEFAULT_REFERENCE: Joints = [2.24, -1.43, -1.6, -1.98, 0.0, 1.57, 1.43];

/// Why [`LineIk`] found no joints.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The line itself is unusable.
    #[error(transparent)]
    Line(#[from] LineError),
    /// The requested height is NaN or infinite.
    #[error("height {height_m} m is not a finite number")]
    NonFiniteHeight {
        /// The height given.
        height_m: f64,
    },
    /// The requested height is off the line's range.
    #[error("height {height_m} m is outside the line's range [{min_m}, {max_m}] m")]
    OutOfRange {
        /// The height given, m.
        height_m: f64,
        /// Lowest height, m.
        min_m: f64,
        /// Highest height, m.
        max_m: f64,
    },
    /// The seed holds a NaN or infinite angle.
    #[error("seed joint {} = {value} is not a finite number", joint + 1)]
    NonFiniteSeed {
        /// 0-based joint index.
        joint: usize,
        /// Its value.
        value: f64,
    },
    /// The iteration did not settle: usually the point is out of the arm's reach.
    #[error(
        "no joints reach height {height_m} m after {iterations} iterations (left {position_error_m:.3e} m, \
         {orientation_error_rad:.3e} rad): probably out of reach"
    )]
    NotConverged {
        /// The height asked for, m.
        height_m: f64,
        /// Iterations spent.
        iterations: usize,
        /// Remaining position error, m.
        position_error_m: f64,
        /// Remaining orientation error, rad.
        orientation_error_rad: f64,
    },
    /// The pose is reached only with a joint outside its limits.
    #[error(
        "height {height_m} m needs joint {} at {value:.4} rad, outside [{min}, {max}] rad",
        joint + 1
    )]
    JointLimit {
        /// The height asked for, m.
        height_m: f64,
        /// 0-based joint index.
        joint: usize,
        /// The angle needed, rad.
        value: f64,
        /// Its lower bound, rad.
        min: f64,
        /// Its upper bound, rad.
        max: f64,
    },
}

/// A solution with the numbers that describe how it was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// The joints, rad.
    pub q: Joints,
    /// Iterations used (0: the seed already was the answer).
    pub iterations: usize,
    /// Distance of the TCP from the requested point, m.
    pub position_error_m: f64,
    /// Angle between the TCP and the requested orientation, rad.
    pub orientation_error_rad: f64,
}

/// Inverse kinematics onto a [`VerticalLine`] with the hand pointing down (the orientation of
/// the TCP at [`Q_READY`]), pulled toward a reference posture in the null space.
#[derive(Debug, Clone, PartialEq)]
pub struct LineIk {
    line: VerticalLine,
    orientation: Matrix3<f64>,
}

/// Iteration cap: a warm start needs a handful; a cold start from far away a few dozen.
pub const MAX_ITERATIONS: usize = 100;
/// Position tolerance of a solution, m.
pub const POSITION_TOLERANCE_M: f64 = 1e-9;
/// Orientation tolerance of a solution, rad.
pub const ORIENTATION_TOLERANCE_RAD: f64 = 1e-9;
// The last step must be this small too, so the null-space pull has settled and the answer no
// longer depends on the seed; it is what keeps finite-difference jerk of a trajectory quiet.
const STEP_TOLERANCE_RAD: f64 = 1e-10;
// Damping grows with the squared error: strong far away or near singularities, where plain
// Newton steps explode, and negligible near the answer, where it would bias the fixed point.
const DAMPING_GAIN: f64 = 1e-2;
const DAMPING_MAX: f64 = 1e-2;
// Bounds of the null-space step multiplier (see `accelerate`).
const NULL_GAIN_MIN: f64 = 0.2;
const NULL_GAIN_MAX: f64 = 20.0;
// Linearisation holds for small steps only; larger ones are scaled down whole.
const MAX_STEP_RAD: f64 = 0.3;

impl LineIk {
    /// An IK for `line`, preferring postures close to its reference posture.
    pub fn new(line: VerticalLine) -> Result<Self, IkError> {
        line.validate()?;
        Ok(Self {
            line,
            orientation: hand_down(),
        })
    }

    /// The line.
    pub fn line(&self) -> &VerticalLine {
        &self.line
    }

    /// The reference posture (the line's).
    pub fn reference(&self) -> &Joints {
        &self.line.reference
    }

    /// The fixed TCP orientation (hand pointing down), base frame.
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.orientation))
    }

    /// Joints putting the TCP `height_m` above the table on the line, hand down, starting the
    /// iteration from `seed` (the previous answer, for a trajectory).
    pub fn solve(&self, height_m: f64, seed: &Joints) -> Result<Joints, IkError> {
        self.solve_detailed(height_m, seed).map(|s| s.q)
    }

    /// [`LineIk::solve`] with the iteration count and the residual errors.
    pub fn solve_detailed(&self, height_m: f64, seed: &Joints) -> Result<IkSolution, IkError> {
        if !height_m.is_finite() {
            return Err(IkError::NonFiniteHeight { height_m });
        }
        if !self.line.contains(height_m) {
            return Err(IkError::OutOfRange {
                height_m,
                min_m: self.line.height_min_m,
                max_m: self.line.height_max_m,
            });
        }
        if let Some(joint) = seed.iter().position(|v| !v.is_finite()) {
            return Err(IkError::NonFiniteSeed {
                joint,
                value: seed[joint],
            });
        }
        let target = self.line.point(height_m);
        let reference = Vector7::from(self.line.reference);
        let mut q = Vector7::from(*seed);
        let (mut position_error_m, mut orientation_error_rad) = (f64::INFINITY, f64::INFINITY);
        let mut null_gain = 1.0;
        let mut previous_null = Vector7::zeros();
        for iterations in 0..MAX_ITERATIONS {
            let joints: Joints = q.into();
            let frames = chain(&joints);
            let e_p = target - frames.tcp.origin;
            let e_r = rotation_log(&(self.orientation * frames.tcp.rotation.transpose()));
            position_error_m = e_p.norm();
            orientation_error_rad = e_r.norm();
            let error = Vector6::new(e_p.x, e_p.y, e_p.z, e_r.x, e_r.y, e_r.z);
            let jacobian = jacobian_at(&frames, &frames.tcp.origin);
            let damping = (DAMPING_GAIN * error.norm_squared()).min(DAMPING_MAX);
            let normal = jacobian * jacobian.transpose() + Matrix6::identity() * damping;
            let Some(cholesky) = normal.cholesky() else {
                break;
            };
            // The Gauss-Newton step J⁺e + (I − J⁺J)(q_ref − q), split into its task and
            // null-space parts so the latter can be accelerated.
            let pull = reference - q;
            let task = jacobian.transpose() * cholesky.solve(&error);
            let null = pull - jacobian.transpose() * cholesky.solve(&(jacobian * pull));
            if position_error_m <= POSITION_TOLERANCE_M
                && orientation_error_rad <= ORIENTATION_TOLERANCE_RAD
                && (task + null).amax() <= STEP_TOLERANCE_RAD
            {
                return self.within_limits(height_m, joints).map(|q| IkSolution {
                    q,
                    iterations,
                    position_error_m,
                    orientation_error_rad,
                });
            }
            null_gain = accelerate(null_gain, &previous_null, &null);
            previous_null = null;
            let mut step = task + null * null_gain;
            let largest = step.amax();
            if largest > MAX_STEP_RAD {
                step *= MAX_STEP_RAD / largest;
            }
            q += step;
            if !q.iter().all(|v| v.is_finite()) {
                break;
            }
        }
        Err(IkError::NotConverged {
            height_m,
            iterations: MAX_ITERATIONS,
            position_error_m,
            orientation_error_rad,
        })
    }

    fn within_limits(&self, height_m: f64, q: Joints) -> Result<Joints, IkError> {
        let l = &JointLimits::PANDA;
        match l.first_outside(&q) {
            None => Ok(q),
            Some(joint) => Err(IkError::JointLimit {
                height_m,
                joint,
                value: q[joint],
                min: l.q_min[joint],
                max: l.q_max[joint],
            }),
        }
    }
}

/// The IK of [`default_line`] with its reference posture [`DEFAULT_REFERENCE`].
pub fn default_ik() -> LineIk {
    LineIk {
        line: default_line(),
        orientation: hand_down(),
    }
}

/// The gripper's fixed orientation: the TCP's at [`Q_READY`], hand pointing straight down.
fn hand_down() -> Matrix3<f64> {
    chain(&Q_READY).tcp.rotation
}

/// The next null-space step multiplier. Gauss-Newton pulls toward the reference as if the
/// self-motion were straight; on the curved self-motion of a swung elbow it then either crawls
/// (the residual shrinking by only 0.87 per iteration at some heights of the default line) or
/// overshoots, so each step is scaled by a secant estimate of the true slope, taken from how
/// much the previous step shrank the residual.
fn accelerate(gain: f64, previous: &Vector7, current: &Vector7) -> f64 {
    let before = previous.norm_squared();
    if before == 0.0 {
        return gain;
    }
    // Residual ratio along the previous null direction: 1 − ratio is the progress the last
    // step (`gain` times the residual) made, so 1 / slope = gain / (1 − ratio).
    let ratio = current.dot(previous) / before;
    let progress = 1.0 - ratio;
    if progress <= 0.0 {
        return NULL_GAIN_MAX.min(gain * 2.0);
    }
    (gain / progress).clamp(NULL_GAIN_MIN, NULL_GAIN_MAX)
}

/// The rotation vector of a rotation matrix. Through the quaternion because its angle comes
/// from `atan2`, exact down to tiny angles, where `acos` of the trace loses half the digits.
fn rotation_log(rotation: &Matrix3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*rotation)).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::tcp;
    use crate::kinematics::tests::SplitMix;
    use crate::limits::{CartesianLimits, MotionMonitor, Usage, Violation};

    const DT: f64 = 1e-3;

    fn assert_on_line(ik: &LineIk, height: f64, q: &Joints) {
        let pose = tcp(q);
        let miss = (pose.translation.vector - ik.line().point(height)).norm();
        let turn = pose.rotation.angle_to(&ik.orientation());
        assert!(
            miss < 1e-8 && turn < 1e-8,
            "height {height}: {miss} m, {turn} rad"
        );
    }

    #[test]
    fn solutions_reach_the_line() {
        let ik = default_ik();
        let mut rng = SplitMix(3);
        for k in 0..=13 {
            let height = 0.05 * k as f64;
            let q = ik.solve(height, &Q_READY).expect("reachable");
            assert_on_line(&ik, height, &q);
            // Any seed near the arm's usual postures leads to the same joints.
            let mut seed = q;
            for v in &mut seed {
                *v += (rng.unit() - 0.5) * 0.4;
            }
            let again = ik.solve(height, &seed).expect("reachable");
            let gap = (0..7).map(|i| (again[i] - q[i]).abs()).fold(0.0, f64::max);
            assert!(gap < 1e-8, "height {height}: seeds disagree by {gap} rad");
        }
    }

    #[test]
    fn joints_are_continuous_along_the_line() {
        let ik = default_ik();
        let mut q = ik.solve(0.0, &Q_READY).expect("reachable");
        let mut largest: f64 = 0.0;
        for k in 1..=650 {
            let height = k as f64 * 1e-3;
            let next = ik.solve(height, &q).expect("reachable");
            assert_on_line(&ik, height, &next);
            for i in 0..7 {
                largest = largest.max((next[i] - q[i]).abs());
            }
            q = next;
        }
        println!("largest joint step along the default line: {largest:.2e} rad per mm");
        // A 1 mm step of the TCP moves no joint by more than a few mrad.
        assert!(largest < 5e-3, "largest joint step {largest} rad per mm");
    }

    #[test]
    fn bad_requests_are_errors() {
        let ik = default_ik();
        for height in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let err = ik.solve(height, &Q_READY).expect_err("must fail");
            assert!(matches!(err, IkError::NonFiniteHeight { .. }), "{err}");
        }
        let err = ik.solve(0.7, &Q_READY).expect_err("must fail");
        assert!(matches!(err, IkError::OutOfRange { .. }), "{err}");
        let mut seed = Q_READY;
        seed[6] = f64::NAN;
        let err = ik.solve(0.3, &seed).expect_err("must fail");
        assert!(
            matches!(err, IkError::NonFiniteSeed { joint: 6, .. }),
            "{err}"
        );
        let far = VerticalLine {
            x_m: 2.0,
            ..default_line()
        };
        let err = LineIk::new(far)
            .expect("valid")
            .solve(0.3, &Q_READY)
            .expect_err("must fail");
        assert!(matches!(err, IkError::NotConverged { .. }), "{err}");
        assert!(err.to_string().contains("out of reach"), "{err}");
    }

    #[test]
    fn bad_lines_and_references_are_errors() {
        let nan = VerticalLine {
            y_m: f64::NAN,
            ..default_line()
        };
        assert!(matches!(
            nan.validate(),
            Err(LineError::NonFinite { name: "y_m", .. })
        ));
        assert!(LineIk::new(nan).is_err());
        let empty = VerticalLine {
            height_min_m: 0.5,
            height_max_m: 0.4,
            ..default_line()
        };
        assert!(matches!(
            LineIk::new(empty),
            Err(IkError::Line(LineError::EmptyRange { .. }))
        ));
        let mut reference = Q_READY;
        reference[3] = 0.0;
        assert!(matches!(
            LineIk::new(VerticalLine {
                reference,
                ..default_line()
            }),
            Err(IkError::Line(LineError::Reference { joint: 3, .. }))
        ));
        assert_eq!(LineIk::new(default_line()).as_ref(), Ok(&default_ik()));
    }

    /// The closed-form quintic rest-to-rest height profile.
    fn quintic(from: f64, to: f64, duration_s: f64, t_s: f64) -> f64 {
        let tau = (t_s / duration_s).clamp(0.0, 1.0);
        from + (to - from) * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    }

    /// Drives `ik` through the quintic move at 1 kHz, with a few resting samples either side so
    /// the start and stop are differentiated too, and measures it.
    fn quintic_move(
        ik: &LineIk,
        from: f64,
        to: f64,
        duration_s: f64,
    ) -> Result<(Usage, Option<Violation>), IkError> {
        let rest = 5;
        let steps = (duration_s / DT).round() as i64;
        let mut monitor =
            MotionMonitor::new(&JointLimits::PANDA, &CartesianLimits::PANDA, DT).expect("period");
        let mut q = ik.solve(from, ik.reference())?;
        for k in -rest..=steps + rest {
            let height = quintic(from, to, duration_s, k as f64 * DT);
            q = ik.solve(height, &q)?;
            // Measuring, not gating: keep going past a violation.
            let _ = monitor.push(&q);
        }
        Ok((monitor.usage(), monitor.first_violation()))
    }

    #[test]
    fn default_line_quintic_moves() {
        let ik = default_ik();
        for (from, to) in [(0.025, 0.625), (0.625, 0.025)] {
            let (usage, violation) = quintic_move(&ik, from, to, 1.1).expect("reachable");
            println!("default line, {from} -> {to} m in 1.1 s: {usage}");
            assert!(violation.is_none(), "{violation:?}");
            assert!(usage.joint.max_fraction() < 0.8, "{usage}");
            assert!(usage.joint.position_margin_rad > 0.3, "{usage}");
            let (usage, violation) = quintic_move(&ik, from, to, 0.5).expect("reachable");
            println!("default line, {from} -> {to} m in 0.5 s: {usage}");
            if let Some(violation) = violation {
                println!("  first violation: {violation}");
            }
        }
    }

    /// A candidate reference posture: [`Q_READY`] with the elbow swung sideways by `swivel`
    /// (joint 1 turned one way, joint 3 the other).
    fn swivelled(swivel: f64) -> Joints {
        let mut reference = Q_READY;
        reference[0] += swivel;
        reference[2] -= swivel;
        reference
    }

    /// Scores a line and reference posture by the worst-case margin of the 1.1 s move, or
    /// `None` if the move breaks a limit or the whole line is not reachable with 0.2 rad of
    /// position margin.
    fn score(line: VerticalLine, reference: Joints) -> Option<(f64, Usage, Usage)> {
        let ik = LineIk::new(VerticalLine { reference, ..line }).ok()?;
        let mut q = ik.solve(0.0, &reference).ok()?;
        let mut margin = f64::INFINITY;
        for k in 0..=650 {
            q = ik.solve(k as f64 * 1e-3, &q).ok()?;
            let l = &JointLimits::PANDA;
            for (i, qi) in q.iter().enumerate() {
                margin = margin.min(qi - l.q_min[i]).min(l.q_max[i] - qi);
            }
        }
        if margin < 0.2 {
            return None;
        }
        let (slow, bad) = quintic_move(&ik, 0.025, 0.625, 1.1).ok()?;
        if bad.is_some() {
            return None;
        }
        let (fast, _) = quintic_move(&ik, 0.025, 0.625, 0.5).ok()?;
        Some((1.0 - slow.joint.max_fraction(), slow, fast))
    }

    #[test]
    #[ignore = "slow search; run in release with --ignored --nocapture"]
    fn search_default_line() {
        let mut found = Vec::new();
        for xi in 0..=6 {
            for y_m in [-0.15, 0.0, 0.15] {
                for zi in 0..=8 {
                    for swivel in [0.0, 0.4, 0.8, 1.2, 1.6, 2.0] {
                        let line = VerticalLine {
                            x_m: 0.55 + 0.025 * xi as f64,
                            y_m,
                            table_z_m: -0.25 + 0.025 * zi as f64,
                            ..default_line()
                        };
                        if let Some(scored) = score(line, swivelled(swivel)) {
                            found.push((scored, line, swivel));
                        }
                    }
                }
            }
        }
        found.sort_by(|a, b| b.0.0.total_cmp(&a.0.0));
        for ((margin, slow, fast), line, swivel) in found.iter().take(10) {
            println!(
                "x {:.3} y {:+.2} table z {:+.3} swivel {swivel:.1}: margin {margin:.3}\n  1.1 s: {slow}\n  0.5 s: {fast}",
                line.x_m, line.y_m, line.table_z_m
            );
        }
        let best_natural = found.iter().find(|(.., swivel)| *swivel == 0.0);
        if let Some(((margin, slow, _), line, _)) = best_natural {
            println!("best with Q_READY as reference: {line:?}: margin {margin:.3}, 1.1 s: {slow}");
        }
    }

    #[test]
    #[ignore = "timing; run in release with --ignored --nocapture"]
    fn warm_solve_time() {
        let ik = default_ik();
        let mut q = ik.solve(0.025, &Q_READY).expect("reachable");
        let n = 20_000;
        let start = std::time::Instant::now();
        let mut iterations = 0;
        for k in 0..n {
            // Up and down the line at 1.6 mm per 1 ms tick, the 1.1 s quintic's peak speed.
            let phase = (k % 750) as f64 / 375.0;
            let height = 0.025 + 0.6 * if phase < 1.0 { phase } else { 2.0 - phase };
            let solution = ik.solve_detailed(height, &q).expect("reachable");
            iterations += solution.iterations;
            q = solution.q;
        }
        let per = start.elapsed() / n;
        println!(
            "warm solve: {per:?} per call, {:.1} iterations",
            iterations as f64 / n as f64
        );
    }
}
