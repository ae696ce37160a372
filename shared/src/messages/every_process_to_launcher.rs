//! `Status`: every process to the recorder and the launcher, at 1 Hz and once more at shutdown.

use bytemuck::{Pod, Zeroable};
#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use super::impl_message;

/// Bits of [`Status::flags`].
pub mod status_flags {
    /// Ports are open; the process answers from now on. The launcher starts the next process.
    pub const READY: u32 = 1 << 0;
    /// The last status before a clean exit: counters and percentiles are final.
    pub const FINAL: u32 = 1 << 1;
    /// Real-time scheduling was granted.
    pub const RT_SCHED: u32 = 1 << 2;
    /// Memory is locked (mlockall).
    pub const RT_MLOCK: u32 = 1 << 3;
}

/// Which process sent a [`Status`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Process {
    Acquisition = 1,
    Estimator = 2,
    Controller = 3,
    Recorder = 4,
}

impl Process {
    pub const ALL: [Process; 4] = [
        Self::Acquisition,
        Self::Estimator,
        Self::Controller,
        Self::Recorder,
    ];

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|p| *p as u32 == v)
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Acquisition => "acquisition",
            Self::Estimator => "estimator",
            Self::Controller => "controller",
            Self::Recorder => "recorder",
        }
    }
}

/// Heartbeat, counters and latency percentiles of one process.
///
/// The `lat_*` arrays are indexed by [`Hop`]; a process fills the hops it
/// measures and leaves the others at count 0.
///
/// History: V1, first layout. V2, `skipped_inputs` after `cpu_ns` (estimators skip non-finite
/// inputs and count them). V3, `stim_off_ns` after `skipped_inputs` (when acquisition last
/// turned stimulation off, for the fault tests and anyone timing a stop without reading logs).
/// V4, `foreign`, `foreign_publishers` and `log_dropped` after `stim_off_ns` (messages from
/// outside the session, dropped; log lines a full log pipe cost).
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("fes::StatusV4"))]
#[repr(C)]
pub struct Status {
    /// Last tick this process handled.
    pub seq: u64,
    /// `t_sample_ns` of that tick (0 before the first).
    pub t_sample_ns: u64,
    pub t_publish_ns: u64,
    /// Time since the process started (ns).
    pub uptime_ns: u64,
    /// Ticks handled (samples for acquisition, messages for the others).
    pub ticks: u64,
    /// Commands that did not reach acquisition before the next tick.
    pub deadline_misses: u64,
    /// Messages lost: sequence gaps seen by a subscriber, or a recorder that fell behind.
    pub dropped: u64,
    /// Ticks at which acquisition woke more than half a period late: the OS (or hypervisor) did
    /// not run it in time. Misses on such ticks come from the machine, not from a pipeline hop.
    pub late_wakeups: u64,
    /// Times the interlock tripped (acquisition only).
    pub interlock_trips: u64,
    /// CPU time the process has used since it started, user and system (ns).
    pub cpu_ns: u64,
    /// Samples whose pulse width or torque was not finite, skipped by the estimator (estimator
    /// only; 0 elsewhere).
    pub skipped_inputs: u64,
    /// Monotonic time (ns, after the device write) at which acquisition last turned stimulation
    /// off, for any reason: a trip, the watchdog inside a tick, an implausible sensor, a command
    /// for 0, the shutdown. 0 if it never did; 0 in the other processes. Acquisition publishes
    /// a status at once whenever it changes (the shutdown's goes in the final status), so a
    /// watcher that keeps up with the topic sees every stop.
    pub stim_off_ns: u64,
    /// Messages this process received from publishers outside the session and dropped, per
    /// topic in the order of [`super::TOPICS`] (docs/design.md, "Trust").
    pub foreign: [u64; 6],
    /// Distinct foreign processes behind them (by PID).
    pub foreign_publishers: u64,
    /// Log lines dropped because the log's reader did not keep up (the process never waits
    /// for its log).
    pub log_dropped: u64,
    pub lat_count: [u64; HOPS],
    pub lat_p50_ns: [u64; HOPS],
    pub lat_p99_ns: [u64; HOPS],
    pub lat_p999_ns: [u64; HOPS],
    pub lat_max_ns: [u64; HOPS],
    /// [`Process`] as u32.
    pub process: u32,
    /// [`status_flags`] bits.
    pub flags: u32,
}

impl_message!(
    Status,
    topic = "status",
    history = 0,
    schema_name = "fes_msgs/msg/Status",
    schema = "uint64 seq
uint64 t_sample_ns
uint64 t_publish_ns
uint64 uptime_ns
uint64 ticks
uint64 deadline_misses
uint64 dropped
uint64 late_wakeups
uint64 interlock_trips
uint64 cpu_ns
uint64 skipped_inputs
uint64 stim_off_ns
uint64[6] foreign
uint64 foreign_publishers
uint64 log_dropped
uint64[5] lat_count
uint64[5] lat_p50_ns
uint64[5] lat_p99_ns
uint64[5] lat_p999_ns
uint64[5] lat_max_ns
uint32 process
uint32 flags
"
);

const _: () = assert!(core::mem::size_of::<Status>() == 368);

/// Number of [`Hop`]s; the length of the `lat_*` arrays in [`Status`].
pub const HOPS: usize = 5;

/// The measured hops. The discriminant indexes the `lat_*` arrays of [`Status`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum Hop {
    /// Estimate k published minus Sample k sensed (estimator).
    SampleToEstimate = 0,
    /// Command k published minus Estimate k published (controller).
    EstimateToCommand = 1,
    /// Command k received at acquisition minus Sample k sensed: the 10 ms budget (acquisition).
    EndToEnd = 2,
    /// Time the process spent on one message, from wake-up to publish (every process).
    Compute = 3,
    /// Acquisition's actual wake-up minus the scheduled tick time.
    TickJitter = 4,
}

impl Hop {
    pub const ALL: [Hop; HOPS] = [
        Self::SampleToEstimate,
        Self::EstimateToCommand,
        Self::EndToEnd,
        Self::Compute,
        Self::TickJitter,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::SampleToEstimate => "sample->estimate",
            Self::EstimateToCommand => "estimate->command",
            Self::EndToEnd => "end-to-end",
            Self::Compute => "compute",
            Self::TickJitter => "tick jitter",
        }
    }
}
