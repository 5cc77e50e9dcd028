//! The calibration's types: the two model families, a measured pair, a fit and its report, the
//! [`Calibration`] the planner uses, and [`CalibrationError`].

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::PathBuf;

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

/// A calibration error above this is reported as doubtful (the field's fits are under 2 mm).
pub const DOUBTFUL_ERROR_M: f64 = 0.01;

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

    /// A warning when the chosen model's error (cross-validated, else its residual) exceeds
    /// [`DOUBTFUL_ERROR_M`]: heights that wrong spend most of the 3.5 cm a catch allows, which
    /// usually means pairs from two setups, a unit slip (mm for m) or a mistyped row.
    pub fn doubt(&self) -> Option<String> {
        let f = self.fits.iter().find(|f| f.model == self.model.kind())?;
        let (what, e) = match f.cv_rms_m {
            Some(cv) => ("cross-validated", cv),
            None => ("rms", f.rms_m),
        };
        (e.is_nan() || e > DOUBTFUL_ERROR_M).then(|| {
            format!(
                "the {} fit's {what} error is {:.1} mm, more than {:.0} mm of the 35 mm a catch \
                 allows: check the pairs (one setup, metres, rows as the tracker reports them)",
                f.model.name(),
                e * 1e3,
                DOUBTFUL_ERROR_M * 1e3
            )
        })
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
