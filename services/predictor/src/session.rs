//! A predictor in service: resets on a new trajectory or after a silence, computes the
//! convergence measure γ, and remembers the trajectory in flight so a replacement process can
//! rebuild the same state (hot-swap).

use crate::endpoint::{EndPoint, EndPointPredictor, TrackInput};
use ipc_schema::{Prediction, Stamp, TrackSample};

/// State is dropped after this long without a sample (the seed: 2 s).
pub const RESET_AFTER_US: i64 = 2_000_000;

pub use crate::gamma::Gamma;

/// One answer of the session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// The end point.
    pub end: EndPoint,
    /// γ, px/s (NaN until N predictions).
    pub gamma: f64,
}

impl Answer {
    /// The wire prediction answering track sample `s` (numbered `sequence`, from predictor
    /// `generation` with weights `model_id`, computed in `compute_ns`), unstamped: the one place
    /// an answer's fields are copied — ŷ_F and γ become f32 here — used by the predictor shell
    /// and the offline chain alike, so a planner sees the same values in both.
    pub fn to_prediction(
        &self,
        s: &TrackSample,
        sequence: u64,
        generation: u32,
        model_id: u64,
        compute_ns: u32,
    ) -> Prediction {
        Prediction {
            stamp: Stamp {
                data_time_us: s.t_us,
                publish_time_ns: 0,
            },
            sequence,
            track_sequence: s.sequence,
            trajectory_id: s.trajectory_id,
            generation,
            t_f_us: self.end.t_f_us,
            model_id,
            y_f_px: self.end.y_f_px as f32,
            gamma: self.gamma as f32,
            compute_ns,
            _pad: [0; 4],
        }
    }
}

/// A predictor plus the rules around it.
pub struct Session {
    predictor: Box<dyn EndPointPredictor + Send>,
    gamma: Gamma,
    gamma_n: Option<usize>,
    trajectory: Option<u32>,
    last_t_us: i64,
    history: Vec<TrackInput>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("trajectory", &self.trajectory)
            .field("history", &self.history.len())
            .finish()
    }
}

/// Samples of one trajectory kept for a hand-over (a 1.2 s throw at 1 kHz fits).
const HISTORY_CAP: usize = 8_192;

impl Session {
    /// A session around `predictor` with γ over the last `gamma_n` predictions, or — `None`,
    /// the default — over the seed's N for the sampling each trajectory's samples carry (so a
    /// 10 Hz track gets N = 1 whichever predictor answers it, live or offline).
    pub fn new(predictor: Box<dyn EndPointPredictor + Send>, gamma_n: Option<usize>) -> Self {
        Session {
            predictor,
            gamma: Gamma::new(gamma_n.unwrap_or(15)),
            gamma_n,
            trajectory: None,
            last_t_us: i64::MIN,
            history: Vec::with_capacity(HISTORY_CAP),
        }
    }

    /// The model id.
    pub fn model_id(&self) -> u64 {
        self.predictor.model_id()
    }

    /// The samples of the trajectory in flight (what a replacement must replay).
    pub fn history(&self) -> &[TrackInput] {
        &self.history
    }

    fn restart(&mut self, s: &TrackInput) {
        self.predictor.reset();
        self.gamma = Gamma::new(self.gamma_n.unwrap_or_else(|| Gamma::seed_n(s.sampling)));
        self.history.clear();
        self.trajectory = Some(s.trajectory);
    }

    /// Predicts for one sample, resetting first on a new trajectory or a silence of 2 s.
    pub fn step(&mut self, s: &TrackInput) -> Answer {
        if self.trajectory != Some(s.trajectory) || s.t_us - self.last_t_us > RESET_AFTER_US {
            self.restart(s);
        }
        self.last_t_us = s.t_us;
        let mut input = *s;
        if self.history.is_empty() {
            input.dt_us = 0;
        }
        if self.history.len() < HISTORY_CAP {
            self.history.push(input);
        }
        let end = self.predictor.step(&input);
        let gamma = self.gamma.push(s.t_us, end.y_f_px);
        Answer { end, gamma }
    }

    /// Rebuilds the state of a trajectory in flight from its samples (hot-swap hand-over):
    /// afterwards the session answers the next sample exactly as the old one would.
    pub fn rebuild(&mut self, samples: &[TrackInput]) -> Option<Answer> {
        let mut last = None;
        for s in samples {
            last = Some(self.step(s));
        }
        last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A predictor that counts steps since its last reset (y_F = steps).
    struct Counter(u32);
    impl EndPointPredictor for Counter {
        fn reset(&mut self) {
            self.0 = 0;
        }
        fn step(&mut self, s: &TrackInput) -> EndPoint {
            self.0 += 1;
            EndPoint {
                y_f_px: self.0 as f64,
                t_f_us: s.t_us,
            }
        }
        fn model_id(&self) -> u64 {
            7
        }
    }

    fn s(traj: u32, t_us: i64) -> TrackInput {
        TrackInput {
            trajectory: traj,
            t_us,
            dt_us: 1000,
            x_px: 0.0,
            y_px: 0.0,
            sampling: ipc_schema::Sampling::Events,
        }
    }

    #[test]
    fn resets_on_a_new_trajectory_and_after_two_seconds_of_silence() {
        let mut ss = Session::new(Box::new(Counter(0)), Some(1));
        assert_eq!(ss.step(&s(1, 0)).end.y_f_px, 1.0);
        assert_eq!(ss.step(&s(1, 1000)).end.y_f_px, 2.0);
        assert_eq!(ss.step(&s(2, 2000)).end.y_f_px, 1.0, "new trajectory");
        assert_eq!(ss.step(&s(2, 2_003_000)).end.y_f_px, 1.0, "silence > 2 s");
        assert_eq!(ss.history().len(), 1);
        assert_eq!(
            ss.history()[0].dt_us,
            0,
            "the first sample after a reset has dt = 0"
        );
    }

    #[test]
    fn rebuilding_from_history_reproduces_the_next_answer() {
        let mut a = Session::new(Box::new(Counter(0)), Some(3));
        for t in 0..10 {
            a.step(&s(4, t * 1000));
        }
        let mut b = Session::new(Box::new(Counter(0)), Some(3));
        b.rebuild(a.history());
        assert_eq!(a.step(&s(4, 10_000)), b.step(&s(4, 10_000)));
    }
}
