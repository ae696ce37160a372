//! Frames the board sends to the host: [`BoardInfo`] (answer to Hello), [`Reading`] (one per
//! tick) and [`Nack`] (advisory: what the board rejected and why).

use crate::error::DecodeError;
use crate::units;
use crate::wire::{Reader, Writer};

/// What the board is: the host names it in its log and refuses settings that need another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum BoardKind {
    /// The STM32F4 board wired to a person.
    Silicon = 0,
    /// The real firmware running under QEMU.
    QemuEmulation = 1,
    /// The PC board emulator (the virtual subject behind the protocol).
    PcEmulator = 2,
}

impl BoardKind {
    /// The kind with this wire value, if there is one.
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Silicon),
            1 => Some(Self::QemuEmulation),
            2 => Some(Self::PcEmulator),
            _ => None,
        }
    }
}

/// The board's answer to [`crate::Hello`]: who it is and the limits it enforces on its own.
///
/// Its version-1 fields keep their offsets in every protocol version, and later fields are only
/// ever appended (see [`crate::PROTOCOL_VERSION`]), so that a host can always tell a board of
/// another version: by its `protocol_version`, or by a body of another length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardInfo {
    /// The board's [`crate::PROTOCOL_VERSION`]; the host refuses to start when it differs.
    pub protocol_version: u16,
    /// Firmware (or emulator) version: major, minor, patch.
    pub firmware_version: [u8; 3],
    pub board_kind: BoardKind,
    /// The nonce of the Hello this answers.
    pub nonce: u32,
    /// The board's own pulse-width ceiling in us: it never applies more, whatever a Drive asks.
    pub pw_ceiling_us: u16,
    /// The largest rise of the applied pulse width per 10 ms of board time, in us.
    pub slew_up_us_per_10ms: u16,
    /// No accepted Drive for this long while armed trips the board (pulse width 0, latched).
    pub link_watchdog_ms: u16,
    /// The board's tick in us ([`crate::TICK_US`]).
    pub tick_us: u32,
    /// Sensor samples averaged per tick ([`crate::SAMPLES_PER_TICK`]).
    pub samples_per_tick: u8,
    /// The largest motor torque magnitude the board accepts, mN.m (the unit of
    /// [`crate::Drive::motor_mnm`]): it rejects a whole Drive with MOTOR_TORQUE that asks more,
    /// so the host caps its torque here. Since protocol version 2.
    pub motor_max_mnm: u32,
}

impl BoardInfo {
    pub const KIND: u8 = 0x02;
    /// protocol_version u16 @0, firmware_version [u8; 3] @2, board_kind u8 @5, nonce u32 @6,
    /// pw_ceiling_us u16 @10, slew_up_us_per_10ms u16 @12, link_watchdog_ms u16 @14,
    /// tick_us u32 @16, samples_per_tick u8 @20, motor_max_mnm u32 @21.
    pub const BODY_LEN: usize = 25;

    /// The board's motor limit in N.m, the host's unit.
    pub fn motor_max_nm(&self) -> f64 {
        f64::from(self.motor_max_mnm) / 1000.0
    }

    pub(crate) fn write_body(&self, body: &mut [u8]) {
        Writer::new(body)
            .u16(self.protocol_version)
            .bytes(&self.firmware_version)
            .u8(self.board_kind as u8)
            .u32(self.nonce)
            .u16(self.pw_ceiling_us)
            .u16(self.slew_up_us_per_10ms)
            .u16(self.link_watchdog_ms)
            .u32(self.tick_us)
            .u8(self.samples_per_tick)
            .u32(self.motor_max_mnm)
            .finish();
    }

    pub(crate) fn read_body(body: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(body);
        let protocol_version = r.u16();
        let firmware_version = r.array();
        let kind = r.u8();
        let info = Self {
            protocol_version,
            firmware_version,
            board_kind: BoardKind::from_u8(kind).ok_or(DecodeError::BadValue {
                kind: Self::KIND,
                field: "board_kind",
                value: u32::from(kind),
            })?,
            nonce: r.u32(),
            pw_ceiling_us: r.u16(),
            slew_up_us_per_10ms: r.u16(),
            link_watchdog_ms: r.u16(),
            tick_us: r.u32(),
            samples_per_tick: r.u8(),
            motor_max_mnm: r.u32(),
        };
        r.finish();
        Ok(info)
    }
}

/// The board's safety state, as of the end of the tick a Reading reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum BoardState {
    /// After boot or a new Hello: pulse width 0, motor holding, until a Drive with ARM.
    Unarmed = 0,
    /// Applying accepted Drives within the board's limits.
    Armed = 1,
    /// A latched trip (the fault flags say why): pulse width 0, motor holding, until a Drive
    /// with ARM once the cause has cleared.
    Tripped = 2,
}

impl BoardState {
    fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Unarmed),
            1 => Some(Self::Armed),
            2 => Some(Self::Tripped),
            _ => None,
        }
    }
}

/// The fault bits of a Reading. Bits 6-15 are reserved: never sent, refused when received.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultFlags(u16);

impl FaultFlags {
    /// Latched trip: no Drive accepted for `link_watchdog_ms` while armed.
    pub const LINK_WATCHDOG: Self = Self(1 << 0);
    /// This tick the board clamped the requested pulse width (ceiling or slew limit). Not a trip.
    pub const PW_LIMITED: Self = Self(1 << 1);
    /// Latched trip: an implausible sensor reading (out of range, stuck, disconnected).
    pub const SENSOR: Self = Self(1 << 2);
    /// Since the previous Reading the board's receive buffer overflowed and bytes were lost.
    pub const RX_OVERFLOW: Self = Self(1 << 3);
    /// Latched: a Drive with STOP was accepted (the host shut down).
    pub const SHUTDOWN: Self = Self(1 << 4);
    /// The board restarted after its independent hardware watchdog fired (silicon only): set in
    /// every Reading of the first session after that restart, so the host that reconnects learns
    /// why the previous session went silent.
    pub const WATCHDOG_RESET: Self = Self(1 << 5);
    /// Every defined bit.
    pub const ALL: Self = Self(
        Self::LINK_WATCHDOG.0
            | Self::PW_LIMITED.0
            | Self::SENSOR.0
            | Self::RX_OVERFLOW.0
            | Self::SHUTDOWN.0
            | Self::WATCHDOG_RESET.0,
    );
    pub const NONE: Self = Self(0);

    /// The flags from raw bits, or `None` when they set a reserved bit.
    pub const fn from_bits(bits: u16) -> Option<Self> {
        if bits & !Self::ALL.0 == 0 {
            Some(Self(bits))
        } else {
            None
        }
    }

    pub const fn bits(self) -> u16 {
        self.0
    }

    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

impl core::ops::BitOr for FaultFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        self.union(rhs)
    }
}

/// The board's link counters since boot, all wrapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReadingCounters {
    /// Received frames rejected for a CRC mismatch.
    pub crc_errors: u16,
    /// Received frames rejected for anything else (COBS, overlong, too short, unknown kind,
    /// wrong length, undefined field value).
    pub framing_errors: u16,
    /// Drives accepted (applied within the limits).
    pub drives_accepted: u32,
    /// Intact Drives rejected (stale or duplicate seq, no session, beyond a limit).
    pub drives_rejected: u16,
}

/// What the board sensed and applied during one tick, sent when the tick ends.
///
/// Equality is equality of the wire bytes: floats compare by their bits, so a Reading with a NaN
/// truth equals its own decoded copy.
#[derive(Debug, Clone, Copy)]
pub struct Reading {
    /// The board's tick counter since boot: Reading k ends tick k.
    pub seq: u32,
    /// Board time at the end of the tick, us since boot.
    pub t_board_us: u64,
    /// Elbow angle, rad: the mean of the tick's samples.
    pub elbow_rad: f32,
    /// SEA spring deflection, rad: the mean of the tick's samples.
    pub sea_deflection_rad: f32,
    /// How many samples the means average (normally [`crate::SAMPLES_PER_TICK`]).
    pub samples: u8,
    /// The pulse width in force at the end of the tick, after the board's limits, in 0.1 us.
    pub applied_pw_x10us: u16,
    /// The motor torque applied at the end of the tick, mN.m.
    pub motor_mnm: i32,
    /// The true FES torque on an emulated board, N.m; NaN on silicon.
    pub truth_fes_nm: f32,
    pub state: BoardState,
    pub fault_flags: FaultFlags,
    /// The seq of the last Drive the board accepted (0 before the first).
    pub last_drive_seq: u32,
    pub counters: ReadingCounters,
}

impl PartialEq for Reading {
    fn eq(&self, o: &Self) -> bool {
        self.seq == o.seq
            && self.t_board_us == o.t_board_us
            && self.elbow_rad.to_bits() == o.elbow_rad.to_bits()
            && self.sea_deflection_rad.to_bits() == o.sea_deflection_rad.to_bits()
            && self.samples == o.samples
            && self.applied_pw_x10us == o.applied_pw_x10us
            && self.motor_mnm == o.motor_mnm
            && self.truth_fes_nm.to_bits() == o.truth_fes_nm.to_bits()
            && self.state == o.state
            && self.fault_flags == o.fault_flags
            && self.last_drive_seq == o.last_drive_seq
            && self.counters == o.counters
    }
}

impl Eq for Reading {}

impl Reading {
    pub const KIND: u8 = 0x04;
    /// seq u32 @0, t_board_us u64 @4, elbow_rad f32 @12, sea_deflection_rad f32 @16,
    /// samples u8 @20, applied_pw_x10us u16 @21, motor_mnm i32 @23, truth_fes_nm f32 @27,
    /// state u8 @31, fault_flags u16 @32, last_drive_seq u32 @34, crc_errors u16 @38,
    /// framing_errors u16 @40, drives_accepted u32 @42, drives_rejected u16 @46.
    pub const BODY_LEN: usize = 48;

    /// The applied pulse width in us.
    pub fn applied_pw_us(&self) -> f64 {
        units::pw_x10_to_us(self.applied_pw_x10us)
    }

    /// The applied motor torque in N.m.
    pub fn motor_nm(&self) -> f64 {
        units::mnm_to_nm(self.motor_mnm)
    }

    pub(crate) fn write_body(&self, body: &mut [u8]) {
        Writer::new(body)
            .u32(self.seq)
            .u64(self.t_board_us)
            .f32(self.elbow_rad)
            .f32(self.sea_deflection_rad)
            .u8(self.samples)
            .u16(self.applied_pw_x10us)
            .i32(self.motor_mnm)
            .f32(self.truth_fes_nm)
            .u8(self.state as u8)
            .u16(self.fault_flags.bits())
            .u32(self.last_drive_seq)
            .u16(self.counters.crc_errors)
            .u16(self.counters.framing_errors)
            .u32(self.counters.drives_accepted)
            .u16(self.counters.drives_rejected)
            .finish();
    }

    pub(crate) fn read_body(body: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(body);
        let seq = r.u32();
        let t_board_us = r.u64();
        let elbow_rad = r.f32();
        let sea_deflection_rad = r.f32();
        let samples = r.u8();
        let applied_pw_x10us = r.u16();
        let motor_mnm = r.i32();
        let truth_fes_nm = r.f32();
        let state_raw = r.u8();
        let fault_raw = r.u16();
        let reading = Self {
            seq,
            t_board_us,
            elbow_rad,
            sea_deflection_rad,
            samples,
            applied_pw_x10us,
            motor_mnm,
            truth_fes_nm,
            state: BoardState::from_u8(state_raw).ok_or(DecodeError::BadValue {
                kind: Self::KIND,
                field: "state",
                value: u32::from(state_raw),
            })?,
            fault_flags: FaultFlags::from_bits(fault_raw).ok_or(DecodeError::BadValue {
                kind: Self::KIND,
                field: "fault_flags",
                value: u32::from(fault_raw),
            })?,
            last_drive_seq: r.u32(),
            counters: ReadingCounters {
                crc_errors: r.u16(),
                framing_errors: r.u16(),
                drives_accepted: r.u32(),
                drives_rejected: r.u16(),
            },
        };
        r.finish();
        Ok(reading)
    }
}

/// Why the board rejected a frame (see [`Nack`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum NackReason {
    /// CRC mismatch.
    BadCrc = 1,
    /// Invalid COBS, overlong or too short.
    Framing = 2,
    /// An intact frame of an unknown kind.
    UnknownKind = 3,
    /// An intact frame of the wrong length for its kind.
    WrongLength = 4,
    /// An intact frame with an undefined field value (reserved flag bits, say).
    BadValue = 5,
    /// A Drive whose seq is not the latest Reading's.
    StaleSeq = 6,
    /// A second Drive for a Reading that already had one accepted.
    DuplicateSeq = 7,
    /// A Drive before a session was opened with Hello.
    NoSession = 8,
    /// A Hello with another protocol version (the board also answers with its BoardInfo).
    VersionMismatch = 9,
    /// A kind the board never receives (a board-to-host kind).
    WrongDirection = 10,
}

impl NackReason {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            1 => Self::BadCrc,
            2 => Self::Framing,
            3 => Self::UnknownKind,
            4 => Self::WrongLength,
            5 => Self::BadValue,
            6 => Self::StaleSeq,
            7 => Self::DuplicateSeq,
            8 => Self::NoSession,
            9 => Self::VersionMismatch,
            10 => Self::WrongDirection,
            _ => return None,
        })
    }

    /// The reason a decode error gives the board to answer with.
    pub fn of(error: &DecodeError) -> Self {
        match error {
            DecodeError::BadCrc { .. } => Self::BadCrc,
            DecodeError::Cobs(_) | DecodeError::Overlong { .. } | DecodeError::TooShort { .. } => {
                Self::Framing
            }
            DecodeError::UnknownKind { .. } => Self::UnknownKind,
            DecodeError::WrongLength { .. } => Self::WrongLength,
            DecodeError::BadValue { .. } => Self::BadValue,
        }
    }
}

/// Advisory: the board tells the host what it rejected. A board may send at most one per frame
/// it rejects and may leave them out (Readings go first); the host logs and counts them and
/// never waits for one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nack {
    pub reason: NackReason,
    /// The kind byte of the rejected frame when it was intact (CRC good), else 0.
    pub rejected_kind: u8,
    /// The seq of the rejected Drive, else 0.
    pub rejected_seq: u32,
    /// The seq of the latest Reading the board had sent when it rejected the frame.
    pub latest_reading_seq: u32,
}

impl Nack {
    pub const KIND: u8 = 0x05;
    /// reason u8 @0, rejected_kind u8 @1, rejected_seq u32 @2, latest_reading_seq u32 @6.
    pub const BODY_LEN: usize = 10;

    pub(crate) fn write_body(&self, body: &mut [u8]) {
        Writer::new(body)
            .u8(self.reason as u8)
            .u8(self.rejected_kind)
            .u32(self.rejected_seq)
            .u32(self.latest_reading_seq)
            .finish();
    }

    pub(crate) fn read_body(body: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader::new(body);
        let reason_raw = r.u8();
        let nack = Self {
            reason: NackReason::from_u8(reason_raw).ok_or(DecodeError::BadValue {
                kind: Self::KIND,
                field: "reason",
                value: u32::from(reason_raw),
            })?,
            rejected_kind: r.u8(),
            rejected_seq: r.u32(),
            latest_reading_seq: r.u32(),
        };
        r.finish();
        Ok(nack)
    }
}
