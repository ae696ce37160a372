//! The emulated board's serial port: a pseudo-terminal pair in raw mode.
//!
//! The host opens the slave (`/dev/pts/N`) as it would the board's `/dev/ttyACM0`; the emulator
//! reads and writes the master. The emulator keeps its own handle on the slave open, so the
//! master never reads a hang-up (EIO) while no host is connected, and hosts can come and go.

use std::fs::File;
use std::os::fd::OwnedFd;

use anyhow::Context;
use rustix::fs::{OFlags, fcntl_getfl, fcntl_setfl};
use rustix::pty::{OpenptFlags, grantpt, openpt, ptsname, unlockpt};
use rustix::termios::{OptionalActions, tcgetattr, tcsetattr};

/// An open pty pair.
#[derive(Debug)]
pub struct Pty {
    /// The emulator's end, non-blocking.
    pub master: File,
    /// The path hosts open.
    pub slave_path: String,
    /// Held open for the reason in the module doc; never read.
    _slave: OwnedFd,
}

impl Pty {
    pub fn open() -> anyhow::Result<Self> {
        let master = openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC)
            .context("openpt")?;
        grantpt(&master).context("grantpt")?;
        unlockpt(&master).context("unlockpt")?;
        let slave_path = ptsname(&master, Vec::new())
            .context("ptsname")?
            .into_string()
            .context("pty path is not UTF-8")?;
        let slave = rustix::fs::open(
            slave_path.as_str(),
            OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC,
            rustix::fs::Mode::empty(),
        )
        .with_context(|| format!("open {slave_path}"))?;
        // Raw: no echo, no line editing, no CR/LF translation, no signals from bytes: the link's
        // bytes pass unchanged both ways.
        let mut t = tcgetattr(&slave).context("tcgetattr")?;
        t.make_raw();
        tcsetattr(&slave, OptionalActions::Now, &t).context("tcsetattr")?;
        let flags = fcntl_getfl(&master).context("fcntl")?;
        fcntl_setfl(&master, flags | OFlags::NONBLOCK).context("fcntl")?;
        Ok(Self {
            master: File::from(master),
            slave_path,
            _slave: slave,
        })
    }
}
