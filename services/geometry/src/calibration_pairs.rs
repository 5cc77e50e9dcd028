//! Calibration pairs of the simulated camera: the image row of a marker held at known heights
//! on the robot's interception line, as the lab records them (`pixel_y,robot_z_m`).

use crate::camera_model::Camera;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// One acquisition: the marker's image row and its height above the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationPair {
    /// Image row of the marker centre, px.
    pub pixel_y: f64,
    /// Marker (gripper) height above the table, m.
    pub robot_z_m: f64,
}

/// The world x on the throw plane whose projection at height `z` lands on `column_px` (the
/// line the robot moves on is where the ball crosses the interception column).
fn line_x(camera: &Camera, column_px: f64, z: f64) -> Option<f64> {
    let u = |x: f64| camera.project([x, 0.0, z]).map(|p| p.0 - column_px);
    let (mut lo, mut hi) = (-5.0, 5.0);
    let (ulo, uhi) = (u(lo)?, u(hi)?);
    if ulo.signum() == uhi.signum() {
        return None;
    }
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if u(mid)?.signum() == ulo.signum() {
            lo = mid
        } else {
            hi = mid
        }
    }
    Some(0.5 * (lo + hi))
}

/// `per_height` acquisitions at each of `heights` (m), with Gaussian row noise of `noise_px`
/// standard deviation, seeded. Heights the camera cannot see are skipped.
pub fn calibration_pairs(
    camera: &Camera,
    column_px: f64,
    heights: &[f64],
    per_height: usize,
    noise_px: f64,
    seed: u64,
) -> Vec<CalibrationPair> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_px.max(0.0)).ok();
    let mut out = Vec::with_capacity(heights.len() * per_height);
    for &z in heights {
        let Some(x) = line_x(camera, column_px, z) else {
            continue;
        };
        let Some((_, v, _)) = camera.project([x, 0.0, z]) else {
            continue;
        };
        for _ in 0..per_height {
            let n = noise.map_or(0.0, |d| d.sample(&mut rng));
            out.push(CalibrationPair {
                pixel_y: v + n,
                robot_z_m: z,
            });
        }
    }
    out
}

/// The lab's protocol: 8 heights from 2.5 cm to 62.5 cm, 10 acquisitions each.
pub fn lab_heights() -> Vec<f64> {
    (0..8).map(|i| 0.025 + i as f64 * 0.6 / 7.0).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera_model::LensConfig;

    #[test]
    fn the_default_camera_maps_200_px_per_metre_above_row_222() {
        let cam = Camera::new(LensConfig::default(), &crate::SetupConfig::default());
        let pairs = calibration_pairs(&cam, 290.0, &[0.0, 0.5], 1, 0.0, 1);
        assert_eq!(pairs.len(), 2);
        // Independent reference: the camera's documented geometry (table on row 222, 200 px/m),
        // up to its small lens distortion.
        assert!((pairs[0].pixel_y - 222.0).abs() < 2.0, "{pairs:?}");
        assert!((pairs[1].pixel_y - 122.0).abs() < 3.0, "{pairs:?}");
        let noisy = calibration_pairs(&cam, 290.0, &lab_heights(), 10, 0.5, 7);
        assert_eq!(noisy.len(), 80);
        assert_eq!(
            noisy,
            calibration_pairs(&cam, 290.0, &lab_heights(), 10, 0.5, 7),
            "seeded"
        );
    }
}
