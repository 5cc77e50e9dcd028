//! Aedat4 reader — placeholder, replaced by the implementation.

use super::{EventReader, FormatError, FormatErrorKind};
use std::io::Read;

/// A streaming Aedat4 reader over `input`.
pub fn reader(input: Box<dyn Read>) -> Result<Box<dyn EventReader>, FormatError> {
    let _ = input;
    Err(FormatError::new(FormatErrorKind::Unsupported, 0, "aedat4 reader not built yet"))
}
