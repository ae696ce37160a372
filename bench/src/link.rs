//! `fes-bench link`: the serial link's round trip, measured in one run beside a raw pty echo.
//!
//! Three rows, each `--pings` round trips of acquisition's own serial code
//! ([`SerialDevice::round_trip`]: a Hello out, its BoardInfo back):
//! - `pty echo`: a thread that echoes every byte on a pty's master, the floor a pty allows
//!   (the Hello's bytes out, the same bytes back);
//! - `fes-board-sim`: the emulated board (its 1 kHz loop reads the pty once per millisecond, as
//!   the firmware's main loop handles a received frame once per tick);
//! - `qemu`: the real firmware under QEMU, when `--qemu` and `--firmware` are given.
//!
//! Pings run outside a session (a Hello resets the board to Unarmed). Wall times on a shared VM
//! swing between hours: compare the rows of one run, not runs.

use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use serde::Serialize;

use fes_board_sim::pty::Pty;
use fes_board_sim::spawn::{qemu_command, wait_for_pty};
use fes_link::{Frame, Hello, MAX_FRAME_LEN, PROTOCOL_VERSION, encode};
use fes_runtime::clock::monotonic_ns;
use fes_serial::SerialDevice;

/// One row of the table.
#[derive(Debug, Serialize)]
pub struct Row {
    pub path: String,
    pub pings: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Row {
    fn new(path: &str, h: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        Self {
            path: path.into(),
            pings: h.len(),
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1_000, 60_000_000_000, 3).expect("valid bounds")
}

/// Runs every row; `bin_dir` holds fes-board-sim.
pub fn run(pings: u64, bin_dir: &Path, qemu: Option<(&Path, &Path)>) -> anyhow::Result<Vec<Row>> {
    if pings == 0 {
        bail!("--pings must be at least 1");
    }
    let mut rows = vec![Row::new("pty echo", &pty_echo(pings)?)];
    let sim = bin_dir.join("fes-board-sim");
    if !sim.is_file() {
        bail!(
            "{} is missing: cargo build --release --workspace",
            sim.display()
        );
    }
    let mut board = Spawned::start(Command::new(&sim).stdout(Stdio::piped()))?;
    rows.push(Row::new("fes-board-sim", &board_pings(&board.pty, pings)?));
    board.stop();
    if let Some((qemu, elf)) = qemu {
        let log = std::env::temp_dir().join(format!("fes-bench-link-{}.jsonl", std::process::id()));
        let mut board = Spawned::start(&mut qemu_command(qemu, &elf, &log))?;
        let h = board_pings(&board.pty, pings);
        board.stop();
        let _ = std::fs::remove_file(&log);
        rows.push(Row::new("qemu (firmware)", &h?));
    }
    Ok(rows)
}

/// The table for people.
pub fn table(rows: &[Row]) -> String {
    let mut s = format!(
        "{:<16} {:>6} {:>10} {:>10} {:>10} {:>10}\n",
        "round trip", "pings", "p50 us", "p99 us", "p99.9 us", "max us"
    );
    for r in rows {
        s += &format!(
            "{:<16} {:>6} {:>10.1} {:>10.1} {:>10.1} {:>10.1}\n",
            r.path, r.pings, r.p50_us, r.p99_us, r.p999_us, r.max_us
        );
    }
    s
}

/// Round trips of a Hello-sized write through a pty whose master echoes at once.
fn pty_echo(pings: u64) -> anyhow::Result<Histogram<u64>> {
    let pty = Pty::open()?;
    let stop = Arc::new(AtomicBool::new(false));
    let mut master = pty.master.try_clone().context("clone the pty master")?;
    let echo = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || -> std::io::Result<()> {
            let mut buf = [0u8; 256];
            while !stop.load(Ordering::Relaxed) {
                let mut fds = [rustix::event::PollFd::new(
                    &master,
                    rustix::event::PollFlags::IN,
                )];
                let timeout = rustix::time::Timespec {
                    tv_sec: 0,
                    tv_nsec: 50_000_000,
                };
                let _ = rustix::event::poll(&mut fds, Some(&timeout));
                match master.read(&mut buf) {
                    Ok(n) => master.write_all(&buf[..n])?,
                    Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(e) => return Err(e),
                }
            }
            Ok(())
        })
    };
    let result = echo_pings(&pty.slave_path, pings);
    stop.store(true, Ordering::Relaxed);
    echo.join().expect("echo thread").context("pty echo")?;
    result
}

fn echo_pings(path: &str, pings: u64) -> anyhow::Result<Histogram<u64>> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut port = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(rustix::fs::OFlags::NOCTTY.bits() as i32)
        .open(path)
        .with_context(|| format!("open {path}"))?;
    let mut t = rustix::termios::tcgetattr(&port)?;
    t.make_raw();
    rustix::termios::tcsetattr(&port, rustix::termios::OptionalActions::Now, &t)?;
    let mut frame = [0u8; MAX_FRAME_LEN];
    let n = encode(
        &Frame::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            host_version: [0; 3],
            nonce: 0,
        }),
        &mut frame,
    )?;
    let mut h = histogram();
    let mut back = vec![0u8; n];
    for _ in 0..pings {
        let t0 = monotonic_ns();
        port.write_all(&frame[..n])?;
        port.read_exact(&mut back)?;
        h.saturating_record((monotonic_ns() - t0).max(1));
        if back != frame[..n] {
            bail!("the pty echo changed the bytes");
        }
    }
    Ok(h)
}

/// Round trips with a board on `pty`, through acquisition's serial code.
fn board_pings(pty: &str, pings: u64) -> anyhow::Result<Histogram<u64>> {
    let cfg = fes_shared::config::Serial {
        path: pty.to_string(),
        ..Default::default()
    };
    // The default safety section: these pings never drive the motor.
    let safety = fes_shared::config::Safety::default();
    let mut dev =
        SerialDevice::open(&cfg, &safety).with_context(|| format!("the board on {pty}"))?;
    let mut h = histogram();
    for i in 0..pings {
        let ns = dev.round_trip(0x5000_0000 | i as u32)?;
        h.saturating_record(ns.max(1));
    }
    Ok(h)
}

/// A board process, stopped by PID on drop.
struct Spawned {
    child: Child,
    pty: String,
}

impl Spawned {
    /// Starts it and reads the pty it names on stdout (`pty /dev/pts/N`, or QEMU's
    /// `char device redirected to /dev/pts/N`).
    fn start(cmd: &mut Command) -> anyhow::Result<Self> {
        let mut child = cmd
            .spawn()
            .with_context(|| format!("start {:?}", cmd.get_program()))?;
        match wait_for_pty(&mut child, Duration::from_secs(10), |_| {}) {
            Ok(pty) => Ok(Self { child, pty }),
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                Err(e).with_context(|| format!("{:?}", cmd.get_program()))
            }
        }
    }

    fn stop(&mut self) {
        if let Some(pid) = rustix::process::Pid::from_raw(self.child.id() as i32) {
            let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
        }
        let start = Instant::now();
        while self.child.try_wait().ok().flatten().is_none() {
            if start.elapsed() > Duration::from_secs(5) {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The directory of this executable (where cargo puts every release binary).
pub fn own_dir() -> anyhow::Result<PathBuf> {
    Ok(std::env::current_exe()?
        .parent()
        .context("no directory")?
        .to_path_buf())
}
