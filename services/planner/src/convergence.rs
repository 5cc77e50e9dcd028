//! The seed's convergence test: t_conv, the first time γ (the mean rate of change of the
//! predicted crossing height, computed by the predictor and carried by each prediction) falls
//! below a threshold γ*.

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
    fn t_conv_is_the_first_prediction_below_the_threshold() {
        // γ of predictions every 10 ms settling on 150 px with N = 2 (rates 4000, 2000, 1000,
        // 500, 200, 100, 0 px/s): unknown twice, then 3000, 1500, 750, 350, 150, 50.
        let gammas = [
            f64::NAN,
            f64::NAN,
            3000.0,
            1500.0,
            750.0,
            350.0,
            150.0,
            50.0,
        ];
        let mut c = ConvergenceTest::new(200.0);
        let mut fired = vec![];
        for (i, g) in gammas.iter().enumerate() {
            if c.observe(i as i64 * 10_000, *g) {
                fired.push(i);
            }
        }
        assert_eq!(
            fired,
            vec![6],
            "150 is the first γ below γ* = 200, and it fires once"
        );
        assert_eq!(c.t_conv_us(), Some(60_000));
        assert!((c.gamma() - 50.0).abs() < 1e-9);
        c.reset();
        assert_eq!(c.t_conv_us(), None);
        assert!(c.gamma().is_nan());
    }

    #[test]
    fn an_unknown_gamma_never_converges() {
        let mut c = ConvergenceTest::new(10.0);
        assert!(!c.observe(0, f64::NAN));
        assert!(!c.observe(1, 20.0));
        assert!(c.observe(2, 5.0));
        assert!(!c.observe(3, 5.0), "fires once");
    }
}
