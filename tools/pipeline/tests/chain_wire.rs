//! What the replay chain's observer reports is what the cores compute on their own, whatever
//! the batching: the track equals the tracker core fed the whole stream in one call (the chain
//! reads 1 ms windows and advances the clock at each window's end), the predictions equal a
//! fresh session stepping those samples, and every command the planner's reports count is
//! reported once, numbered in order. The cross-process counterpart (a live deployment against
//! `evcatch replay --dump-samples`) is tests/offline_live.rs.

use evcatch_camera::CameraConfig;
use evcatch_camera::source::{EventSource, SimSource};
use evcatch_franka::config::FrankaConfig;
use evcatch_franka::sim_robot::{SimPanda, capability};
use evcatch_geometry::SetupConfig;
use evcatch_pipeline::replay::{Chain, FrontEnd, WireSample, for_each_window};
use evcatch_planner::calibration::CalibrationModel;
use evcatch_planner::plan::{DecisionConfig, Planner};
use evcatch_predictor::endpoint::TrackInput;
use evcatch_predictor::physics::{PhysicsConfig, PhysicsPredictor};
use evcatch_predictor::session::Session;
use evcatch_tracker::{TrackerConfig, TrackerCore};
use ipc_schema::{Prediction, RobotCommand, TrackSample};

fn camera() -> CameraConfig {
    let mut cam = CameraConfig::default();
    cam.sim.throws = 2;
    cam.sim.seed = 4;
    cam
}

fn session() -> Session {
    Session::new(
        Box::new(PhysicsPredictor::new(
            PhysicsConfig::default(),
            &SetupConfig::default(),
        )),
        None,
    )
}

#[test]
fn the_observer_sees_what_the_cores_compute_whatever_the_batching() {
    let cam = camera();
    let trk = TrackerConfig::default();
    let franka = FrankaConfig::default();
    let (model, _) = capability(&franka.line(), &franka.motion).expect("default capability");
    // The lab's geometry: 200 px/m, table on row 222 (any monotonic model serves here).
    let calibration = CalibrationModel::Quadratic {
        a: 0.0,
        b: -1.0 / 200.0,
        c: 222.0 / 200.0,
    };
    let mut src = SimSource::new(&cam, &SetupConfig::default()).expect("simulator");
    let size = src.sensor();
    let chain = Chain {
        front: FrontEnd::Events(Box::new(TrackerCore::new(
            &trk,
            SetupConfig::default().line(),
            size.width,
            size.height,
        ))),
        session: session(),
        planner: Planner::new(DecisionConfig::default(), model, calibration),
        robot: SimPanda::new(&franka.line(), &franka.motion, 0).expect("robot"),
        calibration,
    };
    let (mut track, mut predictions, mut commands): (
        Vec<TrackSample>,
        Vec<Prediction>,
        Vec<RobotCommand>,
    ) = (vec![], vec![], vec![]);
    let outcome = chain
        .run_observed(&mut src, &[], &mut |w| match *w {
            WireSample::Track(s) => track.push(s),
            WireSample::Prediction(p) => predictions.push(p),
            WireSample::Command(c) => commands.push(c),
        })
        .expect("runs");

    // The tracker core on the same events (the simulator read as the chain reads it), all in
    // one call.
    let mut events = vec![];
    let mut src = SimSource::new(&cam, &SetupConfig::default()).expect("simulator");
    for_each_window(&mut src, 0, |chunk, _| {
        events.extend_from_slice(&chunk.events)
    })
    .expect("simulates");
    let mut core = TrackerCore::new(&trk, SetupConfig::default().line(), size.width, size.height);
    let mut points = vec![];
    core.push_events(&events, &mut |p| points.push(p));
    let expected: Vec<TrackSample> = points
        .iter()
        .enumerate()
        .map(|(i, p)| p.to_sample(trk.sampling.0, i as u64, p.trajectory))
        .collect();
    assert!(expected.len() > 50, "{} samples", expected.len());
    assert_eq!(
        track, expected,
        "the chain's track is the core's, unbatched"
    );
    assert_eq!(outcome.samples, track.len() as u64);

    // A fresh session on those samples.
    let mut s = session();
    assert_eq!(predictions.len(), track.len(), "one prediction per sample");
    for (i, (p, t)) in predictions.iter().zip(&track).enumerate() {
        let ans = s.step(&TrackInput::from(t));
        assert_eq!(
            (
                p.sequence,
                p.track_sequence,
                p.trajectory_id,
                p.stamp.data_time_us
            ),
            (i as u64, t.sequence, t.trajectory_id, t.t_us)
        );
        assert_eq!(p.t_f_us, ans.end.t_f_us);
        assert_eq!(p.y_f_px.to_bits(), (ans.end.y_f_px as f32).to_bits());
        assert!(p.gamma.to_bits() == (ans.gamma as f32).to_bits() || p.gamma.is_nan());
    }

    // Every command, in order.
    let counted: u32 = outcome
        .throws
        .iter()
        .filter_map(|t| t.plan.as_ref())
        .map(|p| p.commands)
        .sum();
    assert!(counted >= 2, "both throws moved for: {counted} commands");
    assert_eq!(commands.len(), counted as usize);
    assert!(
        commands
            .iter()
            .enumerate()
            .all(|(i, c)| c.sequence == i as u64)
    );
}
