//! Tracker accuracy on the field recordings (when present) and on simulated throws with
//! heavy noise, against independent references: the lab's reference track and the
//! simulator's ground truth.

use evcatch_camera::CameraConfig;
use evcatch_camera::source::{Chunk, EventSource, ReplaySource, SimSource};
use evcatch_tracker::eval::{RefTrack, evaluate, parse_reference};
use evcatch_tracker::{TrackPoint, TrackerConfig, TrackerCore};
use ipc_schema::Event;
use std::path::Path;

const FIELD: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/field/recordings"
);

fn track(
    src: &mut dyn EventSource,
    cfg: &TrackerConfig,
    mut edit: impl FnMut(&mut Vec<Event>),
) -> Vec<TrackPoint> {
    let s = src.sensor();
    let mut core = TrackerCore::new(
        cfg,
        evcatch_geometry::SetupConfig::default().line(),
        s.width,
        s.height,
    );
    let (mut points, mut chunk) = (vec![], Chunk::default());
    let mut t = src.start_us().expect("start");
    loop {
        chunk.clear();
        t += 10_000;
        let more = src.fill(t, &mut chunk).expect("fill");
        edit(&mut chunk.events);
        core.push_events(&chunk.events, &mut |p| points.push(p));
        core.advance(t, &mut |p| points.push(p));
        if !more {
            break;
        }
    }
    points
}

#[test]
fn every_field_throw_is_tracked_once_within_1_5_px() {
    let dir = Path::new(FIELD);
    if !dir.exists() {
        eprintln!("SKIPPED: {FIELD} not found (the field recordings live beside the checkout)");
        return;
    }
    let cfg = TrackerConfig::default();
    for i in 0..10 {
        let rec = dir.join(format!("field-{i:02}.aedat4"));
        let refs = parse_reference(
            &std::fs::read_to_string(dir.join(format!("field-{i:02}.track.csv")))
                .expect("reference"),
        )
        .expect("parses");
        let mut src = ReplaySource::open(&rec, None).expect("opens");
        let e = evaluate(&track(&mut src, &cfg, |_| {}), &refs);
        eprintln!(
            "field-{i:02}: {}/{} once, {} spurious, RMSE {:.3} px",
            e.detected_once, e.throws, e.spurious, e.rmse_px
        );
        assert_eq!(
            e.detected_once, e.throws,
            "field-{i:02}: missed {:?}, split {:?}",
            e.missed, e.split
        );
        assert_eq!(e.spurious, 0, "field-{i:02}");
        assert!(e.rmse_px <= 1.5, "field-{i:02}: RMSE {}", e.rmse_px);
    }
}

/// Simulated throws with their truth as the reference track (ball centre every ms).
fn simulated(cfg: CameraConfig) -> (SimSource, Vec<RefTrack>) {
    let mut src = SimSource::new(&cfg, &evcatch_geometry::SetupConfig::default()).expect("sim");
    // Run once to collect the truth, then again (same seed) for the events.
    let mut chunk = Chunk::default();
    let mut refs: Vec<RefTrack> = vec![];
    let mut t = 0;
    loop {
        chunk.clear();
        t += 50_000;
        let more = src.fill(t, &mut chunk).expect("fill");
        for tr in &chunk.truth {
            // The reference ends at the crossing, like the lab's.
            if tr.stamp.data_time_us > tr.crossing_time_us
                || tr.flags & ipc_schema::TRUTH_IN_VIEW == 0
            {
                continue;
            }
            match refs.iter_mut().find(|r| r.throw == tr.throw_id) {
                Some(r) => r
                    .points
                    .push((tr.stamp.data_time_us, tr.x_px as f64, tr.y_px as f64)),
                None => refs.push(RefTrack {
                    throw: tr.throw_id,
                    points: vec![(tr.stamp.data_time_us, tr.x_px as f64, tr.y_px as f64)],
                }),
            }
        }
        if !more {
            break;
        }
    }
    (
        SimSource::new(&cfg, &evcatch_geometry::SetupConfig::default()).expect("sim"),
        refs,
    )
}

#[test]
fn hot_pixels_heavy_background_activity_and_a_second_blob_do_not_derail_it() {
    let mut cam = CameraConfig::default();
    cam.sim.throws = 6;
    cam.sim.seed = 11;
    cam.sim.sensor.hot_pixels = 40;
    cam.sim.sensor.hot_pixel_rate_hz = 2_000.0;
    cam.sim.sensor.background_rate_hz = 1.0; // 73 k ev/s of noise, about the ball's own rate
    let (mut src, refs) = simulated(cam);
    // Noise at twice the ball's event rate is what the correlation pre-filter is for: without
    // it no batch of 300 events is compact enough to detect the ball.
    let cfg = TrackerConfig {
        prefilter: evcatch_tracker::prefilter::PrefilterConfig {
            refractory_us: 0,
            correlation_us: 5_000,
            detection_correlation_us: 0,
        },
        ..Default::default()
    };
    // A second blob crossing the top of the image while each ball flies (from 100 ms after the
    // throw starts), 8 px wide, as dense as the ball.
    let spans: Vec<(i64, i64)> = refs
        .iter()
        .map(|r| (r.points[0].0 + 100_000, r.points.last().map_or(0, |p| p.0)))
        .collect();
    let mut k = 0u64;
    let points = track(&mut src, &cfg, |evs| {
        let (Some(t0), Some(t1)) = (evs.first().map(|e| e.t_us), evs.last().map(|e| e.t_us)) else {
            return;
        };
        let Some(&(a, b)) = spans.iter().find(|(a, b)| t0 < *b && t1 > *a) else {
            return;
        };
        let mut t = t0.max(a);
        while t < t1.min(b) {
            k += 1;
            let ang = k as f64 * 0.61;
            let cx = 20.0 + (t - a) as f64 * 3e-4; // 300 px/s to the right
            let (x, y) = (cx + 4.0 * ang.cos(), 14.0 + 4.0 * ang.sin());
            evs.push(Event {
                t_us: t,
                x: x.max(0.0) as u16,
                y: y as u16,
                polarity: (k % 2) as u8,
                _pad: [0; 3],
            });
            t += 25; // 40 k ev/s
        }
        evs.sort_by_key(|e| e.t_us);
    });
    let e = evaluate(&points, &refs);
    eprintln!(
        "noisy sim: {}/{} once, {} spurious, RMSE {:.3} px",
        e.detected_once, e.throws, e.spurious, e.rmse_px
    );
    assert_eq!(
        e.detected_once, e.throws,
        "missed {:?}, split {:?}",
        e.missed, e.split
    );
    assert!(e.rmse_px <= 1.5, "RMSE {}", e.rmse_px);
    // The distractor may be tracked as its own (spurious) trajectory, but never inside a throw.
}

/// The fast split's sensor (three times the background activity, twice the contrast spread
/// and the hot pixels) and throws: unfiltered, detection batches of 300 events are too spread
/// out by the noise to detect some balls at all; with the correlation test on detection only,
/// every throw is tracked once, within 1.5 px of the simulator's truth.
#[test]
fn a_noisy_sensor_needs_the_detection_filter_and_it_tracks_every_throw() {
    let mut cam = CameraConfig::default();
    evcatch_pipeline::dataset::fast_throws(&mut cam);
    cam.sim.throws = 25;
    cam.sim.seed = 778;
    cam.sim.distribution.gap_s = [1.2, 1.5];
    let run = |detection_correlation_us: i64| {
        let (mut src, refs) = simulated(cam.clone());
        let cfg = TrackerConfig {
            prefilter: evcatch_tracker::prefilter::PrefilterConfig {
                detection_correlation_us,
                ..Default::default()
            },
            ..Default::default()
        };
        evaluate(&track(&mut src, &cfg, |_| {}), &refs)
    };
    let (off, on) = (run(0), run(1_000));
    eprintln!(
        "fast-split sensor: unfiltered {}/{} once; detection filter {}/{} once, {} spurious, RMSE {:.3} px",
        off.detected_once, off.throws, on.detected_once, on.throws, on.spurious, on.rmse_px
    );
    assert!(off.detected_once < off.throws, "the noise no longer hurts");
    assert_eq!(
        on.detected_once, on.throws,
        "missed {:?}, split {:?}",
        on.missed, on.split
    );
    assert!(on.rmse_px <= 1.5, "RMSE {}", on.rmse_px);
}

#[test]
fn events_outside_the_sensor_are_ignored_without_harm() {
    let cfg = TrackerConfig {
        prefilter: evcatch_tracker::prefilter::PrefilterConfig {
            refractory_us: 1,
            correlation_us: 0,
            detection_correlation_us: 0,
        },
        ..Default::default()
    };
    let mut core = TrackerCore::new(
        &cfg,
        evcatch_geometry::SetupConfig::default().line(),
        304,
        240,
    );
    let evs: Vec<Event> = (0..5000)
        .map(|i| Event {
            t_us: i,
            x: 60_000,
            y: 65_535,
            polarity: 1,
            _pad: [0; 3],
        })
        .collect();
    let mut n = 0;
    core.push_events(&evs, &mut |_| n += 1);
    assert_eq!(n, 0);
    assert_eq!(core.filtered(), 5000);
}

/// The frame baseline on simulated frames: at 60 Hz (15 ms exposure) the ball is segmented in
/// most frames of a flight; at 30 Hz (30 ms exposure) the smear washes its colour out and the segmentation fails — the seed's observation — and the
/// tracker reports nothing rather than a wrong position.
#[test]
fn the_frame_baseline_works_at_60_hz_and_fails_honestly_under_30_hz_blur() {
    use evcatch_tracker::frame_tracker::{FrameTrackerConfig, segment};
    let rate = |rate_hz: f64, exposure_fraction: f64| -> (usize, usize, f64) {
        let mut cam = CameraConfig::default();
        cam.sim.throws = 4;
        cam.sim.seed = 3;
        cam.frames.enabled = true;
        cam.frames.rate_hz = rate_hz;
        cam.frames.exposure_fraction = exposure_fraction;
        cam.frames.noise_sigma = 0.0; // irrelevant to blur, and the slowest part of rendering
        let mut src = SimSource::new(&cam, &evcatch_geometry::SetupConfig::default()).expect("sim");
        let (mut chunk, mut t) = (Chunk::default(), 0);
        let (mut in_flight, mut found, mut err) = (0, 0, 0.0f64);
        let mut truth: Vec<ipc_schema::Truth> = vec![];
        loop {
            chunk.clear();
            t += 50_000;
            let more = src.fill(t, &mut chunk).expect("fill");
            truth.extend(chunk.truth.iter().copied());
            for f in &chunk.frames {
                let mid = (f.exposure_start_us + f.exposure_end_us) / 2;
                // Frames whose mid-exposure has the ball well inside the image.
                let Some(tr) = truth
                    .iter()
                    .rev()
                    .find(|tr| (tr.stamp.data_time_us - mid).abs() <= 500)
                else {
                    continue;
                };
                if !(10.0..290.0).contains(&tr.x_px) {
                    continue;
                }
                in_flight += 1;
                if let Some(b) = segment(&FrameTrackerConfig::default(), 304, 240, 3, &f.data) {
                    found += 1;
                    err = err.max((b.x - tr.x_px as f64).hypot(b.y - tr.y_px as f64));
                }
            }
            if !more {
                break;
            }
        }
        (in_flight, found, err)
    };
    // The default shutter (open 90 % of the frame): 15 ms at 60 Hz, 30 ms at 30 Hz.
    let (n60, f60, e60) = rate(60.0, 0.9);
    let (n30, f30, _) = rate(30.0, 0.9);
    eprintln!("frames: 60 Hz {f60}/{n60} segmented (max error {e60:.1} px), 30 Hz {f30}/{n30}");
    assert!(n60 > 50 && f60 * 10 >= n60 * 8, "60 Hz: {f60}/{n60}");
    assert!(e60 < 4.0, "a segmented ball is where the truth says: {e60}");
    assert!(
        f30 * 2 < n30,
        "30 Hz blur must break segmentation: {f30}/{n30}"
    );
}
