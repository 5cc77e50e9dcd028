//! The seed's convergence test: γ, the mean rate of change of the predicted crossing height, and
//! t_conv, the first time γ falls below a threshold γ*.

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

    /// The seed's N for a sampling name (`events`, `events33hz`, `events10hz`; frames as events).
    pub fn default_n(sampling: &str) -> usize {
        match sampling {
            "events33hz" | "frames30hz" => 3,
            "events10hz" => 1,
            _ => 15,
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

/// The threshold on γ: reports the first time a trajectory's predictions converge.
///
/// γ itself comes with each prediction (the predictor computes it with the N of its sampling),
/// so the live planner, `evcatch replay` and the evaluation all judge the same numbers.
#[derive(Debug, Clone)]
pub struct ConvergenceTest {
    gamma_star: f64,
    t_conv_us: Option<i64>,
    last_gamma: f64,
}

impl ConvergenceTest {
    /// Converged when γ < `gamma_star` (px/s).
    pub fn new(gamma_star: f64) -> Self {
        ConvergenceTest {
            gamma_star,
            t_conv_us: None,
            last_gamma: f64::NAN,
        }
    }

    /// Forgets the trajectory.
    pub fn reset(&mut self) {
        self.t_conv_us = None;
        self.last_gamma = f64::NAN;
    }

    /// Takes γ of the prediction made at `t_us` (NaN until known); returns true exactly once, on
    /// the prediction where γ first falls below γ* (that prediction's time is t_conv).
    pub fn observe(&mut self, t_us: i64, gamma: f64) -> bool {
        self.last_gamma = gamma;
        if self.t_conv_us.is_none() && gamma < self.gamma_star {
            self.t_conv_us = Some(t_us);
            return true;
        }
        false
    }

    /// t_conv of the trajectory, once converged.
    pub fn t_conv_us(&self) -> Option<i64> {
        self.t_conv_us
    }

    /// The latest γ (NaN until known).
    pub fn gamma(&self) -> f64 {
        self.last_gamma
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
        assert_eq!(Gamma::default_n("events10hz"), 1);
        assert_eq!(Gamma::default_n("events33hz"), 3);
        assert_eq!(Gamma::default_n("events"), 15);
    }

    #[test]
    fn t_conv_is_the_first_prediction_below_the_threshold() {
        // Predictions every 10 ms settling on 150 px: differences 40, 20, 10, 5, 2, 1, 0 px →
        // rates 4000, 2000, 1000, 500, 200, 100, 0 px/s; N = 2 means: 3000, 1500, 750, 350, 150, 50.
        let ys = [100.0, 140.0, 160.0, 170.0, 175.0, 177.0, 178.0, 178.0];
        let mut g = Gamma::new(2);
        let mut c = ConvergenceTest::new(200.0);
        let mut fired = vec![];
        for (i, y) in ys.iter().enumerate() {
            let t = i as i64 * 10_000;
            if c.observe(t, g.push(t, *y)) {
                fired.push(i);
            }
        }
        // γ after index 6 = (200 + 100)/2 = 150 < 200: the first below γ*.
        assert_eq!(fired, vec![6]);
        assert_eq!(c.t_conv_us(), Some(60_000));
        assert!((c.gamma() - 50.0).abs() < 1e-9);
        c.reset();
        assert_eq!(c.t_conv_us(), None);
        assert!(c.gamma().is_nan());
    }

    #[test]
    fn n_one_reacts_to_a_single_change() {
        let mut g = Gamma::new(1);
        let mut c = ConvergenceTest::new(10.0);
        let mut push = |t: i64, y: f64| c.observe(t, g.push(t, y));
        assert!(!push(0, 50.0), "γ unknown (NaN) never converges");
        assert!(!push(100_000, 52.0), "20 px/s");
        assert!(push(200_000, 52.5), "5 px/s");
        assert!(!push(300_000, 52.5), "fires once");
    }
}
