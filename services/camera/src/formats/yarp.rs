//! YarpAe reader — placeholder, replaced by the implementation.

use super::{EventReader, FormatError, FormatErrorKind};
use std::io::Read;

/// A streaming YarpAe reader over `input`.
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    let _ = input;
    Err(FormatError::new(FormatErrorKind::Unsupported, 0, "yarp reader not built yet"))
}
