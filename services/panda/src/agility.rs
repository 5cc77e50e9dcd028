//! Per-move limits: each move planned with the fastest bounds that keep *that* move's joints
//! within their limits, instead of one set of bounds made for the hardest moves of the range.
//!
//! The joint-safe bounds of a line are set by its worst moves (full-range moves, near the
//! stretched ends of the line): 3.1 m/s² on the default line's configured range, where the
//! Cartesian limit is 13. Most moves between two heights have room for more (a 7.5 cm
//! correction from 0.41 m takes 237 ms instead of 317). Ruckig plans with constant bounds, so a move's bounds are
//! looked up in a table of time scales for rest-to-rest moves between grid heights, made once
//! at start, and every move planned with them is checked against the joint limits before it is
//! used. A move that does not pass (one starting in motion, say) falls back to the line's
//! uniform bounds. The planner and the driver share this model, so both plan the same profile.
//!
//! A re-target from a faster move may start above the uniform bounds: Ruckig's brake
//! pre-trajectory brings it inside them first ([`JerkLimited::plan`] never raises the bounds to
//! admit the state, which would run the whole move, into the stretched foot of the line, with
//! them).

use crate::limits::JointLimits;
use crate::line_path::{LinePath, scale_joint_limits};
use crate::profile::{AxisLimits, AxisState, JerkLimited, Profile};

/// Grid step of the table, m: 13 heights on the default 61 cm range, 156 moves, tabulated in
/// about 0.1 s (2-core EPYC).
const GRID_M: f64 = 0.05;
/// Bisection steps per tabulated move (a time scale within 0.02 %).
const BISECTIONS: usize = 12;
/// Check step, s: twice the driver's 1 kHz tick, to halve the cost of a check on the
/// planner's path (the driver checks again every tick at the full limits; the 10 % headroom
/// covers what a 2 ms step can miss between samples of these smooth profiles).
const CHECK_DT_S: f64 = 2e-3;
/// Fractions of a move's own time scale tried, in order, for a move that starts in motion.
const OWN_FRACTIONS: [f64; 3] = [1.0, 0.85, 0.7];
/// Fractions of the uniform time scale tried, in order, when no faster move fits.
const UNIFORM_FRACTIONS: [f64; 4] = [1.0, 0.9, 0.8, 0.7];

/// The table of joint-safe time scales between grid heights of one line.
#[derive(Debug, Clone)]
pub struct Agility {
    path: LinePath,
    /// The joint limits with only the headroom share of each derivative bound usable.
    joints: JointLimits,
    /// The joint limits themselves (what the driver refuses beyond).
    full: JointLimits,
    base: AxisLimits,
    uniform: AxisLimits,
    heights: Vec<f64>,
    /// `scale[i * n + j]`: the largest time scale of `base` (no slower than `uniform`) with
    /// which the move from rest at `heights[i]` to rest at `heights[j]` fits (0: none does).
    scale: Vec<f64>,
}

impl Agility {
    /// Tabulates the moves of `path`'s line between `lo` and `hi` m: bounds `base` (the
    /// configured Cartesian ones) time-scaled, never below `uniform` (the line's joint-safe
    /// ones), checked against `joints` with only `headroom` of each derivative bound used.
    pub fn new(
        path: &LinePath,
        joints: &JointLimits,
        headroom: f64,
        base: AxisLimits,
        uniform: AxisLimits,
        lo: f64,
        hi: f64,
    ) -> Self {
        let steps = ((hi - lo) / GRID_M).ceil().max(1.0) as usize;
        let heights: Vec<f64> = (0..=steps)
            .map(|i| (lo + i as f64 * GRID_M).min(hi))
            .collect();
        let mut a = Agility {
            path: path.clone(),
            joints: scale_joint_limits(joints, headroom),
            full: *joints,
            base,
            uniform,
            scale: vec![0.0; heights.len() * heights.len()],
            heights,
        };
        let n = a.heights.len();
        for i in 0..n {
            for j in 0..n {
                if i == j {
                    continue;
                }
                let (from, to) = (AxisState::at_rest(a.heights[i]), a.heights[j]);
                let fits = |k: f64| a.plan_checked(&from, to, &a.limits(k), &a.joints).is_some();
                let (mut ok, mut bad) = (0.0, 1.0);
                if fits(1.0) {
                    ok = 1.0;
                } else {
                    for _ in 0..BISECTIONS {
                        let mid = 0.5 * (ok + bad);
                        if fits(mid) { ok = mid } else { bad = mid }
                    }
                }
                a.scale[i * n + j] = ok;
            }
        }
        a
    }

    /// `base` scaled by `k`, no bound below the uniform one.
    fn limits(&self, k: f64) -> AxisLimits {
        let s = self.base.time_scaled(k);
        AxisLimits {
            velocity: s.velocity.max(self.uniform.velocity),
            acceleration: s.acceleration.max(self.uniform.acceleration),
            jerk: s.jerk.max(self.uniform.jerk),
        }
    }

    /// The move from `from` to rest at `to` with `limits`, when every joint stays within
    /// `joints` along it.
    fn plan_checked(
        &self,
        from: &AxisState,
        to: f64,
        limits: &AxisLimits,
        joints: &JointLimits,
    ) -> Option<JerkLimited> {
        let p = JerkLimited::plan(*from, to, limits, None).ok()?;
        let profile = Profile::JerkLimited(p);
        self.path.check(&profile, CHECK_DT_S, joints).ok()?;
        match profile {
            Profile::JerkLimited(p) => Some(p),
            _ => None,
        }
    }

    /// The grid heights on either side of `h`.
    fn neighbours(&self, h: f64) -> [usize; 2] {
        let n = self.heights.len();
        let x = ((h - self.heights[0]) / GRID_M).clamp(0.0, (n - 1) as f64);
        [
            (x.floor() as usize).min(n - 1),
            (x.ceil() as usize).min(n - 1),
        ]
    }

    /// The time scale for a move from `from` to `to`: the smallest of the tabulated moves
    /// between the grid heights around each end; None when its bounds are no faster than the
    /// uniform ones (or both ends sit on one grid height: no move is tabulated there).
    fn scale_for(&self, from: f64, to: f64) -> Option<f64> {
        let n = self.heights.len();
        let k = self
            .neighbours(from)
            .into_iter()
            .flat_map(|i| self.neighbours(to).map(|j| (i, j)))
            .filter(|(i, j)| i != j)
            .map(|(i, j)| self.scale[i * n + j])
            .reduce(f64::min)?
            .min(1.0);
        (self.limits(k).acceleration > self.uniform.acceleration).then_some(k)
    }

    /// The time-optimal move from `from` to rest at `to` that passes the joint check: from
    /// rest, with the move's own bounds when they are faster than the uniform ones (None
    /// otherwise: the uniform bounds were made for moves from rest).
    ///
    /// In motion (a re-target), bounds tabulated from rest guarantee nothing: the joints also
    /// pay for the speed the gripper already has, most near the stretched foot of the line. The
    /// move's own bounds are tried, then slower ones (within the headroom), then the uniform
    /// bounds and, when even those would break a joint limit on the way, slower than them
    /// (within the driver's full limits, which a uniform move is planned against everywhere
    /// else) — the first that passes; None when none does.
    pub fn fastest(&self, from: &AxisState, to: f64) -> Option<JerkLimited> {
        let k = self.scale_for(from.position, to);
        let at_rest = from.velocity.abs() < 1e-9 && from.acceleration.abs() < 1e-9;
        if at_rest {
            return k.and_then(|k| self.plan_checked(from, to, &self.limits(k), &self.joints));
        }
        let own = k.and_then(|k| {
            OWN_FRACTIONS
                .iter()
                .find_map(|f| self.plan_checked(from, to, &self.limits(k * f), &self.joints))
        });
        own.or_else(|| {
            UNIFORM_FRACTIONS.iter().find_map(|f| {
                self.plan_checked(from, to, &self.uniform.time_scaled(*f), &self.full)
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capability::{JOINT_HEADROOM, capability};
    use crate::ik::default_line;
    use crate::motion::MotionConfig;

    fn table() -> (Agility, AxisLimits) {
        let cfg = MotionConfig {
            per_move_limits: false,
            ..MotionConfig::default()
        };
        let (model, path) = capability(&default_line(), &cfg).expect("default line");
        let a = Agility::new(
            &path,
            &JointLimits::PANDA,
            JOINT_HEADROOM,
            cfg.limits(),
            model.limits(),
            cfg.height_min_m,
            cfg.height_max_m,
        );
        (a, model.limits())
    }

    #[test]
    fn most_moves_are_faster_than_the_uniform_bounds_and_every_one_fits_the_joints() {
        let (a, uniform) = table();
        let mut faster = 0;
        let mut total = 0;
        for from in [0.05, 0.12, 0.28, 0.335, 0.41, 0.5, 0.6] {
            for to in [0.03, 0.15, 0.25, 0.34, 0.45, 0.62] {
                total += 1;
                let start = AxisState::at_rest(from);
                let Some(p) = a.fastest(&start, to) else {
                    continue;
                };
                let uni = JerkLimited::plan(start, to, &uniform, None).expect("plans");
                assert!(p.duration() <= uni.duration() + 1e-9);
                // Independent of the table: the joint check at the driver's tick and limits.
                assert!(
                    a.path
                        .check(&Profile::JerkLimited(p.clone()), 1e-3, &JointLimits::PANDA)
                        .is_ok()
                );
                if p.duration() < 0.95 * uni.duration() {
                    faster += 1;
                }
            }
        }
        assert!(faster * 2 > total, "{faster} of {total} moves ≥ 5 % faster");
        // The move that decided earlier field misses: 7.5 cm down from 0.41 m.
        let p = a.fastest(&AxisState::at_rest(0.41), 0.335).expect("faster");
        let uni =
            JerkLimited::plan(AxisState::at_rest(0.41), 0.335, &uniform, None).expect("plans");
        assert!(
            p.duration() < 0.85 * uni.duration(),
            "{} vs {}",
            p.duration(),
            uni.duration()
        );
    }

    /// Re-targets from the states the faster moves pass through: every one must find a move
    /// that the driver's own check (1 ms, full limits) accepts. Before the brake fix in
    /// `JerkLimited::plan`, a re-target from a state above the uniform acceleration ran its
    /// whole move at that acceleration and broke joint 2's limit near the line's foot.
    #[test]
    fn every_re_target_from_a_faster_move_finds_a_move_the_driver_accepts() {
        let (a, _) = table();
        let (mut retargets, mut above_uniform) = (0, 0);
        for (from, to) in [
            (0.41, 0.335),
            (0.28, 0.1),
            (0.28, 0.05),
            (0.12, 0.45),
            (0.5, 0.2),
        ] {
            let first = a.fastest(&AxisState::at_rest(from), to).expect("faster");
            let mut t = 0.02;
            while t < first.duration() {
                let s = first.sample(t).state();
                above_uniform += usize::from(s.acceleration.abs() > a.uniform.acceleration);
                for target in [0.02, 0.05, s.position, 0.3, 0.6] {
                    let p = a.fastest(&s, target).unwrap_or_else(|| {
                        panic!("no move from {s:?} (on {from}→{to}) to {target}")
                    });
                    let check = a
                        .path
                        .check(&Profile::JerkLimited(p), 1e-3, &JointLimits::PANDA);
                    assert!(check.is_ok(), "{s:?} → {target}: {check:?}");
                    retargets += 1;
                }
                t += 0.04;
            }
        }
        assert!(
            retargets > 100 && above_uniform > 5,
            "{retargets} {above_uniform}"
        );
    }

    #[test]
    fn a_move_that_does_not_fit_falls_back_and_a_zero_move_has_no_bounds_of_its_own() {
        let (a, _) = table();
        // Starting at full speed towards the foot of the line: the tabulated bounds were made
        // for moves from rest; this one must pass the check or be refused.
        let fast = AxisState {
            position: 0.1,
            velocity: -1.2,
            acceleration: 0.0,
        };
        if let Some(p) = a.fastest(&fast, 0.03) {
            assert!(
                a.path
                    .check(&Profile::JerkLimited(p), 1e-3, &JointLimits::PANDA)
                    .is_ok()
            );
        }
        assert!(a.scale_for(0.02, 0.02).is_none());
        assert!(a.scale_for(0.02, 0.3).is_some());
    }
}
