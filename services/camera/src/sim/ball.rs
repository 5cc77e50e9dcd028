//! Ball flight: gravity, quadratic air drag and bounces on the table, integrated with RK4.
//!
//! World frame: x along the throw (towards the robot), y away from the camera, z up; the
//! table surface is z = 0, so the ball rests on it when its centre is at z = radius.

use serde::Deserialize;

/// Physical constants of the ball and the world.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BallPhysics {
    /// Ball radius, m (the paper's ball: 2.5 cm).
    pub radius_m: f64,
    /// Gravity, m/s².
    pub gravity: f64,
    /// Quadratic drag constant k in a = −k |v| v, 1/m (½ ρ C_d A / m).
    pub drag_per_m: f64,
}

impl Default for BallPhysics {
    fn default() -> Self {
        // A 2.5 cm-radius, 40 g ball: k = ½·1.2·0.47·π·0.025² / 0.04 ≈ 0.0138 1/m.
        BallPhysics {
            radius_m: 0.025,
            gravity: 9.81,
            drag_per_m: 0.0138,
        }
    }
}

/// Position and velocity in the vertical throw plane (y is constant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallState {
    /// Along the throw, m.
    pub x: f64,
    /// Height of the centre above the table, m.
    pub z: f64,
    /// m/s.
    pub vx: f64,
    /// m/s.
    pub vz: f64,
}

/// How a bounce changes the velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounce {
    /// Normal restitution: v_z ← −e·v_z.
    pub restitution: f64,
    /// Tangential loss: v_x ← (1 − loss)·v_x.
    pub tangential_loss: f64,
}

impl BallPhysics {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (k, v, lo, hi) in [
            ("radius_m", self.radius_m, 0.001, 1.0),
            ("gravity", self.gravity, 0.0, 100.0),
            ("drag_per_m", self.drag_per_m, 0.0, 10.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((k, format!("{v} is outside {lo}..={hi}")));
            }
        }
        Ok(())
    }

    fn accel(&self, s: &BallState) -> (f64, f64) {
        let speed = (s.vx * s.vx + s.vz * s.vz).sqrt();
        (
            -self.drag_per_m * speed * s.vx,
            -self.gravity - self.drag_per_m * speed * s.vz,
        )
    }

    /// One RK4 step of free flight (no bounce handling).
    pub fn rk4(&self, s: &BallState, dt: f64) -> BallState {
        let f = |s: &BallState| {
            let (ax, az) = self.accel(s);
            (s.vx, s.vz, ax, az)
        };
        let add = |s: &BallState, k: (f64, f64, f64, f64), h: f64| BallState {
            x: s.x + h * k.0,
            z: s.z + h * k.1,
            vx: s.vx + h * k.2,
            vz: s.vz + h * k.3,
        };
        let k1 = f(s);
        let k2 = f(&add(s, k1, dt / 2.0));
        let k3 = f(&add(s, k2, dt / 2.0));
        let k4 = f(&add(s, k3, dt));
        BallState {
            x: s.x + dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0),
            z: s.z + dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1),
            vx: s.vx + dt / 6.0 * (k1.2 + 2.0 * k2.2 + 2.0 * k3.2 + k4.2),
            vz: s.vz + dt / 6.0 * (k1.3 + 2.0 * k2.3 + 2.0 * k3.3 + k4.3),
        }
    }

    /// Advances by `dt`, bouncing on the table with `bounce` if the centre reaches `radius`.
    /// Returns the new state and whether a bounce happened. The contact time inside the step is
    /// found by bisection so bounces do not depend on the step size.
    pub fn step(&self, s: &BallState, dt: f64, bounce: Bounce) -> (BallState, bool) {
        let next = self.rk4(s, dt);
        if next.z >= self.radius_m || s.vz >= 0.0 && next.vz >= 0.0 {
            return (next, false);
        }
        let (mut lo, mut hi) = (0.0, dt);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if self.rk4(s, mid).z > self.radius_m {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let mut contact = self.rk4(s, lo);
        contact.z = self.radius_m;
        contact.vz = -bounce.restitution * contact.vz.min(0.0);
        contact.vx *= 1.0 - bounce.tangential_loss;
        (self.rk4(&contact, dt - lo), true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_drag_flight_is_the_closed_form_parabola() {
        let p = BallPhysics {
            drag_per_m: 0.0,
            ..Default::default()
        };
        let s0 = BallState {
            x: 0.0,
            z: 1.0,
            vx: 2.0,
            vz: 3.0,
        };
        let mut s = s0;
        let dt = 1e-3;
        for _ in 0..300 {
            s = p.rk4(&s, dt);
        }
        let t = 0.3;
        assert!((s.x - 2.0 * t).abs() < 1e-9);
        assert!((s.z - (1.0 + 3.0 * t - 0.5 * 9.81 * t * t)).abs() < 1e-9);
        assert!((s.vz - (3.0 - 9.81 * t)).abs() < 1e-9);
    }

    #[test]
    fn drag_matches_the_closed_form_horizontal_decay() {
        // With gravity off and vz = 0: dv/dt = −k v² → v(t) = v0 / (1 + k v0 t).
        let p = BallPhysics {
            gravity: 0.0,
            drag_per_m: 0.5,
            ..Default::default()
        };
        let mut s = BallState {
            x: 0.0,
            z: 1.0,
            vx: 4.0,
            vz: 0.0,
        };
        for _ in 0..1000 {
            s = p.rk4(&s, 1e-3);
        }
        let want = 4.0 / (1.0 + 0.5 * 4.0 * 1.0);
        assert!((s.vx - want).abs() < 1e-9, "{} vs {want}", s.vx);
        // x(t) = ln(1 + k v0 t) / k
        assert!((s.x - (1.0f64 + 2.0).ln() / 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_bounce_reflects_and_scales_the_velocity_at_the_contact_height() {
        let p = BallPhysics {
            drag_per_m: 0.0,
            ..Default::default()
        };
        let b = Bounce {
            restitution: 0.8,
            tangential_loss: 0.1,
        };
        // Dropped from rest at 0.5 m: contact speed sqrt(2 g h) with h = 0.5 − r.
        let mut s = BallState {
            x: 0.0,
            z: 0.5,
            vx: 1.0,
            vz: 0.0,
        };
        let mut bounced_at = None;
        for i in 0..1000 {
            let (n, b_) = p.step(&s, 1e-3, b);
            if b_ {
                bounced_at = Some(i);
                // Just after the bounce the ball moves up at ≈ e·sqrt(2 g h).
                let v_contact = (2.0 * 9.81 * (0.5 - p.radius_m)).sqrt();
                assert!((n.vz - 0.8 * v_contact).abs() < 0.02, "{}", n.vz);
                assert!((n.vx - 0.9).abs() < 1e-12);
                s = n;
                break;
            }
            s = n;
        }
        assert!(bounced_at.is_some());
        assert!(s.z >= p.radius_m - 1e-9);
    }
}
