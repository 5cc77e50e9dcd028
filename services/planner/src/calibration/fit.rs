//! Fitting the two models to pairs: scaled least squares for the quadratic, a linearised start
//! refined by Levenberg–Marquardt for the homography, leave-one-height-out cross-validation, and
//! [`fit_best`]'s choice between them.

use super::model::{
    Calibration, CalibrationError, CalibrationModel, Fit, FitReport, ModelKind, Pair,
};
use nalgebra::{DMatrix, DVector};

/// Fewer pairs than this leave no redundancy over 3 coefficients.
const MIN_PAIRS: usize = 4;

/// Three coefficients need three distinct abscissae (and ordinates) to be determined.
const MIN_DISTINCT: usize = 3;

/// Rows closer than this are one row, px: a calibration reads rows to a tenth of a pixel at
/// best, and rows 10⁻⁷ px apart would "determine" a model of any steepness.
const SAME_ROW_PX: f64 = 0.01;
/// Heights closer than this are the same robot set point (a text round trip may perturb them).
const SAME_HEIGHT_M: f64 = 1e-9;

/// A design matrix with a smaller singular-value ratio is treated as rank-deficient.
const RANK_RATIO: f64 = 1e-12;

/// Cross-validated errors within this fraction of each other are reported as a near tie.
const NEAR_TIE: f64 = 0.02;

/// The origin named in errors of the slice-based functions.
const PAIRS_ORIGIN: &str = "pairs";

/// The checks every public entry point applies before fitting.
pub(super) fn check_pairs(pairs: &[Pair], origin: &str) -> Result<(), CalibrationError> {
    let data_err = |message: String| CalibrationError::Data {
        origin: origin.to_owned(),
        message,
    };
    if let Some((i, p)) = pairs
        .iter()
        .enumerate()
        .find(|(_, p)| !p.pixel_y.is_finite() || !p.robot_z_m.is_finite())
    {
        return Err(data_err(format!(
            "pair {i} ({}, {}) is not finite",
            p.pixel_y, p.robot_z_m
        )));
    }
    if pairs.len() < MIN_PAIRS {
        return Err(data_err(format!(
            "need at least {MIN_PAIRS} pairs, found {}",
            pairs.len()
        )));
    }
    let rows = count_distinct(pairs.iter().map(|p| p.pixel_y), SAME_ROW_PX);
    if rows < MIN_DISTINCT {
        return Err(data_err(format!(
            "need at least {MIN_DISTINCT} distinct pixel rows, found {rows}"
        )));
    }
    // With two heights only, the third coefficient would be fitted to pixel noise.
    let heights = count_distinct(pairs.iter().map(|p| p.robot_z_m), SAME_HEIGHT_M);
    if heights < MIN_DISTINCT {
        return Err(data_err(format!(
            "need at least {MIN_DISTINCT} distinct robot heights, found {heights}"
        )));
    }
    Ok(())
}

fn count_distinct(values: impl Iterator<Item = f64>, tol: f64) -> usize {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.windows(2).filter(|w| w[1] - w[0] > tol).count() + usize::from(!v.is_empty())
}

/// Least-squares quadratic `z = a·y² + b·y + c`.
pub fn fit_quadratic(pairs: &[Pair]) -> Result<Fit, CalibrationError> {
    fit_checked(ModelKind::Quadratic, pairs, PAIRS_ORIGIN)
}

/// Least-squares homography `z = (p·y + q)/(r·y + 1)` (true residual minimised); refused if its
/// denominator changes sign within the pairs' pixel rows.
pub fn fit_homography(pairs: &[Pair]) -> Result<Fit, CalibrationError> {
    fit_checked(ModelKind::Homography, pairs, PAIRS_ORIGIN)
}

/// Fits both models and keeps the one with the lower cross-validated error.
pub fn fit_best(pairs: &[Pair]) -> Result<Calibration, CalibrationError> {
    fit_best_named(pairs, PAIRS_ORIGIN)
}

fn fit_checked(kind: ModelKind, pairs: &[Pair], origin: &str) -> Result<Fit, CalibrationError> {
    check_pairs(pairs, origin)?;
    let model = fit_model(kind, pairs).map_err(|message| CalibrationError::Fit {
        origin: origin.to_owned(),
        model: kind,
        message,
    })?;
    Ok(evaluate(model, pairs))
}

fn evaluate(model: CalibrationModel, pairs: &[Pair]) -> Fit {
    let (mut sse, mut max_abs) = (0.0_f64, 0.0_f64);
    for p in pairs {
        let e = p.robot_z_m - model.height_m(p.pixel_y);
        sse += e * e;
        max_abs = max_abs.max(e.abs());
    }
    Fit {
        model,
        rms_m: (sse / pairs.len() as f64).sqrt(),
        max_abs_m: max_abs,
        n: pairs.len(),
    }
}

/// Fits without the public checks, so cross-validation folds (which may hold only two heights)
/// still get a model when the maths allows one.
fn fit_model(kind: ModelKind, pairs: &[Pair]) -> Result<CalibrationModel, String> {
    let rows = count_distinct(pairs.iter().map(|p| p.pixel_y), SAME_ROW_PX);
    if rows < MIN_DISTINCT {
        return Err(format!(
            "need at least {MIN_DISTINCT} distinct pixel rows, found {rows}"
        ));
    }
    let scale = Scale::of(pairs);
    match kind {
        ModelKind::Quadratic => fit_quadratic_model(pairs, &scale),
        ModelKind::Homography => fit_homography_model(pairs, &scale),
    }
}

/// Maps pixel rows onto `u ∈ [−1, 1]`: raw rows (~100–220) make the columns of `[y², y, 1]`
/// nearly parallel, which would cost most of the digits of the solution.
struct Scale {
    centre: f64,
    half: f64,
    range: [f64; 2],
}

impl Scale {
    fn of(pairs: &[Pair]) -> Scale {
        let lo = pairs
            .iter()
            .map(|p| p.pixel_y)
            .fold(f64::INFINITY, f64::min);
        let hi = pairs
            .iter()
            .map(|p| p.pixel_y)
            .fold(f64::NEG_INFINITY, f64::max);
        Scale {
            centre: 0.5 * (lo + hi),
            half: 0.5 * (hi - lo),
            range: [lo, hi],
        }
    }

    fn u(&self, y: f64) -> f64 {
        (y - self.centre) / self.half
    }
}

/// Minimum-norm least squares `a·x ≈ b`, refusing a rank-deficient `a`.
fn least_squares(a: DMatrix<f64>, b: &DVector<f64>) -> Result<DVector<f64>, String> {
    let svd = a
        .try_svd(true, true, f64::EPSILON, 10_000)
        .ok_or_else(|| "the singular value decomposition did not converge".to_owned())?;
    let s = &svd.singular_values;
    let (s_max, s_min) = (s.max(), s.min());
    // Written so that a NaN singular value also counts as rank-deficient.
    let well_posed = s_min > RANK_RATIO * s_max;
    if !well_posed {
        return Err("the pairs do not determine 3 coefficients (rank-deficient design)".to_owned());
    }
    let x = svd.solve(b, 0.0).map_err(str::to_owned)?;
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err("the solution is not finite".to_owned())
    }
}

fn fit_quadratic_model(pairs: &[Pair], s: &Scale) -> Result<CalibrationModel, String> {
    let n = pairs.len();
    let a = DMatrix::from_fn(n, 3, |i, j| {
        let u = s.u(pairs[i].pixel_y);
        [u * u, u, 1.0][j]
    });
    let z = DVector::from_fn(n, |i, _| pairs[i].robot_z_m);
    let x = least_squares(a, &z)?;
    let (al, be, ga) = (x[0], x[1], x[2]);
    // Expand α·u² + β·u + γ with u = (y − m)/h back into raw-row coefficients.
    let (m, h) = (s.centre, s.half);
    Ok(CalibrationModel::Quadratic {
        a: al / (h * h),
        b: be / h - 2.0 * al * m / (h * h),
        c: al * m * m / (h * h) - be * m / h + ga,
    })
}

/// Homography in scaled rows: `z = (P·u + Q)/(R·u + 1)`.
#[derive(Clone, Copy)]
struct ScaledHomography([f64; 3]);

impl ScaledHomography {
    fn eval(&self, u: f64) -> f64 {
        let [p, q, r] = self.0;
        (p * u + q) / (r * u + 1.0)
    }

    /// The denominator is 1 at the range centre (u = 0) and linear, so it keeps its sign over
    /// the observed rows iff it is positive at both ends.
    fn pole_free(&self, u_lo: f64, u_hi: f64) -> bool {
        let r = self.0[2];
        r * u_lo + 1.0 > 0.0 && r * u_hi + 1.0 > 0.0
    }

    fn sse(&self, us: &[f64], pairs: &[Pair]) -> f64 {
        us.iter()
            .zip(pairs)
            .map(|(&u, p)| (p.robot_z_m - self.eval(u)).powi(2))
            .sum()
    }
}

fn fit_homography_model(pairs: &[Pair], s: &Scale) -> Result<CalibrationModel, String> {
    let n = pairs.len();
    let us: Vec<f64> = pairs.iter().map(|p| s.u(p.pixel_y)).collect();
    let (u_lo, u_hi) = (s.u(s.range[0]), s.u(s.range[1]));
    let z = DVector::from_fn(n, |i, _| pairs[i].robot_z_m);

    // Linear start: z·(R·u + 1) = P·u + Q is linear in (P, Q, R); it minimises an error weighted
    // by the denominator, which the refinement below then corrects.
    let a = DMatrix::from_fn(n, 3, |i, j| [us[i], 1.0, -us[i] * pairs[i].robot_z_m][j]);
    let algebraic = ScaledHomography(least_squares(a, &z).map(|x| [x[0], x[1], x[2]])?);
    let mut starts = vec![algebraic];
    if !algebraic.pole_free(u_lo, u_hi) {
        // Noise can put the algebraic solution's pole among the rows although the data have
        // none; a straight line is a pole-free start the refinement can bend.
        let line = least_squares(DMatrix::from_fn(n, 2, |i, j| [us[i], 1.0][j]), &z)?;
        starts.push(ScaledHomography([line[0], line[1], 0.0]));
    }
    // The least-squares homography is the lowest-cost refinement; it is refused, not replaced
    // by a worse pole-free one, when its pole lies among the rows: then the data themselves ask
    // for a pole, and no homography is a usable calibration.
    let mut best: Option<(ScaledHomography, f64)> = None;
    for start in starts {
        let h = levenberg_marquardt(start, &us, pairs)?;
        let cost = h.sse(&us, pairs);
        if best.is_none_or(|(_, c)| cost < c) {
            best = Some((h, cost));
        }
    }
    let Some((h, _)) = best else {
        return Err("no starting point for the refinement".to_owned());
    };
    if !h.pole_free(u_lo, u_hi) {
        return Err(format!(
            "the denominator r·y + 1 changes sign at pixel row {:.2}, inside the rows [{}, {}]",
            s.centre - s.half / h.0[2],
            s.range[0],
            s.range[1]
        ));
    }

    // Back to raw rows: the denominator R·(y − m)/h + 1 is renormalised to 1 at y = 0.
    let [pp, qq, rr] = h.0;
    let (m, hw) = (s.centre, s.half);
    let d0 = 1.0 - rr * m / hw;
    if d0.abs() < 1e-9 {
        return Err(
            "the pole sits at pixel row 0, which the form (p·y + q)/(r·y + 1) cannot express"
                .to_owned(),
        );
    }
    let model = CalibrationModel::Homography {
        p: pp / hw / d0,
        q: (qq - pp * m / hw) / d0,
        r: rr / hw / d0,
    };
    check_pole(&model, s.range)?;
    Ok(model)
}

/// Minimises the true residual `z − model(u)` from `start` (Levenberg–Marquardt).
fn levenberg_marquardt(
    start: ScaledHomography,
    us: &[f64],
    pairs: &[Pair],
) -> Result<ScaledHomography, String> {
    const MAX_ITER: usize = 200;
    let n = pairs.len();
    let mut h = start;
    let mut cost = h.sse(us, pairs);
    if !cost.is_finite() {
        return Err("the initial homography does not evaluate".to_owned());
    }
    let mut lambda: f64 = 1e-3;
    for _ in 0..MAX_ITER {
        let [p, q, r] = h.0;
        let mut jac = DMatrix::zeros(n + 3, 3);
        let mut res = DVector::zeros(n + 3);
        for (i, (&u, pair)) in us.iter().zip(pairs).enumerate() {
            let d = r * u + 1.0;
            let f = (p * u + q) / d;
            jac[(i, 0)] = u / d;
            jac[(i, 1)] = 1.0 / d;
            jac[(i, 2)] = -u * f / d;
            res[i] = pair.robot_z_m - f;
        }
        let mut improved = false;
        while lambda < 1e12 {
            // Marquardt's damping scaled by each column's norm, appended as rows so the step is
            // still solved as least squares rather than via the squared normal equations.
            let mut aug = jac.clone();
            for j in 0..3 {
                let col = (0..n).map(|i| jac[(i, j)].powi(2)).sum::<f64>().sqrt();
                aug[(n + j, j)] = lambda.sqrt() * if col > 0.0 { col } else { 1.0 };
            }
            let step = least_squares(aug, &res)?;
            let cand = ScaledHomography([p + step[0], q + step[1], r + step[2]]);
            let cand_cost = cand.sse(us, pairs);
            if cand_cost.is_finite() && cand_cost <= cost {
                let gain = cost - cand_cost;
                let small_step =
                    step.norm() <= 1e-12 * (1.0 + DVector::from_row_slice(&h.0).norm());
                h = cand;
                cost = cand_cost;
                lambda = (lambda * 0.1).max(1e-12);
                improved = !(gain <= 1e-15 * cost || small_step);
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            // No step lowers the cost any more (or only negligibly): a minimum.
            return Ok(h);
        }
    }
    // The cost decreased at every step, so the last iterate is still the best one found.
    Ok(h)
}

/// Refuses a homography whose denominator vanishes at or between the ends of `range`.
pub(super) fn check_pole(model: &CalibrationModel, range: [f64; 2]) -> Result<(), String> {
    if let CalibrationModel::Homography { r, .. } = *model {
        let (d_lo, d_hi) = (r * range[0] + 1.0, r * range[1] + 1.0);
        // Zero (a pole exactly at an end row) counts as a sign change.
        let same_sign = d_lo * d_hi > 0.0;
        if !same_sign {
            return Err(format!(
                "the denominator r·y + 1 changes sign at pixel row {:.2}, inside the rows [{}, {}]",
                -1.0 / r,
                range[0],
                range[1]
            ));
        }
    }
    Ok(())
}

pub(super) fn fit_best_named(
    pairs: &[Pair],
    origin: &str,
) -> Result<Calibration, CalibrationError> {
    check_pairs(pairs, origin)?;
    let groups = height_groups(pairs);
    let scheme = if groups.len() == pairs.len() {
        "leave-one-out".to_owned()
    } else {
        format!("leave-one-height-out ({} folds)", groups.len())
    };

    struct Candidate {
        fit: Fit,
        cv: Result<f64, String>,
    }
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut failures: Vec<(ModelKind, String)> = Vec::new();
    for kind in [ModelKind::Quadratic, ModelKind::Homography] {
        match fit_model(kind, pairs) {
            Ok(model) => candidates.push(Candidate {
                fit: evaluate(model, pairs),
                cv: cross_validate(kind, pairs, &groups),
            }),
            Err(e) => failures.push((kind, e)),
        }
    }

    let with_cv: Vec<(usize, f64)> = candidates
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.cv.as_ref().ok().map(|&cv| (i, cv)))
        .collect();
    // Ties go to the later candidate, the homography: it is the physically motivated model.
    let pick_min = |items: &[(usize, f64)]| {
        items
            .iter()
            .copied()
            .reduce(|best, x| if x.1 <= best.1 { x } else { best })
    };
    let (chosen, reason) = match (candidates.len(), pick_min(&with_cv)) {
        (0, _) => {
            let why = |k: ModelKind| {
                failures
                    .iter()
                    .find(|f| f.0 == k)
                    .map(|f| f.1.clone())
                    .unwrap_or_default()
            };
            return Err(CalibrationError::NoModel {
                origin: origin.to_owned(),
                quadratic: why(ModelKind::Quadratic),
                homography: why(ModelKind::Homography),
            });
        }
        (1, _) => {
            let (kind, why) = failures
                .first()
                .map(|(k, w)| (k.name(), w.as_str()))
                .unwrap_or(("other model", "unknown"));
            (
                0,
                format!("the only model that could be fitted ({kind} failed: {why})"),
            )
        }
        (_, Some((i, cv))) if with_cv.len() == candidates.len() => {
            let others: Vec<String> = with_cv
                .iter()
                .filter(|&&(j, _)| j != i)
                .map(|&(j, c)| format!("{:.4} mm for {}", c * 1e3, candidates[j].fit.model.name()))
                .collect();
            let runner_up = with_cv
                .iter()
                .filter(|&&(j, _)| j != i)
                .map(|&(_, c)| c)
                .fold(f64::INFINITY, f64::min);
            // On near-linear data both models collapse to almost the same curve; say so, lest
            // the choice be read as evidence about the optics.
            let close = if runner_up - cv <= NEAR_TIE * cv {
                "; a near tie, both models fit equally well"
            } else {
                ""
            };
            (
                i,
                format!(
                    "lower {scheme} cross-validated error ({:.4} mm vs {}){close}",
                    cv * 1e3,
                    others.join(", ")
                ),
            )
        }
        (_, Some((i, _))) => {
            let why: Vec<String> = candidates
                .iter()
                .filter_map(|c| {
                    c.cv.as_ref()
                        .err()
                        .map(|e| format!("{}: {e}", c.fit.model.name()))
                })
                .collect();
            (
                i,
                format!(
                    "the only model with a {scheme} cross-validated error ({})",
                    why.join("; ")
                ),
            )
        }
        (_, None) => {
            let items: Vec<(usize, f64)> = candidates
                .iter()
                .enumerate()
                .map(|(i, c)| (i, c.fit.rms_m))
                .collect();
            let i = pick_min(&items).map_or(0, |x| x.0);
            (
                i,
                format!("lowest in-sample RMS; {scheme} cross-validation failed for every model"),
            )
        }
    };

    let range = Scale::of(pairs).range;
    Ok(Calibration {
        model: candidates[chosen].fit.model,
        fits: candidates
            .iter()
            .map(|c| FitReport {
                model: c.fit.model.kind(),
                rms_m: c.fit.rms_m,
                cv_rms_m: c.cv.as_ref().ok().copied(),
                max_abs_m: c.fit.max_abs_m,
                n: c.fit.n,
            })
            .collect(),
        reason,
        source: String::new(),
        valid_pixel_range: range,
    })
}

/// Indices of pairs taken at the same robot height: repeated acquisitions of one set point share
/// its height error and rows, so holding out only one of them would leak its twins into training.
fn height_groups(pairs: &[Pair]) -> Vec<Vec<usize>> {
    let mut idx: Vec<usize> = (0..pairs.len()).collect();
    idx.sort_by(|&i, &j| pairs[i].robot_z_m.total_cmp(&pairs[j].robot_z_m));
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut last = f64::NEG_INFINITY;
    for i in idx {
        let z = pairs[i].robot_z_m;
        match groups.last_mut() {
            Some(g) if z - last <= SAME_HEIGHT_M => g.push(i),
            _ => groups.push(vec![i]),
        }
        last = z;
    }
    groups
}

fn cross_validate(kind: ModelKind, pairs: &[Pair], groups: &[Vec<usize>]) -> Result<f64, String> {
    let mut held_out = vec![false; pairs.len()];
    let mut sse = 0.0;
    for g in groups {
        g.iter().for_each(|&i| held_out[i] = true);
        let train: Vec<Pair> = pairs
            .iter()
            .zip(&held_out)
            .filter(|(_, h)| !**h)
            .map(|(p, _)| *p)
            .collect();
        let model = fit_model(kind, &train).map_err(|e| {
            format!(
                "fold without z = {} m: {e}",
                g.first().map_or(f64::NAN, |&i| pairs[i].robot_z_m)
            )
        })?;
        sse += g
            .iter()
            .map(|&i| (pairs[i].robot_z_m - model.height_m(pairs[i].pixel_y)).powi(2))
            .sum::<f64>();
        g.iter().for_each(|&i| held_out[i] = false);
    }
    let cv = (sse / pairs.len() as f64).sqrt();
    if cv.is_finite() {
        Ok(cv)
    } else {
        Err("a fold's model has a pole at held-out rows".to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::super::file::read_pairs_csv;
    use super::super::synthetic::{Noise, heights, pinhole_pairs, steep_camera};
    use super::*;
    use std::path::{Path, PathBuf};

    fn coefficients(m: &CalibrationModel) -> [f64; 3] {
        match *m {
            CalibrationModel::Quadratic { a, b, c } => [a, b, c],
            CalibrationModel::Homography { p, q, r } => [p, q, r],
        }
    }

    #[test]
    fn pinhole_derivation_matches_ray_casting() {
        let cam = steep_camera();
        let (p, q, r) = cam.pqr();
        let model = CalibrationModel::Homography { p, q, r };
        for z in heights(12) {
            let y = cam.row(z);
            assert!(
                (0.0..240.0).contains(&y),
                "row {y} for z {z} is off the sensor"
            );
            assert!(
                (cam.cast(y) - z).abs() < 1e-12,
                "cast/row disagree at z = {z}"
            );
            assert!(
                (model.height_m(y) - z).abs() < 1e-12,
                "derived p, q, r disagree at z = {z}"
            );
        }
    }

    #[test]
    fn recovers_a_known_quadratic() {
        // z = a·y² + b·y + c from 0.6 m at row 100 down to ~0 at row 220, noise on z.
        let (a, b, c) = (-4e-6, -0.0037, 1.01);
        let sigma = 0.5e-3;
        let mut noise = Noise(7);
        let mut pairs = Vec::new();
        for i in 0..30 {
            let y = 100.0 + 120.0 * i as f64 / 29.0;
            for _ in 0..4 {
                pairs.push(Pair {
                    pixel_y: y,
                    robot_z_m: a * y * y + b * y + c + sigma * noise.gauss(),
                });
            }
        }
        let fit = fit_quadratic(&pairs).expect("quadratic fits");
        let [fa, fb, fc] = coefficients(&fit.model);
        // Theory for 120 pairs uniform in u ∈ [−1, 1]: sd(a) ≈ σ/(h²·√(n·4/45)) ≈ 1% of |a|.
        assert!(
            (fa - a).abs() < 0.05 * a.abs(),
            "a = {fa:e}, expected {a:e}"
        );
        assert!(
            fit.rms_m > 0.8 * sigma && fit.rms_m < 1.2 * sigma,
            "rms {} vs noise {sigma}",
            fit.rms_m
        );
        for i in 0..=24 {
            let y = 100.0 + 5.0 * i as f64;
            let err = fit.model.height_m(y) - (a * y * y + b * y + c);
            // Prediction sd is σ·√(3/n)·(≤1.6) ≈ 0.13 mm; 0.4 mm is ~3 sd.
            assert!(
                err.abs() < 0.4e-3,
                "prediction at row {y} off by {err:e} (b = {fb:e}, c = {fc})"
            );
        }
    }

    #[test]
    fn a_fit_as_noisy_as_the_catch_budget_is_doubted_and_a_good_one_is_not() {
        let pairs = |sigma: f64| {
            let mut noise = Noise(11);
            (0..60)
                .map(|i| {
                    let y = 100.0 + 2.0 * i as f64;
                    Pair {
                        pixel_y: y,
                        robot_z_m: 1.0 - 0.004 * y + sigma * noise.gauss(),
                    }
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(fit_best(&pairs(0.5e-3)).expect("fits").doubt(), None);
        let w = fit_best(&pairs(0.03))
            .expect("fits")
            .doubt()
            .expect("3 cm of noise is doubtful");
        assert!(
            w.contains("error is") && w.contains("check the pairs"),
            "{w}"
        );
    }

    #[test]
    fn recovers_a_pinhole_homography_and_prefers_it() {
        let cam = steep_camera();
        let (p, q, r) = cam.pqr();
        let sigma_px = 0.3;
        let pairs = pinhole_pairs(&cam, 12, 10, sigma_px, 42);
        let fit = fit_homography(&pairs).expect("homography fits");
        let [fp, fq, fr] = coefficients(&fit.model);
        assert!(
            (fr - r).abs() < 0.05 * r.abs(),
            "r = {fr:e}, expected {r:e}"
        );
        assert!(
            (fp - p).abs() < 0.05 * p.abs(),
            "p = {fp:e}, expected {p:e}"
        );
        assert!((fq - q).abs() < 0.05 * q.abs(), "q = {fq}, expected {q}");
        for z in heights(23) {
            let y = cam.row(z);
            let err = fit.model.height_m(y) - z;
            assert!(
                err.abs() < 1e-3,
                "prediction at row {y:.1} (z = {z}) off by {err:e}"
            );
        }
        // A least-squares optimum of the true residual: no small coefficient change lowers it
        // (the algebraic start alone would not pass this).
        let sse = |m: &CalibrationModel| {
            pairs
                .iter()
                .map(|p| (p.robot_z_m - m.height_m(p.pixel_y)).powi(2))
                .sum::<f64>()
        };
        let best = sse(&fit.model);
        for k in 0..3 {
            for sign in [-1.0, 1.0] {
                let mut c = [fp, fq, fr];
                c[k] *= 1.0 + sign * 1e-4;
                let moved = sse(&CalibrationModel::Homography {
                    p: c[0],
                    q: c[1],
                    r: c[2],
                });
                assert!(
                    moved >= best * (1.0 - 1e-9),
                    "coefficient {k} {sign:+} lowers the cost: {moved} < {best}"
                );
            }
        }
        // The residual is pixel noise seen through the local slope dz/dy.
        let slope_rms = (heights(12).iter().map(|&z| {
            let y = cam.row(z);
            ((cam.cast(y + 0.01) - cam.cast(y - 0.01)) / 0.02).powi(2)
        }))
        .sum::<f64>()
            / 12.0;
        let expected = sigma_px * slope_rms.sqrt();
        assert!(
            fit.rms_m > 0.8 * expected && fit.rms_m < 1.2 * expected,
            "rms {} vs {expected}",
            fit.rms_m
        );

        let cal = fit_best(&pairs).expect("fit_best");
        println!("{}", cal.summary());
        assert_eq!(cal.model.kind(), ModelKind::Homography, "{}", cal.summary());
        let q_cv = cal
            .fits
            .iter()
            .find(|f| f.model == ModelKind::Quadratic)
            .and_then(|f| f.cv_rms_m);
        let h_cv = cal
            .fits
            .iter()
            .find(|f| f.model == ModelKind::Homography)
            .and_then(|f| f.cv_rms_m);
        let (Some(q_cv), Some(h_cv)) = (q_cv, h_cv) else {
            panic!("both models need a CV error: {}", cal.summary())
        };
        assert!(
            q_cv > 2.0 * h_cv,
            "the perspective curve should defeat the quadratic: {}",
            cal.summary()
        );
        assert!(
            cal.reason.contains("leave-one-height-out (12 folds)"),
            "{}",
            cal.reason
        );
    }

    #[test]
    fn fit_best_keeps_a_strongly_curved_quadratic() {
        // A parabola bends symmetrically; a homography's curvature grows towards its pole, so it
        // cannot follow (its best RMS here is ~3 mm against 0.5 mm of noise).
        let mut noise = Noise(99);
        let pairs: Vec<Pair> = (0..120)
            .map(|i| {
                let y = 100.0 + 120.0 * (i / 4) as f64 / 29.0;
                let z = -2e-5 * (y - 160.0).powi(2) - 0.0045 * (y - 160.0) + 0.3;
                Pair {
                    pixel_y: y,
                    robot_z_m: z + 0.5e-3 * noise.gauss(),
                }
            })
            .collect();
        let cal = fit_best(&pairs).expect("fit_best");
        assert_eq!(cal.model.kind(), ModelKind::Quadratic, "{}", cal.summary());
        assert!(cal.reason.contains("leave-one-out"), "{}", cal.reason);
    }

    #[test]
    fn one_pair_per_height_uses_leave_one_out() {
        let cam = steep_camera();
        let pairs = pinhole_pairs(&cam, 40, 1, 0.3, 3);
        let cal = fit_best(&pairs).expect("fit_best");
        assert!(cal.reason.contains("leave-one-out"), "{}", cal.reason);
        assert_eq!(cal.fits.len(), 2);
    }

    #[test]
    fn homography_with_a_pole_among_the_rows_is_refused() {
        // z = 0.01/(y − 130): the pole at row 130 splits the data.
        let pairs: Vec<Pair> = [100.0, 110.0, 120.0, 140.0, 160.0, 180.0, 200.0]
            .iter()
            .map(|&y: &f64| Pair {
                pixel_y: y,
                robot_z_m: 0.01 / (y - 130.0),
            })
            .collect();
        let err = fit_homography(&pairs).expect_err("pole inside the range");
        assert!(
            err.to_string().contains("changes sign at pixel row 130.00"),
            "{err}"
        );
        // fit_best still returns the quadratic, saying why.
        let cal = fit_best(&pairs).expect("quadratic remains");
        assert_eq!(cal.model.kind(), ModelKind::Quadratic);
        assert!(cal.reason.contains("homography failed"), "{}", cal.reason);
    }

    #[test]
    fn field_sessions_calibrate_within_5_mm() {
        let dir = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../../shared/field/recordings"
        ));
        let dir = if dir.is_dir() {
            dir.to_path_buf()
        } else {
            PathBuf::from("/work/shared/field/recordings")
        };
        let Ok(entries) = std::fs::read_dir(&dir) else {
            println!("skipped: no field recordings at {}", dir.display());
            return;
        };
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("field-") && n.ends_with(".calib.csv"))
            })
            .collect();
        files.sort();
        if files.is_empty() {
            println!("skipped: no field-*.calib.csv in {}", dir.display());
            return;
        }
        println!("session      quadratic rms/cv/max (mm)   homography rms/cv/max (mm)   chosen");
        for file in &files {
            let cal = Calibration::load(file).expect("field calibration loads");
            let cell = |k: ModelKind| {
                let f = cal
                    .fits
                    .iter()
                    .find(|f| f.model == k)
                    .expect("both models fitted");
                assert!(f.rms_m < 5e-3, "{}: {k} rms {} m", file.display(), f.rms_m);
                format!(
                    "{:.3} / {} / {:.3}",
                    f.rms_m * 1e3,
                    f.cv_rms_m
                        .map_or("n/a".to_owned(), |v| format!("{:.3}", v * 1e3)),
                    f.max_abs_m * 1e3
                )
            };
            let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("?");
            let tie = if cal.reason.contains("near tie") {
                " (near tie)"
            } else {
                ""
            };
            let session = name.strip_suffix(".calib.csv").unwrap_or(name);
            println!(
                "{session:<12} {:<27} {:<28} {}{tie}",
                cell(ModelKind::Quadratic),
                cell(ModelKind::Homography),
                cal.model.name()
            );
            // The chosen model must reproduce the heights through the file's own rows.
            let pairs = read_pairs_csv(file).expect("pairs");
            assert!(pairs.iter().all(|p| cal.in_range(p.pixel_y)));
        }
    }

    #[test]
    fn fit_functions_check_slices() {
        let nan = [Pair {
            pixel_y: f64::NAN,
            robot_z_m: 0.1,
        }; 5];
        assert!(fit_quadratic(&nan).is_err_and(|e| e.to_string().contains("not finite")));
        assert!(fit_homography(&[]).is_err_and(|e| e.to_string().contains("at least 4 pairs")));
        let flat = [
            Pair {
                pixel_y: 100.0,
                robot_z_m: 0.1,
            },
            Pair {
                pixel_y: 100.0,
                robot_z_m: 0.2,
            },
        ];
        assert!(fit_best(&[flat[0], flat[1], flat[0], flat[1]]).is_err());
    }
}
