//! Motion profiles of the gripper along its vertical line: the seed's rest-to-rest quintic, and a
//! time-optimal jerk-limited profile from any state (Ruckig's algorithm, through `rsruckig`).
//!
//! A profile is one-dimensional: the gripper's height above the table against time from the
//! start of the motion. The joints follow through the line's inverse kinematics.

use rsruckig::prelude::{InputParameter, Ruckig, ThrowErrorHandler, Trajectory};

/// Position, velocity and acceleration of the gripper along its line (m, m/s, m/s²).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisState {
    /// Height above the table, m.
    pub position: f64,
    /// Vertical velocity, m/s.
    pub velocity: f64,
    /// Vertical acceleration, m/s².
    pub acceleration: f64,
}

impl AxisState {
    /// At rest at `position`.
    pub fn at_rest(position: f64) -> Self {
        AxisState {
            position,
            velocity: 0.0,
            acceleration: 0.0,
        }
    }

    fn is_finite(&self) -> bool {
        self.position.is_finite() && self.velocity.is_finite() && self.acceleration.is_finite()
    }
}

/// A profile evaluated at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisSample {
    /// Height, m.
    pub position: f64,
    /// m/s.
    pub velocity: f64,
    /// m/s².
    pub acceleration: f64,
    /// m/s³.
    pub jerk: f64,
}

impl AxisSample {
    /// The state part of the sample.
    pub fn state(&self) -> AxisState {
        AxisState {
            position: self.position,
            velocity: self.velocity,
            acceleration: self.acceleration,
        }
    }
}

/// Bounds on |velocity|, |acceleration| and |jerk| along the line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    /// m/s.
    pub velocity: f64,
    /// m/s².
    pub acceleration: f64,
    /// m/s³.
    pub jerk: f64,
}

impl AxisLimits {
    /// The limits scaled by `k` (velocity k, acceleration k², jerk k³: a time scaling by 1/k).
    pub fn time_scaled(&self, k: f64) -> AxisLimits {
        AxisLimits {
            velocity: self.velocity * k,
            acceleration: self.acceleration * k * k,
            jerk: self.jerk * k * k * k,
        }
    }

    fn is_valid(&self) -> bool {
        [self.velocity, self.acceleration, self.jerk]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
    }
}

/// Why a profile could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProfileError {
    /// A position, velocity, limit or duration was NaN or infinite.
    #[error("non-finite motion input ({0})")]
    NonFinite(&'static str),
    /// A duration was zero or negative, or limits were not positive.
    #[error("invalid motion input: {0}")]
    Invalid(String),
    /// The trajectory generator found no profile.
    #[error("no jerk-limited profile: {0}")]
    Generator(String),
}

/// The seed's rest-to-rest quintic s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t / T.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    start: f64,
    distance: f64,
    duration: f64,
}

/// Peak |s'| of the unit quintic (at τ = ½): 15/8.
const QUINTIC_PEAK_VELOCITY: f64 = 1.875;
/// Peak |s''| (at τ = (3 − √3)/6): 10/√3.
const QUINTIC_PEAK_ACCELERATION: f64 = 5.773_502_691_896_258;
/// Peak |s'''| (at τ = 0 and 1): 60.
const QUINTIC_PEAK_JERK: f64 = 60.0;

impl Quintic {
    /// From rest at `from` to rest at `to` in `duration` seconds.
    pub fn rest_to_rest(from: f64, to: f64, duration: f64) -> Result<Self, ProfileError> {
        if !(from.is_finite() && to.is_finite() && duration.is_finite()) {
            return Err(ProfileError::NonFinite("quintic"));
        }
        if duration <= 0.0 {
            return Err(ProfileError::Invalid(format!(
                "quintic duration {duration} s is not positive"
            )));
        }
        Ok(Quintic {
            start: from,
            distance: to - from,
            duration,
        })
    }

    /// The shortest quintic from `from` to `to` whose peaks stay within `limits`.
    pub fn shortest(from: f64, to: f64, limits: &AxisLimits) -> Result<Self, ProfileError> {
        if !limits.is_valid() {
            return Err(ProfileError::Invalid(format!(
                "limits {limits:?} are not all positive"
            )));
        }
        let d = (to - from).abs();
        let t = (QUINTIC_PEAK_VELOCITY * d / limits.velocity)
            .max((QUINTIC_PEAK_ACCELERATION * d / limits.acceleration).sqrt())
            .max((QUINTIC_PEAK_JERK * d / limits.jerk).cbrt());
        Quintic::rest_to_rest(from, to, t.max(1e-3))
    }

    /// Seconds.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The peak |velocity|, |acceleration| and |jerk| of this motion.
    pub fn peaks(&self) -> AxisLimits {
        let (d, t) = (self.distance.abs(), self.duration);
        AxisLimits {
            velocity: QUINTIC_PEAK_VELOCITY * d / t,
            acceleration: QUINTIC_PEAK_ACCELERATION * d / (t * t),
            jerk: QUINTIC_PEAK_JERK * d / (t * t * t),
        }
    }

    /// The profile at `t` seconds from its start (held at the ends outside [0, T]).
    pub fn sample(&self, t: f64) -> AxisSample {
        let tau = (t / self.duration).clamp(0.0, 1.0);
        let inside = t > 0.0 && t < self.duration;
        let (d, big_t) = (self.distance, self.duration);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
        let ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2);
        let dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2);
        let ddds = 60.0 * (1.0 - 6.0 * tau + 6.0 * t2);
        AxisSample {
            position: self.start + d * s,
            velocity: d * ds / big_t,
            acceleration: d * dds / (big_t * big_t),
            jerk: if inside {
                d * ddds / (big_t * big_t * big_t)
            } else {
                0.0
            },
        }
    }
}

/// A time-optimal jerk-limited motion from any state to rest at a target.
#[derive(Debug, Clone)]
pub struct JerkLimited {
    trajectory: Trajectory<1>,
    target: f64,
}

impl JerkLimited {
    /// Plans from `from` to rest at `target` within `limits`; with `min_duration`, the motion is
    /// slowed (synchronised) to take at least that long.
    pub fn plan(
        from: AxisState,
        target: f64,
        limits: &AxisLimits,
        min_duration: Option<f64>,
    ) -> Result<Self, ProfileError> {
        if !from.is_finite() || !target.is_finite() {
            return Err(ProfileError::NonFinite("jerk-limited state or target"));
        }
        if !limits.is_valid() {
            return Err(ProfileError::Invalid(format!(
                "limits {limits:?} are not all positive"
            )));
        }
        if let Some(d) = min_duration
            && !d.is_finite()
        {
            return Err(ProfileError::NonFinite("minimum duration"));
        }
        let mut input = InputParameter::<1>::new(None);
        input.current_position[0] = from.position;
        input.current_velocity[0] = from.velocity;
        input.current_acceleration[0] = from.acceleration;
        input.target_position[0] = target;
        // A state already over a bound (a re-target from a move planned with faster bounds)
        // gets Ruckig's brake pre-trajectory back inside them; the bounds are never raised to
        // admit it, since the whole move would then run with them, where the joints may not.
        input.max_velocity[0] = limits.velocity;
        input.max_acceleration[0] = limits.acceleration;
        input.max_jerk[0] = limits.jerk;
        input.minimum_duration = min_duration.filter(|d| *d > 0.0);
        let mut otg = Ruckig::<1, ThrowErrorHandler>::new(None, 1e-3);
        let mut trajectory = Trajectory::<1>::new(None);
        otg.calculate(&input, &mut trajectory)
            .map_err(|e| ProfileError::Generator(e.to_string()))?;
        Ok(JerkLimited { trajectory, target })
    }

    /// Seconds.
    pub fn duration(&self) -> f64 {
        self.trajectory.get_duration()
    }

    /// The profile at `t` seconds from its start (at rest on the target after the end).
    pub fn sample(&self, t: f64) -> AxisSample {
        if t >= self.duration() {
            return AxisSample {
                position: self.target,
                ..AxisSample::default()
            };
        }
        let mut p = rsruckig::prelude::DataArrayOrVec::<f64, 1>::new(None, 0.0);
        let mut v = p.clone();
        let mut a = p.clone();
        let mut j = p.clone();
        let mut section = None;
        self.trajectory.at_time(
            t.max(0.0),
            &mut Some(&mut p),
            &mut Some(&mut v),
            &mut Some(&mut a),
            &mut Some(&mut j),
            &mut section,
        );
        AxisSample {
            position: p[0],
            velocity: v[0],
            acceleration: a[0],
            jerk: j[0],
        }
    }
}

/// A motion of the gripper along its line, timed from its own start.
#[derive(Debug, Clone)]
pub enum Profile {
    /// Standing still.
    Hold(f64),
    /// The seed's quintic.
    Quintic(Quintic),
    /// Time-optimal, jerk-limited.
    JerkLimited(JerkLimited),
}

impl Profile {
    /// Seconds until the motion ends (0 for `Hold`).
    pub fn duration(&self) -> f64 {
        match self {
            Profile::Hold(_) => 0.0,
            Profile::Quintic(q) => q.duration(),
            Profile::JerkLimited(j) => j.duration(),
        }
    }

    /// The state at `t` seconds from the start.
    pub fn sample(&self, t: f64) -> AxisSample {
        match self {
            Profile::Hold(p) => AxisSample {
                position: *p,
                ..AxisSample::default()
            },
            Profile::Quintic(q) => q.sample(t),
            Profile::JerkLimited(j) => j.sample(t),
        }
    }

    /// Where the motion ends.
    pub fn target(&self) -> f64 {
        self.sample(self.duration() + 1.0).position
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PANDA_LINE: AxisLimits = AxisLimits {
        velocity: 1.7,
        acceleration: 13.0,
        jerk: 6500.0,
    };

    #[test]
    fn quintic_meets_its_boundary_conditions_and_closed_form_peaks() {
        let q = Quintic::rest_to_rest(0.025, 0.625, 1.1).expect("valid in this test");
        let s0 = q.sample(0.0);
        let s1 = q.sample(1.1);
        assert_eq!(
            (s0.position, s0.velocity, s0.acceleration),
            (0.025, 0.0, 0.0)
        );
        assert!(
            (s1.position - 0.625).abs() < 1e-12
                && s1.velocity.abs() < 1e-12
                && s1.acceleration.abs() < 1e-12
        );
        // Midpoint: half way, peak velocity 15/8 · d / T.
        let mid = q.sample(0.55);
        assert!((mid.position - 0.325).abs() < 1e-12);
        assert!((mid.velocity - 1.875 * 0.6 / 1.1).abs() < 1e-12);
        // Derivatives against central finite differences of the position.
        let h = 1e-5;
        for t in [0.1, 0.3, 0.7, 1.0] {
            let (a, b, c) = (q.sample(t - h), q.sample(t), q.sample(t + h));
            assert!(((c.position - a.position) / (2.0 * h) - b.velocity).abs() < 1e-7);
            assert!(((c.velocity - a.velocity) / (2.0 * h) - b.acceleration).abs() < 1e-6);
            assert!(((c.acceleration - a.acceleration) / (2.0 * h) - b.jerk).abs() < 1e-4);
        }
        // The sampled peaks equal the closed form.
        let peak_a = (0..=11000)
            .map(|i| q.sample(i as f64 * 1e-4).acceleration.abs())
            .fold(0.0, f64::max);
        assert!((peak_a - q.peaks().acceleration).abs() < 1e-4);
    }

    #[test]
    fn the_shortest_quintic_touches_one_limit() {
        let q = Quintic::shortest(0.0, 0.6, &PANDA_LINE).expect("valid in this test");
        let p = q.peaks();
        let used = [p.velocity / 1.7, p.acceleration / 13.0, p.jerk / 6500.0];
        assert!(used.iter().all(|u| *u <= 1.0 + 1e-12));
        assert!(used.iter().any(|u| (*u - 1.0).abs() < 1e-9), "{used:?}");
    }

    #[test]
    fn jerk_limited_reaches_the_target_within_limits_from_a_moving_state() {
        let from = AxisState {
            position: 0.3,
            velocity: -0.8,
            acceleration: 2.0,
        };
        let j = JerkLimited::plan(from, 0.55, &PANDA_LINE, None).expect("valid in this test");
        let start = j.sample(0.0);
        assert!((start.position - 0.3).abs() < 1e-9 && (start.velocity + 0.8).abs() < 1e-9);
        let n = (j.duration() / 1e-4) as usize;
        for i in 0..=n {
            let s = j.sample(i as f64 * 1e-4);
            assert!(
                s.velocity.abs() <= 1.7 + 1e-9
                    && s.acceleration.abs() <= 13.0 + 1e-9
                    && s.jerk.abs() <= 6500.0 + 1e-6
            );
        }
        let end = j.sample(j.duration());
        assert!((end.position - 0.55).abs() < 1e-9 && end.velocity.abs() < 1e-9);
        // Time-optimal: faster than the shortest quintic over the same distance from rest.
        let rest = JerkLimited::plan(AxisState::at_rest(0.0), 0.6, &PANDA_LINE, None)
            .expect("valid in this test");
        assert!(
            rest.duration()
                < Quintic::shortest(0.0, 0.6, &PANDA_LINE)
                    .expect("valid in this test")
                    .duration()
        );
    }

    /// A start above the bounds (a re-target from a move planned with faster ones) is braked
    /// back inside them at full jerk: the acceleration is within its bound after
    /// (a₀ − a_max) / j_max (closed form), the velocity after its own brake, and the move
    /// ends at rest on the target.
    #[test]
    fn a_state_above_the_bounds_is_braked_inside_them_not_admitted() {
        let l = AxisLimits {
            velocity: 0.88,
            acceleration: 2.58,
            jerk: 574.0,
        };
        let from = AxisState {
            position: 0.3,
            velocity: -0.5,
            acceleration: 4.0,
        };
        // Every sample from `t0` to the end is within the bounds.
        let within_from = |j: &JerkLimited, t0: f64| {
            let mut t = t0;
            while t < j.duration() {
                let s = j.sample(t);
                assert!(s.acceleration.abs() <= l.acceleration + 1e-6, "{t}: {s:?}");
                assert!(s.velocity.abs() <= l.velocity + 1e-6, "{t}: {s:?}");
                t += 1e-3;
            }
        };
        let j = JerkLimited::plan(from, 0.1, &l, None).expect("valid in this test");
        within_from(&j, (4.0 - l.acceleration) / l.jerk + 1e-4);
        let fast = AxisState {
            position: 0.5,
            velocity: -1.2,
            acceleration: 0.0,
        };
        let j = JerkLimited::plan(fast, 0.2, &l, None).expect("valid in this test");
        // Braking 0.32 m/s at no more than a_max takes at least 0.32 / a_max.
        let t_v = (1.2 - l.velocity) / l.acceleration;
        assert!(j.sample(0.5 * t_v).velocity.abs() > l.velocity);
        within_from(&j, t_v + 2.0 * l.acceleration / l.jerk);
        let end = j.sample(j.duration() + 1e-3);
        assert!((end.position - 0.2).abs() < 1e-9 && end.velocity == 0.0);
    }

    #[test]
    fn jerk_limited_honours_a_minimum_duration() {
        let j = JerkLimited::plan(AxisState::at_rest(0.1), 0.4, &PANDA_LINE, Some(0.9))
            .expect("valid in this test");
        assert!((j.duration() - 0.9).abs() < 1e-9);
        assert!((j.sample(0.9).position - 0.4).abs() < 1e-9);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(Quintic::rest_to_rest(0.0, f64::NAN, 1.0).is_err());
        assert!(Quintic::rest_to_rest(0.0, 0.1, 0.0).is_err());
        assert!(
            JerkLimited::plan(AxisState::at_rest(f64::INFINITY), 0.1, &PANDA_LINE, None).is_err()
        );
        let zero = AxisLimits {
            velocity: 0.0,
            ..PANDA_LINE
        };
        assert!(JerkLimited::plan(AxisState::at_rest(0.0), 0.1, &zero, None).is_err());
        assert!(Quintic::shortest(0.0, 0.1, &zero).is_err());
    }
}
