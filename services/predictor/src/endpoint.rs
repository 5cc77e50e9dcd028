//! The interface every end-point predictor implements (LSTM and physics baseline alike).

use ipc_schema::{Sampling, TrackSample};

/// One track sample as a predictor sees it (pixels, µs; the sensor's time base).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackInput {
    /// Trajectory id; a new id starts a new trajectory.
    pub trajectory: u32,
    /// Time of the position, µs.
    pub t_us: i64,
    /// Time since the previous sample of the trajectory, µs (0 for the first).
    pub dt_us: i64,
    /// Column of the ball centre.
    pub x_px: f64,
    /// Row of the ball centre (grows downwards).
    pub y_px: f64,
    /// How the track was sampled (sets γ's window, and a model must match it).
    pub sampling: Sampling,
}

impl From<&TrackSample> for TrackInput {
    /// The wire sample as a predictor sees it; an unknown sampling code reads as `events` (the
    /// sample check has refused unknown codes before this is called).
    fn from(s: &TrackSample) -> Self {
        TrackInput {
            trajectory: s.trajectory_id,
            t_us: s.t_us,
            dt_us: s.dt_us,
            x_px: s.x_px as f64,
            y_px: s.y_px as f64,
            sampling: Sampling::try_from(s.sampling).unwrap_or(Sampling::Events),
        }
    }
}

/// A prediction of where and when the ball centre crosses the interception column.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndPoint {
    /// Row at the crossing, pixels.
    pub y_f_px: f64,
    /// Time of the crossing, µs (same time base as the input).
    pub t_f_us: i64,
}

/// A stateful end-point predictor fed one track sample at a time.
pub trait EndPointPredictor {
    /// Forgets the trajectory in flight.
    fn reset(&mut self);
    /// Takes the next sample of the current trajectory and predicts the end point.
    /// The caller resets on a new trajectory id or a long silence (see `Session`).
    fn step(&mut self, s: &TrackInput) -> EndPoint;
    /// A stable identifier of the model (0 for models without weights).
    fn model_id(&self) -> u64;
}
