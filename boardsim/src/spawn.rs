//! How a board process is started and found: the QEMU command line that runs the firmware with
//! its link on a pty, and the pty a board names on stdout. The launcher (`--board`) and
//! `fes-bench link` start boards the same way through these.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// QEMU 7.2 running the firmware `elf` on the STM32F405 of `netduinoplus2`: USART1 is the link
/// (a pty, named on stdout), USART2 the event log (written to `event_log`), as
/// firmware/qemu/run.sh has it. Stdout is piped for [`wait_for_pty`].
pub fn qemu_command(qemu: &Path, elf: &Path, event_log: &Path) -> Command {
    let mut cmd = Command::new(qemu);
    cmd.args([
        "-M",
        "netduinoplus2",
        "-nographic",
        "-monitor",
        "none",
        "-kernel",
    ])
    .arg(elf)
    .args(["-serial", "pty", "-serial"])
    .arg(format!("file:{}", event_log.display()))
    .stdout(Stdio::piped());
    cmd
}

/// The pty path in one line of a board's output: `pty /dev/pts/N` (fes-board-sim's first
/// line) or `char device redirected to /dev/pts/N (label serial0)` (QEMU 7.2).
pub fn pty_in(line: &str) -> Option<String> {
    if let Some(p) = line.strip_prefix("pty ") {
        return Some(p.trim().to_string());
    }
    let rest = line.split("char device redirected to ").nth(1)?;
    rest.split_whitespace().next().map(str::to_string)
}

/// Why a board named no pty.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    #[error("the board exited before it named its pty ({0})")]
    Exited(std::process::ExitStatus),
    #[error("the board named no pty within {} s", .0.as_secs())]
    Timeout(Duration),
}

/// Reads `child`'s piped stdout until it names its pty; every other line, before and after,
/// goes to `other` (on a thread of its own, for as long as the board writes).
pub fn wait_for_pty(
    child: &mut Child,
    timeout: Duration,
    mut other: impl FnMut(&str) + Send + 'static,
) -> Result<String, PtyError> {
    let stream = child.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            if !sent && let Some(pty) = pty_in(&line) {
                let _ = tx.send(pty);
                sent = true;
            } else {
                other(&line);
            }
        }
    });
    rx.recv_timeout(timeout)
        .map_err(|_| match child.try_wait().ok().flatten() {
            Some(status) => PtyError::Exited(status),
            None => PtyError::Timeout(timeout),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pty_is_found_in_both_boards_words() {
        assert_eq!(pty_in("pty /dev/pts/7"), Some("/dev/pts/7".into()));
        assert_eq!(
            pty_in("char device redirected to /dev/pts/3 (label serial0)"),
            Some("/dev/pts/3".into())
        );
        assert_eq!(pty_in("fes-board-sim: shutdown at board time 5 ms"), None);
    }
}
