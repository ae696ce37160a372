//! The typed errors of encoding and decoding.

use thiserror::Error;

use crate::cobs::CobsError;

/// Why a frame could not be encoded. Nothing is sent then: the caller decides what to do
/// (on the host, a value it cannot express is a fault of its own, never something to round away).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// The caller's buffer is smaller than the complete wire frame.
    #[error("output buffer too small: the frame needs {needed} bytes, the buffer has {available}")]
    BufferTooSmall { needed: usize, available: usize },
    /// A float handed to a Drive conversion was NaN or infinite.
    #[error("non-finite value for Drive field `{field}`")]
    NonFinite { field: &'static str },
}

/// Why a received frame was rejected. Each is counted in [`crate::DecoderStats`].
///
/// The CRC is checked before the kind and the length are believed, so a frame damaged on the
/// line shows up as [`DecodeError::BadCrc`] (or a framing error), while `UnknownKind`,
/// `WrongLength` and `BadValue` mean an intact frame from a peer that speaks another protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The bytes between two delimiters are not valid COBS.
    #[error("invalid COBS framing: {0}")]
    Cobs(CobsError),
    /// More bytes arrived before a delimiter than the longest frame can have; they were
    /// discarded up to and including the next `0x00`.
    #[error("overlong frame: {len} bytes before a delimiter (the longest frame is {max})")]
    Overlong { len: usize, max: usize },
    /// The decoded frame is too short to hold a kind and a CRC.
    #[error("frame too short: {len} bytes decoded")]
    TooShort { len: usize },
    /// The CRC-32C over kind and body does not match the one received.
    #[error("CRC mismatch: received {received:#010x}, computed {computed:#010x}")]
    BadCrc { received: u32, computed: u32 },
    /// An intact frame of a kind this version does not know.
    #[error("unknown frame kind {kind:#04x}")]
    UnknownKind { kind: u8 },
    /// An intact frame whose body length is not its kind's fixed size.
    #[error("frame kind {kind:#04x} has a {got}-byte body, expected {expected}")]
    WrongLength {
        kind: u8,
        expected: usize,
        got: usize,
    },
    /// An intact frame with a field value outside its enumeration.
    #[error("frame kind {kind:#04x}: field `{field}` has undefined value {value}")]
    BadValue {
        kind: u8,
        field: &'static str,
        value: u32,
    },
}

impl From<CobsError> for DecodeError {
    fn from(e: CobsError) -> Self {
        Self::Cobs(e)
    }
}
