//! The board a session runs against when `--board` is given: `fes-board-sim` (the board
//! emulated on the PC) or QEMU running the real firmware. Both show up as a pseudo-terminal that
//! acquisition opens as `device.serial.path`, and both write the board's event log beside the
//! recording as `<session>.board.jsonl`.
//!
//! The board starts before every other process and stops after all of them: a real board is
//! never stopped by the PC, so everything the session does (acquisition's STOP, or acquisition
//! dying and the board's own watchdog acting) happens while the board runs and is in its log.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use fes_board_sim::spawn::{qemu_command, wait_for_pty};
use fes_runtime::shutdown::SUPERVISOR_ENV;

/// How long a board may take to offer its pty (QEMU loads the firmware first).
const PTY_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a board may take to stop after SIGTERM before it is killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(5);
/// Longest wait, before a board is stopped, for its own log to show stimulation off.
const OFF_TIMEOUT: Duration = Duration::from_secs(2);

/// Which board `--board` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BoardChoice {
    /// fes-board-sim: the board's safety core over the virtual subject, in real time on a pty.
    Sim,
    /// The real firmware (thumbv7em ELF) under QEMU's netduinoplus2 (STM32F405).
    Qemu,
}

/// Fault injection of the emulated board (fes-board-sim's options of the same names).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct BoardFaults {
    /// With --board sim: probability that a frame the board sends is dropped.
    #[arg(long, value_name = "P")]
    pub board_drop: Option<f64>,
    /// With --board sim: probability that a bit of a frame the board sends is flipped.
    #[arg(long, value_name = "P")]
    pub board_corrupt: Option<f64>,
    /// With --board sim: hold every frame the board sends this long (ms).
    #[arg(long, value_name = "MS")]
    pub board_delay_ms: Option<u64>,
    /// With --board sim: the board sends nothing after this many seconds (its watchdog still
    /// runs; acquisition stops the session when the Readings stop).
    #[arg(long, value_name = "S")]
    pub board_silent_after: Option<f64>,
}

impl BoardFaults {
    fn args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(p) = self.board_drop {
            a.extend(["--drop".to_string(), p.to_string()]);
        }
        if let Some(p) = self.board_corrupt {
            a.extend(["--corrupt".to_string(), p.to_string()]);
        }
        if let Some(ms) = self.board_delay_ms {
            a.extend(["--delay-ms".to_string(), ms.to_string()]);
        }
        if let Some(s) = self.board_silent_after {
            a.extend(["--silent-after".to_string(), s.to_string()]);
        }
        a
    }
}

/// Everything needed to start the chosen board.
#[derive(Debug)]
pub struct BoardSpec<'a> {
    pub choice: BoardChoice,
    pub bin_dir: &'a Path,
    pub config: &'a Path,
    pub seed: u64,
    pub event_log: PathBuf,
    pub faults: &'a BoardFaults,
    pub qemu: Option<&'a Path>,
    pub firmware: Option<&'a Path>,
}

/// A running board: its process, its pty, its event log.
#[derive(Debug)]
pub struct Board {
    pub choice: BoardChoice,
    child: Child,
    pub pty: String,
    pub event_log: PathBuf,
    pub exit: Option<ExitStatus>,
    pub killed: bool,
}

impl Board {
    /// Starts the board and waits until it names its pty.
    pub fn start(spec: &BoardSpec) -> anyhow::Result<Self> {
        let faulty = !spec.faults.args().is_empty();
        let mut child = match spec.choice {
            BoardChoice::Sim => {
                let bin = spec.bin_dir.join("fes-board-sim");
                if !bin.is_file() {
                    bail!(
                        "{} is missing: build with `cargo build --release --workspace`",
                        bin.display()
                    );
                }
                spawn(
                    Command::new(&bin)
                        // It stops (pulse width 0, a shutdown line) if the launcher dies.
                        .env(SUPERVISOR_ENV, std::process::id().to_string())
                        .arg("--config")
                        .arg(spec.config)
                        .args(["--seed", &spec.seed.to_string()])
                        .arg("--event-log")
                        .arg(&spec.event_log)
                        .args(spec.faults.args())
                        .stdout(Stdio::piped()),
                )?
            }
            BoardChoice::Qemu => {
                if faulty {
                    bail!(
                        "--board-drop, --board-corrupt, --board-delay-ms and --board-silent-after need --board sim"
                    );
                }
                let qemu = spec.qemu.context(
                    "--board qemu needs --qemu (launch.sh passes target/qemu/qemu-system-arm)",
                )?;
                let elf = spec
                    .firmware
                    .context("--board qemu needs --firmware (launch.sh passes the release ELF)")?;
                for (what, p, how) in [
                    ("QEMU", qemu, "run firmware/qemu/fetch.sh"),
                    ("the firmware", elf, "cd firmware && cargo build --release"),
                ] {
                    if !p.is_file() {
                        bail!("{what} is missing at {}: {how}", p.display());
                    }
                }
                // USART1 is the link (a pty), USART2 the event log (a file): firmware/qemu/run.sh.
                let mut cmd = qemu_command(qemu, elf, &spec.event_log);
                spawn(crate::parent_death::terminate_with_parent(&mut cmd))?
            }
        };
        // The rest of the board's stream goes to the launcher's stderr.
        let pty = match wait_for_pty(&mut child, PTY_TIMEOUT, |line| eprintln!("board: {line}")) {
            Ok(p) => p,
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(e.into());
            }
        };
        Ok(Self {
            choice: spec.choice,
            child,
            pty,
            event_log: spec.event_log.clone(),
            exit: None,
            killed: false,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn name(&self) -> &'static str {
        match self.choice {
            BoardChoice::Sim => "board (fes-board-sim)",
            BoardChoice::Qemu => "board (QEMU)",
        }
    }

    /// Exit status if it has ended (reaps it).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none() {
            self.exit = self.child.try_wait().ok().flatten();
        }
        self.exit
    }

    /// Once the board's log shows stimulation off (at most [`OFF_TIMEOUT`]): SIGTERM by PID,
    /// then waits, then SIGKILL.
    ///
    /// The board turns stimulation off on its own: on acquisition's final drive, or by its link
    /// watchdog when acquisition died. Stopping an emulated board before it did would take that
    /// stop, and its line in the log, with it: QEMU on a loaded machine runs its 30 ms of board
    /// time late (seen: the session ended with the log's last line at 62.5 us).
    pub fn stop(&mut self) -> ExitStatus {
        if let Some(st) = self.poll() {
            return st;
        }
        let start = Instant::now();
        while !log_shows_off(&self.event_log) && start.elapsed() < OFF_TIMEOUT {
            if let Some(st) = self.poll() {
                return st;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        if !log_shows_off(&self.event_log) {
            tracing::warn!(
                "{}'s log does not show stimulation off {} s after the session ended; stopping it",
                self.name(),
                OFF_TIMEOUT.as_secs()
            );
        }
        let (st, killed) = crate::supervisor::stop_child(&mut self.child, STOP_TIMEOUT, || {});
        self.exit = Some(st);
        self.killed = killed;
        st
    }

    /// Stopped on request and ended by itself. QEMU ends on SIGTERM with the signal, which is
    /// how it stops: only a kill after the timeout is unclean for it.
    pub fn clean(&self) -> bool {
        !self.killed
            && self.exit.is_some_and(|s| match self.choice {
                BoardChoice::Sim => s.success(),
                BoardChoice::Qemu => true,
            })
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        if self.poll().is_none() {
            self.stop();
        }
    }
}

/// Whether the board's event log (JSON lines) ends with pulse width 0: its last complete line
/// says `"pw_us": 0`, or there is none (the board never changed its pulse width, or wrote no log
/// yet). The line the board is still writing does not count.
fn log_shows_off(path: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path) else {
        return true;
    };
    let complete = text.rfind('\n').map_or("", |end| &text[..end]);
    let Some(last) = complete.lines().rfind(|l| !l.trim().is_empty()) else {
        return true;
    };
    serde_json::from_str::<serde_json::Value>(last).is_ok_and(|v| v["pw_us"].as_f64() == Some(0.0))
}

fn spawn(cmd: &mut Command) -> anyhow::Result<Child> {
    use std::os::unix::process::CommandExt;
    // Its own process group: a Ctrl-C in the terminal reaches only the launcher, which stops
    // the board last.
    cmd.process_group(0)
        .spawn()
        .with_context(|| format!("start {:?}", cmd.get_program()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_board_log_shows_off_only_when_its_last_line_has_pulse_width_0() {
        let dir = std::env::temp_dir().join(format!("fes-board-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("b.jsonl");
        assert!(log_shows_off(&log), "no log yet: nothing to wait for");
        let on = "{\"t_board_us\":1744000,\"pw_us\":62.5,\"reason\":\"command\"}\n";
        let off = "{\"t_board_us\":1774000,\"pw_us\":0.0,\"reason\":\"watchdog\",\"last_drive_us\":1744000}\n";
        for (text, shows_off) in [
            (String::new(), true),
            (on.to_string(), false),
            (format!("{on}{off}"), true),
            // The line being written is not a line yet.
            (format!("{on}{{\"t_board_us\":17"), false),
            (format!("{off}{on}"), false),
        ] {
            std::fs::write(&log, &text).unwrap();
            assert_eq!(log_shows_off(&log), shows_off, "{text:?}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn fault_options_become_the_emulators_options() {
        let f = BoardFaults {
            board_drop: Some(0.1),
            board_silent_after: Some(2.5),
            ..Default::default()
        };
        assert_eq!(f.args(), ["--drop", "0.1", "--silent-after", "2.5"]);
    }
}
