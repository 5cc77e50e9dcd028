//! Throws: a seeded distribution of initial states and bounce properties, and each throw's
//! whole trajectory computed once (so the renderer can sample it at any time).

use super::ball::{BallPhysics, BallState, Bounce};
use evcatch_geometry::camera_model::Camera;
use rand::Rng;
use serde::Deserialize;

/// The distribution throws are drawn from (uniform in each range `[lo, hi]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThrowDistribution {
    /// Height of the ball centre when it enters the view, m.
    pub start_height_m: [f64; 2],
    /// Horizontal speed at entry, m/s.
    pub speed_x_mps: [f64; 2],
    /// Vertical speed at entry (positive up), m/s.
    pub speed_z_mps: [f64; 2],
    /// Normal restitution of each bounce.
    pub restitution: [f64; 2],
    /// Tangential velocity loss of each bounce.
    pub tangential_loss: [f64; 2],
    /// Accepted time from entering the view to crossing the interception column, s (the
    /// `duration_s` of the lab's truth files).
    pub duration_s: [f64; 2],
    /// Accepted number of bounces before the interception column.
    pub bounces: [u32; 2],
    /// Accepted heights of the ball centre above the table at the crossing, m (the robot's
    /// 60 cm vertical range, offset by the ball radius).
    pub end_height_m: [f64; 2],
    /// Pause between two throws, s.
    pub gap_s: [f64; 2],
}

impl Default for ThrowDistribution {
    fn default() -> Self {
        // Ranges chosen so that accepted throws have the recorded lab statistics: 0.4–1.2 s in
        // view, one or two bounces, crossing heights inside the robot's 60 cm range.
        ThrowDistribution {
            start_height_m: [0.15, 0.75],
            speed_x_mps: [1.0, 3.4],
            speed_z_mps: [-1.5, 1.2],
            restitution: [0.65, 0.88],
            tangential_loss: [0.03, 0.15],
            duration_s: [0.4, 1.2],
            bounces: [1, 2],
            end_height_m: [0.03, 0.625],
            gap_s: [2.0, 3.0],
        }
    }
}

impl ThrowDistribution {
    /// Returns `(key, problem)` for the first bad range.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (k, r) in [
            ("start_height_m", self.start_height_m),
            ("speed_x_mps", self.speed_x_mps),
            ("speed_z_mps", self.speed_z_mps),
            ("restitution", self.restitution),
            ("tangential_loss", self.tangential_loss),
            ("duration_s", self.duration_s),
            ("end_height_m", self.end_height_m),
            ("gap_s", self.gap_s),
        ] {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]) {
                return Err((k, format!("[{}, {}] is not a range lo ≤ hi", r[0], r[1])));
            }
        }
        if self.speed_x_mps[0] <= 0.0 {
            return Err((
                "speed_x_mps",
                "the ball must move towards the robot (> 0)".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.restitution[0]) || self.restitution[1] > 1.0 {
            return Err(("restitution", "must lie in [0, 1]".into()));
        }
        if !(0.0..=1.0).contains(&self.tangential_loss[0]) || self.tangential_loss[1] > 1.0 {
            return Err(("tangential_loss", "must lie in [0, 1]".into()));
        }
        if self.bounces[0] > self.bounces[1] || self.bounces[1] > 4 {
            return Err(("bounces", format!("{:?} must be lo ≤ hi ≤ 4", self.bounces)));
        }
        if self.duration_s[1] > 5.0 {
            return Err(("duration_s", "durations above 5 s are not supported".into()));
        }
        // Beyond an hour between throws the simulated clock (µs in an i64) is no longer the
        // concern, the session is: 10⁹ throws of 1e18 s gaps overflowed it.
        if self.gap_s[0] < 0.0 || self.gap_s[1] > 3600.0 {
            return Err((
                "gap_s",
                format!(
                    "[{}, {}] must lie within 0..=3600 s",
                    self.gap_s[0], self.gap_s[1]
                ),
            ));
        }
        Ok(())
    }
}

/// Trajectory sampling step, s (fine enough that linear interpolation is exact to < 0.01 px).
pub const TRAJECTORY_STEP_S: f64 = 1e-4;

/// One throw, with its trajectory from entering to leaving the view.
#[derive(Debug, Clone)]
pub struct Throw {
    /// Throw counter from 0.
    pub id: u32,
    /// Simulated time when the trajectory starts (ball centre one radius left of the view), µs.
    pub t_start_us: i64,
    /// Ball centre (x, z) every `TRAJECTORY_STEP_S`.
    pub path: Vec<(f64, f64)>,
    /// Bounces before the interception column.
    pub bounces_before_crossing: u32,
    /// When the projected centre crossed the interception column, µs.
    pub t_cross_us: i64,
    /// Image row of the centre at the crossing.
    pub y_cross_px: f64,
    /// Image column of the crossing (the interception column).
    pub x_cross_px: f64,
    /// Height of the centre above the table at the crossing, m.
    pub z_cross_m: f64,
    /// Speed at the crossing, m/s.
    pub speed_cross_mps: f64,
}

impl Throw {
    /// Duration of the trajectory, µs.
    pub fn duration_us(&self) -> i64 {
        ((self.path.len().saturating_sub(1)) as f64 * TRAJECTORY_STEP_S * 1e6) as i64
    }

    /// From entering the view to crossing the interception column, s.
    pub fn time_to_cross_s(&self) -> f64 {
        (self.t_cross_us - self.t_start_us) as f64 * 1e-6
    }

    /// End of the trajectory, µs.
    pub fn t_end_us(&self) -> i64 {
        self.t_start_us + self.duration_us()
    }

    /// Ball centre (x, z) at time `t_us`, if the ball is in flight then.
    pub fn position(&self, t_us: i64) -> Option<(f64, f64)> {
        let s = (t_us - self.t_start_us) as f64 * 1e-6 / TRAJECTORY_STEP_S;
        if s < 0.0 || s > (self.path.len() - 1) as f64 {
            return None;
        }
        let i = (s.floor() as usize).min(self.path.len().saturating_sub(2));
        let f = s - i as f64;
        let (a, b) = (self.path[i], self.path[(i + 1).min(self.path.len() - 1)]);
        Some((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)))
    }
}

/// Most trajectory steps one draw may fly over all its tries (about 1000 five-second flights,
/// seconds of work): a distribution that accepts (almost) nothing — a zero-length duration
/// range, a ball too slow to cross, a lens that folds the view — ends in `None` instead of
/// hours of flying rejected throws.
const DRAW_BUDGET_STEPS: usize = 50_000_000;

/// Draws throws until one satisfies every acceptance range (at most `tries`, and at most
/// [`DRAW_BUDGET_STEPS`] flown).
#[allow(clippy::too_many_arguments)]
pub fn draw_throw(
    rng: &mut impl Rng,
    dist: &ThrowDistribution,
    physics: &BallPhysics,
    camera: &Camera,
    interception_u: f64,
    id: u32,
    t_start_us: i64,
    tries: u32,
) -> Option<Throw> {
    let u = |r: [f64; 2], rng: &mut dyn rand::RngCore| {
        if r[0] == r[1] {
            r[0]
        } else {
            rng.random_range(r[0]..r[1])
        }
    };
    let mut flown = 0usize;
    for _ in 0..tries {
        if flown > DRAW_BUDGET_STEPS {
            return None;
        }
        let z0 = u(dist.start_height_m, rng);
        let vx = u(dist.speed_x_mps, rng);
        let vz = u(dist.speed_z_mps, rng);
        let bounces: Vec<Bounce> = (0..6)
            .map(|_| Bounce {
                restitution: u(dist.restitution, rng),
                tangential_loss: u(dist.tangential_loss, rng),
            })
            .collect();
        let flight = Flight {
            z0,
            vx,
            vz,
            bounces: &bounces,
            interception_u,
            latest_cross_s: dist.duration_s[1],
            most_bounces: dist.bounces[1],
        };
        if let Some(t) = simulate(physics, camera, &flight, id, t_start_us, &mut flown)
            && (dist.bounces[0]..=dist.bounces[1]).contains(&t.bounces_before_crossing)
            && (dist.end_height_m[0]..=dist.end_height_m[1]).contains(&t.z_cross_m)
            && (dist.duration_s[0]..=dist.duration_s[1]).contains(&t.time_to_cross_s())
        {
            return Some(t);
        }
    }
    None
}

/// One drawn throw's start and the column it must cross.
struct Flight<'a> {
    z0: f64,
    vx: f64,
    vz: f64,
    bounces: &'a [Bounce],
    interception_u: f64,
    /// A throw that has not crossed by then is rejected anyway: its flight stops there, s.
    latest_cross_s: f64,
    /// Likewise a throw that bounced more often before crossing.
    most_bounces: u32,
}

/// Flies one throw from the left edge of the view until the ball has left it on the right,
/// adding its steps to `flown`.
fn simulate(
    physics: &BallPhysics,
    camera: &Camera,
    flight: &Flight,
    id: u32,
    t_start_us: i64,
    flown: &mut usize,
) -> Option<Throw> {
    let Flight {
        z0,
        vx,
        vz,
        bounces,
        interception_u,
        latest_cross_s,
        most_bounces,
    } = *flight;
    let r = physics.radius_m;
    let width = camera.config().width as f64;
    // Start where the ball's right edge touches the image's left edge.
    let (u0, _, rp0) = camera.project_ball(0.0, z0, r)?;
    let x0 = (-rp0 - u0) / camera.focal_px() * camera.config().distance_m;
    let mut s = BallState {
        x: x0,
        z: z0.max(r),
        vx,
        vz,
    };
    let mut path = vec![(s.x, s.z)];
    let mut n_bounce = 0usize;
    let mut cross: Option<(f64, f64, f64, f64, u32)> = None; // (t, v, z, speed, bounces)
    let mut prev_u = camera.project_ball(s.x, s.z, r)?.0;
    let max_steps = (5.0 / TRAJECTORY_STEP_S) as usize;
    for step in 1..=max_steps {
        *flown += 1;
        if cross.is_none() && step as f64 * TRAJECTORY_STEP_S > latest_cross_s + TRAJECTORY_STEP_S {
            return None;
        }
        let b = bounces.get(n_bounce).copied().unwrap_or(Bounce {
            restitution: 0.5,
            tangential_loss: 0.2,
        });
        let (next, bounced) = physics.step(&s, TRAJECTORY_STEP_S, b);
        if bounced {
            n_bounce += 1;
            // A bounce step bisects for the contact: ~40 steps' work.
            *flown += 40;
            if cross.is_none() && n_bounce > most_bounces as usize {
                return None;
            }
        }
        let (un, vn, rp) = camera.project_ball(next.x, next.z, r)?;
        if vn < rp {
            return None; // left through the top of the image: the lab's throws stay in view
        }
        if cross.is_none() && prev_u < interception_u && un >= interception_u {
            let f = (interception_u - prev_u) / (un - prev_u);
            let t = (step as f64 - 1.0 + f) * TRAJECTORY_STEP_S;
            let z = s.z + f * (next.z - s.z);
            let (_, v_at, _) = camera.project_ball(s.x + f * (next.x - s.x), z, r)?;
            let speed = (next.vx * next.vx + next.vz * next.vz).sqrt();
            cross = Some((t, v_at, z, speed, n_bounce as u32));
        }
        s = next;
        path.push((s.x, s.z));
        prev_u = un;
        if un - rp > width {
            let (t, v, z, speed, nb) = cross?;
            return Some(Throw {
                id,
                t_start_us,
                path,
                bounces_before_crossing: nb,
                t_cross_us: t_start_us + (t * 1e6).round() as i64,
                y_cross_px: v,
                x_cross_px: interception_u,
                z_cross_m: z,
                speed_cross_mps: speed,
            });
        }
        if s.vx <= 0.0 {
            return None;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_geometry::camera_model::LensConfig;
    use rand::SeedableRng;

    #[test]
    fn a_distribution_that_accepts_nothing_ends_in_none_within_the_flight_budget() {
        let cam = Camera::new(
            LensConfig::default(),
            &evcatch_geometry::SetupConfig::default(),
        );
        let phys = BallPhysics::default();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        // A ball too slow to cross flies to the duration's end each draw: the step budget,
        // not the million tries, ends the draw. A dead ball (no restitution) rolls with a
        // bounce every step: it is dropped at the third.
        for dist in [
            ThrowDistribution {
                speed_x_mps: [1e-9, 1e-9],
                ..Default::default()
            },
            ThrowDistribution {
                restitution: [0.0, 0.0],
                ..Default::default()
            },
        ] {
            assert!(draw_throw(&mut rng, &dist, &phys, &cam, 290.0, 0, 0, 1_000_000).is_none());
        }
    }

    #[test]
    fn accepted_throws_satisfy_every_range_and_are_reproducible() {
        let dist = ThrowDistribution::default();
        let cam = Camera::new(
            LensConfig::default(),
            &evcatch_geometry::SetupConfig::default(),
        );
        let phys = BallPhysics::default();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let mut first = None;
        for id in 0..40 {
            let t =
                draw_throw(&mut rng, &dist, &phys, &cam, 290.0, id, 0, 10_000).expect("a throw");
            let d = t.time_to_cross_s();
            assert!((0.4..=1.2).contains(&d), "duration {d}");
            assert!((1..=2).contains(&t.bounces_before_crossing));
            assert!((0.03..=0.625).contains(&t.z_cross_m));
            // The crossing row is the projection of the crossing height (level camera).
            assert!(
                (t.y_cross_px - (222.0 - 200.0 * t.z_cross_m)).abs() < 0.05,
                "{} {}",
                t.y_cross_px,
                t.z_cross_m
            );
            first.get_or_insert(t.t_cross_us);
        }
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let t = draw_throw(&mut rng, &dist, &phys, &cam, 290.0, 0, 0, 10_000).expect("a throw");
        assert_eq!(Some(t.t_cross_us), first);
    }

    #[test]
    fn position_interpolates_the_path() {
        let t = Throw {
            id: 0,
            t_start_us: 1000,
            path: vec![(0.0, 1.0), (1.0, 2.0), (2.0, 2.0)],
            bounces_before_crossing: 1,
            t_cross_us: 0,
            y_cross_px: 0.0,
            x_cross_px: 290.0,
            z_cross_m: 0.0,
            speed_cross_mps: 0.0,
        };
        let near = |a: Option<(f64, f64)>, b: (f64, f64)| {
            a.is_some_and(|a| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9)
        };
        assert!(near(t.position(1000 + 50), (0.5, 1.5)));
        assert!(near(t.position(1000 + 200), (2.0, 2.0)));
        assert_eq!(t.position(999), None);
        assert_eq!(t.position(1000 + 201), None);
    }
}
