//! The one error type of every reader and writer: what went wrong, and where.

/// What kind of problem a `FormatError` is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatErrorKind {
    /// Reading or writing the file failed.
    Io,
    /// The content is not any format evcatch knows.
    UnknownFormat,
    /// A header is missing, malformed or inconsistent.
    BadHeader,
    /// A data word, packet or line is malformed.
    Corrupt,
    /// The input ended inside a header, packet or word.
    Truncated,
    /// A valid feature this build does not support (named in the message).
    Unsupported,
}

/// A format error with the byte offset where it was found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message} (at byte {offset})")]
pub struct FormatError {
    /// What kind of problem.
    pub kind: FormatErrorKind,
    /// Offset in the input where the problem starts.
    pub offset: u64,
    /// One line saying what is wrong.
    pub message: String,
}

impl FormatError {
    /// A new error.
    pub fn new(kind: FormatErrorKind, offset: u64, message: &str) -> Self {
        FormatError {
            kind,
            offset,
            message: message.to_string(),
        }
    }

    /// An I/O error at `offset`.
    pub fn io(offset: u64, e: &std::io::Error) -> Self {
        FormatError::new(FormatErrorKind::Io, offset, &format!("I/O error: {e}"))
    }
}
