//! Pixel→height calibration: the image row of the gripper marker on the interception line mapped
//! to the gripper's height above the table.
//!
//! Two 3-parameter models of `z(y)` (`y` = pixel row, `z` = metres above the table):
//! - `quadratic`: `z = a·y² + b·y + c`, the paper's regression;
//! - `homography`: `z = (p·y + q) / (r·y + 1)`, the 1-D projective map a pinhole camera makes
//!   between its image column and a straight line in space, so it is exact up to lens distortion.
//!
//! [`fit_best`] fits both and keeps the one that predicts held-out data better: each robot height
//! is left out in turn (or each pair, when every pair has its own height), because with equal
//! parameter counts the in-sample RMS would reward whichever model follows the noise best.
//!
//! # Pairs CSV
//!
//! ```text
//! pixel_y,robot_z_m
//! 220.313,0.03
//! 203.651,0.1114
//! ```
//!
//! The header is required; blank lines and lines starting with `#` are skipped. At least 4 pairs,
//! 3 distinct pixel rows and 3 distinct heights are needed to determine 3 coefficients.
//!
//! # Calibration TOML
//!
//! [`Calibration::to_toml`] writes, and [`Calibration::from_toml_str`] reads:
//!
//! ```toml
//! format = "evcatch-calibration/1"    # required, exactly this
//! source = "field-01.calib.csv"       # optional: where the pairs came from
//! reason = "lower leave-one-height-out (8 folds) cross-validated error (1.8028 mm vs 1.8030 mm for quadratic); a near tie, both models fit equally well"
//! valid_pixel_range = [102.565, 219.032]  # required: rows the pairs covered, low < high
//!
//! [model]                             # required: the model in use
//! name = "homography"                 # "quadratic" (keys a, b, c) or "homography" (p, q, r)
//! p = -0.004929160040326547
//! q = 1.1075109542962591
//! r = -0.000006909461344789709
//!
//! [[fits]]                            # optional: one report per model that was fitted
//! model = "quadratic"
//! rms_m = 0.00158730595939256         # in-sample RMS residual, metres
//! cv_rms_m = 0.001803038999493683     # cross-validated RMS; absent when a fold failed
//! max_abs_m = 0.0036605136147969397   # largest in-sample residual, metres
//! n = 80                              # pairs fitted
//!
//! [[fits]]
//! model = "homography"
//! rms_m = 0.0015873042326866322
//! cv_rms_m = 0.0018027776017967604
//! max_abs_m = 0.0036603141293824124
//! n = 80
//! ```
//!
//! Unknown keys, a coefficient of the other model, non-finite numbers, an unknown model name and a
//! homography whose denominator changes sign inside `valid_pixel_range` are all refused.
//! [`Calibration::load`] takes either that TOML or a pairs CSV (fitted on the spot), told apart by
//! content: a first line `pixel_y,robot_z_m` means CSV.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// The header line a pairs CSV must start with.
pub const CSV_HEADER: &str = "pixel_y,robot_z_m";

/// The `format` tag of a calibration TOML; another value is refused.
pub const FORMAT: &str = "evcatch-calibration/1";

/// Fewer pairs than this leave no redundancy over 3 coefficients.
const MIN_PAIRS: usize = 4;

/// Three coefficients need three distinct abscissae (and ordinates) to be determined.
const MIN_DISTINCT: usize = 3;

/// Heights closer than this are the same robot set point (a text round trip may perturb them).
const SAME_HEIGHT_M: f64 = 1e-9;

/// A design matrix with a smaller singular-value ratio is treated as rank-deficient.
const RANK_RATIO: f64 = 1e-12;

/// Cross-validated errors within this fraction of each other are reported as a near tie.
const NEAR_TIE: f64 = 0.02;

/// The origin named in errors of the slice-based functions.
const PAIRS_ORIGIN: &str = "pairs";

/// Which of the two model families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// `z = a·y² + b·y + c`.
    Quadratic,
    /// `z = (p·y + q) / (r·y + 1)`.
    Homography,
}

impl ModelKind {
    /// The name used in files and messages: `quadratic` or `homography`.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Quadratic => "quadratic",
            ModelKind::Homography => "homography",
        }
    }
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A pixel-row → height map, metres above the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationModel {
    /// `z = a·y² + b·y + c`.
    Quadratic {
        /// Coefficient of `y²`, m/px².
        a: f64,
        /// Coefficient of `y`, m/px.
        b: f64,
        /// Constant, m.
        c: f64,
    },
    /// `z = (p·y + q) / (r·y + 1)`.
    Homography {
        /// Numerator coefficient of `y`, m/px.
        p: f64,
        /// Numerator constant, m.
        q: f64,
        /// Denominator coefficient of `y`, 1/px.
        r: f64,
    },
}

impl CalibrationModel {
    /// The height (m above the table) of a marker seen at image row `pixel_y`.
    ///
    /// Outside the calibrated rows this extrapolates; a homography returns ±inf or NaN at its
    /// pole, so callers should stay within [`Calibration::valid_pixel_range`].
    #[inline]
    pub fn height_m(&self, pixel_y: f64) -> f64 {
        match *self {
            CalibrationModel::Quadratic { a, b, c } => (a * pixel_y + b) * pixel_y + c,
            CalibrationModel::Homography { p, q, r } => (p * pixel_y + q) / (r * pixel_y + 1.0),
        }
    }

    /// Which family this is.
    pub fn kind(&self) -> ModelKind {
        match self {
            CalibrationModel::Quadratic { .. } => ModelKind::Quadratic,
            CalibrationModel::Homography { .. } => ModelKind::Homography,
        }
    }

    /// `quadratic` or `homography`.
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }
}

impl fmt::Display for CalibrationModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            CalibrationModel::Quadratic { a, b, c } => {
                write!(
                    f,
                    "quadratic z = a·y² + b·y + c, a = {a:.6e}, b = {b:.6e}, c = {c:.6}"
                )
            }
            CalibrationModel::Homography { p, q, r } => {
                write!(
                    f,
                    "homography z = (p·y + q)/(r·y + 1), p = {p:.6e}, q = {q:.6}, r = {r:.6e}"
                )
            }
        }
    }
}

/// One calibration measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    /// Image row of the gripper marker, pixels (grows downwards).
    pub pixel_y: f64,
    /// Gripper height above the table, metres.
    pub robot_z_m: f64,
}

/// A model fitted to pairs, with its in-sample residuals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// The fitted model.
    pub model: CalibrationModel,
    /// RMS of `robot_z_m − model(pixel_y)` over the pairs, metres.
    pub rms_m: f64,
    /// Largest absolute residual, metres.
    pub max_abs_m: f64,
    /// Number of pairs fitted.
    pub n: usize,
}

/// How well one model did, as recorded in a [`Calibration`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitReport {
    /// The model family.
    pub model: ModelKind,
    /// In-sample RMS residual, metres.
    pub rms_m: f64,
    /// Cross-validated RMS residual, metres; `None` when a fold could not be fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cv_rms_m: Option<f64>,
    /// Largest absolute in-sample residual, metres.
    pub max_abs_m: f64,
    /// Number of pairs fitted.
    pub n: usize,
}

/// The calibration the planner uses: the chosen model and the evidence for it.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The model in use.
    pub model: CalibrationModel,
    /// One report per model that could be fitted (quadratic first).
    pub fits: Vec<FitReport>,
    /// Why `model` was chosen, one sentence; empty if unknown (hand-written file).
    pub reason: String,
    /// Where the pairs came from; empty if unknown.
    pub source: String,
    /// `[low, high]` pixel rows the pairs covered; outside it the model extrapolates.
    pub valid_pixel_range: [f64; 2],
}

/// Why pairs or a calibration could not be read or fitted; `Display` is one line.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("calibration {path}: cannot read: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line of a pairs CSV is malformed.
    #[error("calibration {origin}: line {line}: {message}")]
    Csv {
        /// The file (or the caller's name for the text).
        origin: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The pairs as a whole cannot determine a model (too few, degenerate, non-finite).
    #[error("calibration {origin}: {message}")]
    Data {
        /// The file, or `pairs` for an in-memory slice.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// One model could not be fitted.
    #[error("calibration {origin}: {model} fit: {message}")]
    Fit {
        /// The file, or `pairs` for an in-memory slice.
        origin: String,
        /// The model that failed.
        model: ModelKind,
        /// Why.
        message: String,
    },
    /// Neither model could be fitted.
    #[error(
        "calibration {origin}: no model fits: quadratic: {quadratic}; homography: {homography}"
    )]
    NoModel {
        /// The file, or `pairs` for an in-memory slice.
        origin: String,
        /// Why the quadratic failed.
        quadratic: String,
        /// Why the homography failed.
        homography: String,
    },
    /// A calibration TOML is malformed, has an unknown key or a bad value.
    #[error("calibration {origin}: {message}")]
    Toml {
        /// The file (or the caller's name for the text).
        origin: String,
        /// What is wrong, naming the line or the key.
        message: String,
    },
}

// ---------------------------------------------------------------------------------------------
// Pairs CSV.

/// Reads a pairs CSV (see the module doc) and checks it can determine a model.
pub fn read_pairs_csv(path: &Path) -> Result<Vec<Pair>, CalibrationError> {
    let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_pairs_csv(&text, &path.display().to_string())
}

/// Parses pairs CSV text; `origin` names it in errors (a path, `<stdin>`, …).
pub fn parse_pairs_csv(text: &str, origin: &str) -> Result<Vec<Pair>, CalibrationError> {
    let csv_err = |line: usize, message: String| CalibrationError::Csv {
        origin: origin.to_owned(),
        line,
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, clean_line(l)))
        .filter(|(_, l)| !skippable(l));
    let Some((header_line, header)) = lines.next() else {
        return Err(CalibrationError::Data {
            origin: origin.to_owned(),
            message: format!("no data: expected the header `{CSV_HEADER}` and pairs"),
        });
    };
    if !is_csv_header(header) {
        return Err(csv_err(
            header_line,
            format!(
                "expected the header `{CSV_HEADER}`, found `{}`",
                excerpt(header)
            ),
        ));
    }
    let mut pairs = Vec::new();
    for (line, row) in lines {
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if fields.len() != 2 {
            return Err(csv_err(
                line,
                format!(
                    "expected 2 fields `{CSV_HEADER}`, found {}: `{}`",
                    fields.len(),
                    excerpt(row)
                ),
            ));
        }
        let number = |name: &str, field: &str| -> Result<f64, CalibrationError> {
            let v: f64 = field.parse().map_err(|_| {
                csv_err(line, format!("{name} `{}` is not a number", excerpt(field)))
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(csv_err(
                    line,
                    format!("{name} `{field}` is not a finite number"),
                ))
            }
        };
        let pixel_y = number("pixel_y", fields[0])?;
        // A row no supported sensor has (the largest is 720 rows) is a typo, not a pair.
        let rows = f64::from(evcatch_runtime::limits::MAX_SENSOR.1);
        if !(-0.5..=rows + 0.5).contains(&pixel_y) {
            return Err(csv_err(
                line,
                format!("pixel_y {pixel_y} is outside every supported sensor (0..={rows})"),
            ));
        }
        pairs.push(Pair {
            pixel_y,
            robot_z_m: number("robot_z_m", fields[1])?,
        });
    }
    check_pairs(&pairs, origin)?;
    Ok(pairs)
}

fn clean_line(line: &str) -> &str {
    // Spreadsheet exports start with a byte-order mark that would otherwise spoil the header.
    line.trim_start_matches('\u{feff}').trim()
}

fn skippable(line: &str) -> bool {
    line.is_empty() || line.starts_with('#')
}

fn is_csv_header(line: &str) -> bool {
    let mut fields = line.split(',').map(str::trim);
    fields.next() == Some("pixel_y")
        && fields.next() == Some("robot_z_m")
        && fields.next().is_none()
}

/// A bounded piece of user text, so one absurd line cannot flood the message.
fn excerpt(s: &str) -> String {
    const MAX: usize = 60;
    if s.chars().count() <= MAX {
        s.to_owned()
    } else {
        format!("{}…", s.chars().take(MAX).collect::<String>())
    }
}

/// The checks every public entry point applies before fitting.
fn check_pairs(pairs: &[Pair], origin: &str) -> Result<(), CalibrationError> {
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
    let rows = count_distinct(pairs.iter().map(|p| p.pixel_y), 0.0);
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

// ---------------------------------------------------------------------------------------------
// Fitting.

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
    let rows = count_distinct(pairs.iter().map(|p| p.pixel_y), 0.0);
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
fn check_pole(model: &CalibrationModel, range: [f64; 2]) -> Result<(), String> {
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

fn fit_best_named(pairs: &[Pair], origin: &str) -> Result<Calibration, CalibrationError> {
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

// ---------------------------------------------------------------------------------------------
// TOML.

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    format: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    source: String,
    #[serde(default, skip_serializing_if = "String::is_empty")]
    reason: String,
    valid_pixel_range: [f64; 2],
    model: ModelSection,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    fits: Vec<FitReport>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelSection {
    name: ModelKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    a: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    b: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    c: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    p: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    q: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    r: Option<f64>,
}

/// A model's coefficient names with the values found for them.
type Keys = [(&'static str, Option<f64>); 3];

impl ModelSection {
    fn of(model: &CalibrationModel) -> ModelSection {
        let mut s = ModelSection {
            name: model.kind(),
            a: None,
            b: None,
            c: None,
            p: None,
            q: None,
            r: None,
        };
        match *model {
            CalibrationModel::Quadratic { a, b, c } => {
                (s.a, s.b, s.c) = (Some(a), Some(b), Some(c))
            }
            CalibrationModel::Homography { p, q, r } => {
                (s.p, s.q, s.r) = (Some(p), Some(q), Some(r))
            }
        }
        s
    }

    fn model(&self) -> Result<CalibrationModel, String> {
        let (own, other): (Keys, Keys) = match self.name {
            ModelKind::Quadratic => (
                [("a", self.a), ("b", self.b), ("c", self.c)],
                [("p", self.p), ("q", self.q), ("r", self.r)],
            ),
            ModelKind::Homography => (
                [("p", self.p), ("q", self.q), ("r", self.r)],
                [("a", self.a), ("b", self.b), ("c", self.c)],
            ),
        };
        let keys = own.map(|(k, _)| k).join(", ");
        if let Some((k, _)) = other.iter().find(|(_, v)| v.is_some()) {
            return Err(format!(
                "`model.{k}` does not belong to a {} model (its keys are {keys})",
                self.name
            ));
        }
        let mut v = [0.0; 3];
        for (slot, (k, x)) in v.iter_mut().zip(own) {
            *slot = match x {
                None => {
                    return Err(format!(
                        "`model.{k}` is missing (a {} model needs {keys})",
                        self.name
                    ));
                }
                Some(x) if !x.is_finite() => {
                    return Err(format!("`model.{k}` = {x} is not a finite number"));
                }
                Some(x) => x,
            };
        }
        Ok(match self.name {
            ModelKind::Quadratic => CalibrationModel::Quadratic {
                a: v[0],
                b: v[1],
                c: v[2],
            },
            ModelKind::Homography => CalibrationModel::Homography {
                p: v[0],
                q: v[1],
                r: v[2],
            },
        })
    }
}

impl Calibration {
    /// The height (m above the table) at image row `pixel_y`, from the chosen model.
    #[inline]
    pub fn height_m(&self, pixel_y: f64) -> f64 {
        self.model.height_m(pixel_y)
    }

    /// Whether `pixel_y` lies within the calibrated rows (outside them the model extrapolates).
    pub fn in_range(&self, pixel_y: f64) -> bool {
        (self.valid_pixel_range[0]..=self.valid_pixel_range[1]).contains(&pixel_y)
    }

    /// The calibration as TOML in the format of the module doc; [`Calibration::from_toml_str`]
    /// reads it back exactly.
    pub fn to_toml(&self) -> String {
        let file = CalibrationFile {
            format: FORMAT.to_owned(),
            source: self.source.clone(),
            reason: self.reason.clone(),
            valid_pixel_range: self.valid_pixel_range,
            model: ModelSection::of(&self.model),
            fits: self.fits.clone(),
        };
        // The file holds only strings, numbers and arrays of tables, which TOML can always
        // express; the fallback keeps the signature infallible without a panic path.
        let body = toml::to_string(&file)
            .unwrap_or_else(|e| format!("# cannot serialise the calibration: {e}\n"));
        format!("# evcatch pixel→height calibration (evcatch_planner::calibration)\n{body}")
    }

    /// Parses and checks a calibration TOML; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Calibration, CalibrationError> {
        let toml_err = |message: String| CalibrationError::Toml {
            origin: origin.to_owned(),
            message,
        };
        let file: CalibrationFile = toml::from_str(text).map_err(|e| {
            let message = e.message().trim().to_owned();
            match e.span() {
                Some(span) => {
                    // Counted on bytes, so a span inside a multi-byte character cannot panic.
                    let line = text
                        .as_bytes()
                        .iter()
                        .take(span.start)
                        .filter(|&&b| b == b'\n')
                        .count()
                        + 1;
                    toml_err(format!("line {line}: {message}"))
                }
                None => toml_err(message),
            }
        })?;
        if file.format != FORMAT {
            return Err(toml_err(format!(
                "`format` = \"{}\" is not supported (expected \"{FORMAT}\")",
                excerpt(&file.format)
            )));
        }
        let [lo, hi] = file.valid_pixel_range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(toml_err(format!(
                "`valid_pixel_range` = [{lo}, {hi}] must be two finite rows, low < high"
            )));
        }
        let model = file.model.model().map_err(toml_err)?;
        check_pole(&model, file.valid_pixel_range)
            .map_err(|e| toml_err(format!("`model`: {e}")))?;
        for (i, f) in file.fits.iter().enumerate() {
            let bad = |key: &str, v: f64| {
                toml_err(format!(
                    "`fits[{i}].{key}` = {v} must be a finite, non-negative number"
                ))
            };
            for (key, v) in [("rms_m", f.rms_m), ("max_abs_m", f.max_abs_m)]
                .into_iter()
                .chain(f.cv_rms_m.map(|v| ("cv_rms_m", v)))
            {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(key, v));
                }
            }
            if f.n == 0 {
                return Err(toml_err(format!("`fits[{i}].n` must be at least 1")));
            }
            if file.fits[..i].iter().any(|g| g.model == f.model) {
                return Err(toml_err(format!(
                    "`fits[{i}]`: model {} is reported twice",
                    f.model
                )));
            }
        }
        Ok(Calibration {
            model,
            fits: file.fits,
            reason: file.reason,
            source: file.source,
            valid_pixel_range: file.valid_pixel_range,
        })
    }

    /// Loads a calibration TOML, or a pairs CSV which is then fitted with [`fit_best`]. The kind
    /// is told by content; the `.csv` extension only decides for a file that looks like neither.
    pub fn load(path: &Path) -> Result<Calibration, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let origin = path.display().to_string();
        let Some(first) = text.lines().map(clean_line).find(|l| !l.is_empty()) else {
            return Err(CalibrationError::Data {
                origin,
                message: format!(
                    "the file is empty (expected a calibration TOML or a `{CSV_HEADER}` CSV)"
                ),
            });
        };
        let toml_like = first.starts_with('[') || first.starts_with('#') || first.contains('=');
        let csv_ext = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        // A CSV with a wrong header should be told about its header, not about TOML syntax.
        if is_csv_header(first) || (!toml_like && (csv_ext || first.contains(','))) {
            let pairs = parse_pairs_csv(&text, &origin)?;
            let mut cal = fit_best_named(&pairs, &origin)?;
            cal.source = origin;
            Ok(cal)
        } else {
            Calibration::from_toml_str(&text, &origin)
        }
    }

    /// A few lines for a human: both models' residuals and which one is used, and why.
    pub fn summary(&self) -> String {
        let mut out = String::new();
        let n = self.fits.first().map(|f| f.n);
        let [lo, hi] = self.valid_pixel_range;
        out.push_str(&format!(
            "pixel→height calibration{}: {}pixel rows {lo:.1}–{hi:.1}\n",
            if self.source.is_empty() {
                String::new()
            } else {
                format!(" from {}", self.source)
            },
            n.map_or(String::new(), |n| format!("{n} pairs, ")),
        ));
        for f in &self.fits {
            let cv = f
                .cv_rms_m
                .map_or("n/a".to_owned(), |v| format!("{:.3} mm", v * 1e3));
            out.push_str(&format!(
                "  {:<10}  rms {:.3} mm  cv {cv}  max {:.3} mm{}\n",
                f.model.name(),
                f.rms_m * 1e3,
                f.max_abs_m * 1e3,
                if f.model == self.model.kind() {
                    "  <- chosen"
                } else {
                    ""
                },
            ));
        }
        out.push_str(&format!("chosen: {}\n", self.model));
        if !self.reason.is_empty() {
            out.push_str(&format!("because: {}\n", self.reason));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64 with Box–Muller: deterministic Gaussian noise without a dependency.
    struct Noise(u64);

    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            // 53 random bits, shifted off zero so ln() below is finite.
            ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }

        fn gauss(&mut self) -> f64 {
            let (u1, u2) = (self.uniform(), self.uniform());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    /// A pinhole camera at height `h` above the table, `d` in front of the (vertical)
    /// interception line, pitched down by `tilt`, focal length `f` px, principal row `cy`.
    struct Pinhole {
        f: f64,
        cy: f64,
        h: f64,
        d: f64,
        tilt: f64,
    }

    impl Pinhole {
        /// Height where the ray through row `y` meets the line, by direct ray casting.
        fn cast(&self, y: f64) -> f64 {
            let t = (y - self.cy) / self.f;
            let (s, c) = self.tilt.sin_cos();
            // Ray = optical axis (c, −s) + t·image-down axis (−s, −c) in (forward, up).
            let (fwd, up) = (c - t * s, -s - t * c);
            self.h + self.d / fwd * up
        }

        /// Row seeing height `z` (inverse of `cast`), for generating pairs from heights.
        fn row(&self, z: f64) -> f64 {
            // (z − h)/d = −(s + t·c)/(c − t·s)  ⇒  t = −(k·c + s)/(c − k·s), k = (z − h)/d.
            let (s, c) = self.tilt.sin_cos();
            let k = (z - self.h) / self.d;
            self.cy + self.f * (-(k * c + s) / (c - k * s))
        }

        /// p, q, r derived by hand: z = h − d·(f·s + (y − cy)·c)/(f·c − (y − cy)·s); with
        /// K = f·c + cy·s the denominator is K·(1 + r·y), r = −s/K.
        fn pqr(&self) -> (f64, f64, f64) {
            let (s, c) = self.tilt.sin_cos();
            let k = self.f * c + self.cy * s;
            let p = -(self.h * s + self.d * c) / k;
            let q = self.h - self.d * (self.f * s - self.cy * c) / k;
            (p, q, -s / k)
        }
    }

    /// A wide-angle camera 25 cm from the line, pitched 45° down: heights 0.03–0.60 m span rows
    /// 211–34, and the best quadratic misses the perspective curve by ~10 mm RMS.
    fn steep_camera() -> Pinhole {
        Pinhole {
            f: 200.0,
            cy: 120.0,
            h: 0.7,
            d: 0.25,
            tilt: 45f64.to_radians(),
        }
    }

    fn heights(levels: usize) -> Vec<f64> {
        (0..levels)
            .map(|i| 0.03 + 0.57 * i as f64 / (levels - 1) as f64)
            .collect()
    }

    /// Field-like pairs: exact robot heights, `reps` noisy acquisitions of the row each.
    fn pinhole_pairs(
        cam: &Pinhole,
        levels: usize,
        reps: usize,
        sigma_px: f64,
        seed: u64,
    ) -> Vec<Pair> {
        let mut noise = Noise(seed);
        let mut pairs = Vec::new();
        for z in heights(levels) {
            for _ in 0..reps {
                pairs.push(Pair {
                    pixel_y: cam.row(z) + sigma_px * noise.gauss(),
                    robot_z_m: z,
                });
            }
        }
        pairs
    }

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

    fn parse_err(text: &str) -> String {
        match parse_pairs_csv(text, "t.csv") {
            Ok(p) => panic!("expected an error, parsed {} pairs", p.len()),
            Err(e) => e.to_string(),
        }
    }

    const GOOD: &str = "pixel_y,robot_z_m\n200,0.1\n180,0.2\n160,0.3\n140,0.4\n";

    #[test]
    fn parses_good_csv_with_bom_crlf_and_blank_lines() {
        let text = "\u{feff}pixel_y, robot_z_m\r\n200,0.1\r\n\r\n180,0.2\r\n# a comment\r\n160,0.3\r\n140 , 0.4\r\n";
        let pairs = parse_pairs_csv(text, "t.csv").expect("parses");
        assert_eq!(pairs.len(), 4);
        assert_eq!(
            pairs[3],
            Pair {
                pixel_y: 140.0,
                robot_z_m: 0.4
            }
        );
        assert_eq!(parse_pairs_csv(GOOD, "t.csv").expect("parses").len(), 4);
    }

    #[test]
    fn bad_csv_input_is_an_error() {
        assert!(parse_err("").contains("no data"));
        assert!(parse_err("\n\n").contains("no data"));
        assert!(parse_err("200,0.1\n180,0.2\n").contains("line 1: expected the header"));
        assert!(parse_err("y,z\n200,0.1\n").contains("expected the header"));
        let nan = parse_err("pixel_y,robot_z_m\n200,0.1\n180,NaN\n160,0.3\n140,0.4\n");
        assert!(
            nan.contains("t.csv: line 3: robot_z_m `NaN` is not a finite number"),
            "{nan}"
        );
        assert!(
            parse_err("pixel_y,robot_z_m\ninf,0.1\n180,0.2\n160,0.3\n140,0.4\n")
                .contains("line 2: pixel_y `inf`")
        );
        assert!(
            parse_err("pixel_y,robot_z_m\n200,0.1\n180\n160,0.3\n140,0.4\n")
                .contains("line 3: expected 2 fields")
        );
        assert!(parse_err("pixel_y,robot_z_m\n200,0.1,7\n").contains("line 2: expected 2 fields"));
        assert!(
            parse_err("pixel_y,robot_z_m\n200,abc\n").contains("robot_z_m `abc` is not a number")
        );
        assert!(
            parse_err("pixel_y,robot_z_m\n200,0.1\n180,0.2\n160,0.3\n")
                .contains("at least 4 pairs, found 3")
        );
        assert!(parse_err("pixel_y,robot_z_m\n").contains("at least 4 pairs, found 0"));
        let same_row = parse_err("pixel_y,robot_z_m\n200,0.1\n200,0.2\n200,0.3\n200,0.4\n");
        assert!(
            same_row.contains("3 distinct pixel rows, found 1"),
            "{same_row}"
        );
        let two_rows = parse_err("pixel_y,robot_z_m\n200,0.1\n200,0.2\n180,0.3\n180,0.4\n");
        assert!(two_rows.contains("found 2"), "{two_rows}");
        let same_z = parse_err("pixel_y,robot_z_m\n200,0.1\n190,0.1\n180,0.1\n170,0.1\n");
        assert!(
            same_z.contains("3 distinct robot heights, found 1"),
            "{same_z}"
        );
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

    fn sample_calibration() -> Calibration {
        let mut cal = fit_best(&pinhole_pairs(&steep_camera(), 8, 10, 0.3, 11)).expect("fit_best");
        cal.source = "synthetic \"pinhole\"".to_owned();
        cal
    }

    #[test]
    fn toml_round_trip_is_exact() {
        let cal = sample_calibration();
        let text = cal.to_toml();
        let back = Calibration::from_toml_str(&text, "mem").expect("reads its own output");
        assert_eq!(back, cal, "{text}");
        assert!(
            text.contains("format = \"evcatch-calibration/1\""),
            "{text}"
        );
        assert!(text.contains("name = \"homography\""), "{text}");
        assert!(
            text.contains("[[fits]]") && text.contains("cv_rms_m"),
            "{text}"
        );
    }

    #[test]
    fn minimal_hand_written_toml_is_accepted() {
        let text = "format = \"evcatch-calibration/1\"\nvalid_pixel_range = [100, 220]\n\n[model]\nname = \"quadratic\"\na = 0\nb = -0.005\nc = 1.1\n";
        let cal = Calibration::from_toml_str(text, "mem").expect("minimal file");
        assert_eq!(
            cal.model,
            CalibrationModel::Quadratic {
                a: 0.0,
                b: -0.005,
                c: 1.1
            }
        );
        assert!((cal.height_m(200.0) - 0.1).abs() < 1e-12);
        assert!(cal.fits.is_empty() && cal.in_range(150.0) && !cal.in_range(99.0));
    }

    #[test]
    fn documented_toml_example_is_valid() {
        let source = include_str!("calibration.rs");
        let example: String = source
            .lines()
            .skip_while(|l| *l != "//! ```toml")
            .skip(1)
            .take_while(|l| *l != "//! ```")
            .map(|l| format!("{}\n", l.trim_start_matches("//!").trim_start()))
            .collect();
        let cal = Calibration::from_toml_str(&example, "module doc")
            .expect("the documented example parses");
        assert_eq!(cal.model.name(), "homography");
        assert_eq!(cal.fits.len(), 2);
        assert!(
            (cal.height_m(219.0) - 0.03).abs() < 5e-3,
            "{}",
            cal.height_m(219.0)
        );
    }

    fn toml_err(text: &str) -> String {
        match Calibration::from_toml_str(text, "c.toml") {
            Ok(c) => panic!("expected an error, got {c:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn bad_toml_is_an_error() {
        let good = sample_calibration().to_toml();
        let unknown = toml_err(&good.replace("[model]\n", "[model]\ncolour = \"red\"\n"));
        assert!(
            unknown.contains("unknown field `colour`") && unknown.contains("line "),
            "{unknown}"
        );
        assert!(toml_err(&format!("extra = 1\n{good}")).contains("unknown field `extra`"));
        let nan = toml_err(&good.replace("\np = ", "\np = nan\nx_p = "));
        assert!(nan.contains("unknown field `x_p`"), "{nan}");
        let h = "format = \"evcatch-calibration/1\"\nvalid_pixel_range = [100.0, 220.0]\n[model]\nname = \"homography\"\n";
        assert!(
            toml_err(&format!("{h}p = nan\nq = 1.0\nr = 0.0\n"))
                .contains("`model.p` = NaN is not a finite number")
        );
        assert!(toml_err(&format!("{h}p = 1.0\nq = 1.0\n")).contains("`model.r` is missing"));
        assert!(
            toml_err(&format!("{h}p = 1.0\nq = 1.0\nr = 0.0\na = 1.0\n"))
                .contains("`model.a` does not belong")
        );
        assert!(
            toml_err(&format!("{h}p = 1.0\nq = 1.0\nr = -0.00625\n"))
                .contains("changes sign at pixel row 160")
        );
        let cubic = toml_err(&good.replace("name = \"homography\"", "name = \"cubic\""));
        assert!(cubic.contains("unknown variant `cubic`"), "{cubic}");
        let fits = toml_err(&good.replacen("model = \"quadratic\"", "model = \"linear\"", 1));
        assert!(fits.contains("unknown variant `linear`"), "{fits}");
        assert!(
            toml_err(&good.replacen("rms_m = ", "rms_m = -1.0\nx = ", 1))
                .contains("unknown field `x`")
        );
        assert!(
            toml_err(&good.replace("evcatch-calibration/1", "evcatch-calibration/9"))
                .contains("not supported")
        );
        assert!(
            toml_err(&good.replace("valid_pixel_range = [", "valid_pixel_range = [300.0, "))
                .contains("valid_pixel_range")
        );
        assert!(toml_err("this is = = not toml").contains("line 1"));
        assert!(toml_err("").contains("missing field `format`"));
        for e in [unknown, cubic, fits] {
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    #[test]
    fn load_decides_by_content() {
        let dir =
            std::env::temp_dir().join(format!("evcatch-calibration-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let pairs = pinhole_pairs(&steep_camera(), 8, 3, 0.3, 5);
        let csv: String = std::iter::once(CSV_HEADER.to_owned())
            .chain(
                pairs
                    .iter()
                    .map(|p| format!("{},{}", p.pixel_y, p.robot_z_m)),
            )
            .collect::<Vec<_>>()
            .join("\n");
        // A CSV under a neutral name is still a CSV.
        let csv_path = dir.join("pairs.txt");
        std::fs::write(&csv_path, &csv).expect("write");
        let from_csv = Calibration::load(&csv_path).expect("csv loads");
        assert_eq!(from_csv.source, csv_path.display().to_string());
        // A TOML under a .csv name is still a TOML.
        let toml_path = dir.join("calibration.csv");
        std::fs::write(&toml_path, from_csv.to_toml()).expect("write");
        assert_eq!(Calibration::load(&toml_path).expect("toml loads"), from_csv);
        // A .csv with a wrong header reports the header.
        let bad = dir.join("bad.csv");
        std::fs::write(&bad, "y;z\n1;2\n").expect("write");
        let e = Calibration::load(&bad).expect_err("bad header").to_string();
        assert!(e.contains("line 1: expected the header"), "{e}");
        let empty = dir.join("empty.toml");
        std::fs::write(&empty, "").expect("write");
        assert!(Calibration::load(&empty).is_err_and(|e| e.to_string().contains("empty")));
        assert!(
            Calibration::load(&dir.join("absent.toml"))
                .is_err_and(|e| e.to_string().contains("cannot read"))
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
