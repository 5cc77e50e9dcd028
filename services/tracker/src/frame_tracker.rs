//! The frame baseline: colour segmentation of the ball and the centroid of its pixels.
//!
//! It sees only the image: a ball smeared by a long exposure loses its colour against the
//! background and is no longer segmented — the failure the paper reports at 30 Hz — and the
//! tracker reports nothing rather than guessing.

use serde::Deserialize;

/// `[tracker.frames]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameTrackerConfig {
    /// A pixel is ball when red exceeds both green and blue by this many levels.
    pub min_red_margin: u8,
    /// Fewest ball pixels for a detection.
    pub min_area_px: usize,
}

impl Default for FrameTrackerConfig {
    fn default() -> Self {
        FrameTrackerConfig { min_red_margin: 90, min_area_px: 12 }
    }
}

impl FrameTrackerConfig {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.min_area_px == 0 || self.min_area_px > 100_000 {
            return Err(("min_area_px", format!("{} is outside 1..=100000", self.min_area_px)));
        }
        Ok(())
    }
}

/// A segmented ball: centroid and area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Column of the centroid (pixel centres at +0.5).
    pub x: f64,
    /// Row of the centroid.
    pub y: f64,
    /// Ball pixels.
    pub area: usize,
}

/// Segments one RGB frame (`channels` = 3, row-major); grey frames carry no colour and give
/// None.
pub fn segment(cfg: &FrameTrackerConfig, width: usize, height: usize, channels: usize, data: &[u8]) -> Option<Blob> {
    if channels != 3 || data.len() < width * height * 3 {
        return None;
    }
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    let m = cfg.min_red_margin as i32;
    for (i, px) in data[..width * height * 3].chunks_exact(3).enumerate() {
        let (r, g, b) = (px[0] as i32, px[1] as i32, px[2] as i32);
        if r - g > m && r - b > m {
            sx += (i % width) as f64 + 0.5;
            sy += (i / width) as f64 + 0.5;
            n += 1;
        }
    }
    (n >= cfg.min_area_px).then(|| Blob { x: sx / n as f64, y: sy / n as f64, area: n })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: usize, h: usize, ball: &[(usize, usize)], rgb: [u8; 3]) -> Vec<u8> {
        let mut d = vec![90u8; w * h * 3];
        for &(x, y) in ball {
            d[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&rgb);
        }
        d
    }

    #[test]
    fn a_saturated_ball_is_found_at_its_centroid_and_a_faded_one_is_not() {
        let ball: Vec<(usize, usize)> = (10..14).flat_map(|y| (20..24).map(move |x| (x, y))).collect();
        let cfg = FrameTrackerConfig::default();
        let b = segment(&cfg, 40, 30, 3, &frame(40, 30, &ball, [255, 115, 25])).expect("found");
        assert_eq!((b.x, b.y, b.area), (22.0, 12.0, 16));
        // Half-covered by blur: colour mixed 50/50 with the grey background.
        assert!(segment(&cfg, 40, 30, 3, &frame(40, 30, &ball, [172, 102, 57])).is_none());
        assert!(segment(&cfg, 40, 30, 1, &[0; 1200]).is_none(), "grey frames have no colour");
        assert!(segment(&cfg, 40, 30, 3, &[0; 10]).is_none(), "short buffer");
    }
}
