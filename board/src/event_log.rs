//! The board's event log: one JSON line per change of the applied pulse width.
//!
//! Written without allocation into a fixed buffer ([`EventLine`]); the firmware sends each line
//! out of its second UART, the PC emulator appends it to a file. A line looks like
//! `{"t_board_us":30000,"pw_us":0.0,"reason":"watchdog","last_drive_us":0}`: `pw_us` is the
//! pulse width now applied; `last_drive_us` (the board time of the last accepted Drive) appears
//! on watchdog lines only, so a reader can check the watchdog's delay without other records.

use core::fmt::{self, Write};

/// Why the applied pulse width changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// An accepted Drive asked for it (or a new Hello reset the session to 0).
    Command,
    /// The link watchdog expired: no accepted Drive for `link_watchdog_ms` of board time.
    Watchdog,
    /// A Drive asked for more than this step of the slew limit allows: the change is the
    /// limit's, short of the request.
    Limit,
    /// A sensor sample was implausible.
    Fault,
    /// A Drive with STOP (the host shutting down), or the board itself going down.
    Shutdown,
}

impl Reason {
    /// The name in the log's `reason` field.
    pub const fn as_str(self) -> &'static str {
        match self {
            Reason::Command => "command",
            Reason::Watchdog => "watchdog",
            Reason::Limit => "limit",
            Reason::Fault => "fault",
            Reason::Shutdown => "shutdown",
        }
    }
}

/// One change of the applied pulse width.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    /// Board time of the change, us since boot.
    pub t_board_us: u64,
    /// The pulse width applied from now on, 0.1 us.
    pub pw_x10us: u16,
    pub reason: Reason,
    /// Board time of the last accepted Drive, us; set on watchdog events only.
    pub last_drive_us: Option<u64>,
}

impl Event {
    /// Writes the event as one JSON object followed by `\n`.
    pub fn write_json<W: Write>(&self, w: &mut W) -> fmt::Result {
        // pw in 0.1 us printed as a decimal with one digit: exact, and no float formatting
        // (which would pull in a lot of code on the microcontroller).
        write!(
            w,
            "{{\"t_board_us\":{},\"pw_us\":{}.{},\"reason\":\"{}\"",
            self.t_board_us,
            self.pw_x10us / 10,
            self.pw_x10us % 10,
            self.reason.as_str()
        )?;
        if let Some(t) = self.last_drive_us {
            write!(w, ",\"last_drive_us\":{t}")?;
        }
        w.write_str("}\n")
    }

    /// The event as a line in a fixed buffer.
    pub fn to_line(&self) -> EventLine {
        let mut line = EventLine::new();
        // Cannot fail: the longest line (u64 times, the longest reason) fits EventLine::CAPACITY,
        // checked in the tests.
        let _ = self.write_json(&mut line);
        line
    }
}

/// A fixed buffer holding one event line; `core::fmt::Write` into it fails rather than grow.
#[derive(Clone)]
pub struct EventLine {
    buf: [u8; Self::CAPACITY],
    len: usize,
}

impl fmt::Debug for EventLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("EventLine").field(&self.as_str()).finish()
    }
}

impl Default for EventLine {
    fn default() -> Self {
        Self::new()
    }
}

impl EventLine {
    /// Bytes in the buffer: the longest line is 111 (20-digit times, "shutdown" is shorter
    /// than "watchdog"); room to spare for a field added later.
    pub const CAPACITY: usize = 128;

    pub const fn new() -> Self {
        Self {
            buf: [0; Self::CAPACITY],
            len: 0,
        }
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    pub fn as_str(&self) -> &str {
        // Only `write_str` fills the buffer, and it copies whole `&str`s.
        core::str::from_utf8(self.as_bytes()).unwrap_or("")
    }
}

impl Write for EventLine {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let end = self.len + s.len();
        if end > Self::CAPACITY {
            return Err(fmt::Error);
        }
        self.buf[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}
