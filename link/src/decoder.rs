//! Turning received bytes back into frames: [`decode`] for one delimited frame, [`Decoder`] for
//! a byte stream.

use crate::board_to_host::{BoardInfo, Nack, Reading};
use crate::cobs;
use crate::crc::crc32c;
use crate::error::DecodeError;
use crate::frame::{ENVELOPE_LEN, Frame, Kind, MAX_ENCODED_LEN};
use crate::host_to_board::{Drive, Hello};

/// Decodes one frame from its COBS bytes (everything between two delimiters, neither included).
///
/// Checks in this order, so that damage is told apart from a peer of another version: COBS,
/// length at least kind + CRC, the CRC, then (of an intact frame) the kind, the body length for
/// that kind, and the values of enumerated fields.
pub fn decode(encoded: &[u8]) -> Result<Frame, DecodeError> {
    if encoded.len() > MAX_ENCODED_LEN {
        return Err(DecodeError::Overlong {
            len: encoded.len(),
            max: MAX_ENCODED_LEN,
        });
    }
    // COBS decoding always shortens, so the encoded bound holds any decoded frame.
    let mut raw = [0u8; MAX_ENCODED_LEN];
    let len = cobs::decode(encoded, &mut raw)?;
    let raw = &raw[..len];
    if len < ENVELOPE_LEN {
        return Err(DecodeError::TooShort { len });
    }
    let (covered, crc_bytes) = raw.split_at(len - 4);
    let received = u32::from_le_bytes([crc_bytes[0], crc_bytes[1], crc_bytes[2], crc_bytes[3]]);
    let computed = crc32c(covered);
    if received != computed {
        return Err(DecodeError::BadCrc { received, computed });
    }
    let kind_byte = covered[0];
    let body = &covered[1..];
    let kind = Kind::from_u8(kind_byte).ok_or(DecodeError::UnknownKind { kind: kind_byte })?;
    if body.len() != kind.body_len() {
        return Err(DecodeError::WrongLength {
            kind: kind_byte,
            expected: kind.body_len(),
            got: body.len(),
        });
    }
    Ok(match kind {
        Kind::Hello => Frame::Hello(Hello::read_body(body)),
        Kind::BoardInfo => Frame::BoardInfo(BoardInfo::read_body(body)?),
        Kind::Drive => Frame::Drive(Drive::read_body(body)?),
        Kind::Reading => Frame::Reading(Reading::read_body(body)?),
        Kind::Nack => Frame::Nack(Nack::read_body(body)?),
    })
}

/// What a [`Decoder`] has seen since it was made, all counters wrapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames decoded and returned.
    pub frames_ok: u32,
    /// Frames rejected for a CRC mismatch.
    pub crc_errors: u32,
    /// Frames rejected as invalid COBS, too short or overlong.
    pub framing_errors: u32,
    /// Intact frames of an unknown kind.
    pub unknown_kinds: u32,
    /// Intact frames of the wrong length for their kind.
    pub wrong_lengths: u32,
    /// Intact frames with an undefined field value.
    pub bad_values: u32,
    /// Overlong frames, each dropped up to the next delimiter (a subset of `framing_errors`).
    pub resyncs: u32,
    /// Bytes that were part of no good frame: those of rejected frames and of overlong runs
    /// (delimiters not counted).
    pub bytes_discarded: u32,
}

impl DecoderStats {
    /// Every rejection that is not a CRC mismatch: what a board reports as `framing_errors`.
    pub fn non_crc_errors(&self) -> u32 {
        self.framing_errors
            .wrapping_add(self.unknown_kinds)
            .wrapping_add(self.wrong_lengths)
            .wrapping_add(self.bad_values)
    }

    fn count(&mut self, result: &Result<Frame, DecodeError>, len: usize) {
        let counter = match result {
            Ok(_) => &mut self.frames_ok,
            Err(DecodeError::BadCrc { .. }) => &mut self.crc_errors,
            Err(DecodeError::Cobs(_) | DecodeError::TooShort { .. }) => &mut self.framing_errors,
            Err(DecodeError::Overlong { .. }) => {
                self.resyncs = self.resyncs.wrapping_add(1);
                &mut self.framing_errors
            }
            Err(DecodeError::UnknownKind { .. }) => &mut self.unknown_kinds,
            Err(DecodeError::WrongLength { .. }) => &mut self.wrong_lengths,
            Err(DecodeError::BadValue { .. }) => &mut self.bad_values,
        };
        *counter = counter.wrapping_add(1);
        if result.is_err() {
            self.bytes_discarded = self
                .bytes_discarded
                .wrapping_add(u32::try_from(len).unwrap_or(u32::MAX));
        }
    }
}

/// A streaming decoder: fed the received bytes one at a time (or a slice at a time), it returns
/// each frame when its delimiter arrives.
///
/// Its buffer is fixed ([`MAX_ENCODED_LEN`] bytes). A run longer than that is a lost delimiter or
/// garbage: the decoder drops it up to and including the next `0x00` and reports one
/// [`DecodeError::Overlong`]. Empty frames (two delimiters in a row) are ignored, so a sender may
/// send a lone `0x00` at any time to end whatever partial frame the receiver holds.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_ENCODED_LEN],
    len: usize,
    /// Bytes dropped so far of an overlong run (0 when not in one).
    overlong: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_ENCODED_LEN],
            len: 0,
            overlong: 0,
            stats: DecoderStats {
                frames_ok: 0,
                crc_errors: 0,
                framing_errors: 0,
                unknown_kinds: 0,
                wrong_lengths: 0,
                bad_values: 0,
                resyncs: 0,
                bytes_discarded: 0,
            },
        }
    }

    /// Takes one received byte; returns a result when it was a delimiter ending a non-empty frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        if byte != 0 {
            if self.overlong > 0 {
                self.overlong += 1;
            } else if self.len < MAX_ENCODED_LEN {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.overlong = self.len + 1;
                self.len = 0;
            }
            return None;
        }
        let (result, len) = if self.overlong > 0 {
            let len = self.overlong;
            self.overlong = 0;
            (
                Err(DecodeError::Overlong {
                    len,
                    max: MAX_ENCODED_LEN,
                }),
                len,
            )
        } else if self.len == 0 {
            return None;
        } else {
            let len = self.len;
            self.len = 0;
            (decode(&self.buf[..len]), len)
        };
        self.stats.count(&result, len);
        Some(result)
    }

    /// Takes a slice of received bytes, calling `on_frame` with each result in order.
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Result<Frame, DecodeError>)) {
        for &byte in bytes {
            if let Some(result) = self.push(byte) {
                on_frame(result);
            }
        }
    }

    /// Drops a partial frame (after a port reopen, say) without counting it.
    pub fn reset(&mut self) {
        self.len = 0;
        self.overlong = 0;
    }

    /// Bytes of the frame in progress.
    pub fn pending(&self) -> usize {
        if self.overlong > 0 {
            self.overlong
        } else {
            self.len
        }
    }

    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }
}
