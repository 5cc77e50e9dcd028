//! The joints as a function of the gripper height along its line, tabulated once, so a planned
//! motion can be checked against every joint limit before it starts — in microseconds, without
//! an inverse-kinematics solve per millisecond.
//!
//! Along a profile h(t): q̇ = q′·ḣ, q̈ = q″·ḣ² + q′·ḧ, q⃛ = q‴·ḣ³ + 3q″·ḣ·ḧ + q′·h⃛ (chain rule),
//! with q′, q″, q‴ = dⁿq/dhⁿ from finite differences of the table (the IK converges to 1e-9,
//! far below what a 2 mm step amplifies).

use crate::ik::{IkError, LineIk, VerticalLine};
use crate::kinematics::Joints;
use crate::limits::{JointLimits, JointUsage, Violation};
use crate::profile::{AxisLimits, AxisState, JerkLimited, Profile};

/// Table step, m.
const STEP_M: f64 = 0.002;

/// q(h) and its first three derivatives on a regular grid of heights.
#[derive(Debug, Clone)]
pub struct LinePath {
    line: VerticalLine,
    h0: f64,
    q: Vec<Joints>,
    d1: Vec<Joints>,
    d2: Vec<Joints>,
    d3: Vec<Joints>,
}

fn diff(a: &Joints, b: &Joints, scale: f64) -> Joints {
    std::array::from_fn(|i| (b[i] - a[i]) * scale)
}

fn lerp(a: &Joints, b: &Joints, f: f64) -> Joints {
    std::array::from_fn(|i| a[i] + (b[i] - a[i]) * f)
}

impl LinePath {
    /// Tabulates `line` (2 mm steps, two margin steps beyond each end), solving the IK
    /// outwards from the middle of the line, near the line's reference posture.
    pub fn new(line: &VerticalLine) -> Result<Self, IkError> {
        let reference = &line.reference;
        let h0 = line.height_min_m - 2.0 * STEP_M;
        let n = ((line.height_max_m - line.height_min_m) / STEP_M).ceil() as usize + 5;
        // The IK takes heights on its line only: widen it by the margin steps.
        let wide = VerticalLine {
            height_min_m: h0,
            height_max_m: h0 + (n - 1) as f64 * STEP_M,
            ..*line
        };
        let ik = LineIk::new(wide)?;
        // Start from the middle of the line and walk both ways, so both halves stay on the
        // branch of the reference posture.
        let mid = n / 2;
        let mut q = vec![*reference; n];
        q[mid] = ik.solve(h0 + mid as f64 * STEP_M, reference)?;
        for k in (0..mid).rev() {
            q[k] = ik.solve(h0 + k as f64 * STEP_M, &q[k + 1])?;
        }
        for k in mid + 1..n {
            q[k] = ik.solve(h0 + k as f64 * STEP_M, &q[k - 1])?;
        }
        let central = |v: &[Joints], scale: f64| -> Vec<Joints> {
            (0..v.len())
                .map(|k| {
                    let (a, b) = (k.saturating_sub(1), (k + 1).min(v.len() - 1));
                    diff(&v[a], &v[b], scale / (b - a) as f64)
                })
                .collect()
        };
        let d1 = central(&q, 1.0 / STEP_M);
        let d2 = central(&d1, 1.0 / STEP_M);
        let d3 = central(&d2, 1.0 / STEP_M);
        Ok(LinePath {
            line: *line,
            h0,
            q,
            d1,
            d2,
            d3,
        })
    }

    /// The line.
    pub fn line(&self) -> &VerticalLine {
        &self.line
    }

    fn at(&self, table: &[Joints], h: f64) -> Joints {
        let x = ((h - self.h0) / STEP_M).clamp(0.0, (table.len() - 1) as f64);
        let k = (x.floor() as usize).min(table.len() - 2);
        lerp(&table[k], &table[k + 1], x - k as f64)
    }

    /// The joints at height `h` (interpolated; use the IK for control).
    pub fn joints(&self, h: f64) -> Joints {
        self.at(&self.q, h)
    }

    /// The largest vertical acceleration the gripper has from rest at height `h` with only
    /// `headroom` of each joint's acceleration bound used, m/s² (q̈ = q′·ḧ at ḣ = 0): the
    /// measure of how well a reference posture shares the vertical motion among the joints.
    pub fn rest_acceleration(&self, h: f64, limits: &JointLimits, headroom: f64) -> f64 {
        let d1 = self.at(&self.d1, h);
        (0..7)
            .map(|i| headroom * limits.ddq_max[i] / d1[i].abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// Checks a profile, sampled every `dt_s`, against the line's range and every joint limit
    /// (times in a violation count from the profile's start).
    pub fn check(
        &self,
        profile: &Profile,
        dt_s: f64,
        limits: &JointLimits,
    ) -> Result<JointUsage, Violation> {
        let mut usage = JointUsage::NONE;
        let n = (profile.duration() / dt_s).ceil() as usize;
        for k in 0..=n {
            let t = (k as f64 * dt_s).min(profile.duration());
            let s = profile.sample(t);
            if s.position < self.line.height_min_m - 1e-9
                || s.position > self.line.height_max_m + 1e-9
            {
                return Err(Violation::CartesianPosition {
                    axis: crate::limits::Axis::Z,
                    value: s.position,
                    t_s: t,
                });
            }
            let (q, d1, d2, d3) = (
                self.joints(s.position),
                self.at(&self.d1, s.position),
                self.at(&self.d2, s.position),
                self.at(&self.d3, s.position),
            );
            let (v, a, j) = (s.velocity, s.acceleration, s.jerk);
            for i in 0..7 {
                let margin = (q[i] - limits.q_min[i]).min(limits.q_max[i] - q[i]);
                if margin < 0.0 {
                    let limit = if q[i] < limits.q_min[i] {
                        limits.q_min[i]
                    } else {
                        limits.q_max[i]
                    };
                    return Err(Violation::JointPosition {
                        joint: i,
                        value: q[i],
                        limit,
                        t_s: t,
                    });
                }
                usage.position_margin_rad = usage.position_margin_rad.min(margin);
                let dq = d1[i] * v;
                let ddq = d2[i] * v * v + d1[i] * a;
                let dddq = d3[i] * v * v * v + 3.0 * d2[i] * v * a + d1[i] * j;
                if dq.abs() > limits.dq_max[i] {
                    return Err(Violation::JointVelocity {
                        joint: i,
                        value: dq,
                        limit: limits.dq_max[i],
                        t_s: t,
                    });
                }
                if ddq.abs() > limits.ddq_max[i] {
                    return Err(Violation::JointAcceleration {
                        joint: i,
                        value: ddq,
                        limit: limits.ddq_max[i],
                        t_s: t,
                    });
                }
                if dddq.abs() > limits.dddq_max[i] {
                    return Err(Violation::JointJerk {
                        joint: i,
                        value: dddq,
                        limit: limits.dddq_max[i],
                        t_s: t,
                    });
                }
                usage.velocity = usage.velocity.max(dq.abs() / limits.dq_max[i]);
                usage.acceleration = usage.acceleration.max(ddq.abs() / limits.ddq_max[i]);
                usage.jerk = usage.jerk.max(dddq.abs() / limits.dddq_max[i]);
            }
        }
        Ok(usage)
    }

    /// Bounds along the line, within `limits`, at which the hardest motions — time-optimal
    /// moves from rest over the full range and from either end to the middle — stay inside the
    /// joint limits with only `headroom` of each used (e.g. 0.9). Found by bisection: first a
    /// common time scaling of all three bounds, then each bound raised alone as far as the
    /// checked motions allow (the joints bind on velocity and acceleration, rarely on jerk).
    /// The planner and the driver both move with them.
    pub fn joint_safe_limits(
        &self,
        limits: &AxisLimits,
        joints: &JointLimits,
        headroom: f64,
    ) -> AxisLimits {
        let scaled = scale_joint_limits(joints, headroom);
        let (lo, hi) = (self.line.height_min_m, self.line.height_max_m);
        let mid = 0.5 * (lo + hi);
        let fits = |l: &AxisLimits| -> bool {
            [(lo, hi), (hi, lo), (lo, mid), (hi, mid)]
                .iter()
                .all(|(a, b)| {
                    JerkLimited::plan(AxisState::at_rest(*a), *b, l, None)
                        .is_ok_and(|p| self.check(&Profile::JerkLimited(p), 1e-3, &scaled).is_ok())
                })
        };
        let bisect = |mut ok: f64, mut bad: f64, make: &dyn Fn(f64) -> AxisLimits| -> f64 {
            for _ in 0..20 {
                let m = 0.5 * (ok + bad);
                if fits(&make(m)) { ok = m } else { bad = m }
            }
            ok
        };
        if fits(limits) {
            return *limits;
        }
        let k = bisect(0.0, 1.0, &|k| limits.time_scaled(k));
        let mut l = limits.time_scaled(k);
        let v = bisect(l.velocity, limits.velocity, &|v| AxisLimits {
            velocity: v,
            ..l
        });
        l.velocity = v;
        let a = bisect(l.acceleration, limits.acceleration, &|a| AxisLimits {
            acceleration: a,
            ..l
        });
        l.acceleration = a;
        let j = bisect(l.jerk, limits.jerk, &|j| AxisLimits { jerk: j, ..l });
        l.jerk = j;
        l
    }
}

/// Joint limits with only `headroom` of each derivative bound usable.
pub fn scale_joint_limits(l: &JointLimits, headroom: f64) -> JointLimits {
    let s = |v: &Joints| -> Joints { std::array::from_fn(|i| v[i] * headroom) };
    JointLimits {
        q_min: l.q_min,
        q_max: l.q_max,
        dq_max: s(&l.dq_max),
        ddq_max: s(&l.ddq_max),
        dddq_max: s(&l.dddq_max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::default_line;
    use crate::kinematics::tcp;
    use crate::profile::Quintic;

    #[test]
    fn the_table_follows_the_line_and_its_derivatives_match_the_ik() {
        let line = default_line();
        let path = LinePath::new(&line).expect("valid in this test");
        let ik = LineIk::new(line).expect("valid in this test");
        for h in [0.013, 0.2, 0.4444, 0.6] {
            let q = path.joints(h);
            // Interpolated joints put the TCP on the line within 0.1 mm.
            let p = tcp(&q).translation.vector;
            assert!((p - line.point(h)).norm() < 1e-4, "{h}: {p:?}");
            // q′ against an independent central difference of two fresh IK solves.
            let (a, b) = (
                ik.solve(h - 1e-4, &q).expect("valid in this test"),
                ik.solve(h + 1e-4, &q).expect("valid in this test"),
            );
            let d1 = path.at(&path.d1, h);
            for i in 0..7 {
                assert!(
                    ((b[i] - a[i]) / 2e-4 - d1[i]).abs() < 1e-3 * (1.0 + d1[i].abs()),
                    "joint {i} at {h}"
                );
            }
        }
    }

    #[test]
    fn the_seed_quintic_fits_and_a_too_fast_move_is_caught_before_it_starts() {
        let path = LinePath::new(&default_line()).expect("valid in this test");
        let slow =
            Profile::Quintic(Quintic::rest_to_rest(0.025, 0.625, 1.1).expect("valid in this test"));
        let u = path
            .check(&slow, 1e-3, &JointLimits::PANDA)
            .expect("valid in this test");
        assert!(
            u.velocity < 1.0 && u.acceleration < 1.0 && u.jerk < 1.0,
            "{u}"
        );
        let fast = Profile::Quintic(
            Quintic::rest_to_rest(0.025, 0.625, 0.12).expect("valid in this test"),
        );
        assert!(path.check(&fast, 1e-3, &JointLimits::PANDA).is_err());
    }

    #[test]
    fn joint_safe_limits_make_the_hardest_moves_fit() {
        let path = LinePath::new(&default_line()).expect("valid in this test");
        let cart = AxisLimits {
            velocity: 1.7,
            acceleration: 13.0,
            jerk: 6500.0,
        };
        let safe = path.joint_safe_limits(&cart, &JointLimits::PANDA, 0.9);
        assert!(
            safe.velocity <= cart.velocity
                && safe.acceleration <= cart.acceleration
                && safe.jerk <= cart.jerk
        );
        let full = JerkLimited::plan(AxisState::at_rest(0.025), 0.625, &safe, None)
            .expect("valid in this test")
            .duration();
        eprintln!("joint-safe line limits {safe:?}: 60 cm time-optimal in {full:.3} s");
        assert!(full < 1.1, "faster than the seed's quintic");
        let p = JerkLimited::plan(AxisState::at_rest(0.0), 0.65, &safe, None)
            .expect("valid in this test");
        assert!(
            path.check(
                &Profile::JerkLimited(p),
                1e-3,
                &scale_joint_limits(&JointLimits::PANDA, 0.9)
            )
            .is_ok()
        );
    }
}
