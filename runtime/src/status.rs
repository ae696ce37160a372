//! The 1 Hz heartbeat every process publishes on the status topic.

use crate::clock::monotonic_ns;
use crate::ipc::{Ipc, IpcError, Pub};
use crate::latency::Latency;
use crate::rt::RtReport;
use crate::trust::SharedLedger;
use fes_shared::messages::{Process, Status, status_flags};

/// Status publishing period (ns of wall time).
pub const STATUS_PERIOD_NS: u64 = 1_000_000_000;

/// Counters a process reports; the reporter adds stamps, uptime and percentiles.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub seq: u64,
    pub t_sample_ns: u64,
    pub ticks: u64,
    pub deadline_misses: u64,
    pub dropped: u64,
    pub late_wakeups: u64,
    pub interlock_trips: u64,
    /// Samples the estimator skipped for a non-finite pulse width or torque.
    pub skipped_inputs: u64,
    /// When acquisition last turned stimulation off (monotonic ns; 0: never).
    pub stim_off_ns: u64,
}

#[derive(Debug)]
pub struct StatusReporter {
    port: Pub<Status>,
    process: Process,
    start_ns: u64,
    next_ns: u64,
    period_ns: u64,
    rt_flags: u32,
    /// The foreign messages the process's subscribers dropped (every status carries them).
    ledger: SharedLedger,
}

impl StatusReporter {
    pub fn new(ipc: &Ipc, process: Process, rt: &RtReport) -> Result<Self, IpcError> {
        let mut rt_flags = 0;
        if rt.sched_granted() {
            rt_flags |= status_flags::RT_SCHED;
        }
        if rt.mlock_granted() {
            rt_flags |= status_flags::RT_MLOCK;
        }
        let now = monotonic_ns();
        Ok(Self {
            port: ipc.publisher::<Status>()?,
            process,
            start_ns: now,
            next_ns: now,
            period_ns: STATUS_PERIOD_NS,
            rt_flags,
            ledger: SharedLedger::clone(ipc.ledger()),
        })
    }

    /// Publishes at most every `period_ns` instead of every second; 0 publishes at every
    /// [`Self::tick`]. For a process whose progress another one waits on (the recorder in a
    /// lock-step replay).
    pub fn with_period(mut self, period_ns: u64) -> Self {
        self.period_ns = period_ns;
        self
    }

    fn publish(
        &self,
        now: u64,
        c: &Counters,
        latency: &Latency,
        flags: u32,
    ) -> Result<(), IpcError> {
        let mut st = Status {
            seq: c.seq,
            t_sample_ns: c.t_sample_ns,
            uptime_ns: now - self.start_ns,
            ticks: c.ticks,
            deadline_misses: c.deadline_misses,
            dropped: c.dropped,
            late_wakeups: c.late_wakeups,
            interlock_trips: c.interlock_trips,
            skipped_inputs: c.skipped_inputs,
            stim_off_ns: c.stim_off_ns,
            cpu_ns: crate::clock::process_cpu_ns(),
            process: self.process as u32,
            flags: flags | self.rt_flags,
            log_dropped: crate::logging::dropped_lines(),
            ..Status::default()
        };
        if let Ok(mut l) = self.ledger.lock() {
            // A forger that has gone quiet still gets its summary line.
            l.summary_if_due(now);
            st.foreign = l.by_topic();
            st.foreign_publishers = l.publishers();
        }
        latency.fill_status(&mut st);
        self.port.publish(st).map(|_| ())
    }

    /// Announces that the process's ports are open.
    pub fn ready(&mut self, c: &Counters, latency: &Latency) -> Result<(), IpcError> {
        let now = monotonic_ns();
        self.next_ns = now + self.period_ns;
        self.publish(now, c, latency, status_flags::READY)
    }

    /// Publishes if a period (a second unless [`Self::with_period`]) has passed since the last
    /// status; cheap to call every tick.
    pub fn tick(&mut self, now: u64, c: &Counters, latency: &Latency) -> Result<(), IpcError> {
        if now < self.next_ns {
            return Ok(());
        }
        self.next_ns = now + self.period_ns;
        self.publish(now, c, latency, status_flags::READY)
    }

    /// Publishes now, whatever the period: for an event a watcher must not miss (acquisition
    /// turning stimulation off). The next periodic status still comes on time.
    pub fn now(&self, c: &Counters, latency: &Latency) -> Result<(), IpcError> {
        self.publish(monotonic_ns(), c, latency, status_flags::READY)
    }

    /// The last status, with final counters and percentiles; the last summary of foreign
    /// messages goes to the log.
    pub fn finish(&self, c: &Counters, latency: &Latency) -> Result<(), IpcError> {
        if let Ok(mut l) = self.ledger.lock() {
            l.final_summary();
        }
        self.publish(
            monotonic_ns(),
            c,
            latency,
            status_flags::READY | status_flags::FINAL,
        )
    }
}
