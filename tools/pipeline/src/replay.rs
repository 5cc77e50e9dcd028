//! The whole chain in one process — tracker (events or frames) → predictor → planner →
//! simulated Panda (+ referee) — on the same library cores the live services run,
//! deterministically and as fast as the CPU allows. Processing takes no time here: each track
//! sample is answered, and its command executed, when the sample exists (the event tracker's
//! sample time; a frame's end of exposure), and the live system adds its measured latency.
//!
//! The chain is fed chunk by chunk, so several chains (strategies, samplings, predictors) can
//! share one pass of the simulator or of a recording (`evcatch eval`).
//!
//! Between the cores every value goes through the wire payload the live channel carries, by
//! the same conversion the live shell uses: track point → `TrackSample` → `TrackInput`, answer
//! → `Prediction` (f32 ŷ_F and γ) → `PredictionIn`, robot tick → `RobotState` → the planner's
//! robot (no acceleration), command → `RobotCommand` → the driver's request. An observer can
//! see those payloads ([`WireSample`]), which is how `evcatch replay --dump-samples` shows
//! that a live deployment computes the same ones.

use crate::truth::TruthThrow;
use evcatch_camera::source::{Chunk, EventSource};
use evcatch_franka::referee::{Crossing, Referee, Verdict};
use evcatch_franka::sim_robot::SimPanda;
use evcatch_planner::calibration::CalibrationModel;
use evcatch_planner::plan::{Command, Planner, PredictionIn, ThrowReport, planning_state};
use evcatch_predictor::SampleCheck;
use evcatch_predictor::endpoint::TrackInput;
use evcatch_predictor::session::Session;
use evcatch_tracker::TrackerCore;
use evcatch_tracker::frame_tracker::FrameFrontEnd;
use evcatch_tracker::sampling::TrackPoint;
use ipc_schema::{Prediction, RobotCommand, Sampling, TrackSample};
use std::collections::HashSet;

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
    /// Ball height at the crossing the referee judged against, m.
    pub ball_z_m: Option<f64>,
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

/// A payload the chain computed, as the live channel carries it: numbered like the live
/// publisher numbers it (from 0, one counter per channel), unstamped (`publish_time_ns` 0),
/// from generation 0 and with no compute time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WireSample {
    /// What the tracker publishes on `track`.
    Track(TrackSample),
    /// What the predictor publishes on `prediction`.
    Prediction(Prediction),
    /// What the planner publishes on `command`.
    Command(RobotCommand),
}

/// Where the chain's track samples come from.
pub enum FrontEnd {
    /// The event tracker (centre of mass and a sampling); boxed, it is ten times the frames'.
    Events(Box<TrackerCore>),
    /// The frame baseline (the tracker's frame front end), at the sampling of the frame
    /// camera's rate.
    Frames(FrameFrontEnd, Sampling),
    /// A track made beforehand, at this sampling, handed in by
    /// [`RunningChain::feed_track`] (chunks fed to it only move the robot's clock).
    Recorded(Sampling),
}

impl FrontEnd {
    /// How the tracks this front end makes are sampled (what the track samples carry).
    pub fn sampling(&self) -> Sampling {
        match self {
            FrontEnd::Events(t) => t.sampling(),
            FrontEnd::Frames(_, s) | FrontEnd::Recorded(s) => *s,
        }
    }
}

/// The cores of one replay.
pub struct Chain {
    /// Tracker.
    pub front: FrontEnd,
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

/// Robot time simulated after the data ends, so the last throw is judged, µs.
const TAIL_US: i64 = 2_000_000;

/// A step longer than this is a skipped gap in the data (see `RunningChain::feed`), µs.
const GAP_US: i64 = 2 * TAIL_US;

/// A chain being fed: the cores plus the referee and what was measured so far.
pub struct RunningChain {
    chain: Chain,
    referee: Referee,
    expected: HashSet<u32>,
    verdicts: Vec<Verdict>,
    points: Vec<(TrackPoint, i64)>,
    /// The predictor shell's validation of each track sample.
    check: SampleCheck,
    predictions: u64,
    commands: u64,
    out: ReplayOutcome,
    t_us: i64,
}

impl Chain {
    /// Runs `source` to its end (and 2 s more for the robot and referee).
    pub fn run(
        self,
        source: &mut dyn EventSource,
        truth: &[TruthThrow],
    ) -> Result<ReplayOutcome, String> {
        self.run_observed(source, truth, &mut |_| {})
    }

    /// [`run`](Self::run), handing every track sample, prediction and command to `observer`
    /// in the order the chain computes them.
    pub fn run_observed(
        self,
        source: &mut dyn EventSource,
        truth: &[TruthThrow],
        observer: &mut dyn FnMut(&WireSample),
    ) -> Result<ReplayOutcome, String> {
        let t0 = source.start_us().map_err(|e| e.to_string())?;
        let mut running = self.start(t0);
        for t in truth {
            running.expect(t);
        }
        for_each_window(source, t0, |chunk, t| {
            running.feed_observed(chunk, t, observer)
        })?;
        Ok(running.finish(truth))
    }

    /// Starts feeding at data time `t0_us` (the robot's clock starts there).
    pub fn start(mut self, t0_us: i64) -> RunningChain {
        self.robot.set_clock(t0_us);
        RunningChain {
            chain: self,
            referee: Referee::new(),
            expected: HashSet::new(),
            verdicts: vec![],
            points: vec![],
            check: SampleCheck::new(),
            predictions: 0,
            commands: 0,
            out: ReplayOutcome::default(),
            t_us: t0_us,
        }
    }
}

impl RunningChain {
    /// Tells the referee about a throw's crossing (before the robot reaches that time). A throw
    /// already expected is ignored.
    pub fn expect(&mut self, t: &TruthThrow) {
        if self.expected.insert(t.throw) {
            let z = t
                .z_cross_m
                .unwrap_or_else(|| self.chain.calibration.height_m(t.y_cross_px));
            self.referee.expect(Crossing {
                throw_id: t.throw,
                t_us: t.t_cross_us,
                ball_z_m: z,
            });
        }
    }

    /// Feeds everything of `chunk` (data time before `t_end_us`) and runs the robot to it.
    pub fn feed(&mut self, chunk: &Chunk, t_end_us: i64) {
        self.feed_observed(chunk, t_end_us, &mut |_| {});
    }

    /// [`feed`](Self::feed), handing every wire payload computed to `observer`.
    pub fn feed_observed(
        &mut self,
        chunk: &Chunk,
        t_end_us: i64,
        observer: &mut dyn FnMut(&WireSample),
    ) {
        self.skip_gap(t_end_us);
        self.points.clear();
        let points = &mut self.points;
        match &mut self.chain.front {
            FrontEnd::Events(tracker) => {
                tracker.push_events(&chunk.events, &mut |p| points.push((p, p.t_us)));
                tracker.advance(t_end_us, &mut |p| points.push((p, p.t_us)));
            }
            FrontEnd::Frames(front, _) => {
                for f in &chunk.frames {
                    // Stamped mid-exposure (what the centroid describes, as the camera
                    // publishes it); usable only once the exposure has ended.
                    let mid = (f.exposure_start_us + f.exposure_end_us) / 2;
                    let (w, h, ch) = (f.width as usize, f.height as usize, f.channels as usize);
                    if let Some(p) = front.push_frame(w, h, ch, &f.data, mid) {
                        points.push((p, f.exposure_end_us));
                    }
                }
            }
            FrontEnd::Recorded(_) => {}
        }
        self.step_points(t_end_us, observer);
    }

    /// Feeds track `points` made beforehand (in time order, none at or after `t_end_us`) and
    /// runs the robot to `t_end_us`: each point is answered when it exists, as the tracker's
    /// would be.
    pub fn feed_track(&mut self, points: &[TrackPoint], t_end_us: i64) {
        self.skip_gap(t_end_us);
        self.points.clear();
        self.points.extend(points.iter().map(|p| (*p, p.t_us)));
        self.step_points(t_end_us, &mut |_| {});
    }

    /// A time jump in the data: the robot settles as after the data's end, then its clock
    /// jumps over the gap instead of ticking through it.
    fn skip_gap(&mut self, t_end_us: i64) {
        if t_end_us - self.t_us > GAP_US {
            self.advance_robot(self.t_us + TAIL_US);
            self.chain.robot.set_clock(t_end_us - WINDOW_US);
        }
    }

    /// Steps the points collected for this window, then runs the robot to its end.
    fn step_points(&mut self, t_end_us: i64, observer: &mut dyn FnMut(&WireSample)) {
        for i in 0..self.points.len() {
            let (p, available_us) = self.points[i];
            self.step(&p, available_us, observer);
        }
        self.advance_robot(t_end_us);
        self.t_us = t_end_us;
    }

    fn advance_robot(&mut self, t_us: i64) {
        let referee = &mut self.referee;
        self.chain.robot.advance_to(t_us, |tick| {
            referee.record(tick.t_us, tick.axis.position, tick.trajectory)
        });
        self.verdicts.extend(self.referee.verdicts());
    }

    fn step(&mut self, p: &TrackPoint, available_us: i64, observer: &mut dyn FnMut(&WireSample)) {
        self.advance_robot(available_us.max(self.t_us));
        let sampling = self.chain.front.sampling();
        let c = &mut self.chain;
        // The tracker shell's sample, then what the predictor shell does with it.
        let sample = p.to_sample(sampling, self.out.samples, p.trajectory);
        self.out.samples += 1;
        observer(&WireSample::Track(sample));
        if self.check.check(&sample).is_err() {
            return;
        }
        let ans = c.session.step(&TrackInput::from(&sample));
        let prediction = ans.to_prediction(&sample, self.predictions, 0, c.session.model_id(), 0);
        self.predictions += 1;
        observer(&WireSample::Prediction(prediction));
        // The planner shell's: the prediction and the robot as the wire carries them.
        let Some(robot) = planning_state(&c.robot.tick_state().to_state(0)) else {
            return;
        };
        let Some(cmd) = c
            .planner
            .on_prediction(&PredictionIn::from(&prediction), &robot)
        else {
            return;
        };
        let payload = cmd.to_payload(self.commands);
        self.commands += 1;
        observer(&WireSample::Command(payload));
        // And the driver's.
        let accepted = Command::from_payload(&payload).is_ok_and(|r| c.robot.command(&r).is_ok());
        if !accepted {
            self.out.refused += 1;
        }
    }

    /// Runs the robot 2 s past the data and pairs the planner's reports with `truth` (every
    /// throw of `truth` is also expected by the referee, if it was not already).
    pub fn finish(mut self, truth: &[TruthThrow]) -> ReplayOutcome {
        for t in truth {
            self.expect(t);
        }
        self.advance_robot(self.t_us + TAIL_US);
        self.chain.planner.finish();
        let mut out = self.out;
        out.throws = pair(self.chain.planner.take_finished(), truth, &self.verdicts);
        out
    }
}

/// Reads `source` from `t0_us` to its end in windows of `WINDOW_US`, handing each window's
/// chunk and end time to `f`.
pub fn for_each_window(
    source: &mut dyn EventSource,
    t0_us: i64,
    mut f: impl FnMut(&Chunk, i64),
) -> Result<(), String> {
    let mut chunk = Chunk::default();
    let mut t = t0_us;
    let mut quiet_since = t0_us;
    loop {
        chunk.clear();
        t += WINDOW_US;
        let more = source.fill(t, &mut chunk).map_err(|e| e.to_string())?;
        f(&chunk, t);
        if !more {
            return Ok(());
        }
        if !chunk.events.is_empty() || !chunk.frames.is_empty() {
            quiet_since = t;
        } else {
            // A time jump is a gap: skipped once the chain has settled after the last event.
            t = evcatch_camera::source::skip_settled_gap(source, t, WINDOW_US, quiet_since)
                .map_err(|e| e.to_string())?;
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
            .filter(|(i, r)| {
                !used[*i]
                    && r.t_first_us <= t.t_cross_us
                    && r.t_first_us >= t.t_cross_us - 1_500_000
            })
            .min_by_key(|(_, r)| r.t_first_us)
            .map(|(i, _)| i);
        let v = verdicts.iter().find(|v| v.throw_id == t.throw);
        let plan = candidate.map(|i| {
            used[i] = true;
            reports[i].clone()
        });
        rows.push((
            t.t_cross_us,
            ThrowResult {
                plan,
                throw: Some(t.throw),
                t_cross_us: Some(t.t_cross_us),
                hit: v.map(|v| v.hit),
                error_z_m: v.map(|v| v.error_z_m),
                ball_z_m: v.map(|v| v.ball_z_m),
            },
        ));
    }
    for (i, r) in reports.into_iter().enumerate() {
        if !used[i] {
            rows.push((
                r.t_first_us,
                ThrowResult {
                    plan: Some(r),
                    throw: None,
                    t_cross_us: None,
                    hit: None,
                    error_z_m: None,
                    ball_z_m: None,
                },
            ));
        }
    }
    rows.sort_by_key(|(t, _)| *t);
    rows.into_iter().map(|(_, r)| r).collect()
}
