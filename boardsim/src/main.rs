//! `fes-board-sim`: the exoskeleton board emulated on the PC, for running the whole serial path
//! (acquisition's `device.source = "serial"`) without the board.
//!
//! The board's own safety core (`fes_board::Board`) runs on a 1 kHz loop at absolute monotonic
//! times, over the virtual subject (`fes-subject`), on a pseudo-terminal: the same code as the
//! firmware, so what a test shows here about the watchdog is the board's rule, not a copy of it.

mod faults;

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use fes_board::{Board, BoardConfig, Event, Identity, Output, Reason};
use fes_link::{BoardKind, Frame, MAX_FRAME_LEN, encode};
use fes_runtime::clock::{monotonic_ns, sleep_until};
use fes_runtime::shutdown::Shutdown;
use fes_shared::config::Config;

use crate::faults::{FaultConfig, Faults};
use fes_board::emulated::SubjectHardware;
use fes_board_sim::pty;

/// The exoskeleton board emulated on a pseudo-terminal.
///
/// Prints `pty /dev/pts/N` as the first line of stdout: point `[device.serial] path` at it.
/// Runs fes-board's safety core (watchdog, slew limit, ceiling) at 1 kHz in real time over the
/// virtual subject, with the board's default limits (watchdog 30 ms). Time runs at 1x only.
/// SIGTERM or SIGINT stops it: pulse width 0, a `shutdown` line in the event log.
#[derive(Debug, Parser)]
#[command(version = fes_about::VERSION)]
struct Args {
    /// Session config whose `[subject]` parameters the virtual subject uses (defaults if absent).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of the subject's noise and of the fault injection.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also write the pty path (one line) to this file.
    #[arg(long)]
    pty_file: Option<PathBuf>,
    /// Append the board's event log (a JSON line per change of pulse width) to this file.
    #[arg(long)]
    event_log: Option<PathBuf>,
    /// Probability that a frame the board sends is dropped.
    #[arg(long, default_value_t = 0.0, value_parser = probability)]
    drop: f64,
    /// Probability that one random bit of a frame the board sends is flipped.
    #[arg(long, default_value_t = 0.0, value_parser = probability)]
    corrupt: f64,
    /// Hold every outgoing frame this long (ms of board time).
    #[arg(long, default_value_t = 0)]
    delay_ms: u64,
    /// Send nothing after this many seconds of board time (the board keeps running).
    #[arg(long)]
    silent_after: Option<f64>,
    /// A clock fault, for the host's clock check: every Reading claims this many times its
    /// board time (2.0: each 10 ms tick says 20 ms).
    #[arg(long, default_value_t = 1.0)]
    clock_scale: f64,
    /// A clock fault: from this many seconds of board time on, Readings count seq and time from
    /// 0 again, as a board that restarted would.
    #[arg(long)]
    restart_after: Option<f64>,
    /// A clock fault: from this many seconds of board time on, Readings carry a time 40 ms
    /// earlier than the truth (one step back).
    #[arg(long)]
    time_back_after: Option<f64>,
    /// From this many seconds of board time on, every Reading goes out as a frame of an
    /// unknown kind (valid COBS and CRC): a board that talks, but another protocol.
    #[arg(long)]
    garble_after: Option<f64>,
    /// A lie in BoardInfo: announce this pulse-width ceiling (us) instead of the real one.
    #[arg(long)]
    announce_pw_ceiling_us: Option<u16>,
    /// A lie in BoardInfo: announce this slew limit (us per 10 ms) instead of the real one.
    #[arg(long)]
    announce_slew_us_per_10ms: Option<u16>,
    /// A lie in BoardInfo: announce this link watchdog (ms) instead of the real one.
    #[arg(long)]
    announce_watchdog_ms: Option<u16>,
    #[command(flatten)]
    docs: fes_about::Docs,
}

fn probability(s: &str) -> Result<f64, String> {
    let p: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(format!("{p} is not a probability (0..=1)"))
    }
}

/// This emulator's version, reported as the firmware version in BoardInfo.
fn version() -> [u8; 3] {
    let v = |s: &str| s.parse().unwrap_or(0);
    [
        v(env!("CARGO_PKG_VERSION_MAJOR")),
        v(env!("CARGO_PKG_VERSION_MINOR")),
        v(env!("CARGO_PKG_VERSION_PATCH")),
    ]
}

/// The clock faults and the lies of the command line, applied to the frames the board sends.
#[derive(Debug, Default)]
struct ClockLie {
    scale: f64,
    restart_after_us: Option<u64>,
    time_back_after_us: Option<u64>,
    /// seq and time subtracted once the restart began.
    restart_offset: Option<(u32, u64)>,
    /// Announced instead of the real limits: ceiling, slew, watchdog.
    announce: (Option<u16>, Option<u16>, Option<u16>),
}

impl ClockLie {
    fn apply(&mut self, t_us: u64, frame: &Frame) -> Frame {
        if let Frame::BoardInfo(i) = frame {
            let mut i = *i;
            let (ceiling, slew, watchdog) = self.announce;
            i.pw_ceiling_us = ceiling.unwrap_or(i.pw_ceiling_us);
            i.slew_up_us_per_10ms = slew.unwrap_or(i.slew_up_us_per_10ms);
            i.link_watchdog_ms = watchdog.unwrap_or(i.link_watchdog_ms);
            return Frame::BoardInfo(i);
        }
        let Frame::Reading(r) = frame else {
            return frame.clone();
        };
        let mut r = r.clone();
        r.t_board_us = (r.t_board_us as f64 * self.scale) as u64;
        if self.time_back_after_us.is_some_and(|at| t_us >= at) {
            r.t_board_us = r.t_board_us.saturating_sub(40_000);
        }
        if self.restart_after_us.is_some_and(|at| t_us >= at) {
            let (seq0, t0) = *self
                .restart_offset
                .get_or_insert((r.seq, r.t_board_us.saturating_sub(10_000)));
            r.seq -= seq0;
            r.t_board_us -= t0;
            r.last_drive_seq = 0;
        }
        Frame::Reading(r)
    }
}

/// A wire frame of kind 0xEE (no such kind) with a valid CRC, written to `out`; its length.
fn unknown_kind_frame(out: &mut [u8; MAX_FRAME_LEN]) -> usize {
    let mut raw = [0xEE, 1, 2, 3, 4, 0, 0, 0, 0];
    let crc = fes_link::crc::crc32c(&raw[..5]);
    raw[5..].copy_from_slice(&crc.to_le_bytes());
    let n = fes_link::cobs::encode(&raw, &mut out[..]).expect("a short frame fits");
    out[n] = 0;
    n + 1
}

/// Where a call's outputs go: frames to the fault injector, events to the log.
struct Sinks {
    faults: Faults,
    clock: ClockLie,
    garble_after_us: Option<u64>,
    log: Option<File>,
}

impl Sinks {
    fn emit(&mut self, t_us: u64, out: &Output) -> anyhow::Result<()> {
        if let Some(frame) = &out.frame {
            let frame = &self.clock.apply(t_us, frame);
            let mut buf = [0u8; MAX_FRAME_LEN];
            if matches!(frame, Frame::Reading(_))
                && self.garble_after_us.is_some_and(|at| t_us >= at)
            {
                let n = unknown_kind_frame(&mut buf);
                self.faults.push(t_us, &buf[..n]);
                return Ok(());
            }
            let n = encode(frame, &mut buf).context("encode")?;
            self.faults.push(t_us, &buf[..n]);
        }
        if let Some(event) = &out.event {
            self.log_event(event)?;
        }
        Ok(())
    }

    fn log_event(&mut self, event: &Event) -> anyhow::Result<()> {
        if let Some(log) = &mut self.log {
            // One write per line on an unbuffered file: a reader sees whole lines at once.
            log.write_all(event.to_line().as_bytes())
                .context("event log")?;
        }
        Ok(())
    }
}

/// Feeds every byte the host wrote to the board (board time `t_us`).
fn receive(
    pty: &mut pty::Pty,
    board: &mut Board<SubjectHardware>,
    sinks: &mut Sinks,
    t_us: u64,
    rx: &mut [u8],
) -> anyhow::Result<()> {
    loop {
        match pty.master.read(rx) {
            Ok(0) => return Ok(()),
            Ok(n) => {
                for &b in &rx[..n] {
                    let out = board.on_rx_byte(t_us, b);
                    sinks.emit(t_us, &out)?;
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(()),
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => return Err(e).context("read the pty"),
        }
    }
}

/// Writes the frames that are due to the host.
fn transmit(pty: &mut pty::Pty, tx: &[u8]) -> anyhow::Result<()> {
    if tx.is_empty() {
        return Ok(());
    }
    match pty.master.write(tx) {
        // A full pty (no host reading) loses frames, as a UART with nobody listening does; a
        // partial frame is resynchronised by the host's decoder.
        Ok(_) => Ok(()),
        Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => Ok(()),
        Err(e) => Err(e).context("write the pty"),
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let params = match &args.config {
        Some(path) => Config::load(path)?.subject,
        None => Config::default().subject,
    };
    let shutdown = Shutdown::install().context("signal handlers")?;
    let limits = BoardConfig::default()
        .validate()
        .context("the board's default limits")?;
    let mut board = Board::new(
        SubjectHardware::new(&params, args.seed),
        limits,
        Identity {
            firmware_version: version(),
            kind: BoardKind::PcEmulator,
        },
    );
    let mut pty = pty::Pty::open()?;
    println!("pty {}", pty.slave_path);
    std::io::stdout().flush()?;
    if let Some(path) = &args.pty_file {
        std::fs::write(path, format!("{}\n", pty.slave_path))
            .with_context(|| format!("write {}", path.display()))?;
    }
    let log = match &args.event_log {
        Some(path) => Some(
            File::options()
                .create(true)
                .append(true)
                .open(path)
                .with_context(|| format!("open {}", path.display()))?,
        ),
        None => None,
    };
    let mut sinks = Sinks {
        faults: Faults::new(
            FaultConfig {
                drop: args.drop,
                corrupt: args.corrupt,
                delay_us: args.delay_ms * 1000,
                silent_after_us: args.silent_after.map(|s| (s * 1e6) as u64),
            },
            args.seed,
        ),
        garble_after_us: args.garble_after.map(|s| (s * 1e6) as u64),
        clock: ClockLie {
            scale: args.clock_scale,
            restart_after_us: args.restart_after.map(|s| (s * 1e6) as u64),
            time_back_after_us: args.time_back_after.map(|s| (s * 1e6) as u64),
            restart_offset: None,
            announce: (
                args.announce_pw_ceiling_us,
                args.announce_slew_us_per_10ms,
                args.announce_watchdog_ms,
            ),
        },
        log,
    };

    let t0 = monotonic_ns();
    let mut done_ms: u64 = 0;
    let mut rx = [0u8; 256];
    let mut tx = Vec::with_capacity(4096);
    while !shutdown.requested() {
        sleep_until(t0 + (done_ms + 1) * 1_000_000);
        // Board time is ticks x 1 ms, as on the board; a late wake-up runs the missed ticks.
        let now_ms = (monotonic_ns() - t0) / 1_000_000;
        while done_ms < now_ms {
            done_ms += 1;
            let out = board.tick_1khz(done_ms * 1000);
            sinks.emit(done_ms * 1000, &out)?;
        }
        let t_us = done_ms * 1000;
        receive(&mut pty, &mut board, &mut sinks, t_us, &mut rx)?;
        tx.clear();
        sinks.faults.due(t_us, &mut tx);
        transmit(&mut pty, &tx)?;
    }
    let t_us = done_ms * 1000;
    let event = board.shutdown(t_us).unwrap_or(Event {
        t_board_us: t_us,
        pw_x10us: 0,
        reason: Reason::Shutdown,
        last_drive_us: None,
    });
    sinks.log_event(&event)?;
    eprintln!(
        "fes-board-sim: shutdown at board time {} ms; {} frames dropped, {} corrupted by injection",
        done_ms, sinks.faults.dropped, sinks.faults.corrupted
    );
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fes-board-sim: {e:#}");
            ExitCode::FAILURE
        }
    }
}
