//! Why a message is rejected. Each variant names the field that differs.

use thiserror::Error;

/// Why a message from the other side is refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ProtocolError {
    /// The peer speaks another protocol version.
    #[error("protocol version mismatch: expected {expected}, got {got}")]
    Version {
        /// This side's [`crate::PROTOCOL_VERSION`].
        expected: u32,
        /// The message's.
        got: u32,
    },
    /// The message belongs to another run on this host.
    #[error("run mismatch: expected run tag {expected:#x}, got {got:#x}")]
    Run {
        /// This run's tag ([`crate::services::run_tag`]).
        expected: u64,
        /// The message's.
        got: u64,
    },
    /// The message was made for another environment.
    #[error("environment mismatch: expected {expected}, got code {got}")]
    Env {
        /// The run's environment.
        expected: crate::EnvId,
        /// The message's environment code.
        got: u32,
    },
    /// A dimension (observation, action, steps, parameter count) differs from the run's.
    #[error("{field} mismatch: expected {expected}, got {got}")]
    Dimension {
        /// Which dimension.
        field: &'static str,
        /// The run's.
        expected: u64,
        /// The message's.
        got: u64,
    },
    /// The batch was collected with another policy version than the one asked for.
    #[error("policy version mismatch: expected {expected}, got {got}")]
    PolicyVersion {
        /// The version the batch was asked for with.
        expected: u64,
        /// The batch's.
        got: u64,
    },
    /// The payload slice is not as long as the header's dimensions imply.
    #[error("payload length mismatch: header implies {expected} floats, got {got}")]
    PayloadLength {
        /// The length the header implies.
        expected: usize,
        /// The payload's.
        got: usize,
    },
    /// A value that must be finite is NaN or infinite.
    #[error("non-finite value in {section} at index {index}")]
    NonFinite {
        /// The payload section that holds it.
        section: &'static str,
        /// Its index in that section.
        index: usize,
    },
    /// A flag or count holds a value outside its range.
    #[error("invalid {field}: {detail}")]
    Invalid {
        /// The field that holds it.
        field: &'static str,
        /// The value and the range it is outside of.
        detail: String,
    },
    /// A control message could not be decoded.
    #[error("malformed control message: {0}")]
    Malformed(String),
}

/// Compare one header field against the expected value.
pub(crate) fn expect_eq(field: &'static str, expected: u64, got: u64) -> Result<(), ProtocolError> {
    if expected == got {
        Ok(())
    } else {
        Err(ProtocolError::Dimension {
            field,
            expected,
            got,
        })
    }
}

/// Reject the first non-finite value of a section.
pub(crate) fn expect_finite(section: &'static str, values: &[f32]) -> Result<(), ProtocolError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(ProtocolError::NonFinite { section, index }),
    }
}
