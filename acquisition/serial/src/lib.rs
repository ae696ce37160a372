//! The board on a serial port (`device.source = "serial"`): the exoskeleton's STM32F4, or
//! `fes-board-sim` on a pty, speaking fes-link (docs/protocol.md).
//!
//! The port is a plain `std::fs::File` put in raw mode with rustix's termios, not the
//! `serialport` crate: rustix is already a dependency, a pty slave opens like any tty, and no
//! libudev or enumeration is needed: the path comes from the config.
//!
//! The board paces the loop: [`SerialDevice::read`] blocks until its next Reading, and
//! [`SerialDevice::apply`] answers that Reading with one Drive. The board keeps its own
//! watchdog; this side only reports silence ([`SerialError::Silent`]) so the session stops.
//!
//! The pure parts (Reading conversion, the Drive for a drive within the board's announced
//! limits, the motor-limit warning, the link statistics) are free functions and a struct,
//! unit-tested below.

pub mod board_clock;

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::time::{Duration, Instant};

use fes_link::{
    BoardInfo, BoardKind, BoardState, DecodeError, Decoder, DriveFlags, Frame, Hello,
    MAX_FRAME_LEN, PROTOCOL_VERSION, encode,
};
use rustix::event::{PollFd, PollFlags, poll};
use rustix::termios::{OptionalActions, QueueSelector, tcflush, tcgetattr, tcsetattr};
use tracing::{info, warn};

use fes_shared::messages::{Link, link_flags};

use fes_acquisition_core::device::{Device, DeviceError, Drive, Motor, Reading};

/// How often the handshake repeats Hello (docs/protocol.md).
const HELLO_EVERY: Duration = Duration::from_millis(100);
/// How long the handshake waits for BoardInfo in all.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, thiserror::Error)]
pub enum SerialError {
    #[error("cannot open the board's port {path}: {source}")]
    Open {
        path: String,
        source: std::io::Error,
    },
    #[error("no answer from the board at {path} (no BoardInfo within {}s)", HANDSHAKE_TIMEOUT.as_secs())]
    NoAnswer { path: String },
    #[error(
        "the board at {path} speaks protocol version {board}, this acquisition version {host}: update one of them"
    )]
    Version { path: String, board: u16, host: u16 },
    /// BoardInfo's version-1 fields never move and later versions only append, so a BoardInfo
    /// of another length is a board of another version, even though it cannot be decoded here.
    #[error(
        "the board at {path} answered with a {got}-byte BoardInfo, where this acquisition version's protocol {host} has {expected} bytes: the board speaks another protocol version; update one of them"
    )]
    BoardInfoLength {
        path: String,
        got: usize,
        expected: usize,
        host: u16,
    },
    #[error(
        "the board at {path} ticks every {board} us, this acquisition version every {host} us: the session's rates would be wrong; update one of them"
    )]
    Tick { path: String, board: u32, host: u32 },
    #[error(
        "the board at {path} announces {field} = {value}, outside {min}..={max}: its own safety layer would not hold; refusing it"
    )]
    Limits {
        path: String,
        field: &'static str,
        value: u32,
        min: u32,
        max: u32,
    },
    #[error("the board went silent (no Reading for {0} ms)")]
    Silent(u64),
    #[error(
        "the board at {path} sent frames this host cannot read ({crc} with a bad CRC, {other} unknown, malformed or misframed) and no Reading for {ms} ms: another protocol, or a broken line"
    )]
    Garbled {
        path: String,
        ms: u64,
        crc: u32,
        other: u32,
    },
    #[error("the board at {path}: {fault}; stopping the session")]
    Clock {
        path: String,
        fault: board_clock::ClockFault,
    },
    #[error("serial port {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

impl From<SerialError> for DeviceError {
    fn from(e: SerialError) -> Self {
        DeviceError::Read(e.to_string())
    }
}

/// A board Reading in acquisition's terms. The truth torque is the board's (NaN on silicon).
pub fn to_reading(r: &fes_link::Reading) -> Reading {
    Reading {
        elbow_rad: f64::from(r.elbow_rad),
        sea_deflection_rad: f64::from(r.sea_deflection_rad),
        tau_fes_true_nm: f64::from(r.truth_fes_nm),
    }
}

/// The Drive answering Reading `seq` with `drive`, within the limits `limits` announced.
///
/// ARM is set when the drive stimulates or drives torque while the board is not armed (after the
/// handshake, or latched by one of its trips): the host's interlock has already decided the
/// drive is allowed. The pulse width is capped at the board's announced ceiling and the torque
/// at its announced motor limit (either sign): the board would otherwise reject the whole Drive,
/// and a rejected Drive does not feed its watchdog. NaN and infinities are not capped, so that
/// they are still refused here rather than clamped into a valid command.
pub fn drive_frame(
    seq: u32,
    drive: Drive,
    board: BoardState,
    limits: &BoardInfo,
) -> Result<fes_link::Drive, DeviceError> {
    let pw = cap(drive.pw_us, 0.0, f64::from(limits.pw_ceiling_us));
    let max_nm = limits.motor_max_nm();
    let torque = cap(drive.motor.torque_nm(), -max_nm, max_nm);
    fes_link::Drive::from_units(seq, pw, torque, drive_flags(drive, board))
        .map_err(|e| DeviceError::Write(format!("drive for seq {seq}: {e}")))
}

/// MOTOR_TORQUE for a torque drive; ARM when the drive is active and the board is not armed.
fn drive_flags(drive: Drive, board: BoardState) -> DriveFlags {
    let mut flags = DriveFlags::NONE;
    let active = match drive.motor {
        Motor::Hold => drive.pw_us > 0.0,
        Motor::Torque(_) => {
            flags = flags | DriveFlags::MOTOR_TORQUE;
            true
        }
    };
    if active && board != BoardState::Armed {
        flags = flags | DriveFlags::ARM;
    }
    flags
}

/// `v` clamped to `lo..=hi` when finite; NaN and infinities unchanged, for the wire's
/// conversion to refuse (a clamp would turn an infinity into the limit).
fn cap(v: f64, lo: f64, hi: f64) -> f64 {
    if v.is_finite() { v.clamp(lo, hi) } else { v }
}

/// The warning for a session whose `safety.motor_max_nm` is above the board's motor limit: its
/// larger torques are sent capped at the board's, so the session gets less than it asks.
pub fn motor_limit_warning(host_max_nm: f64, board: &BoardInfo) -> Option<String> {
    let board_nm = board.motor_max_nm();
    (host_max_nm > board_nm).then(|| {
        format!(
            "safety.motor_max_nm is {host_max_nm} N.m but the board accepts at most {board_nm} N.m: larger torques are sent as {board_nm} N.m"
        )
    })
}

/// The board `info` describes, if this host can run a session with it: the same protocol
/// version, and the tick this host's 100 Hz loop and every rate in the config assume.
pub fn check_board_info(path: &str, info: BoardInfo) -> Result<BoardInfo, SerialError> {
    if info.protocol_version != PROTOCOL_VERSION {
        return Err(SerialError::Version {
            path: path.into(),
            board: info.protocol_version,
            host: PROTOCOL_VERSION,
        });
    }
    if info.tick_us != fes_link::TICK_US {
        return Err(SerialError::Tick {
            path: path.into(),
            board: info.tick_us,
            host: fes_link::TICK_US,
        });
    }
    Ok(info)
}

/// The board's own limits, checked against the hard bounds every session runs within (the
/// same as the config's, `fes_shared::config`): the board is the second safety layer, and one
/// that announces a ceiling above 500 us, a faster rise than 50 us per 10 ms, or a link
/// watchdog longer than 100 ms (or any of them 0) is not one.
pub fn check_board_limits(path: &str, info: &BoardInfo) -> Result<(), SerialError> {
    use fes_shared::config::{HARD_PW_LIMIT_US, HARD_SLEW_UP_US_PER_10MS, HARD_WATCHDOG_MAX_MS};
    let checks = [
        ("pw_ceiling_us", info.pw_ceiling_us, HARD_PW_LIMIT_US),
        (
            "slew_up_us_per_10ms",
            info.slew_up_us_per_10ms,
            HARD_SLEW_UP_US_PER_10MS,
        ),
        (
            "link_watchdog_ms",
            info.link_watchdog_ms,
            HARD_WATCHDOG_MAX_MS,
        ),
    ];
    for (field, value, max) in checks {
        if value == 0 || f64::from(value) > max {
            return Err(SerialError::Limits {
                path: path.into(),
                field,
                value: u32::from(value),
                min: 1,
                max: max as u32,
            });
        }
    }
    Ok(())
}

/// What the link has seen, for the end-of-session line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Readings received.
    pub readings: u64,
    /// Readings received but superseded by a newer one before the loop read (late loop).
    pub skipped: u64,
    /// Readings never received (gaps in seq).
    pub gaps: u64,
    pub nacks: u64,
    /// Readings after which the board had not accepted a Drive for the tick before.
    pub board_missed_drives: u64,
    /// The board's counters from its latest Reading.
    pub board: fes_link::ReadingCounters,
    last_seq: Option<u32>,
}

impl LinkStats {
    /// Counts one received Reading; gaps in seq are lost frames.
    pub fn on_reading(&mut self, seq: u32) {
        self.readings += 1;
        if let Some(last) = self.last_seq {
            self.gaps += u64::from(seq.wrapping_sub(last).saturating_sub(1));
        }
        self.last_seq = Some(seq);
    }

    /// Counts a Reading whose `last_drive_seq` is not the tick before: the board ran that tick
    /// without a fresh Drive. Before the first accepted Drive there is nothing to miss.
    pub fn on_board_drive(&mut self, seq: u32, last_drive_seq: u32) {
        if last_drive_seq != 0 && last_drive_seq.wrapping_add(1) != seq {
            self.board_missed_drives += 1;
        }
    }

    /// Lost Readings: never received, or received too late to be used.
    pub fn lost(&self) -> u64 {
        self.skipped + self.gaps
    }
}

/// The board behind a serial port.
#[derive(Debug)]
pub struct SerialDevice {
    port: File,
    path: String,
    timeout: Duration,
    decoder: Decoder,
    info: BoardInfo,
    /// The newest Reading handed to the loop, and whether a Drive answered it yet.
    latest: Option<fes_link::Reading>,
    answered: bool,
    /// When the newest Reading arrived (monotonic ns), for the turnaround.
    arrived_ns: u64,
    stats: LinkStats,
    /// The board's clock, checked at every Reading.
    clock: board_clock::BoardClock,
    /// The decoder's CRC and other errors when the last Reading came: more of them and no
    /// Reading is a board that talks, but not this protocol.
    errors_at_reading: (u32, u32),
    /// Reading arrival to Drive written (ns); allocated once here, recording never allocates.
    turnaround: hdrhistogram::Histogram<u64>,
}

impl SerialDevice {
    /// Opens `path`, performs the handshake and logs who the board is; warns when `safety`
    /// allows more motor torque than the board does.
    pub fn open(
        cfg: &fes_shared::config::Serial,
        safety: &fes_shared::config::Safety,
    ) -> Result<Self, SerialError> {
        let path = cfg.path.clone();
        let port = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags((rustix::fs::OFlags::NOCTTY | rustix::fs::OFlags::NONBLOCK).bits() as i32)
            .open(&path)
            .map_err(|source| SerialError::Open {
                path: path.clone(),
                source,
            })?;
        let io = |e: rustix::io::Errno| SerialError::Io {
            path: path.clone(),
            source: e.into(),
        };
        let mut t = tcgetattr(&port).map_err(io)?;
        t.make_raw();
        t.set_speed(cfg.baud).map_err(io)?;
        tcsetattr(&port, OptionalActions::Now, &t).map_err(io)?;
        // Whatever the board sent before we came is stale.
        tcflush(&port, QueueSelector::IFlush).map_err(io)?;
        let mut dev = Self {
            port,
            path,
            timeout: Duration::from_millis(cfg.timeout_ms),
            decoder: Decoder::new(),
            info: handshake_placeholder(),
            latest: None,
            answered: true,
            arrived_ns: 0,
            stats: LinkStats::default(),
            clock: board_clock::BoardClock::default(),
            errors_at_reading: (0, 0),
            turnaround: hdrhistogram::Histogram::new_with_bounds(1_000, 10_000_000_000, 3)
                .expect("valid histogram bounds"),
        };
        dev.info = dev.handshake()?;
        check_board_limits(&dev.path, &dev.info)?;
        dev.log_board(safety.motor_max_nm);
        Ok(dev)
    }

    /// Who the board is and its limits, and a warning if the session's motor limit is above it.
    fn log_board(&self, host_motor_max_nm: f64) {
        let i = &self.info;
        let [a, b, c] = i.firmware_version;
        info!(
            "board at {}: {:?}, firmware {a}.{b}.{c}, protocol {}; its limits: pw ceiling {} us, slew {} us per 10 ms, link watchdog {} ms, motor {} N.m, tick {} us",
            self.path,
            i.board_kind,
            i.protocol_version,
            i.pw_ceiling_us,
            i.slew_up_us_per_10ms,
            i.link_watchdog_ms,
            i.motor_max_nm(),
            i.tick_us
        );
        if let Some(w) = motor_limit_warning(host_motor_max_nm, i) {
            warn!("board at {}: {w}", self.path);
        }
    }

    /// The board's BoardInfo from the handshake.
    pub fn board_info(&self) -> &BoardInfo {
        &self.info
    }

    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The board and the link so far, as the `link` topic carries them.
    pub fn report(&self) -> Link {
        let (s, d, i) = (&self.stats, self.decoder.stats(), &self.info);
        let [major, minor, patch] = i.firmware_version.map(u32::from);
        let q = |q: f64| {
            if self.turnaround.is_empty() {
                0
            } else {
                self.turnaround.value_at_quantile(q)
            }
        };
        let latest = self.latest.as_ref();
        Link {
            seq: latest.map_or(0, |r| u64::from(r.seq)),
            t_sample_ns: self.arrived_ns,
            t_publish_ns: 0,
            t_board_us: latest.map_or(0, |r| r.t_board_us),
            readings: s.readings,
            lost_never_arrived: s.gaps,
            lost_superseded: s.skipped,
            board_missed_drives: s.board_missed_drives,
            host_crc_errors: u64::from(d.crc_errors),
            host_framing_errors: u64::from(d.non_crc_errors()),
            host_resyncs: u64::from(d.resyncs),
            nacks: s.nacks,
            board_crc_errors: u64::from(s.board.crc_errors),
            board_framing_errors: u64::from(s.board.framing_errors),
            board_drives_accepted: u64::from(s.board.drives_accepted),
            board_drives_rejected: u64::from(s.board.drives_rejected),
            turnaround_p50_ns: q(0.5),
            turnaround_p999_ns: q(0.999),
            turnaround_max_ns: if self.turnaround.is_empty() {
                0
            } else {
                self.turnaround.max()
            },
            protocol_version: u32::from(i.protocol_version),
            firmware_version: (major << 16) | (minor << 8) | patch,
            board_kind: i.board_kind as u32,
            pw_ceiling_us: u32::from(i.pw_ceiling_us),
            link_watchdog_ms: u32::from(i.link_watchdog_ms),
            flags: if i.board_kind == BoardKind::Silicon {
                0
            } else {
                link_flags::EMULATED
            },
        }
    }

    /// One round trip over the link: a Hello out, its BoardInfo back (ns of the monotonic
    /// clock, from before the write to after the decode). A Hello resets the board to Unarmed at
    /// pulse width 0, so this is for measuring the link outside a session (`fes-bench link`).
    pub fn round_trip(&mut self, nonce: u32) -> Result<u64, SerialError> {
        let t0 = fes_runtime::clock::monotonic_ns();
        self.send(&Frame::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            host_version: host_version(),
            nonce,
        }))?;
        let until = Instant::now() + HANDSHAKE_TIMEOUT;
        loop {
            let mut back = false;
            self.drain(|f| back |= matches!(f, Frame::BoardInfo(i) if i.nonce == nonce))?;
            if back {
                return Ok(fes_runtime::clock::monotonic_ns() - t0);
            }
            if Instant::now() >= until {
                return Err(SerialError::NoAnswer {
                    path: self.path.clone(),
                });
            }
            self.wait_readable(until)?;
        }
    }

    fn handshake(&mut self) -> Result<BoardInfo, SerialError> {
        // A lone delimiter ends whatever partial frame the board holds.
        self.send_bytes(&[0])?;
        let start = Instant::now();
        // The nonce only tells this open's answers from stale ones: the clock is enough.
        let base = (fes_runtime::clock::monotonic_ns() as u32) & 0xFFFF_FF00;
        let mut attempt: u32 = 0;
        while start.elapsed() < HANDSHAKE_TIMEOUT {
            self.send(&Frame::Hello(Hello {
                protocol_version: PROTOCOL_VERSION,
                host_version: host_version(),
                nonce: base | (attempt & 0xFF),
            }))?;
            if let Some(i) = self.board_info_until(Instant::now() + HELLO_EVERY, base, attempt)? {
                return check_board_info(&self.path, i);
            }
            attempt += 1;
        }
        Err(SerialError::NoAnswer {
            path: self.path.clone(),
        })
    }

    /// The BoardInfo answering one of this handshake's Hellos (nonce `base | 0..=attempt`), if
    /// it comes before `until`. An intact BoardInfo of another length is a board of another
    /// protocol version (its nonce cannot be read, and it needs none: any such answer says so).
    fn board_info_until(
        &mut self,
        until: Instant,
        base: u32,
        attempt: u32,
    ) -> Result<Option<BoardInfo>, SerialError> {
        let ours = |nonce: u32| nonce & 0xFFFF_FF00 == base && (nonce & 0xFF) <= attempt;
        let (mut found, mut other_len) = (None, None);
        while found.is_none() && Instant::now() < until {
            self.wait_readable(until)?;
            self.drain_results(|r| match r {
                Ok(Frame::BoardInfo(i)) if ours(i.nonce) => found = Some(i),
                Err(DecodeError::WrongLength {
                    kind: BoardInfo::KIND,
                    got,
                    ..
                }) => other_len = Some(got),
                _ => {}
            })?;
            if let Some(got) = other_len {
                return Err(SerialError::BoardInfoLength {
                    path: self.path.clone(),
                    got,
                    expected: BoardInfo::BODY_LEN,
                    host: PROTOCOL_VERSION,
                });
            }
        }
        Ok(found)
    }

    fn io(&self, source: std::io::Error) -> SerialError {
        SerialError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn send(&mut self, frame: &Frame) -> Result<(), SerialError> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(frame, &mut buf).expect("MAX_FRAME_LEN holds every frame");
        self.send_bytes(&buf[..n])
    }

    fn send_bytes(&mut self, mut bytes: &[u8]) -> Result<(), SerialError> {
        // A frame is 55 bytes at most: the port's buffer takes it at once unless the board stopped
        // reading, and then a short wait decides.
        let until = Instant::now() + self.timeout.max(Duration::from_millis(10));
        while !bytes.is_empty() {
            match self.port.write(bytes) {
                Ok(n) => bytes = &bytes[n..],
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock && Instant::now() < until => {
                    std::thread::sleep(Duration::from_micros(200));
                }
                Err(e) => return Err(self.io(e)),
            }
        }
        Ok(())
    }

    /// Waits until the port has bytes or `until` passes.
    fn wait_readable(&self, until: Instant) -> Result<(), SerialError> {
        let left = until.saturating_duration_since(Instant::now());
        let ts = rustix::time::Timespec {
            tv_sec: left.as_secs() as i64,
            tv_nsec: i64::from(left.subsec_nanos()),
        };
        let mut fds = [PollFd::new(&self.port, PollFlags::IN)];
        match poll(&mut fds, Some(&ts)) {
            Ok(_) | Err(rustix::io::Errno::INTR) => Ok(()),
            Err(e) => Err(self.io(e.into())),
        }
    }

    /// Reads every byte available now, handing each decoded frame to `on_frame`.
    fn drain(&mut self, mut on_frame: impl FnMut(Frame)) -> Result<(), SerialError> {
        self.drain_results(|r| {
            if let Ok(f) = r {
                on_frame(f);
            }
        })
    }

    /// Reads every byte available now, handing each of the decoder's results, rejections
    /// included, to `on_result`.
    fn drain_results(
        &mut self,
        mut on_result: impl FnMut(Result<Frame, DecodeError>),
    ) -> Result<(), SerialError> {
        let mut buf = [0u8; 512];
        loop {
            match self.port.read(&mut buf) {
                Ok(0) => return Ok(()),
                Ok(n) => self.decoder.feed(&buf[..n], &mut on_result),
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(()),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.io(e)),
            }
        }
    }

    /// Blocks until the board's next Reading (the newest if several came), or the timeout.
    fn next_reading(&mut self) -> Result<fes_link::Reading, SerialError> {
        let until = Instant::now() + self.timeout;
        loop {
            let mut newest: Option<fes_link::Reading> = None;
            let mut stats = self.stats;
            let mut clock = self.clock;
            let mut clock_fault = None;
            self.drain(|f| match f {
                Frame::Reading(r) => {
                    if let Err(e) = clock.on_reading(r.seq, r.t_board_us) {
                        clock_fault.get_or_insert(e);
                    }
                    stats.on_reading(r.seq);
                    if newest.is_some() {
                        stats.skipped += 1;
                    }
                    newest = Some(r);
                }
                Frame::Nack(_) => stats.nacks += 1,
                _ => {}
            })?;
            self.stats = stats;
            self.clock = clock;
            if let Some(fault) = clock_fault {
                // The stop that follows answers the board's newest Reading, not one it has
                // moved past (which it would reject, leaving the stop to its own watchdog).
                if newest.is_some() {
                    self.latest = newest;
                    self.answered = false;
                }
                return Err(SerialError::Clock {
                    path: self.path.clone(),
                    fault,
                });
            }
            let d = self.decoder.stats();
            let errors = (d.crc_errors, d.non_crc_errors());
            if let Some(r) = newest {
                self.errors_at_reading = errors;
                self.arrived_ns = fes_runtime::clock::monotonic_ns();
                self.stats.on_board_drive(r.seq, r.last_drive_seq);
                self.stats.board = r.counters;
                return Ok(r);
            }
            if Instant::now() >= until {
                let ms = self.timeout.as_millis() as u64;
                let (crc0, other0) = self.errors_at_reading;
                if errors != self.errors_at_reading {
                    return Err(SerialError::Garbled {
                        path: self.path.clone(),
                        ms,
                        crc: errors.0 - crc0,
                        other: errors.1 - other0,
                    });
                }
                return Err(SerialError::Silent(ms));
            }
            self.wait_readable(until)?;
        }
    }

    fn log_stats(&self) {
        let s = &self.stats;
        let d = self.decoder.stats();
        info!(
            "serial link {}: {} readings, {} lost ({} never arrived, {} superseded), {} nacks; host decoder: {} CRC errors, {} framing errors, {} resyncs; board: {} CRC errors, {} framing errors, {} drives accepted, {} rejected",
            self.path,
            s.readings,
            s.lost(),
            s.gaps,
            s.skipped,
            s.nacks,
            d.crc_errors,
            d.non_crc_errors(),
            d.resyncs,
            s.board.crc_errors,
            s.board.framing_errors,
            s.board.drives_accepted,
            s.board.drives_rejected
        );
    }
}

/// BoardInfo before the handshake filled it in (never read: open returns only after it).
fn handshake_placeholder() -> BoardInfo {
    BoardInfo {
        protocol_version: 0,
        firmware_version: [0; 3],
        board_kind: BoardKind::Silicon,
        nonce: 0,
        pw_ceiling_us: 0,
        slew_up_us_per_10ms: 0,
        link_watchdog_ms: 0,
        tick_us: 0,
        samples_per_tick: 0,
        motor_max_mnm: 0,
    }
}

fn host_version() -> [u8; 3] {
    let v = |s: &str| s.parse().unwrap_or(0);
    [
        v(env!("CARGO_PKG_VERSION_MAJOR")),
        v(env!("CARGO_PKG_VERSION_MINOR")),
        v(env!("CARGO_PKG_VERSION_PATCH")),
    ]
}

impl Device for SerialDevice {
    fn simulated(&self) -> bool {
        self.info.board_kind != BoardKind::Silicon
    }

    fn paced_by_device(&self) -> bool {
        true
    }

    fn read(&mut self) -> Result<Reading, DeviceError> {
        let r = self.next_reading()?;
        self.latest = Some(r);
        self.answered = false;
        Ok(to_reading(&r))
    }

    /// Sends the Drive answering the newest Reading. The board accepts one Drive per Reading, so
    /// a second apply in the same tick (the loop's stop on a fault after its first) is not sent;
    /// the loop's stops come before its settled drive in a tick, so what the board got is the
    /// first, a stop, and the interlock latches it anyway. Before any Reading there is nothing to
    /// answer: the board is unarmed at pulse width 0 after the handshake.
    fn apply(&mut self, drive: Drive) -> Result<(), DeviceError> {
        let Some(r) = self.latest else {
            return Ok(());
        };
        if self.answered {
            return Ok(());
        }
        let d = drive_frame(r.seq, drive, r.state, &self.info)?;
        self.answered = true;
        self.send(&Frame::Drive(d))
            .map_err(|e| DeviceError::Write(e.to_string()))?;
        let took = fes_runtime::clock::monotonic_ns().saturating_sub(self.arrived_ns);
        self.turnaround.saturating_record(took.max(1));
        Ok(())
    }

    fn link_report(&self) -> Option<Link> {
        Some(self.report())
    }

    /// Latches the board off with a STOP Drive answering its next Reading (the shutdown drive
    /// answered the current one), so it does not wait for its watchdog.
    fn stop(&mut self) -> Result<(), DeviceError> {
        let r = self.next_reading()?;
        let d = fes_link::Drive {
            seq: r.seq,
            pw_x10us: 0,
            motor_mnm: 0,
            flags: DriveFlags::STOP,
        };
        self.latest = Some(r);
        self.answered = true;
        self.send(&Frame::Drive(d))
            .map_err(|e| DeviceError::Write(e.to_string()))
    }
}

impl Drop for SerialDevice {
    fn drop(&mut self) {
        self.log_stats();
        if self.stats.lost() > 0 {
            warn!(
                "serial link {}: {} Readings lost in the session",
                self.path,
                self.stats.lost()
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A board announcing these two limits (the rest as before any handshake).
    fn board(pw_ceiling_us: u16, motor_max_mnm: u32) -> BoardInfo {
        BoardInfo {
            pw_ceiling_us,
            motor_max_mnm,
            ..handshake_placeholder()
        }
    }

    #[test]
    fn a_board_whose_own_limits_are_no_safety_layer_is_refused_naming_the_field() {
        let ours = BoardInfo {
            slew_up_us_per_10ms: 20,
            link_watchdog_ms: 30,
            ..board(500, 4000)
        };
        assert!(check_board_limits("/dev/ttyACM0", &ours).is_ok());
        for (info, field) in [
            (
                BoardInfo {
                    pw_ceiling_us: 6553,
                    ..ours
                },
                "pw_ceiling_us = 6553",
            ),
            (
                BoardInfo {
                    slew_up_us_per_10ms: 65535,
                    ..ours
                },
                "slew_up_us_per_10ms = 65535",
            ),
            (
                BoardInfo {
                    link_watchdog_ms: 65535,
                    ..ours
                },
                "link_watchdog_ms = 65535",
            ),
            (
                BoardInfo {
                    link_watchdog_ms: 0,
                    ..ours
                },
                "link_watchdog_ms = 0",
            ),
        ] {
            let e = check_board_limits("/dev/ttyACM0", &info)
                .unwrap_err()
                .to_string();
            assert!(e.contains(field) && e.contains("refusing"), "{e}");
        }
    }

    #[test]
    fn a_board_of_another_version_or_tick_is_refused_naming_both() {
        let ours = BoardInfo {
            protocol_version: PROTOCOL_VERSION,
            tick_us: fes_link::TICK_US,
            ..handshake_placeholder()
        };
        assert!(check_board_info("/dev/ttyUSB0", ours).is_ok());
        let old = BoardInfo {
            protocol_version: 1,
            ..ours
        };
        let e = check_board_info("/dev/ttyUSB0", old)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("protocol version 1") && e.contains(&format!("version {PROTOCOL_VERSION}")),
            "{e}"
        );
        let slow = BoardInfo {
            tick_us: 20_000,
            ..ours
        };
        let e = check_board_info("/dev/ttyUSB0", slow)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("every 20000 us") && e.contains("every 10000 us"),
            "{e}"
        );
    }

    #[test]
    fn a_reading_keeps_its_values_and_a_nan_truth() {
        let mut r = fes_link::Reading {
            seq: 7,
            t_board_us: 80_000,
            elbow_rad: 0.25,
            sea_deflection_rad: -0.125,
            samples: 10,
            applied_pw_x10us: 0,
            motor_mnm: 0,
            truth_fes_nm: 1.5,
            state: BoardState::Armed,
            fault_flags: fes_link::FaultFlags::NONE,
            last_drive_seq: 6,
            counters: fes_link::ReadingCounters::default(),
        };
        let a = to_reading(&r);
        assert_eq!(a.elbow_rad, 0.25);
        assert_eq!(a.sea_deflection_rad, -0.125);
        assert_eq!(a.tau_fes_true_nm, 1.5);
        r.truth_fes_nm = f32::NAN;
        assert!(to_reading(&r).tau_fes_true_nm.is_nan());
    }

    #[test]
    fn stimulation_arms_an_unarmed_or_tripped_board_only() {
        let stim = Drive::stimulation(200.0);
        for (state, arm) in [
            (BoardState::Unarmed, true),
            (BoardState::Tripped, true),
            (BoardState::Armed, false),
        ] {
            let d = drive_frame(3, stim, state, &board(500, 10_000)).unwrap();
            assert_eq!(d.seq, 3);
            assert_eq!(d.pw_x10us, 2000);
            assert_eq!(d.flags.contains(DriveFlags::ARM), arm, "{state:?}");
            assert!(!d.flags.contains(DriveFlags::MOTOR_TORQUE));
        }
        let off = drive_frame(
            3,
            Drive::default(),
            BoardState::Tripped,
            &board(500, 10_000),
        )
        .unwrap();
        assert_eq!(off.flags, DriveFlags::NONE);
        assert_eq!(off.pw_x10us, 0);
    }

    #[test]
    fn torque_sets_its_flag_and_arms() {
        let d = Drive {
            pw_us: 0.0,
            motor: Motor::Torque(-1.25),
        };
        let f = drive_frame(1, d, BoardState::Unarmed, &board(500, 10_000)).unwrap();
        assert!(f.flags.contains(DriveFlags::MOTOR_TORQUE));
        assert!(f.flags.contains(DriveFlags::ARM));
        assert_eq!(f.motor_mnm, -1250);
    }

    #[test]
    fn pulse_width_is_capped_at_the_board_ceiling_and_non_finite_refused() {
        let limits = board(400, 10_000);
        let d = drive_frame(1, Drive::stimulation(900.0), BoardState::Armed, &limits).unwrap();
        assert_eq!(d.pw_x10us, 4000);
        for pw in [f64::NAN, f64::INFINITY] {
            assert!(drive_frame(1, Drive::stimulation(pw), BoardState::Armed, &limits).is_err());
        }
    }

    #[test]
    fn torque_is_capped_at_the_boards_motor_limit_either_way_and_non_finite_refused() {
        let limits = board(500, 4_000);
        let torque = |nm| Drive {
            pw_us: 0.0,
            motor: Motor::Torque(nm),
        };
        for (nm, sent_mnm) in [(6.5, 4_000), (-6.5, -4_000), (4.0, 4_000), (-3.25, -3_250)] {
            let d = drive_frame(1, torque(nm), BoardState::Armed, &limits).unwrap();
            assert_eq!(d.motor_mnm, sent_mnm, "{nm} N.m");
            assert!(d.flags.contains(DriveFlags::MOTOR_TORQUE));
        }
        for nm in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(
                drive_frame(1, torque(nm), BoardState::Armed, &limits).is_err(),
                "{nm} N.m"
            );
        }
    }

    #[test]
    fn a_session_motor_limit_above_the_boards_is_warned_with_both_numbers() {
        let limits = board(500, 7_500);
        let w = motor_limit_warning(10.0, &limits).expect("10 N.m is above the board's 7.5");
        assert!(w.contains("10 N.m") && w.contains("7.5 N.m"), "{w}");
        assert_eq!(motor_limit_warning(7.5, &limits), None);
        assert_eq!(motor_limit_warning(2.0, &limits), None);
    }

    #[test]
    fn seq_gaps_and_superseded_readings_are_lost() {
        let mut s = LinkStats::default();
        for seq in [10, 11, 14, 15] {
            s.on_reading(seq);
        }
        s.skipped += 1;
        assert_eq!(s.readings, 4);
        assert_eq!(s.gaps, 2);
        assert_eq!(s.lost(), 3);
    }
}
