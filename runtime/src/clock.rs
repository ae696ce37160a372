//! The one clock of the pipeline: `CLOCK_MONOTONIC` in nanoseconds.
//!
//! Every header stamp comes from here, in every process, so stamps from different processes can
//! be subtracted. Wall-clock time is only used to label recordings.

use rustix::thread::ClockId;
use rustix::time::{Timespec, clock_gettime};

/// Nanoseconds per millisecond.
pub const NS_PER_MS: u64 = 1_000_000;

fn to_ns(ts: Timespec) -> u64 {
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// `CLOCK_MONOTONIC` now (ns).
pub fn monotonic_ns() -> u64 {
    to_ns(clock_gettime(rustix::time::ClockId::Monotonic))
}

/// `CLOCK_REALTIME` now (ns since the Unix epoch).
pub fn realtime_ns() -> u64 {
    to_ns(clock_gettime(rustix::time::ClockId::Realtime))
}

/// CPU time of the whole process so far, user and system (ns).
pub fn process_cpu_ns() -> u64 {
    to_ns(clock_gettime(rustix::time::ClockId::ProcessCPUTime))
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns`.
///
/// An absolute deadline, so that the loop period does not drift by the time the loop body takes,
/// and a signal only shortens the sleep (the caller checks for shutdown and goes on).
pub fn sleep_until(deadline_ns: u64) {
    let ts = Timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as i64,
        tv_nsec: (deadline_ns % 1_000_000_000) as i64,
    };
    // Interrupted by a signal: return early; the caller's loop checks its shutdown flag.
    let _ = rustix::thread::clock_nanosleep_absolute(ClockId::Monotonic, &ts);
}

/// Offset that turns a monotonic stamp into wall-clock time: `wall = mono + offset`.
pub fn wall_offset_ns() -> i64 {
    let mono = monotonic_ns();
    let wall = realtime_ns();
    wall as i64 - mono as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_reaches_its_deadline() {
        let start = monotonic_ns();
        let deadline = start + 2 * NS_PER_MS;
        sleep_until(deadline);
        assert!(monotonic_ns() >= deadline);
    }
}
