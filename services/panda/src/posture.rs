//! The arm's reference posture along its line: how well it shares the vertical motion among
//! the joints, and a search for a better one.
//!
//! The Panda has one redundant joint, so the IK of a line takes, of the postures that hold the
//! hand down on it, the one nearest a reference ([`crate::ik::LineIk`]). That choice sets
//! q′ = dq/dh along the line, and so the vertical acceleration the joints allow: from rest at
//! height h it is minᵢ headroom·q̈ᵢ,max / |q′ᵢ(h)|. With the elbow merely swung sideways joint 2,
//! the Panda's slowest (7.5 rad/s²), carries most of the motion. No IK or robotics crate offers
//! this search for a 1-D line (TOPP-style tools take the joint path as given), so it is here:
//! a coordinate search over the seven reference joints on a 0.01 rad lattice, a few hundred
//! line tabulations, a fraction of a second.

use crate::ik::{IkError, VerticalLine};
use crate::kinematics::Joints;
use crate::limits::JointLimits;
use crate::line_path::LinePath;

/// Share of each joint's acceleration bound the score counts (the planner's headroom).
const HEADROOM: f64 = crate::capability::JOINT_HEADROOM;
/// Every joint stays this far inside its position bounds along the whole line, rad.
pub const POSITION_MARGIN_RAD: f64 = 0.3;
/// Spacing of the heights the score looks at, m.
const SCORE_STEP_M: f64 = 0.02;
/// The crossings the score weighs: this share of the range above its bottom up to…
const CROSSINGS_FROM: f64 = 0.1;
/// …this share (a ball loses height bounce by bounce: crossings cluster low in the range).
const CROSSINGS_TO: f64 = 0.8;
/// The search's first step, rad (halved down to [`LAST_STEP_RAD`]); multiples of the lattice.
const FIRST_STEP_RAD: f64 = 0.32;
/// The search's last step and lattice, rad.
const LAST_STEP_RAD: f64 = 0.01;
/// The line's ends may lose at most this share of the start's acceleration there.
const ENDS_KEPT: f64 = 0.9;

/// How fast a posture lets the gripper move, m/s² from rest with the planner's headroom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostureScore {
    /// Harmonic mean over the crossing heights (10–80 % of the range, every 2 cm): the mean
    /// time scale of short corrections there.
    pub crossings_mps2: f64,
    /// The smaller of the two near the line's ends (1 cm inside): the full-range moves.
    pub ends_mps2: f64,
}

/// Why a posture has no score.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PostureError {
    /// The line or the posture is unusable.
    #[error(transparent)]
    Ik(#[from] IkError),
    /// A joint comes too close to a position bound somewhere on the line.
    #[error(
        "joint {} comes within {margin_rad:.3} rad of its bound at height {height_m:.2} m \
         (at least {POSITION_MARGIN_RAD} wanted)",
        joint + 1
    )]
    Margin {
        /// 0-based joint index.
        joint: usize,
        /// The height, m.
        height_m: f64,
        /// Its margin there, rad.
        margin_rad: f64,
    },
}

/// Scores `line`'s reference posture (see [`PostureScore`]); refused when a joint comes
/// within [`POSITION_MARGIN_RAD`] of a bound anywhere on the line (every centimetre).
pub fn score(line: &VerticalLine) -> Result<PostureScore, PostureError> {
    let path = LinePath::new(line)?;
    let l = &JointLimits::PANDA;
    let (lo, hi) = (line.height_min_m, line.height_max_m);
    let span = hi - lo;
    for k in 0..=(span / 0.01).floor() as usize {
        let h = lo + k as f64 * 0.01;
        let q = path.joints(h);
        for (i, qi) in q.iter().enumerate() {
            let margin_rad = (qi - l.q_min[i]).min(l.q_max[i] - qi);
            if margin_rad < POSITION_MARGIN_RAD {
                return Err(PostureError::Margin {
                    joint: i,
                    height_m: h,
                    margin_rad,
                });
            }
        }
    }
    let a = |h: f64| path.rest_acceleration(h, l, HEADROOM);
    let (from, to) = (lo + CROSSINGS_FROM * span, lo + CROSSINGS_TO * span);
    let n = ((to - from) / SCORE_STEP_M).floor() as usize + 1;
    let inverse: f64 = (0..n)
        .map(|k| 1.0 / a(from + k as f64 * SCORE_STEP_M))
        .sum();
    let end = 0.01_f64.min(0.5 * span);
    Ok(PostureScore {
        crossings_mps2: n as f64 / inverse,
        ends_mps2: a(lo + end).min(a(hi - end)),
    })
}

/// `q` as a TOML array at 0.01 rad (the search's lattice): what a `reference_rad` line holds.
pub fn toml_joints(q: &Joints) -> String {
    let parts: Vec<String> = q.iter().map(|x| format!("{x:.2}")).collect();
    format!("[{}]", parts.join(", "))
}

/// What [`search`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostureSearch {
    /// The starting posture's score.
    pub start: PostureScore,
    /// The best posture found (the start when nothing beat it), on the 0.01 rad lattice.
    pub reference: Joints,
    /// Its score.
    pub best: PostureScore,
}

/// Searches from `line`'s reference posture for one whose crossing score is higher: each
/// joint ±step while the score rises, the step halved from 0.32 to 0.01 rad, on a 0.01 rad
/// lattice (what a config writes); a candidate must keep every joint [`POSITION_MARGIN_RAD`]
/// inside its bounds and the ends at least 90 % of the start's. A local search: it improves
/// the posture it is given, it does not promise the best of all.
pub fn search(line: &VerticalLine) -> Result<PostureSearch, PostureError> {
    let on_lattice =
        |r: Joints| -> Joints { r.map(|x| (x / LAST_STEP_RAD).round() * LAST_STEP_RAD) };
    let start_line = VerticalLine {
        reference: on_lattice(line.reference),
        ..*line
    };
    let start = score(line)?;
    let (mut reference, mut best) = match score(&start_line) {
        Ok(s) if s.crossings_mps2 >= start.crossings_mps2 => (start_line.reference, s),
        _ => (line.reference, start),
    };
    let mut step = FIRST_STEP_RAD;
    while step >= LAST_STEP_RAD * 0.999 {
        let mut improved = false;
        for i in 0..7 {
            for sign in [-1.0, 1.0] {
                let mut r = reference;
                r[i] += sign * step;
                let candidate = VerticalLine {
                    reference: on_lattice(r),
                    ..*line
                };
                let Ok(s) = score(&candidate) else { continue };
                if s.crossings_mps2 > best.crossings_mps2
                    && s.ends_mps2 >= ENDS_KEPT * start.ends_mps2
                {
                    (reference, best, improved) = (candidate.reference, s, true);
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    Ok(PostureSearch {
        start,
        reference,
        best,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::{DEFAULT_REFERENCE, default_line};
    use crate::kinematics::Q_READY;
    use crate::profile::{AxisLimits, AxisState, JerkLimited, Profile};

    /// The configured range of the default deployment (`[franka.motion]`).
    fn configured() -> VerticalLine {
        VerticalLine {
            height_min_m: 0.02,
            height_max_m: 0.63,
            ..default_line()
        }
    }

    /// The posture before the search: the ready posture with the elbow swung sideways.
    fn swivelled_ready() -> Joints {
        let mut r = Q_READY;
        r[0] += 1.6;
        r[2] -= 1.6;
        r
    }

    /// The score against an independent measure: the fastest rest-to-rest 5 cm move at the
    /// middle of the crossings whose joints (checked along the whole profile at 1 kHz) stay
    /// within the limits. A higher score must mean a faster real move.
    fn fastest_short_move_s(line: &VerticalLine) -> f64 {
        let path = LinePath::new(line).expect("reachable");
        let joints = crate::line_path::scale_joint_limits(&JointLimits::PANDA, HEADROOM);
        let fits = |a: f64| {
            let l = AxisLimits {
                velocity: 1.7,
                acceleration: a,
                jerk: 2000.0,
            };
            JerkLimited::plan(AxisState::at_rest(0.3), 0.25, &l, None)
                .ok()
                .filter(|p| {
                    path.check(&Profile::JerkLimited(p.clone()), 1e-3, &joints)
                        .is_ok()
                })
                .map(|p| p.duration())
        };
        let (mut ok, mut bad) = (1.0, 13.0);
        for _ in 0..20 {
            let m = 0.5 * (ok + bad);
            if fits(m).is_some() { ok = m } else { bad = m }
        }
        fits(ok).expect("1 m/s² fits")
    }

    #[test]
    fn the_search_reproduces_the_default_posture_and_it_moves_faster() {
        let line = VerticalLine {
            reference: swivelled_ready(),
            ..configured()
        };
        let found = search(&line).expect("searchable");
        eprintln!("{found:?}");
        assert_eq!(found.reference, DEFAULT_REFERENCE, "the documented default");
        assert!(found.best.crossings_mps2 > 1.15 * found.start.crossings_mps2);
        assert!(found.best.ends_mps2 >= ENDS_KEPT * found.start.ends_mps2);
        let (old, new) = (
            fastest_short_move_s(&line),
            fastest_short_move_s(&configured()),
        );
        eprintln!("5 cm at 0.3 m: {old:.3} s → {new:.3} s");
        assert!(new < 0.95 * old, "{old} → {new}");
    }

    #[test]
    fn another_line_gets_a_posture_of_its_own_within_the_margins() {
        // A robot mounted closer to the table and the line: the default posture is not its
        // best, and what the search finds scores higher and keeps every margin.
        let line = VerticalLine {
            x_m: 0.55,
            y_m: 0.0,
            table_z_m: -0.1,
            ..configured()
        };
        let found = search(&line).expect("searchable");
        eprintln!("{found:?}");
        assert!(found.best.crossings_mps2 > found.start.crossings_mps2);
        assert!(
            score(&VerticalLine {
                reference: found.reference,
                ..line
            })
            .is_ok()
        );
    }

    #[test]
    fn postures_too_close_to_a_bound_and_bad_lines_are_refused_with_a_reason() {
        let mut r = DEFAULT_REFERENCE;
        r[6] = 2.75; // the hand turned: the arm reaches the line's foot with joint 2 near its bound
        let err = score(&VerticalLine {
            reference: r,
            ..configured()
        })
        .expect_err("within 0.3 rad of the bound");
        assert!(matches!(err, PostureError::Margin { .. }), "{err}");
        let far = VerticalLine {
            x_m: 3.0,
            ..configured()
        };
        assert!(matches!(search(&far), Err(PostureError::Ik(_))));
    }
}
