//! The optional live view of a session (`--live`): `fes-live` serving every topic to Foxglove.
//!
//! It is the one child that is not essential. It starts before the pipeline (so it sees the
//! first sample), stops after it (so it shows the last), and when it dies, or cannot start, the
//! session goes on: the launcher logs it once and the summary says so. Stopped like every other
//! child, by PID (SIGTERM, then SIGKILL after the timeout).

use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use anyhow::Context;
use tracing::warn;

use fes_runtime::shutdown::SUPERVISOR_ENV;

use crate::supervisor::stop_child;

/// Where `--live` without an address serves: this PC only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// How long the live view may take to stop after SIGTERM before it is killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(3);

/// The running (or ended) live view.
#[derive(Debug)]
pub struct LiveView {
    child: Child,
    pub addr: SocketAddr,
    pub exit: Option<ExitStatus>,
    /// It ended before the launcher stopped it, this long after it started.
    pub died_after: Option<Duration>,
    started: Instant,
    /// It had to be killed after the stop timeout.
    pub killed: bool,
}

impl LiveView {
    /// Starts `fes-live` from `bin_dir` with the pipeline's `common` options, serving on `addr`.
    pub fn start(bin_dir: &Path, addr: SocketAddr, common: &[String]) -> anyhow::Result<Self> {
        use std::os::unix::process::CommandExt;
        let bin = bin_dir.join("fes-live");
        let child = Command::new(&bin)
            .args(common)
            .args(["--listen", &addr.to_string()])
            .env(SUPERVISOR_ENV, std::process::id().to_string())
            .process_group(0)
            .spawn()
            .with_context(|| format!("start {}", bin.display()))?;
        Ok(Self {
            child,
            addr,
            exit: None,
            died_after: None,
            started: Instant::now(),
            killed: false,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The URL a Foxglove client opens.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Reaps the live view if it has ended; says so once, and returns true then. The session
    /// goes on either way.
    pub fn poll(&mut self) -> bool {
        if self.exit.is_some() {
            return false;
        }
        let Ok(Some(st)) = self.child.try_wait() else {
            return false;
        };
        self.exit = Some(st);
        self.died_after = Some(self.started.elapsed());
        warn!(
            "the live view (pid {}) exited ({st}); the session goes on without it",
            self.pid()
        );
        true
    }

    /// Stops it by PID if it still runs.
    pub fn stop(&mut self) {
        self.poll();
        if self.exit.is_none() {
            let (st, killed) = stop_child(&mut self.child, STOP_TIMEOUT, || {});
            self.exit = Some(st);
            self.killed = killed;
        }
    }

    /// How it ended, as people read it.
    pub fn describe(&self) -> String {
        match (self.exit, self.died_after) {
            (None, _) => "running".to_string(),
            (Some(st), Some(after)) => format!(
                "died after {:.1} s ({st}); the session went on without it",
                after.as_secs_f64()
            ),
            (Some(_), None) if self.killed => "killed after stop timeout".to_string(),
            (Some(st), None) => format!("stopped ({st})"),
        }
    }
}

impl Drop for LiveView {
    /// Never leave it behind, whatever path the launcher takes out.
    fn drop(&mut self) {
        self.stop();
    }
}
