//! Evt3 reader — placeholder, replaced by the implementation.

use super::{EventReader, FormatError, FormatErrorKind};
use std::io::Read;

/// A streaming Evt3 reader over `input`.
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    let _ = input;
    Err(FormatError::new(FormatErrorKind::Unsupported, 0, "evt3 reader not built yet"))
}

/// A streaming Evt3 writer.
pub fn writer(output: Box<dyn std::io::Write>, sensor: super::SensorSize) -> Result<Box<dyn super::EventWriter>, FormatError> {
    let _ = (output, sensor);
    Err(FormatError::new(FormatErrorKind::Unsupported, 0, "evt3 writer not built yet"))
}
