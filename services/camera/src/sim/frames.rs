//! The frame camera of the paper's RGB baseline: each frame integrates the scene over its
//! exposure, so a fast ball smears into a faint streak (which is why 30 Hz segmentation fails).

use super::esim::Disc;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;

/// Frame camera parameters.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameConfig {
    /// Publish frames (the frame-camera baseline); off by default.
    pub enabled: bool,
    /// Frames per second (the paper compares 60 and 30).
    pub rate_hz: f64,
    /// Exposure as a fraction of the frame period (1.0 = shutter open all the time).
    pub exposure_fraction: f64,
    /// RGB (3 channels) or grey (1).
    pub rgb: bool,
    /// Pixel noise, standard deviation in 8-bit levels.
    pub noise_sigma: f64,
    /// Ball colour, RGB 0–1.
    pub ball_rgb: [f64; 3],
    /// Background colour, RGB 0–1.
    pub background_rgb: [f64; 3],
}

impl Default for FrameConfig {
    fn default() -> Self {
        FrameConfig {
            enabled: false,
            rate_hz: 60.0,
            exposure_fraction: 0.9,
            rgb: true,
            noise_sigma: 2.0,
            ball_rgb: [1.0, 0.45, 0.1],
            background_rgb: [0.35, 0.35, 0.38],
        }
    }
}

impl FrameConfig {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.rate_hz.is_finite() && (1.0..=1000.0).contains(&self.rate_hz)) {
            return Err(("rate_hz", format!("{} is outside 1..=1000", self.rate_hz)));
        }
        if !(self.exposure_fraction.is_finite()
            && self.exposure_fraction > 0.0
            && self.exposure_fraction <= 1.0)
        {
            return Err((
                "exposure_fraction",
                format!("{} is outside (0, 1]", self.exposure_fraction),
            ));
        }
        if !(self.noise_sigma.is_finite() && (0.0..=64.0).contains(&self.noise_sigma)) {
            return Err((
                "noise_sigma",
                format!("{} is outside 0..=64", self.noise_sigma),
            ));
        }
        for c in self.ball_rgb.iter().chain(&self.background_rgb) {
            if !(0.0..=1.0).contains(c) {
                return Err(("ball_rgb", format!("colour component {c} is outside 0..=1")));
            }
        }
        Ok(())
    }

    /// Channels per pixel.
    pub fn channels(&self) -> u8 {
        if self.rgb { 3 } else { 1 }
    }

    /// Frame period, µs.
    pub fn period_us(&self) -> i64 {
        (1e6 / self.rate_hz).round() as i64
    }
}

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameImage {
    /// Exposure start, µs.
    pub exposure_start_us: i64,
    /// Exposure end, µs.
    pub exposure_end_us: i64,
    /// Columns.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// 1 or 3.
    pub channels: u8,
    /// Row-major pixels.
    pub data: Vec<u8>,
}

/// Renders a frame over `[t0_us, t1_us)`; `ball_at(t)` gives the ball's image at time t.
pub fn render(
    cfg: &FrameConfig,
    width: u16,
    height: u16,
    t0_us: i64,
    t1_us: i64,
    ball_at: impl Fn(i64) -> Option<Disc>,
    rng: &mut impl Rng,
) -> FrameImage {
    let (w, h, ch) = (width as usize, height as usize, cfg.channels() as usize);
    let colour = |rgb: [f64; 3]| -> [f64; 3] {
        if cfg.rgb {
            rgb.map(|c| c * 255.0)
        } else {
            [(0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]) * 255.0; 3]
        }
    };
    let (bg, ball) = (colour(cfg.background_rgb), colour(cfg.ball_rgb));
    // Sub-samples: enough that the ball moves ≤ 0.5 px between two of them.
    let probe = [t0_us, (t0_us + t1_us) / 2, t1_us];
    let discs: Vec<Disc> = probe.iter().filter_map(|&t| ball_at(t)).collect();
    let travel = discs
        .windows(2)
        .map(|p| (p[1].u - p[0].u).hypot(p[1].v - p[0].v))
        .sum::<f64>();
    let k = ((travel / 0.5).ceil() as usize).clamp(1, 256);
    let mut cover = vec![0f32; w * h];
    for s in 0..k {
        let t = t0_us + ((s as f64 + 0.5) / k as f64 * (t1_us - t0_us) as f64) as i64;
        let Some(d) = ball_at(t) else { continue };
        let (x0, x1) = (
            (d.u - d.r - 1.0).floor().max(0.0) as usize,
            ((d.u + d.r + 2.0).ceil().max(0.0) as usize).min(w),
        );
        let (y0, y1) = (
            (d.v - d.r - 1.0).floor().max(0.0) as usize,
            ((d.v + d.r + 2.0).ceil().max(0.0) as usize).min(h),
        );
        for y in y0..y1 {
            for x in x0..x1 {
                let dx = x as f64 + 0.5 - d.u;
                let dy = y as f64 + 0.5 - d.v;
                cover[y * w + x] += ((d.r + 0.5 - dx.hypot(dy)).clamp(0.0, 1.0) / k as f64) as f32;
            }
        }
    }
    let noise = Normal::new(0.0, cfg.noise_sigma.max(1e-9)).ok();
    let mut data = vec![0u8; w * h * ch];
    for (i, c) in cover.iter().enumerate() {
        let c = *c as f64;
        for j in 0..ch {
            let n = if cfg.noise_sigma > 0.0 {
                noise.map_or(0.0, |d| d.sample(rng))
            } else {
                0.0
            };
            data[i * ch + j] = (bg[j] + (ball[j] - bg[j]) * c + n)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    FrameImage {
        exposure_start_us: t0_us,
        exposure_end_us: t1_us,
        width,
        height,
        channels: ch as u8,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_still_ball_is_sharp_and_a_moving_one_is_smeared_with_the_same_total_colour() {
        let cfg = FrameConfig {
            noise_sigma: 0.0,
            rgb: false,
            ..Default::default()
        };
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0);
        let still = render(
            &cfg,
            100,
            40,
            0,
            10_000,
            |_| {
                Some(Disc {
                    u: 50.0,
                    v: 20.0,
                    r: 5.0,
                })
            },
            &mut rng,
        );
        let moving = render(
            &cfg,
            100,
            40,
            0,
            10_000,
            |t| {
                Some(Disc {
                    u: 20.0 + t as f64 * 0.006,
                    v: 20.0,
                    r: 5.0,
                })
            },
            &mut rng,
        );
        let bg = ((0.299 * 0.35 + 0.587 * 0.35 + 0.114 * 0.38) * 255.0f64).round() as u8;
        let excess = |f: &FrameImage| f.data.iter().map(|&p| p as f64 - bg as f64).sum::<f64>();
        let peak = |f: &FrameImage| *f.data.iter().max().unwrap_or(&0);
        // Integrated brightness is conserved by the blur (within rounding), the peak is not.
        assert!(
            (excess(&still) - excess(&moving)).abs() / excess(&still) < 0.05,
            "{} {}",
            excess(&still),
            excess(&moving)
        );
        assert!(peak(&moving) < peak(&still));
        // Centre pixel of the still ball has the ball's grey level.
        let ball = ((0.299 * 1.0 + 0.587 * 0.45 + 0.114 * 0.1) * 255.0f64).round() as u8;
        assert_eq!(still.data[20 * 100 + 50], ball);
    }
}
