//! The frame baseline: colour segmentation of the ball and the centroid of its pixels.
//!
//! It sees only the image: a ball smeared by a long exposure loses its colour against the
//! background and is no longer segmented — the failure the paper reports at 30 Hz — and the
//! tracker reports nothing rather than guessing.

use evcatch_geometry::InterceptionLine;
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
        FrameTrackerConfig {
            min_red_margin: 90,
            min_area_px: 12,
        }
    }
}

impl FrameTrackerConfig {
    /// Returns `(key, problem)` for the first invalid value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.min_area_px == 0 || self.min_area_px > 100_000 {
            return Err((
                "min_area_px",
                format!("{} is outside 1..=100000", self.min_area_px),
            ));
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
pub fn segment(
    cfg: &FrameTrackerConfig,
    width: usize,
    height: usize,
    channels: usize,
    data: &[u8],
) -> Option<Blob> {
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
    (n >= cfg.min_area_px).then(|| Blob {
        x: sx / n as f64,
        y: sy / n as f64,
        area: n,
    })
}

/// Turns the blobs of successive frames into trajectories, as the event tracker does: a blob
/// left of the interception column starts a trajectory, every frame with a blob adds a sample,
/// the first sample at or past the column ends it, and `reset_us` without a blob forgets it.
#[derive(Debug, Clone)]
pub struct FrameTrajectories {
    line: InterceptionLine,
    reset_us: i64,
    trajectory: u32,
    last_t_us: i64,
    tracking: bool,
}

impl FrameTrajectories {
    /// Trajectories ending at the interception `line`, dropped after `reset_us` unseen.
    pub fn new(line: InterceptionLine, reset_us: i64) -> Self {
        FrameTrajectories {
            line,
            reset_us,
            trajectory: 0,
            last_t_us: 0,
            tracking: false,
        }
    }

    /// Takes the segmentation of the frame at `t_us`; returns its track sample, if any.
    pub fn push(&mut self, blob: Option<Blob>, t_us: i64) -> Option<crate::sampling::TrackPoint> {
        match blob {
            // A ball already past the column is leaving: no new trajectory.
            Some(b) if !self.tracking && self.line.crossed(b.x) => None,
            Some(b) => {
                let first = !self.tracking;
                if first {
                    self.trajectory += 1;
                }
                self.tracking = true;
                let end = self.line.crossed(b.x);
                let p = crate::sampling::TrackPoint {
                    trajectory: self.trajectory,
                    t_us,
                    dt_us: if first { 0 } else { t_us - self.last_t_us },
                    x: b.x,
                    y: b.y,
                    first,
                    end,
                };
                self.last_t_us = t_us;
                if end {
                    self.tracking = false;
                }
                Some(p)
            }
            None => {
                self.tracking = self.tracking && t_us - self.last_t_us < self.reset_us;
                None
            }
        }
    }
}

/// The frame front end: colour segmentation of each frame, then trajectories. The tracker
/// service runs it on a frame stream and the offline chain on simulated frames: one code path.
#[derive(Debug, Clone)]
pub struct FrameFrontEnd {
    cfg: FrameTrackerConfig,
    trajectories: FrameTrajectories,
}

impl FrameFrontEnd {
    /// Segments with `cfg`; trajectories end at `line` and are dropped after `reset_us` unseen.
    pub fn new(cfg: FrameTrackerConfig, line: InterceptionLine, reset_us: i64) -> Self {
        FrameFrontEnd {
            cfg,
            trajectories: FrameTrajectories::new(line, reset_us),
        }
    }

    /// Takes one `width` × `height` frame of `channels` interleaved bytes per pixel, stamped
    /// mid-exposure at `t_us` (what its centroid describes); returns the track point it makes.
    pub fn push_frame(
        &mut self,
        width: usize,
        height: usize,
        channels: usize,
        data: &[u8],
        t_us: i64,
    ) -> Option<crate::sampling::TrackPoint> {
        let blob = segment(&self.cfg, width, height, channels, data);
        self.trajectories.push(blob, t_us)
    }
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
        let ball: Vec<(usize, usize)> = (10..14)
            .flat_map(|y| (20..24).map(move |x| (x, y)))
            .collect();
        let cfg = FrameTrackerConfig::default();
        let b = segment(&cfg, 40, 30, 3, &frame(40, 30, &ball, [255, 115, 25])).expect("found");
        assert_eq!((b.x, b.y, b.area), (22.0, 12.0, 16));
        // Half-covered by blur: colour mixed 50/50 with the grey background.
        assert!(segment(&cfg, 40, 30, 3, &frame(40, 30, &ball, [172, 102, 57])).is_none());
        assert!(
            segment(&cfg, 40, 30, 1, &[0; 1200]).is_none(),
            "grey frames have no colour"
        );
        assert!(segment(&cfg, 40, 30, 3, &[0; 10]).is_none(), "short buffer");
    }

    #[test]
    fn frame_blobs_become_trajectories_that_end_at_the_column() {
        let mut t = FrameTrajectories::new(
            InterceptionLine {
                column_px: 290.0,
                direction: evcatch_geometry::Direction::LeftToRight,
            },
            100_000,
        );
        let b = |x: f64| {
            Some(Blob {
                x,
                y: 100.0,
                area: 50,
            })
        };
        assert!(
            t.push(b(295.0), 0).is_none(),
            "a ball past the column starts nothing"
        );
        let p1 = t.push(b(100.0), 16_000).expect("first");
        assert!(p1.first && !p1.end && p1.trajectory == 1 && p1.dt_us == 0);
        let p2 = t.push(b(200.0), 32_000).expect("second");
        assert_eq!((p2.dt_us, p2.first), (16_000, false));
        let p3 = t.push(b(291.0), 48_000).expect("end");
        assert!(p3.end);
        let p4 = t.push(b(50.0), 64_000).expect("next throw");
        assert_eq!(p4.trajectory, 2);
        assert!(t.push(None, 200_000).is_none());
        let p5 = t.push(b(60.0), 216_000).expect("after a gap");
        assert!(
            p5.first && p5.trajectory == 3,
            "more than reset_us unseen: a new trajectory"
        );
    }
}
