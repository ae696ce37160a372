//! Frames the host sends to the board: [`Hello`] (handshake) and [`Drive`] (one per Reading).

use crate::error::{DecodeError, EncodeError};
use crate::units;
use crate::wire::{Reader, Writer};

/// Opens a session: the host sends it until a [`crate::BoardInfo`] with the same nonce arrives.
///
/// Layout frozen across protocol versions (see [`crate::PROTOCOL_VERSION`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hello {
    /// The host's [`crate::PROTOCOL_VERSION`].
    pub protocol_version: u16,
    /// The host software's version: major, minor, patch.
    pub host_version: [u8; 3],
    /// Chosen by the host for this attempt and echoed in BoardInfo, so that an answer to an
    /// earlier Hello (or another session's) is never taken for this one's.
    pub nonce: u32,
}

impl Hello {
    pub const KIND: u8 = 0x01;
    /// protocol_version u16 @0, host_version [u8; 3] @2, nonce u32 @5.
    pub const BODY_LEN: usize = 9;

    pub(crate) fn write_body(&self, body: &mut [u8]) {
        Writer::new(body)
            .u16(self.protocol_version)
            .bytes(&self.host_version)
            .u32(self.nonce)
            .finish();
    }

    pub(crate) fn read_body(body: &[u8]) -> Self {
        let mut r = Reader::new(body);
        let hello = Self {
            protocol_version: r.u16(),
            host_version: r.array(),
            nonce: r.u32(),
        };
        r.finish();
        hello
    }
}

/// The flag byte of a [`Drive`]. Bits 3-7 are reserved: never sent, refused when received.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveFlags(u8);

impl DriveFlags {
    /// The motor applies `motor_mnm`; without it the motor holds its angle and `motor_mnm` is
    /// ignored.
    pub const MOTOR_TORQUE: Self = Self(1 << 0);
    /// Asks the board to arm (from unarmed, or to leave a latched trip).
    pub const ARM: Self = Self(1 << 1);
    /// The host is shutting down: pulse width 0 and motor hold, latched until a later ARM.
    /// Wins over ARM in the same Drive.
    pub const STOP: Self = Self(1 << 2);
    /// Every defined bit.
    pub const ALL: Self = Self(Self::MOTOR_TORQUE.0 | Self::ARM.0 | Self::STOP.0);
    /// No flag: stimulate at `pw_x10us` (if armed) with the motor holding.
    pub const NONE: Self = Self(0);

    /// The flags from a raw byte, or `None` when it sets a reserved bit.
    pub const fn from_bits(bits: u8) -> Option<Self> {
        if bits & !Self::ALL.0 == 0 {
            Some(Self(bits))
        } else {
            None
        }
    }

    pub const fn bits(self) -> u8 {
        self.0
    }

    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

impl core::ops::BitOr for DriveFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        self.union(rhs)
    }
}

/// The host's answer to Reading `seq`: what to stimulate and how to drive the motor.
///
/// The board applies it only if `seq` is the latest Reading it sent and it has not yet accepted
/// a Drive for that Reading; it then clamps `pw_x10us` to its ceiling and slew limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Drive {
    /// The seq of the Reading this Drive answers.
    pub seq: u32,
    /// Pulse width in 0.1 us (0..=6553.5 us on the wire; the board clamps to its ceiling).
    pub pw_x10us: u16,
    /// Motor torque in mN.m, used only with [`DriveFlags::MOTOR_TORQUE`].
    pub motor_mnm: i32,
    pub flags: DriveFlags,
}

impl Drive {
    pub const KIND: u8 = 0x03;
    /// seq u32 @0, pw_x10us u16 @4, motor_mnm i32 @6, flags u8 @10.
    pub const BODY_LEN: usize = 11;

    /// A Drive from the host's units: pulse width in us and motor torque in N.m, both rounded to
    /// the wire's resolution and saturated to its range; NaN or infinity is refused (what a
    /// non-finite command means is the host's decision, made before it gets here).
    pub fn from_units(
        seq: u32,
        pw_us: f64,
        motor_nm: f64,
        flags: DriveFlags,
    ) -> Result<Self, EncodeError> {
        Ok(Self {
            seq,
            pw_x10us: units::pw_us_to_x10(pw_us)
                .ok_or(EncodeError::NonFinite { field: "pw_us" })?,
            motor_mnm: units::nm_to_mnm(motor_nm)
                .ok_or(EncodeError::NonFinite { field: "motor_nm" })?,
            flags,
        })
    }

    /// The pulse width in us.
    pub fn pw_us(&self) -> f64 {
        units::pw_x10_to_us(self.pw_x10us)
    }

    /// The motor torque in N.m.
    pub fn motor_nm(&self) -> f64 {
        units::mnm_to_nm(self.motor_mnm)
    }

    pub(crate) fn write_body(&self, body: &mut [u8]) {
        Writer::new(body)
            .u32(self.seq)
            .u16(self.pw_x10us)
            .i32(self.motor_mnm)
            .u8(self.flags.bits())
            .finish();
    }

    pub(crate) fn read_body(body: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(body);
        let seq = r.u32();
        let pw_x10us = r.u16();
        let motor_mnm = r.i32();
        let bits = r.u8();
        r.finish();
        let flags = DriveFlags::from_bits(bits).ok_or(DecodeError::BadValue {
            kind: Self::KIND,
            field: "flags",
            value: u32::from(bits),
        })?;
        Ok(Self {
            seq,
            pw_x10us,
            motor_mnm,
            flags,
        })
    }
}
