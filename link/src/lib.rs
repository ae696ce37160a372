//! The wire protocol between the exoskeleton's board (STM32F4 firmware, QEMU, PC emulator) and
//! the host's `acquisition` process, specified in `docs/protocol.md`.
//!
//! One crate for both ends, so the two can never disagree on a byte: `#![no_std]`, no
//! allocation, every buffer fixed in size.
//!
//! On the wire a frame is `COBS(kind | body | crc32c) 0x00`:
//! - [`Frame`] is every kind; its bodies are fixed-size and hand-encoded little endian
//!   ([`host_to_board`], [`board_to_host`]);
//! - [`encode`] writes one complete wire frame into a caller's buffer;
//! - [`Decoder`] is fed bytes as they arrive and returns frames, rejecting (and counting) every
//!   frame whose COBS, CRC, kind, length or field values are wrong, and resynchronising at the
//!   next `0x00`;
//! - [`units`] converts between the host's floating-point units and the integers on the wire,
//!   refusing non-finite values.
#![no_std]

pub mod board_to_host;
pub mod cobs;
pub mod crc;
mod decoder;
mod error;
mod frame;
pub mod host_to_board;
pub mod units;
mod wire;

pub use board_to_host::{
    BoardInfo, BoardKind, BoardState, FaultFlags, Nack, NackReason, Reading, ReadingCounters,
};
pub use decoder::{Decoder, DecoderStats, decode};
pub use error::{DecodeError, EncodeError};
pub use frame::{Frame, Kind, MAX_ENCODED_LEN, MAX_FRAME_LEN, MAX_RAW_LEN, encode};
pub use host_to_board::{Drive, DriveFlags, Hello};

/// The protocol version both ends announce in the handshake ([`Hello`], [`BoardInfo`]).
///
/// Bump it whenever any byte layout, kind number or rule in `docs/protocol.md` changes. The
/// layout of `Hello` (kind 1) is frozen across versions, and `BoardInfo` (kind 2) only grows at
/// its end with its version-1 fields in place, so that a host can always read a board's version
/// and name both, or at least tell from a BoardInfo of another length that the board's differs.
///
/// History: 1 = first version (Hello, BoardInfo, Drive, Reading, Nack); 2 = BoardInfo announces
/// the board's motor limit (`motor_max_mnm`, appended: body 21 -> 25 bytes).
pub const PROTOCOL_VERSION: u16 = 2;

/// The board's tick in microseconds: one Reading per tick.
pub const TICK_US: u32 = 10_000;

/// The board's sensor samples per tick (1 kHz sampling, averaged over each 10 ms tick).
pub const SAMPLES_PER_TICK: u8 = 10;
