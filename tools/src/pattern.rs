//! The test pattern `evcatch probe pub` sends: every field a known function of the sample index.
//!
//! The cross-language test (`tools/py/check_track_pattern.py`) checks every field against the
//! same formulas, written independently in Python.

use ipc_schema::{Prediction, Stamp, TrackSample};

/// Track sample number `i` of the pattern.
pub fn track(i: u64) -> TrackSample {
    TrackSample {
        stamp: Stamp {
            data_time_us: 1_000_000 + 1_000 * i as i64,
            publish_time_ns: 0,
        },
        sequence: i,
        trajectory_id: (i / 10) as u32 + 1,
        sampling: (i % 6) as u8,
        flags: (i % 8) as u8,
        _pad: [0; 2],
        t_us: 1_000_000 + 1_000 * i as i64,
        dt_us: if i.is_multiple_of(10) { 0 } else { 1_000 },
        x_px: 0.5 * i as f32,
        y_px: 240.0 - 0.25 * i as f32,
    }
}

/// Prediction number `i` of the pattern.
pub fn prediction(i: u64) -> Prediction {
    Prediction {
        stamp: Stamp {
            data_time_us: 2_000_000 + 500 * i as i64,
            publish_time_ns: 0,
        },
        sequence: i,
        track_sequence: i + 100,
        trajectory_id: (i / 10) as u32 + 1,
        generation: 3,
        t_f_us: 2_500_000 + i as i64,
        model_id: 0xDEAD_BEEF_0000_0000 | i,
        y_f_px: 100.0 + 0.125 * i as f32,
        gamma: 0.5 * i as f32,
        compute_ns: 1_000 + i as u32,
        _pad: [0; 4],
    }
}
