//! The child processes of a session: start, wait for ready, stop by PID.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use anyhow::Context;
use rustix::process::{Pid, Signal, kill_process};

use fes_runtime::shutdown::SUPERVISOR_ENV;
use fes_shared::messages::Process;

/// How long a process may take to report ready.
pub const READY_TIMEOUT: Duration = Duration::from_secs(15);
/// How long a process may take to stop after SIGTERM before it is killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(5);

/// One running process of the session.
#[derive(Debug)]
pub struct Managed {
    pub process: Process,
    child: Child,
    pub exit: Option<ExitStatus>,
    /// When the launcher saw it exit (its polls are 5 ms apart).
    pub exited_at: Option<Instant>,
    /// It had to be killed after STOP_TIMEOUT.
    pub killed: bool,
}

/// The binary of a process.
pub fn binary(bin_dir: &Path, process: Process) -> PathBuf {
    bin_dir.join(format!("fes-{}", process.name()))
}

impl Managed {
    /// Starts `process` with `args`. It gets its own process group, so a Ctrl-C in the terminal
    /// reaches only the launcher, which then stops the processes in the safe order.
    pub fn spawn(bin_dir: &Path, process: Process, args: &[String]) -> anyhow::Result<Self> {
        use std::os::unix::process::CommandExt;
        let bin = binary(bin_dir, process);
        let child = Command::new(&bin)
            .args(args)
            .env(SUPERVISOR_ENV, std::process::id().to_string())
            .process_group(0)
            .spawn()
            .with_context(|| format!("start {}", bin.display()))?;
        Ok(Self {
            process,
            child,
            exit: None,
            exited_at: None,
            killed: false,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Exit status if the process has ended (reaps it).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none() {
            self.exit = self.child.try_wait().ok().flatten();
            if self.exit.is_some() {
                self.exited_at = Some(Instant::now());
            }
        }
        self.exit
    }

    /// SIGTERM, then waits up to STOP_TIMEOUT, then SIGKILL. `idle` runs while waiting (the
    /// launcher keeps draining status messages).
    pub fn stop(&mut self, idle: impl FnMut()) -> ExitStatus {
        if let Some(st) = self.poll() {
            return st;
        }
        let (st, killed) = stop_child(&mut self.child, STOP_TIMEOUT, idle);
        self.exit = Some(st);
        self.exited_at = Some(Instant::now());
        self.killed = killed;
        st
    }

    /// True if the process ended on its own with status 0 after being asked to stop.
    pub fn clean(&self) -> bool {
        !self.killed && self.exit.is_some_and(|s| s.success())
    }
}

/// SIGTERM to `child` by PID, then waits up to `timeout` (running `idle` every 5 ms), then
/// SIGKILL. Returns its exit status and whether it had to be killed. Every child of a session
/// (the pipeline's processes and the board) stops this way.
pub fn stop_child(
    child: &mut Child,
    timeout: Duration,
    mut idle: impl FnMut(),
) -> (ExitStatus, bool) {
    if let Ok(Some(st)) = child.try_wait() {
        return (st, false);
    }
    if let Some(pid) = Pid::from_raw(child.id() as i32) {
        let _ = kill_process(pid, Signal::TERM);
    }
    let start = Instant::now();
    loop {
        if let Ok(Some(st)) = child.try_wait() {
            return (st, false);
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            return (child.wait().expect("wait for a killed child"), true);
        }
        idle();
        std::thread::sleep(Duration::from_millis(5));
    }
}

impl Drop for Managed {
    /// Never leave a process behind, whatever path the launcher takes out.
    fn drop(&mut self) {
        if self.poll().is_none() {
            self.stop(|| {});
        }
    }
}
