//! Prediction accuracy along the trajectory: mean |ŷ_F − y_F| and |t̂_F − t_F| when 25, 50,
//! 75 and 90 % of each trajectory's samples have been seen (the seed's Fig. 3 in numbers).

use crate::endpoint::EndPointPredictor;
use crate::labelled::Labelled;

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
    /// Median |ŷ_F − y_F|, px, at 25/50/75/90 % (robust to the odd throw a tracker cut).
    pub y_median_px: [f64; 4],
}

/// Runs `predictor` over every trajectory (reset before each) and measures.
pub fn measure(predictor: &mut dyn EndPointPredictor, items: &[Labelled]) -> Accuracy {
    let mut e = Errors::default();
    e.add(predictor, items);
    e.accuracy()
}

/// Absolute errors at the fractions of `AT`, gathered over several runs (one per predictor
/// fitted without a part of the throws, measured on that part) into one `Accuracy`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Errors {
    y_px: [Vec<f64>; 4],
    t_ms: [Vec<f64>; 4],
    trajectories: usize,
}

impl Errors {
    /// Adds `predictor`'s errors on `items` (reset before each trajectory).
    pub fn add(&mut self, predictor: &mut dyn EndPointPredictor, items: &[Labelled]) {
        let (ey, et, n) = errors_at(predictor, items, &AT);
        for j in 0..AT.len() {
            self.y_px[j].extend(&ey[j]);
            self.t_ms[j].extend(&et[j]);
        }
        self.trajectories += n;
    }

    /// The |ŷ_F − y_F| of every throw added, px, at fraction `AT[j]`, in the order added.
    pub fn y_px_at(&self, j: usize) -> &[f64] {
        &self.y_px[j]
    }

    /// Adds one throw's |ŷ_F − y_F| at the four fractions (tests of what reads them).
    #[cfg(test)]
    pub(crate) fn push_y(&mut self, y_px: &[f64; 4]) {
        for (v, e) in self.y_px.iter_mut().zip(y_px) {
            v.push(*e);
        }
        self.trajectories += 1;
    }

    /// Means and medians over everything added.
    pub fn accuracy(&self) -> Accuracy {
        Accuracy {
            trajectories: self.trajectories,
            y_error_px: [0, 1, 2, 3].map(|j| mean_std(&self.y_px[j]).0),
            t_error_ms: [0, 1, 2, 3].map(|j| mean_std(&self.t_ms[j]).0),
            y_median_px: [0, 1, 2, 3].map(|j| median(&self.y_px[j])),
        }
    }
}

/// Error statistics at one fraction of the trajectories.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CurvePoint {
    /// Fraction of each trajectory's samples seen (0–1].
    pub fraction: f64,
    /// Mean |ŷ_F − y_F|, px.
    pub y_mean_px: f64,
    /// Standard deviation of |ŷ_F − y_F|, px.
    pub y_std_px: f64,
    /// Median |ŷ_F − y_F|, px.
    pub y_median_px: f64,
    /// Mean |t̂_F − t_F|, ms.
    pub t_mean_ms: f64,
    /// Standard deviation of |t̂_F − t_F|, ms.
    pub t_std_ms: f64,
}

/// The error along the trajectory (the seed's Fig. 3).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Curve {
    /// Trajectories measured.
    pub trajectories: usize,
    /// One point per requested fraction.
    pub points: Vec<CurvePoint>,
    /// Every trajectory's errors at the fractions of `AT`, when the requested fractions hold
    /// them (else empty): for paired comparisons between curves of the same throws.
    #[serde(skip)]
    pub errors: Errors,
}

/// Runs `predictor` over every trajectory (reset before each) and takes the absolute errors
/// when `fractions` of its samples have been seen: sample ⌈f·n⌉ (1-based), so 100 % is the
/// last sample before the crossing. Mean and (population) standard deviation over trajectories.
pub fn curve(
    predictor: &mut dyn EndPointPredictor,
    items: &[Labelled],
    fractions: &[f64],
) -> Curve {
    let (ey, et, n) = errors_at(predictor, items, fractions);
    let points = fractions
        .iter()
        .enumerate()
        .map(|(j, &fraction)| {
            let ((y_mean_px, y_std_px), (t_mean_ms, t_std_ms)) =
                (mean_std(&ey[j]), mean_std(&et[j]));
            CurvePoint {
                fraction,
                y_mean_px,
                y_std_px,
                y_median_px: median(&ey[j]),
                t_mean_ms,
                t_std_ms,
            }
        })
        .collect();
    let mut errors = Errors::default();
    let found: Vec<usize> = AT
        .iter()
        .filter_map(|a| fractions.iter().position(|f| (f - a).abs() < 1e-9))
        .collect();
    if found.len() == AT.len() {
        for (k, &j) in found.iter().enumerate() {
            errors.y_px[k] = ey[j].clone();
            errors.t_ms[k] = et[j].clone();
        }
        errors.trajectories = n;
    }
    Curve {
        trajectories: n,
        points,
        errors,
    }
}

/// Per fraction, every trajectory's |ŷ_F − y_F| (px) and |t̂_F − t_F| (ms) at sample ⌈f·n⌉,
/// and how many trajectories had samples.
fn errors_at(
    predictor: &mut dyn EndPointPredictor,
    items: &[Labelled],
    fractions: &[f64],
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, usize) {
    let mut ey: Vec<Vec<f64>> = vec![vec![]; fractions.len()];
    let mut et: Vec<Vec<f64>> = vec![vec![]; fractions.len()];
    let mut n = 0;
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
        for (j, f) in fractions.iter().enumerate() {
            let k = ((f * preds.len() as f64).ceil() as usize).clamp(1, preds.len()) - 1;
            ey[j].push((preds[k].y_f_px - l.y_f_px).abs());
            et[j].push((preds[k].t_f_us - l.t_f_us).abs() as f64 / 1e3);
        }
        n += 1;
    }
    (ey, et, n)
}

/// The mean and population standard deviation (NaN for none).
fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt(),
    )
}

/// The median of the finite values (NaN for none).
pub(crate) fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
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
            EndPoint {
                y_f_px: s.y_px,
                t_f_us: s.t_us,
            }
        }
        fn model_id(&self) -> u64 {
            0
        }
    }

    /// A trajectory of `n` samples on row 0, 1 ms apart, crossing on row `y_f` as the last
    /// sample is taken.
    fn flat(id: u32, n: i64, y_f: f64) -> Labelled {
        Labelled {
            trajectory: id,
            samples: (0..n)
                .map(|k| TrackInput {
                    trajectory: id,
                    t_us: k * 1000,
                    dt_us: 1000,
                    x_px: k as f64,
                    y_px: 0.0,
                    sampling: ipc_schema::Sampling::Events,
                })
                .collect(),
            y_f_px: y_f,
            t_f_us: (n - 1) * 1000,
        }
    }

    #[test]
    fn errors_are_taken_at_the_fraction_of_each_trajectory() {
        let samples: Vec<TrackInput> = (0..4)
            .map(|k| TrackInput {
                trajectory: 1,
                t_us: k * 1000,
                dt_us: 1000,
                x_px: 0.0,
                y_px: k as f64,
                sampling: ipc_schema::Sampling::Events,
            })
            .collect();
        let l = Labelled {
            trajectory: 1,
            samples,
            y_f_px: 3.0,
            t_f_us: 4000,
        };
        let a = measure(&mut Current, &[l]);
        // 25 % → sample 0 (y 0), 50 % → 1, 75 % → 2, 90 % → 3.
        assert_eq!(a.y_error_px, [3.0, 2.0, 1.0, 0.0]);
        assert_eq!(a.t_error_ms, [4.0, 3.0, 2.0, 1.0]);
    }

    #[test]
    fn errors_gathered_in_parts_have_the_medians_of_the_whole() {
        // Flat trajectories ending 1, 2, 3 and 10 rows below their samples: the median of the
        // four is 2.5, which neither half's median (1.5 and 6.5) nor their mean (4) gives.
        let mk = |id, y_f| flat(id, 4, y_f);
        let mut e = Errors::default();
        e.add(&mut Current, &[mk(1, 1.0), mk(2, 10.0)]);
        e.add(&mut Current, &[mk(3, 2.0), mk(4, 3.0)]);
        let a = e.accuracy();
        assert_eq!(a.trajectories, 4);
        assert_eq!(a.y_median_px, [2.5; 4]);
        assert_eq!(a.y_error_px, [4.0; 4]);
        assert_eq!(
            a,
            measure(
                &mut Current,
                &[mk(1, 1.0), mk(2, 10.0), mk(3, 2.0), mk(4, 3.0)]
            )
        );
    }

    #[test]
    fn the_curve_gives_mean_and_spread_over_trajectories() {
        // Two flat trajectories ending 2 and 6 rows below their samples: at every fraction
        // the errors are 2 and 6 → mean 4, population std 2.
        let mk = |id, y_f| flat(id, 10, y_f);
        let c = curve(&mut Current, &[mk(1, 2.0), mk(2, 6.0)], &[0.1, 1.0]);
        assert_eq!(c.trajectories, 2);
        assert_eq!((c.points[0].y_mean_px, c.points[0].y_std_px), (4.0, 2.0));
        // 10 % → first sample (t 0, 9 ms early); 100 % → last (t 9 ms, exact).
        assert_eq!(
            (
                c.points[0].t_mean_ms,
                c.points[1].t_mean_ms,
                c.points[1].t_std_ms
            ),
            (9.0, 0.0, 0.0)
        );
        assert!(
            curve(&mut Current, &[], &[0.5]).points[0]
                .y_mean_px
                .is_nan()
        );
        // Without the fractions of AT among its points a curve keeps no per-throw errors;
        // with them, the same errors a measurement gathers.
        assert_eq!(c.errors, Errors::default());
        let items = [mk(1, 2.0), mk(2, 6.0), flat(3, 7, 1.0)];
        let with_at = curve(&mut Current, &items, &[0.1, 0.25, 0.5, 0.75, 0.9, 1.0]);
        let mut e = Errors::default();
        e.add(&mut Current, &items);
        assert_eq!(with_at.errors, e);
    }
}
