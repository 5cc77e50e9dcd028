//! Training data: simulated throws run through the real tracker, one sequence per trajectory
//! and sampling, labelled with where and when the tracker's own full-rate track crosses the
//! interception column.
//!
//! The label comes from the full-rate track, interpolated between the two centre updates
//! around the column — not from the last sample of the subsampled track, which at 10 Hz can
//! be up to 100 ms (and tens of pixels) before the crossing. The same labelling serves
//! fine-tuning on recordings, where no ground truth exists.

use evcatch_camera::CameraConfig;
use evcatch_camera::source::{Chunk, EventSource, SimSource};
use evcatch_geometry::{InterceptionLine, SetupConfig};
use evcatch_predictor::endpoint::TrackInput;
use evcatch_predictor::frame_map::FrameMap;
use evcatch_predictor::labelled::Labelled;
use evcatch_tracker::TrackerConfig;
use evcatch_tracker::TrackerCore;
use evcatch_tracker::sampling::TrackPoint;
use ipc_schema::{Event, Sampling};
use std::collections::BTreeMap;

/// Where the full-rate track `full` (one trajectory, time-ordered) crosses the interception
/// `line`, interpolated linearly between the two updates around it.
pub fn crossing(full: &[TrackPoint], line: &InterceptionLine) -> Option<(f64, i64)> {
    full.windows(2)
        .find_map(|w| Some((w, line.crossing_fraction(w[0].x, w[1].x)?)))
        .map(|(w, f)| {
            (
                w[0].y + f * (w[1].y - w[0].y),
                w[0].t_us + (f * (w[1].t_us - w[0].t_us) as f64).round() as i64,
            )
        })
}

/// Runs the tracker once over `events`, producing the full-rate track and every requested
/// sampling from the same centre updates (the tracker core's fan-out).
pub struct MultiTracker {
    core: TrackerCore,
    line: InterceptionLine,
    /// Full-rate points.
    pub full_points: Vec<TrackPoint>,
    /// Points per requested sampling (same order as requested).
    pub points: Vec<Vec<TrackPoint>>,
    samplings: Vec<Sampling>,
}

impl MultiTracker {
    /// A tracker for a `width` × `height` sensor producing `samplings`, labelling at `line`.
    pub fn new(
        cfg: &TrackerConfig,
        line: InterceptionLine,
        width: u16,
        height: u16,
        samplings: &[Sampling],
    ) -> Self {
        let all: Vec<Sampling> = std::iter::once(Sampling::Full)
            .chain(samplings.iter().copied())
            .collect();
        MultiTracker {
            core: TrackerCore::with_samplings(cfg, line, width, height, &all),
            line,
            full_points: vec![],
            points: vec![vec![]; samplings.len()],
            samplings: samplings.to_vec(),
        }
    }

    /// Feeds time-ordered events.
    pub fn push(&mut self, events: &[Event]) {
        let (full, points) = (&mut self.full_points, &mut self.points);
        self.core.push_events_fanned(events, &mut |k, p| match k {
            0 => full.push(p),
            k => points[k - 1].push(p),
        });
    }

    /// Labels every trajectory that crossed the column: one `Vec<Labelled>` per sampling.
    pub fn label(&self) -> Vec<Vec<Labelled>> {
        let mut full: BTreeMap<u32, Vec<TrackPoint>> = BTreeMap::new();
        for p in &self.full_points {
            full.entry(p.trajectory).or_default().push(*p);
        }
        let labels: BTreeMap<u32, (f64, i64)> = full
            .iter()
            .filter_map(|(t, pts)| Some((*t, crossing(pts, &self.line)?)))
            .collect();
        self.points
            .iter()
            .zip(&self.samplings)
            .map(|(pts, &sampling)| {
                let mut by: BTreeMap<u32, Vec<TrackInput>> = BTreeMap::new();
                for p in pts {
                    if let Some(&(_, t_f)) = labels.get(&p.trajectory)
                        && p.t_us < t_f
                    {
                        let v = by.entry(p.trajectory).or_default();
                        let dt = v.last().map_or(0, |l: &TrackInput| p.t_us - l.t_us);
                        v.push(TrackInput {
                            trajectory: p.trajectory,
                            t_us: p.t_us,
                            dt_us: dt,
                            x_px: p.x,
                            y_px: p.y,
                            sampling,
                        });
                    }
                }
                by.into_iter()
                    .filter(|(_, v)| v.len() >= 3)
                    .map(|(t, samples)| {
                        let (y_f_px, t_f_us) = labels[&t];
                        Labelled {
                            trajectory: t,
                            samples,
                            y_f_px,
                            t_f_us,
                        }
                    })
                    .collect()
            })
            .collect()
    }
}

/// Throws per work unit of a split. A unit's seed depends only on the dataset seed, the split
/// and the unit's index, so the files do not depend on the number of threads, and the
/// evaluation can regenerate exactly the test split.
pub const UNIT_THROWS: u32 = 25;

/// The work units of split `split` (0 train, 1 validation, 2 test) of a `throws`-throw split
/// of the dataset made with `seed`: (unit seed, throws in the unit).
pub fn split_units(seed: u64, split: u64, throws: u32) -> Vec<(u64, u32)> {
    (0..throws.div_ceil(UNIT_THROWS))
        .map(|k| {
            (
                seed.wrapping_mul(1_000_003)
                    .wrapping_add(split * 100_003 + k as u64),
                UNIT_THROWS.min(throws - k * UNIT_THROWS),
            )
        })
        .collect()
}

/// The fast split's throws: horizontal speeds up to 4.6 m/s (the seed's lab throws reach
/// 3.4), crossing after as little as 0.25 s, and a noisier sensor (three times the
/// background activity, twice the contrast-threshold spread, twice the hot pixels).
pub fn fast_throws(camera: &mut CameraConfig) {
    let d = &mut camera.sim.distribution;
    d.speed_x_mps[1] = 4.6;
    d.duration_s[0] = 0.25;
    let e = &mut camera.sim.sensor;
    e.background_rate_hz *= 3.0;
    e.contrast_sigma *= 2.0;
    e.hot_pixels *= 2;
}

/// The camera of one work unit: `camera` with the unit's seed and throw count, and short
/// pauses between throws — still longer than the tracker's reset, so each throw is a fresh
/// detection and no time is spent simulating empty seconds.
pub fn unit_camera(camera: &CameraConfig, seed: u64, throws: u32) -> CameraConfig {
    let mut cam = camera.clone();
    cam.sim.seed = seed;
    cam.sim.throws = throws;
    cam.frames.enabled = false;
    cam.sim.distribution.gap_s = [1.2, 1.5];
    cam
}

/// Simulates `throws` throws with `seed` and labels them for every sampling.
pub fn simulate(
    camera: &CameraConfig,
    setup: &SetupConfig,
    tracker: &TrackerConfig,
    samplings: &[Sampling],
    seed: u64,
    throws: u32,
    mut progress: impl FnMut(u32),
) -> Result<Vec<Vec<Labelled>>, String> {
    let cam = unit_camera(camera, seed, throws);
    let mut src = SimSource::new(&cam, setup).map_err(|e| e.to_string())?;
    let s = src.sensor();
    let mut mt = MultiTracker::new(tracker, setup.line(), s.width, s.height, samplings);
    let (mut chunk, mut t, mut done) = (Chunk::default(), 0i64, 0u32);
    loop {
        chunk.clear();
        t += 100_000;
        let more = src.fill(t, &mut chunk).map_err(|e| e.to_string())?;
        mt.push(&chunk.events);
        let now = src.records().len() as u32;
        if now > done {
            progress(now - done);
            done = now;
        }
        if !more {
            break;
        }
    }
    Ok(mt.label())
}

/// A labelled trajectory of a lab in a model's frame.
pub fn map_labelled(map: &FrameMap, mut l: Labelled) -> Labelled {
    for s in &mut l.samples {
        s.x_px = map.x(s.x_px);
        s.y_px = map.y(s.y_px);
    }
    l.y_f_px = map.y(l.y_f_px);
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use evcatch_predictor::labelled::{read_csv, write_csv};

    fn tp(t_us: i64, x: f64, y: f64) -> TrackPoint {
        TrackPoint {
            trajectory: 1,
            t_us,
            dt_us: 0,
            x,
            y,
            first: false,
            end: false,
        }
    }

    #[test]
    fn the_label_is_the_interpolated_full_rate_crossing() {
        let full = [
            tp(0, 280.0, 100.0),
            tp(1000, 288.0, 110.0),
            tp(2000, 292.0, 120.0),
        ];
        let ltr = InterceptionLine {
            column_px: 290.0,
            direction: evcatch_geometry::Direction::LeftToRight,
        };
        assert_eq!(crossing(&full, &ltr), Some((115.0, 1500)));
        assert_eq!(crossing(&full[..2], &ltr), None);
        // The same flight seen from the other side of the table, column mirrored to 14.
        let mirrored: Vec<TrackPoint> = full
            .iter()
            .map(|p| TrackPoint {
                x: 304.0 - p.x,
                ..*p
            })
            .collect();
        let rtl = InterceptionLine {
            column_px: 14.0,
            direction: evcatch_geometry::Direction::RightToLeft,
        };
        assert_eq!(crossing(&mirrored, &rtl), Some((115.0, 1500)));
        assert_eq!(crossing(&mirrored, &ltr), None);
    }

    #[test]
    fn simulated_labels_match_the_simulator_truth_and_subsampled_tracks_end_early() {
        labels_match_truth(&SetupConfig::default());
    }

    /// Another lab: the camera on the other side (right to left), the table on row 150 at
    /// 185 px/m, the robot at column 14 — simulated, tracked and labelled like the first.
    #[test]
    fn a_right_to_left_lab_is_simulated_tracked_and_labelled_like_the_first() {
        labels_match_truth(&SetupConfig {
            interception_x_px: 14.0,
            direction: evcatch_geometry::Direction::RightToLeft,
            table_row_px: 150.0,
            px_per_m: 185.0,
            ..Default::default()
        });
    }

    fn labels_match_truth(setup: &SetupConfig) {
        let cam = CameraConfig::default();
        let trk = TrackerConfig::default();
        let samplings = [Sampling::Events, Sampling::Events10Hz];
        let sets = simulate(&cam, setup, &trk, &samplings, 5, 3, |_| {}).expect("simulates");
        // The same throws' truth.
        let mut c2 = cam.clone();
        c2.sim.seed = 5;
        c2.sim.throws = 3;
        c2.sim.distribution.gap_s = [1.2, 1.5];
        let mut src = SimSource::new(&c2, setup).expect("sim");
        let (mut chunk, mut t) = (Chunk::default(), 0);
        loop {
            chunk.clear();
            t += 100_000;
            if !src.fill(t, &mut chunk).expect("fill") {
                break;
            }
        }
        let truth = src.records().to_vec();
        assert_eq!(sets[0].len(), 3, "every throw labelled");
        for (l, r) in sets[0].iter().zip(&truth) {
            assert!(
                (l.y_f_px - r.y_cross_px).abs() < 1.5,
                "label row {} vs truth {}",
                l.y_f_px,
                r.y_cross_px
            );
            assert!(
                (l.t_f_us - r.t_cross_us).abs() < 3_000,
                "label time {} vs truth {}",
                l.t_f_us,
                r.t_cross_us
            );
        }
        // At 10 Hz the last sample is well before the crossing; the label is not that sample.
        for l in &sets[1] {
            let last = l.samples.last().expect("samples");
            assert!(last.t_us < l.t_f_us && l.t_f_us - last.t_us <= 100_000 + 5_000);
        }
        // CSV round trip.
        let mut buf = vec![];
        write_csv(&mut buf, &sets[0]).expect("writes");
        let dir = std::env::temp_dir().join(format!("evcatch-ds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let p = dir.join("x.csv");
        std::fs::write(&p, &buf).expect("write");
        let back = read_csv(&p).expect("reads");
        assert_eq!(back.len(), sets[0].len());
        assert_eq!(back[0].samples.len(), sets[0][0].samples.len());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
