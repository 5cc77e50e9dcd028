//! The closed loop on labelled throws, against closed-form flights: the physics baseline
//! predicts a noise-free ballistic flight exactly, so the robot must be at its crossing — and
//! must miss the same flight labelled 30 cm lower. Throws from two recordings whose clocks
//! overlap are judged one by one all the same.

use evcatch_franka::config::FrankaConfig;
use evcatch_franka::sim_robot::{SimPanda, capability};
use evcatch_geometry::SetupConfig;
use evcatch_pipeline::labelled_loop::{LoopParts, catches};
use evcatch_planner::calibration::CalibrationModel;
use evcatch_planner::plan::{DecisionConfig, Planner};
use evcatch_predictor::endpoint::TrackInput;
use evcatch_predictor::labelled::Labelled;
use evcatch_predictor::physics::{PhysicsConfig, PhysicsPredictor};
use ipc_schema::Sampling;

/// The default lab's calibration: 200 px/m, the table on row 222.
const CALIBRATION: CalibrationModel = CalibrationModel::Quadratic {
    a: 0.0,
    b: -1.0 / 200.0,
    c: 222.0 / 200.0,
};

fn parts() -> LoopParts {
    let franka = FrankaConfig::default();
    let (model, _) = capability(&franka.line(), &franka.motion).expect("default capability");
    LoopParts {
        planner: Planner::new(DecisionConfig::default(), model, CALIBRATION),
        robot: SimPanda::new(&franka.line(), &franka.motion, 0).expect("robot"),
        calibration: CALIBRATION,
    }
}

/// A flight of the default lab that never reaches the table: from row `y0` at x = 20 up and
/// back down to `y0` at the interception column 0.6 s later (0.36 m above the table for
/// y0 = 150), starting at `t0_us`, labelled `label_shift_px` rows below its true crossing.
fn flight(trajectory: u32, t0_us: i64, y0: f64, label_shift_px: f64) -> Labelled {
    let setup = SetupConfig::default();
    let g = setup.gravity_px_s2();
    let (dur, x0) = (0.6, 20.0);
    let (vx, vy) = ((setup.interception_x_px - x0) / dur, -0.5 * g * dur);
    let samples = (0..)
        .map(|k| k as f64 * 0.004)
        .take_while(|&t| t < dur - 0.004)
        .enumerate()
        .map(|(k, t)| TrackInput {
            trajectory,
            t_us: t0_us + (t * 1e6).round() as i64,
            dt_us: if k == 0 { 0 } else { 4000 },
            x_px: x0 + vx * t,
            y_px: y0 + vy * t + 0.5 * g * t * t,
            sampling: Sampling::Events,
        })
        .collect();
    Labelled {
        trajectory,
        samples,
        y_f_px: y0 + label_shift_px,
        t_f_us: t0_us + (dur * 1e6) as i64,
    }
}

fn physics() -> Box<PhysicsPredictor> {
    Box::new(PhysicsPredictor::new(
        PhysicsConfig::default(),
        &SetupConfig::default(),
    ))
}

#[test]
fn a_flight_the_physics_predicts_is_caught_and_the_same_flight_labelled_elsewhere_is_not() {
    // Two recordings' worth: both start at their clock's 1 s.
    let right = [
        flight(1, 1_000_000, 150.0, 0.0),
        flight(2, 1_000_000, 140.0, 0.0),
    ];
    let c = catches(&parts(), Sampling::Events, physics(), None, &right);
    assert_eq!((c.caught, c.judged), (2, 2), "{c:?}");
    assert!(c.mean_abs_error_z_m < 0.01, "{c:?}");
    let wrong = [flight(1, 1_000_000, 150.0, 60.0)];
    let w = catches(&parts(), Sampling::Events, physics(), None, &wrong);
    assert_eq!((w.caught, w.judged), (0, 1), "{w:?}");
    assert!((w.mean_abs_error_z_m - 0.3).abs() < 0.02, "{w:?}");
    // Counted together: 2 of 3, the mean over all three.
    let all = c.plus(&w);
    assert_eq!((all.caught, all.judged), (2, 3));
    assert_eq!(all.hits, [true, true, false]);
    let mean = (2.0 * c.mean_abs_error_z_m + w.mean_abs_error_z_m) / 3.0;
    assert!((all.mean_abs_error_z_m - mean).abs() < 1e-12);
}
