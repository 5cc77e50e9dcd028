//! Pinhole camera with pose and radial distortion, looking at the vertical throw plane.
//!
//! Camera frame: X right, Y down, Z forward. With zero angles the camera looks along world +y
//! (towards the throw plane y = 0) from `distance_m` in front of it, so world x maps to image
//! columns and world z (up) to image rows (down).

use crate::setup::SetupConfig;
use serde::Deserialize;

/// Camera intrinsics and pose (the `[camera.lens]`-style keys of the sim config).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LensConfig {
    /// Sensor columns (≤ 1280).
    pub width: u16,
    /// Sensor rows (≤ 720).
    pub height: u16,
    /// Distance from the camera centre to the throw plane, m (the focal length follows from
    /// it and `[setup] px_per_m`).
    pub distance_m: f64,
    /// World x where the optical axis meets the throw plane, m (the height follows from
    /// `[setup] table_row_px`).
    pub axis_x_m: f64,
    /// Rotation about the optical axis, degrees (a camera that is not level).
    pub roll_deg: f64,
    /// Tilt up/down, degrees.
    pub pitch_deg: f64,
    /// Pan left/right, degrees.
    pub yaw_deg: f64,
    /// Radial distortion coefficient of r².
    pub k1: f64,
    /// Radial distortion coefficient of r⁴.
    pub k2: f64,
}

impl Default for LensConfig {
    fn default() -> Self {
        // 304×240 ATIS 1.3 m from the throw plane; with the default `[setup]` (200 px/m, the
        // table on row 222) column 0 is at x = 0 and the interception column 290 at 1.45 m.
        LensConfig {
            width: 304,
            height: 240,
            distance_m: 1.3,
            axis_x_m: 0.76,
            roll_deg: 0.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
            k1: 0.0,
            k2: 0.0,
        }
    }
}

impl LensConfig {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.width == 0 || self.width > 1280 {
            return Err(("width", format!("{} is outside 1..=1280", self.width)));
        }
        if self.height == 0 || self.height > 720 {
            return Err(("height", format!("{} is outside 1..=720", self.height)));
        }
        for (k, v, lo, hi) in [
            ("distance_m", self.distance_m, 0.05, 100.0),
            ("roll_deg", self.roll_deg, -45.0, 45.0),
            ("pitch_deg", self.pitch_deg, -45.0, 45.0),
            ("yaw_deg", self.yaw_deg, -45.0, 45.0),
            ("k1", self.k1, -1.0, 1.0),
            ("k2", self.k2, -1.0, 1.0),
            ("axis_x_m", self.axis_x_m, -100.0, 100.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((k, format!("{v} is outside {lo}..={hi}")));
            }
        }
        Ok(())
    }
}

/// The camera, ready to project.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    cfg: LensConfig,
    /// Focal length, px: `px_per_m × distance`.
    focal_px: f64,
    /// World → camera rotation, row-major.
    rot: [[f64; 3]; 3],
    /// Camera centre in world coordinates.
    centre: [f64; 3],
}

fn mat_mul(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

impl Camera {
    /// The camera of `cfg` aimed so that, level and undistorted, it renders `setup`'s scale
    /// (`px_per_m` on the throw plane) with the table (z = 0) on `setup`'s table row.
    pub fn new(cfg: LensConfig, setup: &SetupConfig) -> Self {
        let focal_px = setup.px_per_m * cfg.distance_m;
        let axis_z_m = (setup.table_row_px - cfg.height as f64 / 2.0) / setup.px_per_m;
        // Base orientation: camera X = world x, camera Y = −world z, camera Z = world y.
        let base = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
        let (r, p, y) = (
            cfg.roll_deg.to_radians(),
            cfg.pitch_deg.to_radians(),
            cfg.yaw_deg.to_radians(),
        );
        let roll = [
            [r.cos(), -r.sin(), 0.0],
            [r.sin(), r.cos(), 0.0],
            [0.0, 0.0, 1.0],
        ];
        let pitch = [
            [1.0, 0.0, 0.0],
            [0.0, p.cos(), -p.sin()],
            [0.0, p.sin(), p.cos()],
        ];
        let yaw = [
            [y.cos(), 0.0, y.sin()],
            [0.0, 1.0, 0.0],
            [-y.sin(), 0.0, y.cos()],
        ];
        let rot = mat_mul(roll, mat_mul(pitch, mat_mul(yaw, base)));
        Camera {
            cfg,
            focal_px,
            rot,
            centre: [cfg.axis_x_m, -cfg.distance_m, axis_z_m],
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LensConfig {
        &self.cfg
    }

    /// Focal length, px.
    pub fn focal_px(&self) -> f64 {
        self.focal_px
    }

    /// Projects a world point; returns `(u, v, depth)` with u, v in pixels (pixel centres at
    /// integer + 0.5) or None behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        let d = [
            p[0] - self.centre[0],
            p[1] - self.centre[1],
            p[2] - self.centre[2],
        ];
        let c: Vec<f64> = self
            .rot
            .iter()
            .map(|row| row[0] * d[0] + row[1] * d[1] + row[2] * d[2])
            .collect();
        if c[2] <= 1e-6 {
            return None;
        }
        let (xn, yn) = (c[0] / c[2], c[1] / c[2]);
        let r2 = xn * xn + yn * yn;
        let k = 1.0 + self.cfg.k1 * r2 + self.cfg.k2 * r2 * r2;
        let u = self.focal_px * xn * k + self.cfg.width as f64 / 2.0;
        let v = self.focal_px * yn * k + self.cfg.height as f64 / 2.0;
        Some((u, v, c[2]))
    }

    /// Projects the ball centre at world (x, 0, z): `(u, v, radius_px)`.
    pub fn project_ball(&self, x: f64, z: f64, radius_m: f64) -> Option<(f64, f64, f64)> {
        let (u, v, depth) = self.project([x, 0.0, z])?;
        Some((u, v, self.focal_px * radius_m / depth))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_geometry_matches_the_lab() {
        let cam = Camera::new(LensConfig::default(), &SetupConfig::default());
        // 200 px per metre, table on row 222, interception column 290 at x = 1.45 m.
        let (u, v, _) = cam.project([1.45, 0.0, 0.0]).expect("in front");
        assert!(
            (u - 290.0).abs() < 1e-9 && (v - 222.0).abs() < 1e-9,
            "{u} {v}"
        );
        let (u2, v2, _) = cam.project([1.55, 0.0, 0.5]).expect("in front");
        assert!((u2 - u - 20.0).abs() < 1e-9 && (v - v2 - 100.0).abs() < 1e-9);
        let (_, _, r) = cam.project_ball(1.0, 0.2, 0.025).expect("in front");
        assert!((r - 5.0).abs() < 1e-9);
    }

    #[test]
    fn the_camera_renders_the_setups_table_row_and_scale() {
        let lab_b = SetupConfig {
            interception_x_px: 14.0,
            direction: crate::setup::Direction::RightToLeft,
            table_row_px: 150.0,
            px_per_m: 185.0,
            ..Default::default()
        };
        let cam = Camera::new(LensConfig::default(), &lab_b);
        let (_, v0, _) = cam.project([1.0, 0.0, 0.0]).expect("in front");
        let (_, v1, _) = cam.project([1.0, 0.0, 0.2]).expect("in front");
        assert!((v0 - 150.0).abs() < 1e-9, "table row {v0}");
        assert!((v0 - v1 - 37.0).abs() < 1e-9, "185 px/m: {}", v0 - v1);
    }

    #[test]
    fn roll_rotates_about_the_image_centre_and_distortion_is_radial() {
        let cfg = LensConfig {
            roll_deg: 90.0,
            ..Default::default()
        };
        let cam = Camera::new(cfg, &SetupConfig::default());
        // A point 0.1 m right of the axis lands 20 px below (or above) the centre.
        let (u, v, _) = cam.project([0.86, 0.0, 0.51]).expect("in front");
        assert!(
            (u - 152.0).abs() < 1e-6 && ((v - 120.0).abs() - 20.0).abs() < 1e-6,
            "{u} {v}"
        );
        let d = Camera::new(
            LensConfig {
                k1: 0.1,
                ..Default::default()
            },
            &SetupConfig::default(),
        );
        let (u, v, _) = d.project([0.76, 0.0, 0.51]).expect("in front");
        assert!(
            (u - 152.0).abs() < 1e-9 && (v - 120.0).abs() < 1e-9,
            "centre is fixed"
        );
        let (u, _, _) = d.project([1.26, 0.0, 0.51]).expect("in front");
        let xn: f64 = 0.5 / 1.3;
        assert!((u - (152.0 + 260.0 * xn * (1.0 + 0.1 * xn * xn))).abs() < 1e-9);
    }
}
