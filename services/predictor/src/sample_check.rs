//! Validation of track samples before they reach a model.

use ipc_schema::{Sampling, TrackSample};

/// Why a track sample was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleProblem {
    /// x or y is NaN or infinite.
    NotFinite,
    /// The sampling code is unknown.
    UnknownSampling(u8),
    /// Earlier than the previous sample of the same trajectory.
    TimeBackwards,
    /// `dt_us` is negative.
    NegativeDt,
}

/// Checks a stream of track samples.
#[derive(Debug, Clone, Default)]
pub struct SampleCheck {
    last: Option<(u32, i64)>,
}

impl SampleCheck {
    /// A checker that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Accepts or rejects one sample (a rejected sample does not move the clock).
    pub fn check(&mut self, s: &TrackSample) -> Result<Sampling, SampleProblem> {
        if !s.x_px.is_finite() || !s.y_px.is_finite() {
            return Err(SampleProblem::NotFinite);
        }
        let sampling = Sampling::try_from(s.sampling)
            .map_err(|_| SampleProblem::UnknownSampling(s.sampling))?;
        if s.dt_us < 0 {
            return Err(SampleProblem::NegativeDt);
        }
        if let Some((traj, t)) = self.last
            && traj == s.trajectory_id
            && s.t_us < t
        {
            return Err(SampleProblem::TimeBackwards);
        }
        self.last = Some((s.trajectory_id, s.t_us));
        Ok(sampling)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(traj: u32, t_us: i64, x: f32) -> TrackSample {
        TrackSample {
            trajectory_id: traj,
            t_us,
            x_px: x,
            y_px: 10.0,
            sampling: 1,
            ..Default::default()
        }
    }

    #[test]
    fn rejects_nan_unknown_codes_and_time_going_backwards() {
        let mut c = SampleCheck::new();
        assert_eq!(c.check(&sample(1, 100, 5.0)), Ok(Sampling::Events));
        assert_eq!(
            c.check(&sample(1, 50, 5.0)),
            Err(SampleProblem::TimeBackwards)
        );
        assert_eq!(
            c.check(&sample(1, 150, f32::NAN)),
            Err(SampleProblem::NotFinite)
        );
        let mut bad = sample(1, 200, 1.0);
        bad.sampling = 99;
        assert_eq!(c.check(&bad), Err(SampleProblem::UnknownSampling(99)));
        // A new trajectory may start at any time.
        assert!(c.check(&sample(2, 10, 1.0)).is_ok());
    }
}
