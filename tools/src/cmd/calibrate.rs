//! `evcatch calibrate`: fits the pixel→height calibration (the seed's quadratic and a line
//! homography, the better by cross-validation) to `pixel_y,robot_z_m` pairs.

use super::CliError;
use evcatch_planner::calibration::{Calibration, fit_best, read_pairs_csv};
use std::path::PathBuf;

/// Options of `evcatch calibrate`.
#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// Pairs CSV with header `pixel_y,robot_z_m` (e.g. `field-00.calib.csv`).
    pairs: PathBuf,
    /// Write the calibration here (TOML); without it, only the report is printed.
    #[arg(long, short)]
    out: Option<PathBuf>,
}

/// Fits, reports both models' residuals, and writes the chosen one.
pub fn run(a: CalibrateArgs) -> Result<(), CliError> {
    if let Some(out) = &a.out {
        crate::output::refuse_inputs(out, &[&a.pairs])?;
    }
    let pairs = read_pairs_csv(&a.pairs).map_err(|e| CliError::Other(e.to_string()))?;
    let cal =
        fit_best(&pairs).map_err(|e| CliError::Other(format!("{}: {e}", a.pairs.display())))?;
    // A fit the loader would refuse (a residual that overflowed, a model steeper than any
    // lens) is an error here, never a file that fails later at start-up.
    let text = cal.to_toml();
    Calibration::from_toml_str(&text, &a.pairs.display().to_string())
        .map_err(|e| CliError::Other(format!("the fit is unusable: {e}")))?;
    println!("{}", cal.summary());
    if let Some(w) = cal.doubt() {
        eprintln!("calibrate: warning: {w}");
    }
    if let Some(out) = &a.out {
        super::write_atomic(out, text.as_bytes())?;
        eprintln!("calibrate: {} → {}", a.pairs.display(), out.display());
    }
    Ok(())
}
