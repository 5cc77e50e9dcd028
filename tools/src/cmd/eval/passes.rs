//! One pass over a data source feeding many chains at once: every (predictor, sampling,
//! strategy) variant of the evaluation sees exactly the same events (or frames) and truth, and
//! the source is decoded or simulated only once.

use evcatch_camera::source::EventSource;
use evcatch_geometry::InterceptionLine;
use evcatch_pipeline::dataset::MultiTracker;
use evcatch_pipeline::replay::{Chain, FrontEnd, ReplayOutcome, RunningChain, for_each_window};
use evcatch_pipeline::truth::TruthThrow;
use evcatch_predictor::labelled::Labelled;
use evcatch_predictor::session::Session;
use evcatch_tracker::frame_tracker::FrameFrontEnd;
use evcatch_tracker::{TrackerConfig, TrackerCore};
use ipc_schema::{Sampling, Strategy};
use std::collections::HashSet;

/// Which chain a result belongs to.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Variant {
    /// `physics` or `lstm`.
    pub predictor: &'static str,
    /// Sampling name (`events`, …, `frames30hz`).
    pub sampling: &'static str,
    /// Strategy.
    pub strategy: Strategy,
}

impl Ord for Variant {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.predictor, self.sampling, self.strategy.as_str()).cmp(&(
            o.predictor,
            o.sampling,
            o.strategy.as_str(),
        ))
    }
}

impl PartialOrd for Variant {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}

/// What a pass produced.
pub struct PassResult {
    /// One outcome per variant.
    pub outcomes: Vec<(Variant, ReplayOutcome)>,
    /// Labelled trajectories per event sampling (for the accuracy curves), when asked for.
    pub labelled: Vec<(Sampling, Vec<Labelled>)>,
}

/// Builds the predictor of (`physics` | `lstm`, sampling).
pub type BuildPredictor<'a> = dyn Fn(
        &'static str,
        &'static str,
    ) -> Result<Box<dyn evcatch_predictor::endpoint::EndPointPredictor + Send>, String>
    + 'a;

/// The parts a chain is made of, built once per pass and cloned per variant.
pub struct ChainParts {
    /// Tracker settings (sampling replaced per variant).
    pub tracker: TrackerConfig,
    /// The lab's interception line.
    pub line: InterceptionLine,
    /// Sensor size.
    pub size: (u16, u16),
    /// Builds the predictor of (`physics` | `lstm`, sampling).
    pub predictor: Box<BuildPredictor<'static>>,
    /// A fresh planner per strategy (cloned for each chain).
    pub planners: Vec<(Strategy, evcatch_planner::plan::Planner)>,
    /// Simulated Panda at rest at home, fresh.
    pub robot: evcatch_franka::sim_robot::SimPanda,
    /// Pixel→height calibration.
    pub calibration: evcatch_planner::calibration::CalibrationModel,
}

impl ChainParts {
    /// The chain of one variant.
    pub fn chain(&self, v: &Variant) -> Result<Chain, String> {
        let sampling = Sampling::from_name(v.sampling)
            .ok_or_else(|| format!("unknown sampling {}", v.sampling))?;
        let front = if v.sampling.starts_with("frames") {
            FrontEnd::Frames(
                FrameFrontEnd::new(self.tracker.frames, self.line, self.tracker.com.reset_us),
                sampling,
            )
        } else {
            let mut t = self.tracker.clone();
            t.sampling = evcatch_tracker::config::SamplingName(sampling);
            FrontEnd::Events(Box::new(TrackerCore::new(
                &t,
                self.line,
                self.size.0,
                self.size.1,
            )))
        };
        Ok(Chain {
            front,
            session: Session::new((self.predictor)(v.predictor, v.sampling)?, None),
            planner: self
                .planners
                .iter()
                .find(|(s, _)| *s == v.strategy)
                .map(|(_, p)| p.clone())
                .ok_or_else(|| format!("no planner for {}", v.strategy.as_str()))?,
            robot: self.robot.clone(),
            calibration: self.calibration,
        })
    }
}

/// Runs `source` once through every variant's chain (and, for `label`, the dataset's labeller
/// of those event samplings), then judges the throws against `truth_of(source)` (a recording's
/// truth file, or the simulator's own records once it is done).
pub fn run_pass<S: EventSource>(
    source: &mut S,
    parts: &ChainParts,
    variants: &[Variant],
    label: &[Sampling],
    truth_of: impl Fn(&S) -> Vec<TruthThrow>,
) -> Result<PassResult, String> {
    let t0 = source.start_us().map_err(|e| e.to_string())?;
    let mut chains: Vec<RunningChain> = variants
        .iter()
        .map(|v| parts.chain(v).map(|c| c.start(t0)))
        .collect::<Result<_, _>>()?;
    for c in &mut chains {
        for t in truth_of(source) {
            c.expect(&t);
        }
    }
    let mut labeller = (!label.is_empty()).then(|| {
        MultiTracker::new(
            &parts.tracker,
            parts.line,
            parts.size.0,
            parts.size.1,
            label,
        )
    });
    let mut seen: HashSet<u32> = HashSet::new();
    for_each_window(source, t0, |chunk, t| {
        // The simulator states each throw's crossing from its first instant: the referee
        // learns it long before the robot's clock gets there.
        for s in &chunk.truth {
            if seen.insert(s.throw_id) {
                let tt = TruthThrow {
                    throw: s.throw_id,
                    t_cross_us: s.crossing_time_us,
                    y_cross_px: s.crossing_y_px as f64,
                    z_cross_m: Some(s.crossing_z_m as f64),
                };
                for c in &mut chains {
                    c.expect(&tt);
                }
            }
        }
        for c in &mut chains {
            c.feed(chunk, t);
        }
        if let Some(l) = &mut labeller {
            l.push(&chunk.events);
        }
    })?;
    let judged = truth_of(source);
    let outcomes = variants
        .iter()
        .cloned()
        .zip(chains.into_iter().map(|c| c.finish(&judged)))
        .collect();
    let labelled = match labeller {
        Some(l) => label.iter().copied().zip(l.label()).collect(),
        None => vec![],
    };
    Ok(PassResult { outcomes, labelled })
}
