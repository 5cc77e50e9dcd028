//! Prediction accuracy along the trajectory: mean |ŷ_F − y_F| and |t̂_F − t_F| when 25, 50,
//! 75 and 90 % of each trajectory's samples have been seen (the seed's Fig. 3 in numbers).

use crate::dataset::Labelled;
use crate::endpoint::EndPointPredictor;

/// Fractions of a trajectory at which the error is reported.
pub const AT: [f64; 4] = [0.25, 0.50, 0.75, 0.90];

/// Errors at each fraction of `AT`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Accuracy {
    /// Trajectories measured.
    pub trajectories: usize,
    /// Mean |ŷ_F − y_F|, px, at 25/50/75/90 %.
    pub y_error_px: [f64; 4],
    /// Mean |t̂_F − t_F|, ms, at 25/50/75/90 %.
    pub t_error_ms: [f64; 4],
}

/// Runs `predictor` over every trajectory (reset before each) and measures.
pub fn measure(predictor: &mut dyn EndPointPredictor, items: &[Labelled]) -> Accuracy {
    let (mut ey, mut et, mut n) = ([0.0; 4], [0.0; 4], 0usize);
    for l in items {
        if l.samples.is_empty() {
            continue;
        }
        predictor.reset();
        let preds: Vec<_> = l
            .samples
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let mut s = *s;
                if k == 0 {
                    s.dt_us = 0;
                }
                predictor.step(&s)
            })
            .collect();
        for (j, f) in AT.iter().enumerate() {
            let k = ((f * preds.len() as f64).ceil() as usize).clamp(1, preds.len()) - 1;
            ey[j] += (preds[k].y_f_px - l.y_f_px).abs();
            et[j] += (preds[k].t_f_us - l.t_f_us).abs() as f64 / 1e3;
        }
        n += 1;
    }
    let d = n.max(1) as f64;
    Accuracy { trajectories: n, y_error_px: ey.map(|v| v / d), t_error_ms: et.map(|v| v / d) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::endpoint::{EndPoint, TrackInput};

    /// Predicts y_F = the current row: exact at the end of a flat trajectory.
    struct Current;
    impl EndPointPredictor for Current {
        fn reset(&mut self) {}
        fn step(&mut self, s: &TrackInput) -> EndPoint {
            EndPoint { y_f_px: s.y_px, t_f_us: s.t_us }
        }
        fn model_id(&self) -> u64 {
            0
        }
    }

    #[test]
    fn errors_are_taken_at_the_fraction_of_each_trajectory() {
        let samples: Vec<TrackInput> =
            (0..4).map(|k| TrackInput { trajectory: 1, t_us: k * 1000, dt_us: 1000, x_px: 0.0, y_px: k as f64 }).collect();
        let l = Labelled { trajectory: 1, samples, y_f_px: 3.0, t_f_us: 4000 };
        let a = measure(&mut Current, &[l]);
        // 25 % → sample 0 (y 0), 50 % → 1, 75 % → 2, 90 % → 3.
        assert_eq!(a.y_error_px, [3.0, 2.0, 1.0, 0.0]);
        assert_eq!(a.t_error_ms, [4.0, 3.0, 2.0, 1.0]);
    }
}
