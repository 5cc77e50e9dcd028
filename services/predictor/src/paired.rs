//! Whether one predictor is really ahead of another on the same throws: the difference of their
//! median end-point errors at each fraction of `accuracy::AT`, with a paired bootstrap 95 %
//! interval over the throws. On a few dozen real throws two close predictors' medians move by
//! half a pixel from one session to the next; an interval that holds 0 says the data cannot
//! tell them apart.

use crate::accuracy::{Errors, median};
use rand::{Rng, SeedableRng};

/// Resamples of the bootstrap: the 2.5 / 97.5 % quantiles move by under 0.05 px between seeds
/// on 60 field throws.
pub const RESAMPLES: usize = 2000;

/// `b` against `a` at one fraction of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MedianDifference {
    /// median |error| of `b` − median |error| of `a`, px (negative: `b` is ahead).
    pub px: f64,
    /// Paired bootstrap 95 % interval of that difference, px.
    pub interval_px: [f64; 2],
    /// Throws on which `b`'s error is smaller.
    pub b_ahead: usize,
    /// Throws on which `b`'s error is larger.
    pub b_behind: usize,
}

impl MedianDifference {
    /// Whether the interval excludes 0: one of the two is ahead beyond what resampling the
    /// throws moves.
    pub fn significant(&self) -> bool {
        self.interval_px[0] > 0.0 || self.interval_px[1] < 0.0
    }
}

/// `b`'s median |ŷ_F − y_F| against `a`'s at each fraction of `AT`, the two measured on the
/// same throws in the same order; None when they were not (different counts).
pub fn compare_y(a: &Errors, b: &Errors, seed: u64) -> Option<[MedianDifference; 4]> {
    let mut out = [MedianDifference {
        px: 0.0,
        interval_px: [0.0; 2],
        b_ahead: 0,
        b_behind: 0,
    }; 4];
    for (j, o) in out.iter_mut().enumerate() {
        let (ea, eb) = (a.y_px_at(j), b.y_px_at(j));
        if ea.len() != eb.len() || ea.is_empty() {
            return None;
        }
        *o = difference(ea, eb, seed.wrapping_add(j as u64));
    }
    Some(out)
}

/// The median difference of paired samples `b` − `a`, with its bootstrap interval.
fn difference(a: &[f64], b: &[f64], seed: u64) -> MedianDifference {
    let n = a.len();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let (mut ra, mut rb) = (vec![0.0; n], vec![0.0; n]);
    let mut diffs: Vec<f64> = (0..RESAMPLES)
        .map(|_| {
            for k in 0..n {
                let i = rng.random_range(0..n);
                ra[k] = a[i];
                rb[k] = b[i];
            }
            median(&rb) - median(&ra)
        })
        .filter(|d| d.is_finite())
        .collect();
    diffs.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if diffs.is_empty() {
            return f64::NAN;
        }
        diffs[((p * (diffs.len() - 1) as f64).round() as usize).min(diffs.len() - 1)]
    };
    MedianDifference {
        px: median(b) - median(a),
        interval_px: [q(0.025), q(0.975)],
        b_ahead: a.iter().zip(b).filter(|(x, y)| y < x).count(),
        b_behind: a.iter().zip(b).filter(|(x, y)| y > x).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Errors drawn from a fixed spread, as a predictor's would be.
    fn spread(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(0.0..10.0)).collect()
    }

    #[test]
    fn a_constant_shift_is_the_difference_and_its_whole_interval() {
        let a = spread(61, 1);
        let b: Vec<f64> = a.iter().map(|x| x + 0.75).collect();
        let d = difference(&a, &b, 3);
        assert!((d.px - 0.75).abs() < 1e-12, "{d:?}");
        // Every resample shifts by the same amount: the interval is the point.
        assert!((d.interval_px[0] - 0.75).abs() < 1e-12, "{d:?}");
        assert!((d.interval_px[1] - 0.75).abs() < 1e-12, "{d:?}");
        assert!(d.significant());
        assert_eq!((d.b_ahead, d.b_behind), (0, 61));
    }

    #[test]
    fn two_draws_of_the_same_spread_are_not_told_apart() {
        let (a, b) = (spread(60, 1), spread(60, 2));
        let d = difference(&a, &b, 3);
        assert!(!d.significant(), "{d:?}");
        // The interval is the bootstrap's, not a point: for 60 errors uniform on 0–10 px the
        // median's standard error is √(100/(4·60)) ≈ 0.65 px, so a difference of two such
        // medians spreads by about ±1.8 px at 95 % (paired on independent draws).
        let width = d.interval_px[1] - d.interval_px[0];
        assert!((1.5..6.0).contains(&width), "{d:?}");
    }

    #[test]
    fn different_throw_counts_are_not_compared() {
        let mut a = Errors::default();
        let b = Errors::default();
        a.push_y(&[1.0, 2.0, 3.0, 4.0]);
        assert!(compare_y(&a, &b, 1).is_none());
        assert!(compare_y(&Errors::default(), &b, 1).is_none());
    }
}
