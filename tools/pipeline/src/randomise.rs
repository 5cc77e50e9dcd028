//! Domain randomisation: labs nobody recorded yet, drawn from a seed. A drawn lab has its own
//! direction of travel, interception column, table row, scale, camera roll and lens, and its
//! own bounce statistics (the table's restitution and friction), so that training and tests
//! cover setups beyond the two labs we have recordings of.

use evcatch_camera::CameraConfig;
use evcatch_geometry::{Direction, SetupConfig};
use rand::{Rng, SeedableRng};

/// The ranges a lab is drawn from (uniform in each `[lo, hi]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabRanges {
    /// Image scale on the throw plane, px/m.
    pub px_per_m: [f64; 2],
    /// Table row as a fraction of the sensor's height.
    pub table_row_frac: [f64; 2],
    /// Distance of the interception column from the sensor edge the ball travels to, as a
    /// fraction of the width (the rest of the image is where the ball is seen coming).
    pub column_margin_frac: [f64; 2],
    /// Camera roll, degrees.
    pub roll_deg: [f64; 2],
    /// Radial distortion k1.
    pub k1: [f64; 2],
    /// Shift of both ends of the restitution range.
    pub restitution_shift: [f64; 2],
    /// Shift of both ends of the tangential-loss range.
    pub tangential_loss_shift: [f64; 2],
}

impl Default for LabRanges {
    fn default() -> Self {
        // Around the two labs we know (200 and 185 px/m, table rows 222 and 150 of 240,
        // columns 14 px and 290 px of 304 from the far edge), with room on each side.
        LabRanges {
            px_per_m: [160.0, 230.0],
            table_row_frac: [0.55, 0.95],
            column_margin_frac: [0.02, 0.10],
            roll_deg: [-2.0, 2.0],
            k1: [-0.05, 0.05],
            restitution_shift: [-0.08, 0.05],
            tangential_loss_shift: [-0.03, 0.05],
        }
    }
}

/// A drawn lab: its geometry and the camera that renders it.
#[derive(Debug, Clone)]
pub struct RandomLab {
    /// Where the ball travels and how the image is scaled.
    pub setup: SetupConfig,
    /// `base`'s camera with the lab's lens and bounce statistics.
    pub camera: CameraConfig,
}

fn draw(rng: &mut impl Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

/// The lab of `seed`, drawn from `ranges` around the base camera and setup (whose ball radius
/// and sensor it keeps). The same seed gives the same lab.
pub fn draw_lab(
    camera: &CameraConfig,
    setup: &SetupConfig,
    ranges: &LabRanges,
    seed: u64,
) -> RandomLab {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x6c61_625f_7261_6e64);
    let mut cam = camera.clone();
    let (w, h) = (
        f64::from(cam.sim.lens.width),
        f64::from(cam.sim.lens.height),
    );
    let direction = if rng.random_bool(0.5) {
        Direction::LeftToRight
    } else {
        Direction::RightToLeft
    };
    let margin = (draw(&mut rng, ranges.column_margin_frac) * w).round();
    let interception_x_px = match direction {
        Direction::LeftToRight => w - 1.0 - margin,
        Direction::RightToLeft => margin,
    };
    let lab = SetupConfig {
        interception_x_px,
        direction,
        table_row_px: (draw(&mut rng, ranges.table_row_frac) * h).round(),
        px_per_m: draw(&mut rng, ranges.px_per_m),
        ball_radius_m: setup.ball_radius_m,
    };
    cam.sim.lens.roll_deg = draw(&mut rng, ranges.roll_deg);
    cam.sim.lens.k1 = draw(&mut rng, ranges.k1);
    let d = &mut cam.sim.distribution;
    let e = draw(&mut rng, ranges.restitution_shift);
    d.restitution = d.restitution.map(|v| (v + e).clamp(0.3, 0.98));
    let t = draw(&mut rng, ranges.tangential_loss_shift);
    d.tangential_loss = d.tangential_loss.map(|v| (v + t).clamp(0.0, 0.6));
    RandomLab {
        setup: lab,
        camera: cam,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawn_labs_are_valid_varied_and_reproducible() {
        let (cam, setup) = (CameraConfig::default(), SetupConfig::default());
        let r = LabRanges::default();
        let labs: Vec<RandomLab> = (0..200).map(|s| draw_lab(&cam, &setup, &r, s)).collect();
        let sensor = Some((cam.sim.lens.width, cam.sim.lens.height));
        for l in &labs {
            l.setup.check(sensor).expect("a valid setup");
            l.camera.sim.lens.validate().expect("a valid lens");
            l.camera
                .sim
                .distribution
                .validate()
                .expect("a valid distribution");
        }
        let rtl = labs
            .iter()
            .filter(|l| l.setup.direction == Direction::RightToLeft)
            .count();
        assert!((60..=140).contains(&rtl), "{rtl} of 200 right to left");
        let rows: Vec<f64> = labs.iter().map(|l| l.setup.table_row_px).collect();
        let spread = rows.iter().cloned().fold(f64::MIN, f64::max)
            - rows.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 60.0, "table rows spread {spread} px");
        assert_eq!(
            draw_lab(&cam, &setup, &r, 7).setup,
            draw_lab(&cam, &setup, &r, 7).setup
        );
    }
}
