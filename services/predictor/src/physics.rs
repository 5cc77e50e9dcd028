//! Physics baseline (being written).
