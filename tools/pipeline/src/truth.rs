//! Truth CSVs of recordings: the field's `throw,t_start_us,t_cross_us,y_cross_px,…` and the
//! simulator's, which adds `z_cross_m` (the ball's real height at the crossing); parsed by
//! `evcatch_camera::truth_csv` (which the fuzz target calls too).

use std::path::Path;

pub use evcatch_camera::truth_csv::{TruthThrow, parse_truth};

/// Reads a truth CSV by its header's column names; any bad row is an error naming the line.
pub fn read_truth(path: &Path) -> Result<Vec<TruthThrow>, String> {
    let text = evcatch_runtime::input::read_to_string(path, evcatch_runtime::input::MAX_DATA_BYTES)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    parse_truth(&text).map_err(|e| format!("{}: {e}", path.display()))
}
