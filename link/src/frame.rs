//! The frame envelope: `COBS(kind | body | crc32c) 0x00`, and the encoder.

use crate::board_to_host::{BoardInfo, Nack, Reading};
use crate::cobs;
use crate::crc::crc32c;
use crate::error::EncodeError;
use crate::host_to_board::{Drive, Hello};

/// The kind byte that opens every frame, one per message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    Hello = Hello::KIND,
    BoardInfo = BoardInfo::KIND,
    Drive = Drive::KIND,
    Reading = Reading::KIND,
    Nack = Nack::KIND,
}

impl Kind {
    pub const ALL: [Kind; 5] = [
        Kind::Hello,
        Kind::BoardInfo,
        Kind::Drive,
        Kind::Reading,
        Kind::Nack,
    ];

    pub fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u8 == v)
    }

    /// The fixed body size of this kind, bytes.
    pub const fn body_len(self) -> usize {
        match self {
            Kind::Hello => Hello::BODY_LEN,
            Kind::BoardInfo => BoardInfo::BODY_LEN,
            Kind::Drive => Drive::BODY_LEN,
            Kind::Reading => Reading::BODY_LEN,
            Kind::Nack => Nack::BODY_LEN,
        }
    }
}

/// The kind byte and the CRC around every body.
pub(crate) const ENVELOPE_LEN: usize = 1 + 4;

const fn max_body_len() -> usize {
    let mut max = 0;
    let mut i = 0;
    while i < Kind::ALL.len() {
        let len = Kind::ALL[i].body_len();
        if len > max {
            max = len;
        }
        i += 1;
    }
    max
}

/// The longest frame before COBS: kind, the longest body, CRC.
pub const MAX_RAW_LEN: usize = ENVELOPE_LEN + max_body_len();
/// The longest COBS-encoded frame, without its delimiter.
pub const MAX_ENCODED_LEN: usize = cobs::max_encoded_len(MAX_RAW_LEN);
/// The longest complete wire frame, delimiter included: the buffer [`encode`] needs at most.
pub const MAX_FRAME_LEN: usize = MAX_ENCODED_LEN + 1;

/// Any frame of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    Hello(Hello),
    BoardInfo(BoardInfo),
    Drive(Drive),
    Reading(Reading),
    Nack(Nack),
}

impl Frame {
    pub fn kind(&self) -> Kind {
        match self {
            Frame::Hello(_) => Kind::Hello,
            Frame::BoardInfo(_) => Kind::BoardInfo,
            Frame::Drive(_) => Kind::Drive,
            Frame::Reading(_) => Kind::Reading,
            Frame::Nack(_) => Kind::Nack,
        }
    }

    /// Writes `kind | body | crc` into `raw`, returning its length.
    pub(crate) fn write_raw(&self, raw: &mut [u8; MAX_RAW_LEN]) -> usize {
        let kind = self.kind();
        let body_end = 1 + kind.body_len();
        raw[0] = kind as u8;
        let body = &mut raw[1..body_end];
        match self {
            Frame::Hello(f) => f.write_body(body),
            Frame::BoardInfo(f) => f.write_body(body),
            Frame::Drive(f) => f.write_body(body),
            Frame::Reading(f) => f.write_body(body),
            Frame::Nack(f) => f.write_body(body),
        }
        let crc = crc32c(&raw[..body_end]);
        raw[body_end..body_end + 4].copy_from_slice(&crc.to_le_bytes());
        body_end + 4
    }
}

/// Writes `frame` as a complete wire frame (COBS-encoded, then one `0x00`) at the start of
/// `out`, returning the number of bytes written. `out` needs at most [`MAX_FRAME_LEN`] bytes.
pub fn encode(frame: &Frame, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut raw = [0u8; MAX_RAW_LEN];
    let raw_len = frame.write_raw(&mut raw);
    let mut encoded = [0u8; MAX_ENCODED_LEN];
    let n = cobs::encode(&raw[..raw_len], &mut encoded)
        .expect("MAX_ENCODED_LEN holds the COBS encoding of every frame");
    let needed = n + 1;
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall {
            needed,
            available: out.len(),
        });
    }
    out[..n].copy_from_slice(&encoded[..n]);
    out[n] = 0;
    Ok(needed)
}

const _: () = assert!(
    MAX_RAW_LEN == 53,
    "update docs/protocol.md with the new lengths"
);
const _: () = assert!(
    MAX_FRAME_LEN == 55,
    "update docs/protocol.md with the new lengths"
);
