//! γ, the seed's convergence measure: the mean rate of change of the predicted crossing height
//! over the last N predictions. The predictor computes it (with the N of the track's sampling)
//! and publishes it with each prediction; the planner's convergence test only compares it with
//! γ*, so live, replay and evaluation judge the same numbers.

use ipc_schema::Sampling;
use std::collections::VecDeque;

/// γ(i) = mean over the last N predictions of |ŷ_F(j) − ŷ_F(j−1)| / (t(j) − t(j−1)), px/s.
#[derive(Debug, Clone)]
pub struct Gamma {
    n: usize,
    rates: VecDeque<f64>,
    last: Option<(i64, f64)>,
}

impl Gamma {
    /// γ over the last `n` changes (the seed: 15 for events, 3 at 33 Hz, 1 at 10 Hz).
    pub fn new(n: usize) -> Self {
        Gamma {
            n: n.max(1),
            rates: VecDeque::with_capacity(n.max(1) + 1),
            last: None,
        }
    }

    /// The seed's N for a sampling: 15 for the dense ones (spatial sampling, full rate, 60 Hz
    /// frames), 3 at 33 Hz and 30 Hz frames, 1 at 10 Hz.
    pub fn seed_n(sampling: Sampling) -> usize {
        match sampling {
            Sampling::Events33Hz | Sampling::Frames30Hz => 3,
            Sampling::Events10Hz => 1,
            Sampling::Full | Sampling::Events | Sampling::Frames60Hz => 15,
        }
    }

    /// N.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Forgets the trajectory.
    pub fn reset(&mut self) {
        self.rates.clear();
        self.last = None;
    }

    /// Takes the prediction made at `t_us`; returns γ once N changes are known (else NaN).
    /// A prediction at the same or an earlier time than the last one adds no rate (time must
    /// advance for a rate to exist) but becomes the new reference.
    pub fn push(&mut self, t_us: i64, y_f: f64) -> f64 {
        if let Some((t0, y0)) = self.last {
            let dt = (t_us - t0) as f64 * 1e-6;
            if dt > 0.0 && y_f.is_finite() && y0.is_finite() {
                self.rates.push_back((y_f - y0).abs() / dt);
                if self.rates.len() > self.n {
                    self.rates.pop_front();
                }
            }
        }
        self.last = Some((t_us, y_f));
        if self.rates.len() < self.n {
            f64::NAN
        } else {
            self.rates.iter().sum::<f64>() / self.n as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gamma_is_the_mean_rate_of_change_over_the_last_n() {
        let mut g = Gamma::new(2);
        assert!(g.push(0, 100.0).is_nan());
        assert!(g.push(100_000, 110.0).is_nan(), "one change known, N = 2");
        // rates 100 px/s and 50 px/s → 75.
        assert!((g.push(200_000, 115.0) - 75.0).abs() < 1e-9);
        // window slides: 50 and 0 → 25.
        assert!((g.push(300_000, 115.0) - 25.0).abs() < 1e-9);
        // Time standing still adds no rate.
        assert!((g.push(300_000, 500.0) - 25.0).abs() < 1e-9);
    }

    #[test]
    fn the_seed_n_follows_the_sampling() {
        assert_eq!(Gamma::seed_n(Sampling::Events10Hz), 1);
        assert_eq!(Gamma::seed_n(Sampling::Events33Hz), 3);
        assert_eq!(Gamma::seed_n(Sampling::Events), 15);
    }

    #[test]
    fn n_one_reacts_to_a_single_change() {
        let mut g = Gamma::new(1);
        assert!(g.push(0, 50.0).is_nan());
        assert!((g.push(100_000, 52.0) - 20.0).abs() < 1e-9);
        assert!((g.push(200_000, 52.5) - 5.0).abs() < 1e-9);
    }
}
