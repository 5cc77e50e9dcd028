//! The offline pipeline: the live services' cores chained in one process.

pub mod replay;
pub mod truth;
