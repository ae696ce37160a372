//! [`Board`]: the safety core wired to a [`Hardware`] and the link's frames.
//!
//! The adapter (firmware or PC emulator) calls three things, each with the board time in us
//! since boot, and sends what they return:
//! - [`Board::tick_1khz`] from its 1 kHz timer: samples the sensors, runs the watchdog and the
//!   slew limit, and every 10 ms of board time returns the tick's [`Reading`];
//! - [`Board::on_rx_byte`] for each received byte (or [`Board::on_frame`] for a decoded frame):
//!   answers Hello with [`BoardInfo`], applies or rejects Drives, answers rejects with a [`Nack`];
//! - each call's [`Output::event`] is a change of the applied pulse width, for the event log.
//!
//! Rules (each has a unit test that breaks it):
//! - Unarmed after boot and after every Hello; a Drive with ARM arms, from pulse width 0.
//! - A Drive is accepted only in a session (after Hello), only for the latest Reading's seq, only
//!   once per seq, and only with a pulse width within the ceiling and a motor torque within the
//!   motor limit; otherwise it is rejected, counted and nacked, and changes nothing: in
//!   particular it does not feed the watchdog. Only the latest seq, not the one before: Drive k
//!   must reach the board before Reading k+1 leaves it, which is the 10 ms budget of DESIGN.md;
//!   a late Drive is a missed deadline, and accepting it would let a host run a tick behind.
//! - The applied pulse width falls at once and rises by at most the slew step per 10 ms of
//!   board time.
//! - No accepted Drive for `link_watchdog_ms` of board time while armed: pulse width 0 on that
//!   very 1 kHz tick, latched (Tripped) until a Drive with ARM, which ramps again from 0.
//! - An implausible sensor sample or a Drive with STOP trips the same way.
//! - The stimulator is set before anything else happens whenever the pulse width falls.

use fes_link::{
    BoardInfo, BoardKind, BoardState, Decoder, DecoderStats, Drive, DriveFlags, FaultFlags, Frame,
    Hello, Nack, NackReason, PROTOCOL_VERSION, Reading, ReadingCounters,
};

use crate::averager::Averager;
use crate::event_log::Event;
use crate::guard::{Guard, Request, State, TripReason};
use crate::hardware::{Hardware, Motor, PulseWidth};
use crate::limits::{Limits, TICK_US};

/// Who the board is, for BoardInfo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// Firmware (or emulator) version: major, minor, patch.
    pub firmware_version: [u8; 3],
    pub kind: BoardKind,
}

/// What a call asks the adapter to do: send `frame` (if any) on the link, log `event` (if any).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Output {
    pub frame: Option<Frame>,
    pub event: Option<Event>,
}

/// Why an intact Drive was rejected (also what its Nack says).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rejection {
    NoSession,
    Stale,
    Duplicate,
    OutOfRange,
}

impl Rejection {
    fn nack_reason(self) -> NackReason {
        match self {
            Rejection::NoSession => NackReason::NoSession,
            Rejection::Stale => NackReason::StaleSeq,
            Rejection::Duplicate => NackReason::DuplicateSeq,
            Rejection::OutOfRange => NackReason::BadValue,
        }
    }
}

/// The board: the pulse-width guard, the 10 ms averaging, the link's state and counters, over a
/// [`Hardware`].
#[derive(Debug)]
pub struct Board<H: Hardware> {
    hw: H,
    limits: Limits,
    identity: Identity,
    guard: Guard,
    averager: Averager,
    decoder: Decoder,
    motor: Motor,
    /// Index of the 10 ms tick in progress (board time / TICK_US), once the first sample came.
    tick: Option<u32>,
    /// Seq of the latest Reading sent.
    latest_reading: Option<u32>,
    /// Seq of the last accepted Drive.
    last_accepted: Option<u32>,
    /// A Hello with our protocol version has been answered.
    session: bool,
    drives_accepted: u32,
    drives_rejected: u16,
    /// Set during a tick, reported and cleared by its Reading.
    pw_limited: bool,
    rx_overflow: bool,
    /// The independent hardware watchdog reset the board; reported until the next Hello.
    watchdog_reset: bool,
}

impl<H: Hardware> Board<H> {
    /// A board at boot: stimulator off and motor holding before anything else, Unarmed.
    pub fn new(mut hw: H, limits: Limits, identity: Identity) -> Self {
        hw.set_pulse_width(PulseWidth::ZERO);
        hw.set_motor(Motor::Hold);
        Self {
            hw,
            limits,
            identity,
            guard: Guard::new(limits),
            averager: Averager::default(),
            decoder: Decoder::new(),
            motor: Motor::Hold,
            tick: None,
            latest_reading: None,
            last_accepted: None,
            session: false,
            drives_accepted: 0,
            drives_rejected: 0,
            pw_limited: false,
            rx_overflow: false,
            watchdog_reset: false,
        }
    }

    /// Marks this boot as caused by the independent hardware watchdog (silicon: RCC_CSR.IWDGRSTF),
    /// reported in every Reading until the next Hello.
    pub fn note_watchdog_reset(&mut self) {
        self.watchdog_reset = true;
    }

    /// The adapter lost received bytes (its ring buffer overflowed): reported in the next Reading.
    /// Not a trip: the lost bytes fail their frame's CRC, and silence is the watchdog's.
    pub fn note_rx_overflow(&mut self) {
        self.rx_overflow = true;
    }

    pub fn state(&self) -> State {
        self.guard.state()
    }

    pub fn applied_pw(&self) -> PulseWidth {
        PulseWidth::from_x10us(self.guard.applied_x10us())
    }

    /// Board time of the last accepted Drive, us.
    pub fn last_drive_us(&self) -> Option<u64> {
        self.guard.last_drive_us()
    }

    pub fn motor(&self) -> Motor {
        self.motor
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    pub fn decoder_stats(&self) -> &DecoderStats {
        self.decoder.stats()
    }

    pub fn hardware(&self) -> &H {
        &self.hw
    }

    pub fn hardware_mut(&mut self) -> &mut H {
        &mut self.hw
    }

    /// The 1 kHz tick at board time `t_us` (non-decreasing between calls).
    ///
    /// Closes the 10 ms tick in progress when `t_us` has entered the next one (returning its
    /// Reading), then samples the sensors (an implausible sample trips at once), then runs the
    /// link watchdog and the next slew step.
    pub fn tick_1khz(&mut self, t_us: u64) -> Output {
        let mut out = Output::default();
        let index = (t_us / TICK_US) as u32;
        if let Some(current) = self.tick {
            if index != current {
                out.frame = Some(Frame::Reading(self.close_tick(current, t_us)));
            }
        }
        self.tick = Some(index);

        let s = self.hw.sample(t_us);
        let truth = self.hw.truth_fes_nm();
        self.averager.add(s, truth);
        let change = if self.limits.plausible(s.elbow_rad, s.sea_deflection_rad) {
            self.guard.tick(t_us)
        } else {
            self.guard.trip(t_us, TripReason::Sensor)
        };
        out.event = self.apply(change);
        out
    }

    /// One received byte at board time `t_us`: a complete frame is handled by
    /// [`Board::on_frame`]; a damaged or foreign one is counted and nacked.
    pub fn on_rx_byte(&mut self, t_us: u64, byte: u8) -> Output {
        match self.decoder.push(byte) {
            None => Output::default(),
            Some(Ok(frame)) => self.on_frame(t_us, &frame),
            Some(Err(e)) => Output {
                frame: Some(self.nack(NackReason::of(&e), rejected_kind(&e), 0)),
                event: None,
            },
        }
    }

    /// A decoded frame at board time `t_us`.
    pub fn on_frame(&mut self, t_us: u64, frame: &Frame) -> Output {
        match frame {
            Frame::Hello(h) => self.on_hello(t_us, h),
            Frame::Drive(d) => self.on_drive(t_us, d),
            Frame::BoardInfo(_) | Frame::Reading(_) | Frame::Nack(_) => Output {
                frame: Some(self.nack(NackReason::WrongDirection, frame.kind() as u8, 0)),
                event: None,
            },
        }
    }

    /// The board itself is going down (the PC emulator on SIGTERM, say): pulse width 0 and motor
    /// hold, latched like a STOP.
    pub fn shutdown(&mut self, t_us: u64) -> Option<Event> {
        let change = self.guard.trip(t_us, TripReason::Shutdown);
        self.apply(change)
    }

    fn on_hello(&mut self, t_us: u64, h: &Hello) -> Output {
        let mut out = Output::default();
        if h.protocol_version == PROTOCOL_VERSION {
            let change = self.guard.reset(t_us);
            out.event = self.apply(change);
            self.session = true;
            self.last_accepted = None;
            self.watchdog_reset = false;
        }
        // A host of another version gets our BoardInfo too, so it can name both versions; its
        // Drives stay rejected (no session is opened for it).
        let c = self.limits.config();
        out.frame = Some(Frame::BoardInfo(BoardInfo {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: self.identity.firmware_version,
            board_kind: self.identity.kind,
            nonce: h.nonce,
            pw_ceiling_us: c.pw_ceiling_us,
            slew_up_us_per_10ms: c.slew_up_us_per_10ms,
            link_watchdog_ms: c.link_watchdog_ms,
            tick_us: fes_link::TICK_US,
            samples_per_tick: fes_link::SAMPLES_PER_TICK,
            // The very value check_drive enforces (the config's N.m converted once), so that a
            // host capping at it is never rejected.
            motor_max_mnm: self.limits.motor_max_mnm.unsigned_abs(),
        }));
        out
    }

    fn check_drive(&self, d: &Drive) -> Result<(), Rejection> {
        if !self.session {
            return Err(Rejection::NoSession);
        }
        if self.latest_reading != Some(d.seq) {
            return Err(Rejection::Stale);
        }
        if self.last_accepted == Some(d.seq) {
            return Err(Rejection::Duplicate);
        }
        let torque = d.flags.contains(DriveFlags::MOTOR_TORQUE);
        if d.pw_x10us > self.limits.pw_ceiling_x10us
            || (torque && d.motor_mnm.unsigned_abs() > self.limits.motor_max_mnm.unsigned_abs())
        {
            return Err(Rejection::OutOfRange);
        }
        Ok(())
    }

    fn on_drive(&mut self, t_us: u64, d: &Drive) -> Output {
        if let Err(r) = self.check_drive(d) {
            self.drives_rejected = self.drives_rejected.wrapping_add(1);
            return Output {
                frame: Some(self.nack(r.nack_reason(), Drive::KIND, d.seq)),
                event: None,
            };
        }
        self.drives_accepted = self.drives_accepted.wrapping_add(1);
        self.last_accepted = Some(d.seq);
        let change = self.guard.drive(
            t_us,
            Request {
                pw_x10us: d.pw_x10us,
                arm: d.flags.contains(DriveFlags::ARM),
                stop: d.flags.contains(DriveFlags::STOP),
            },
        );
        let event = self.apply(change);
        if self.guard.state() == State::Armed {
            let motor = if d.flags.contains(DriveFlags::MOTOR_TORQUE) {
                Motor::Torque { mnm: d.motor_mnm }
            } else {
                Motor::Hold
            };
            self.set_motor(motor);
        }
        Output { frame: None, event }
    }

    /// Puts a change of the guard into effect: the stimulator first, then the motor to hold if
    /// the board is no longer armed.
    fn apply(&mut self, change: Option<Event>) -> Option<Event> {
        if let Some(e) = change {
            self.hw.set_pulse_width(PulseWidth::from_x10us(e.pw_x10us));
        }
        if self.guard.state() != State::Armed {
            self.set_motor(Motor::Hold);
        }
        self.pw_limited |= self.guard.limited();
        change
    }

    fn set_motor(&mut self, motor: Motor) {
        if motor != self.motor {
            self.motor = motor;
            self.hw.set_motor(motor);
        }
    }

    fn close_tick(&mut self, index: u32, t_us: u64) -> Reading {
        let means = self.averager.take();
        let (state, mut flags) = match self.guard.state() {
            State::Unarmed => (BoardState::Unarmed, FaultFlags::NONE),
            State::Armed => (BoardState::Armed, FaultFlags::NONE),
            State::Tripped(r) => (
                BoardState::Tripped,
                match r {
                    TripReason::Watchdog => FaultFlags::LINK_WATCHDOG,
                    TripReason::Sensor => FaultFlags::SENSOR,
                    TripReason::Shutdown => FaultFlags::SHUTDOWN,
                },
            ),
        };
        if self.pw_limited || self.guard.limited() {
            flags = flags | FaultFlags::PW_LIMITED;
        }
        if self.rx_overflow {
            flags = flags | FaultFlags::RX_OVERFLOW;
        }
        if self.watchdog_reset {
            flags = flags | FaultFlags::WATCHDOG_RESET;
        }
        self.pw_limited = false;
        self.rx_overflow = false;
        self.latest_reading = Some(index);
        let stats = self.decoder.stats();
        Reading {
            seq: index,
            t_board_us: t_us,
            elbow_rad: means.elbow_rad,
            sea_deflection_rad: means.sea_deflection_rad,
            samples: means.samples,
            applied_pw_x10us: self.guard.applied_x10us(),
            motor_mnm: self.motor.reported_mnm(),
            truth_fes_nm: means.truth_fes_nm,
            state,
            fault_flags: flags,
            last_drive_seq: self.last_accepted.unwrap_or(0),
            counters: ReadingCounters {
                crc_errors: stats.crc_errors as u16,
                framing_errors: stats.non_crc_errors() as u16,
                drives_accepted: self.drives_accepted,
                drives_rejected: self.drives_rejected,
            },
        }
    }

    fn nack(&self, reason: NackReason, rejected_kind: u8, rejected_seq: u32) -> Frame {
        Frame::Nack(Nack {
            reason,
            rejected_kind,
            rejected_seq,
            latest_reading_seq: self.latest_reading.unwrap_or(0),
        })
    }
}

/// The kind byte of a rejected frame when it was intact (its CRC matched), else 0.
fn rejected_kind(e: &fes_link::DecodeError) -> u8 {
    use fes_link::DecodeError as E;
    match *e {
        E::UnknownKind { kind } | E::WrongLength { kind, .. } | E::BadValue { kind, .. } => kind,
        _ => 0,
    }
}
