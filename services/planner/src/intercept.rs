//! Interception in motion: the closed-loop move that puts the gripper at the target at the
//! predicted crossing even when a move that comes to rest there cannot make it in time.
//!
//! A time-optimal move to rest at the target brakes over its last part; when it would reach
//! the target after the crossing, the gripper is still short at the crossing by what that
//! braking costs. Passing through the target and stopping beyond it skips the braking: from
//! rest it covers up to a·T²/2 in T. That is worth a few catches in a hundred, not more: the
//! late re-targets that decide the misses (the last bounce seen 150–250 ms before the crossing,
//! the target 4–8 cm away at this arm's joint-safe 3–5 m/s²) mostly need more than
//! accelerating throughout gives; what caught them was a faster arm (the reference posture
//! of `evcatch_panda::ik::DEFAULT_REFERENCE`). The move is an ordinary time-optimal move to rest, only at a
//! stop height beyond the target inside the line's range, so the driver executes and checks it
//! like any other; only the planner knows it aims short of the stop.

use evcatch_panda::motion::MotionModel;
use evcatch_panda::profile::{AxisState, JerkLimited, ProfileError};

/// The move to rest at the target is kept when it is this close to the target at the crossing,
/// m; farther, the gripper passes through instead.
pub const PASS_TOLERANCE_M: f64 = 0.001;

/// A move for the gripper to be at a target at a given time.
#[derive(Debug, Clone)]
pub struct Intercept {
    /// The height the move comes to rest at: the target, or beyond it when passing through.
    pub stop_z_m: f64,
    /// The time-optimal move from the current state to rest at `stop_z_m`.
    pub profile: JerkLimited,
    /// Whether the gripper passes the target in motion rather than stopping there.
    pub through: bool,
}

/// The move that brings the gripper from `from` nearest to `target` `t_go_s` from now: the
/// time-optimal move to rest at `target` when it gets within [`PASS_TOLERANCE_M`] by then;
/// else the move to rest at the nearest stop height beyond `target` — at most `beyond_m`
/// beyond, inside the line's range — from which it passes `target` at `t_go_s`, or the
/// farthest such stop when none is enough (it comes closest).
///
/// Only a gripper at rest or already moving towards the target passes through: one moving away
/// must first turn round, and a farther stop would only make it turn faster and leave it far
/// from home for the next throw. (Letting it pass through as well cost catches everywhere
/// `evcatch eval` looks: physics at events 93.5 → 90.3 % of field 08–09, 33 Hz 90.3 → 85.5 %,
/// simulated 10 Hz 46.0 → 44.0 %; none gained. Letting it pass through only when the move to
/// rest would miss by over 2 or 3.5 cm left the simulated events split at 96.7 % and cost 10 Hz
/// 2–3 throws: the misses it touched ended 1–2 cm farther off.)
pub fn intercept(
    model: &MotionModel,
    from: &AxisState,
    target: f64,
    t_go_s: f64,
    beyond_m: f64,
) -> Result<Intercept, ProfileError> {
    let plain = model.fastest(from, target)?;
    let at = |p: &JerkLimited| p.sample(t_go_s).position;
    let short = target - at(&plain);
    let rest_at_target = Intercept {
        stop_z_m: target,
        profile: plain,
        through: false,
    };
    if t_go_s.is_nan() || t_go_s <= 0.0 || short.abs() <= PASS_TOLERANCE_M {
        return Ok(rest_at_target);
    }
    // The side the move to rest falls short on: beyond the target in that direction.
    let dir = short.signum();
    if from.velocity * dir < -1e-3 || (target - from.position) * dir < 0.0 {
        return Ok(rest_at_target);
    }
    let cfg = model.config();
    let end = (target + dir * beyond_m).clamp(cfg.height_min_m, cfg.height_max_m);
    if (end - target) * dir <= 0.0 {
        return Ok(rest_at_target);
    }
    let progress = |stop: f64| -> Result<(JerkLimited, f64), ProfileError> {
        let p = model.fastest(from, stop)?;
        let reached = (at(&p) - target) * dir;
        Ok((p, reached))
    };
    let (far, reached) = progress(end)?;
    if reached < -PASS_TOLERANCE_M {
        return Ok(Intercept {
            stop_z_m: end,
            profile: far,
            through: true,
        });
    }
    // A stop farther away keeps accelerating longer, so the height reached at t_go grows with
    // the stop: bisect for the nearest stop that gets there (the slowest pass).
    let (mut near, mut far_stop, mut best) = (target, end, far);
    for _ in 0..40 {
        let mid = 0.5 * (near + far_stop);
        let (p, reached) = progress(mid)?;
        if reached >= -PASS_TOLERANCE_M {
            far_stop = mid;
            best = p;
        } else {
            near = mid;
        }
        if (far_stop - near).abs() < 1e-5 {
            break;
        }
    }
    Ok(Intercept {
        stop_z_m: far_stop,
        profile: best,
        through: true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_panda::motion::MotionConfig;
    use evcatch_panda::profile::AxisLimits;

    /// A line with round limits (no jerk ramps to speak of): 1 m/s, 2 m/s², 1e6 m/s³.
    fn model() -> MotionModel {
        let limits = AxisLimits {
            velocity: 1.0,
            acceleration: 2.0,
            jerk: 1e6,
        };
        MotionModel::new(MotionConfig::default(), limits)
    }

    #[test]
    fn a_move_that_arrives_in_time_stops_at_the_target() {
        let m = model();
        let i = intercept(&m, &AxisState::at_rest(0.3), 0.35, 1.0, 1.0).expect("plans");
        assert!(!i.through);
        assert_eq!(i.stop_z_m, 0.35);
    }

    #[test]
    fn a_late_move_passes_the_target_at_the_crossing() {
        // Closed form, bang-bang at 2 m/s² from rest: the move to rest 10 cm away takes
        // 2·√(0.1/2) = 0.447 s, so at T = 0.33 s it is still braking, a·(0.447 − T)²/2 = 1.4 cm
        // short; accelerating throughout covers a·T²/2 = 10.9 cm by T, so passing through can.
        let m = model();
        let t = 0.33;
        let from = AxisState::at_rest(0.3);
        let plain = m.fastest(&from, 0.40).expect("plans");
        let short = 0.40 - plain.sample(t).position;
        assert!((short - 2.0 * (0.1f64.sqrt() * 2.0 / 2f64.sqrt() - t).powi(2) / 2.0).abs() < 1e-3);
        assert!(short > 0.01, "stopping is more than 1 cm short: {short}");
        let i = intercept(&m, &from, 0.40, t, 1.0).expect("plans");
        assert!(i.through);
        let at = i.profile.sample(t).position;
        assert!((at - 0.40).abs() <= 2.0 * PASS_TOLERANCE_M, "at {at}");
        assert!(i.stop_z_m > 0.40 && i.stop_z_m <= MotionConfig::default().height_max_m);
        // Passing 10 cm from rest in T takes at least the mean speed.
        assert!(i.profile.sample(t).velocity >= 0.10 / t);
        // Every sample of the move stays inside the limits and the range.
        let peaks = (0..=1000)
            .map(|k| i.profile.sample(i.profile.duration() * k as f64 / 1000.0))
            .fold((0.0f64, 0.0f64, f64::MAX, f64::MIN), |(v, a, lo, hi), s| {
                (
                    v.max(s.velocity.abs()),
                    a.max(s.acceleration.abs()),
                    lo.min(s.position),
                    hi.max(s.position),
                )
            });
        assert!(peaks.0 <= 1.0 + 1e-9 && peaks.1 <= 2.0 + 1e-6, "{peaks:?}");
        assert!(
            peaks.2 >= 0.3 - 1e-9 && peaks.3 <= i.stop_z_m + 1e-9,
            "{peaks:?}"
        );
    }

    #[test]
    fn downwards_too_and_out_of_reach_it_comes_closest() {
        let m = model();
        let from = AxisState::at_rest(0.3);
        // 3 cm down in 0.2 s: the move to rest takes 2·√(0.03/2) = 0.245 s, 2 mm short at
        // 0.2 s; a·T²/2 = 4 cm is enough to pass.
        let i = intercept(&m, &from, 0.27, 0.2, 1.0).expect("plans");
        assert!(i.through && i.stop_z_m < 0.27);
        assert!((i.profile.sample(0.2).position - 0.27).abs() <= 2.0 * PASS_TOLERANCE_M);
        // 25 cm in 0.2 s is beyond a·T²/2 = 4 cm: the range's end comes closest.
        let far = intercept(&m, &from, 0.05, 0.2, 1.0).expect("plans");
        assert!(far.through);
        assert_eq!(far.stop_z_m, MotionConfig::default().height_min_m);
        let at = far.profile.sample(0.2).position;
        assert!(
            (at - (0.3 - 2.0 * 0.2 * 0.2 / 2.0)).abs() < 1e-3,
            "accelerating throughout: {at}"
        );
    }

    #[test]
    fn the_stop_stays_within_reach_of_the_target_and_a_gripper_moving_away_stops() {
        let m = model();
        let from = AxisState::at_rest(0.3);
        let i = intercept(&m, &from, 0.05, 0.2, 0.05).expect("plans");
        // 5 cm beyond 0.05 m is below the range: the range's foot, 0.02 m.
        assert!(i.through);
        assert_eq!(i.stop_z_m, MotionConfig::default().height_min_m);
        assert!(
            !intercept(&m, &from, 0.40, 0.33, 0.0)
                .expect("plans")
                .through
        );
        // Moving down at 0.5 m/s, the target 2 cm above: turn round and stop there.
        let away = AxisState {
            position: 0.3,
            velocity: -0.5,
            acceleration: 0.0,
        };
        let i = intercept(&m, &away, 0.32, 0.1, 1.0).expect("plans");
        assert!(!i.through && i.stop_z_m == 0.32);
    }

    #[test]
    fn no_time_left_or_no_room_beyond_keeps_the_plain_move() {
        let m = model();
        let from = AxisState::at_rest(0.3);
        assert!(!intercept(&m, &from, 0.5, 0.0, 1.0).expect("plans").through);
        let top = MotionConfig::default().height_max_m;
        let i = intercept(&m, &from, top, 0.1, 1.0).expect("plans");
        assert!(!i.through && i.stop_z_m == top);
    }
}
