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
//! The parts: [`model`] (the two model families, pairs, fit reports, [`Calibration`] and its
//! error), [`fit`] (least squares, Levenberg–Marquardt, cross-validation and the choice) and
//! [`file`](mod@file) (the pairs CSV and the calibration TOML, documented there, and
//! [`Calibration::load`]).

pub mod file;
pub mod fit;
pub mod model;
#[cfg(test)]
mod synthetic;

pub use file::{CSV_HEADER, FORMAT, parse_pairs_csv, read_pairs_csv};
pub use fit::{fit_best, fit_homography, fit_quadratic};
pub use model::{Calibration, CalibrationError, CalibrationModel, Fit, FitReport, ModelKind, Pair};
