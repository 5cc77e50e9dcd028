//! evcatch predictor service: the stateful LSTM and physics end-point predictors (cores arrive
//! with the "Predictor" issue) and its process shell.
//!
//! What is here now: validation of incoming track samples, so NaN, unknown codes and time going
//! backwards are counted and skipped before any model sees them.

pub mod sample_check;
pub mod shell;

pub use sample_check::{SampleCheck, SampleProblem};
