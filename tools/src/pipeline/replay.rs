//! The whole chain in one process — decoder → tracker → predictor → planner → simulated Panda
//! (+ referee) — on the same library cores the live services run, deterministically and as
//! fast as the CPU allows. Processing takes no time here: each track sample is answered, and
//! its command executed, at the sample's own time (the live system adds its measured latency).

use super::truth::TruthThrow;
use evcatch_camera::source::{Chunk, EventSource};
use evcatch_franka::referee::{Crossing, Referee, Verdict};
use evcatch_franka::sim_robot::SimPanda;
use evcatch_planner::calibration::CalibrationModel;
use evcatch_planner::plan::{Planner, PredictionIn, ThrowReport};
use evcatch_predictor::endpoint::TrackInput;
use evcatch_predictor::session::Session;
use evcatch_tracker::TrackerCore;
use evcatch_tracker::sampling::TrackPoint;

/// One throw's result: what the planner did, and what the referee saw.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ThrowResult {
    /// The planner's report (None when the tracker never saw the throw).
    #[serde(flatten)]
    pub plan: Option<ThrowReport>,
    /// Truth throw number, when matched.
    pub throw: Option<u32>,
    /// Truth crossing time, µs.
    pub t_cross_us: Option<i64>,
    /// Gripper touched the ball (recordings with truth).
    pub hit: Option<bool>,
    /// Gripper minus ball height at the crossing, m.
    pub error_z_m: Option<f64>,
}

/// Everything one replay produced.
#[derive(Debug, Clone, Default)]
pub struct ReplayOutcome {
    /// One per trajectory or truth throw, in time order.
    pub throws: Vec<ThrowResult>,
    /// Track samples processed.
    pub samples: u64,
    /// Commands the robot refused (limits).
    pub refused: u64,
}

/// The cores of one replay.
pub struct Chain {
    /// Tracker.
    pub tracker: TrackerCore,
    /// Predictor session (γ included).
    pub session: Session,
    /// Planner.
    pub planner: Planner,
    /// Simulated Panda.
    pub robot: SimPanda,
    /// Pixel→height calibration (maps truth rows to heights when the truth has no height).
    pub calibration: CalibrationModel,
}

/// Window of events fed per step, µs.
const WINDOW_US: i64 = 1_000;

impl Chain {
    /// Runs `source` to its end (and 2 s more for the robot and referee).
    pub fn run(mut self, source: &mut dyn EventSource, truth: &[TruthThrow]) -> Result<ReplayOutcome, String> {
        let mut referee = Referee::new();
        for t in truth {
            let z = t.z_cross_m.unwrap_or_else(|| self.calibration.height_m(t.y_cross_px));
            referee.expect(Crossing { throw_id: t.throw, t_us: t.t_cross_us, ball_z_m: z });
        }
        let mut out = ReplayOutcome::default();
        let mut chunk = Chunk::default();
        let mut t = source.start_us().map_err(|e| e.to_string())?;
        self.robot.set_clock(t);
        let mut points: Vec<TrackPoint> = vec![];
        let mut verdicts: Vec<Verdict> = vec![];
        loop {
            chunk.clear();
            t += WINDOW_US;
            let more = source.fill(t, &mut chunk).map_err(|e| e.to_string())?;
            points.clear();
            self.tracker.push_events(&chunk.events, &mut |p| points.push(p));
            self.tracker.advance(t, &mut |p| points.push(p));
            for p in &points {
                self.step(p, &mut referee, &mut out);
            }
            let robot = &mut self.robot;
            robot.advance_to(t, |tick| referee.record(tick.t_us, tick.axis.position, tick.trajectory));
            verdicts.extend(referee.verdicts());
            if !more {
                break;
            }
        }
        let end = t + 2_000_000;
        self.robot.advance_to(end, |tick| referee.record(tick.t_us, tick.axis.position, tick.trajectory));
        verdicts.extend(referee.verdicts());
        self.planner.finish();
        out.throws = pair(self.planner.take_finished(), truth, &verdicts);
        Ok(out)
    }

    fn step(&mut self, p: &TrackPoint, referee: &mut Referee, out: &mut ReplayOutcome) {
        let robot = &mut self.robot;
        robot.advance_to(p.t_us, |tick| referee.record(tick.t_us, tick.axis.position, tick.trajectory));
        let input = TrackInput { trajectory: p.trajectory, t_us: p.t_us, dt_us: p.dt_us, x_px: p.x, y_px: p.y };
        let ans = self.session.step(&input);
        out.samples += 1;
        let pred = PredictionIn { trajectory: p.trajectory, t_us: p.t_us, y_f_px: ans.end.y_f_px, t_f_us: ans.end.t_f_us, gamma: ans.gamma };
        if let Some(c) = self.planner.on_prediction(&pred, &self.robot.axis())
            && self.robot.command(&c).is_err()
        {
            out.refused += 1;
        }
    }
}

/// Pairs planner reports with truth throws by time: a throw belongs to the trajectory that
/// began before its crossing (within 1.5 s) and started earliest.
fn pair(reports: Vec<ThrowReport>, truth: &[TruthThrow], verdicts: &[Verdict]) -> Vec<ThrowResult> {
    let mut used = vec![false; reports.len()];
    let mut rows: Vec<(i64, ThrowResult)> = vec![];
    for t in truth {
        let candidate = reports
            .iter()
            .enumerate()
            .filter(|(i, r)| !used[*i] && r.t_first_us <= t.t_cross_us && r.t_first_us >= t.t_cross_us - 1_500_000)
            .min_by_key(|(_, r)| r.t_first_us)
            .map(|(i, _)| i);
        let v = verdicts.iter().find(|v| v.throw_id == t.throw);
        let plan = candidate.map(|i| {
            used[i] = true;
            reports[i].clone()
        });
        rows.push((
            t.t_cross_us,
            ThrowResult { plan, throw: Some(t.throw), t_cross_us: Some(t.t_cross_us), hit: v.map(|v| v.hit), error_z_m: v.map(|v| v.error_z_m) },
        ));
    }
    for (i, r) in reports.into_iter().enumerate() {
        if !used[i] {
            rows.push((r.t_first_us, ThrowResult { plan: Some(r), throw: None, t_cross_us: None, hit: None, error_z_m: None }));
        }
    }
    rows.sort_by_key(|(t, _)| *t);
    rows.into_iter().map(|(_, r)| r).collect()
}
