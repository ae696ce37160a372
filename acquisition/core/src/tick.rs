//! One tick of acquisition as a pure core: sense (a reading becomes Sample k) and settle (the
//! command that answered it, through the interlock, becomes the drive for the next period).
//!
//! No IPC, no clock, no device: the loop hands in the times and the reading and applies what
//! comes out. The live loop, the board link and the offline evaluations run this same core.

use fes_shared::config::Config;
use fes_shared::messages::{Command, Sample, sample_flags};

use crate::device::{Drive, Reading};
use crate::interlock::{Answer, Interlock, Limits, PublisherId, Reason, Tick, Verdict};
use crate::torque::MeasuredTorque;

/// A command as it reached acquisition: who sent it and when it arrived (monotonic ns).
#[derive(Debug, Clone, Copy)]
pub struct Received {
    pub command: Command,
    pub publisher: PublisherId,
    pub arrived_ns: u64,
}

/// What settling a tick decided.
#[derive(Debug, Clone, Copy)]
pub struct Settled {
    pub verdict: Verdict,
    /// The command did not arrive before the deadline (or not at all).
    pub deadline_missed: bool,
    /// End-to-end latency of the command (ns), if one arrived.
    pub latency_ns: Option<u64>,
    /// Stimulation became allowed again at this tick.
    pub rearmed: bool,
}

/// The state acquisition carries from one tick to the next.
#[derive(Debug, Clone)]
pub struct TickCore {
    eq6: MeasuredTorque,
    interlock: Interlock,
    applied: Drive,
    /// Flags of the previous settle, reported in the next sample.
    state_flags: u32,
    reason: Reason,
    last_latency_ns: u64,
    simulated: u32,
    /// The sample of the tick being settled.
    sample: Sample,
    /// Whether any tick was sensed yet.
    sensed: bool,
}

impl TickCore {
    pub fn new(cfg: &Config, simulated: bool) -> Self {
        Self {
            eq6: MeasuredTorque::new(&cfg.subject),
            interlock: Interlock::new(Limits::from_config(cfg)),
            applied: Drive::default(),
            state_flags: 0,
            reason: Reason::NotArmed,
            last_latency_ns: 0,
            simulated: if simulated {
                sample_flags::SIMULATED
            } else {
                0
            },
            sample: Sample::default(),
            sensed: false,
        }
    }

    pub fn interlock(&self) -> &Interlock {
        &self.interlock
    }

    /// The drive in force.
    pub fn applied(&self) -> Drive {
        self.applied
    }

    /// Tick `k`, sensed at `t_sample_ns`: returns Sample k, and `Some(drive)` if the drive must
    /// change at once (an implausible reading while driving: stimulation off and the motor
    /// holding now, not after the controller's answer; the interlock flags it when settling).
    pub fn sense(
        &mut self,
        k: u64,
        t_sample_ns: u64,
        reading: &Reading,
    ) -> (Sample, Option<Drive>) {
        let mut stop = None;
        if !self.interlock.sensor_plausible(reading) && self.applied != Drive::default() {
            self.applied = Drive::default();
            stop = Some(self.applied);
        }
        let t = self.eq6.step(reading);
        let mut flags = self.simulated | self.state_flags;
        if self.applied.pw_us > 0.0 {
            flags |= sample_flags::STIMULATING;
        }
        self.sensed = true;
        self.sample = Sample {
            seq: k,
            t_sample_ns,
            t_publish_ns: 0,
            pw_us: self.applied.pw_us,
            elbow_rad: reading.elbow_rad,
            sea_deflection_rad: reading.sea_deflection_rad,
            tau_g_nm: t.tau_g_nm,
            tau_a_nm: t.tau_a_nm,
            z_nm: t.z_nm,
            motor_nm: self.applied.motor.torque_nm(),
            tau_fes_true_nm: reading.tau_fes_true_nm,
            command_latency_ns: self.last_latency_ns,
            flags,
            trip_reason: self.reason as u32,
        };
        (self.sample, stop)
    }

    /// When the watchdog expires (monotonic ns) while stimulating or driving the motor: the loop
    /// must stop at that moment if no valid command comes first.
    pub fn watchdog_deadline_ns(&self) -> Option<u64> {
        (self.applied != Drive::default())
            .then(|| self.interlock.watchdog_expiry_ns())
            .flatten()
    }

    /// The watchdog expired inside the tick: stimulation off and the motor holding now,
    /// counted and latched as a trip. Returns the drive to apply at once and whether a new trip
    /// began.
    pub fn watchdog_stop(&mut self, now_ns: u64) -> (Drive, bool) {
        let newly = self.interlock.watchdog_stop(now_ns);
        self.applied = Drive::default();
        (self.applied, newly)
    }

    /// Settles the sensed tick with what arrived by `deadline_ns` (or a foreign command).
    pub fn settle(
        &mut self,
        now_ns: u64,
        deadline_ns: u64,
        received: Option<&Received>,
        reading: &Reading,
    ) -> Settled {
        let latency_ns = received.map(|r| r.arrived_ns.saturating_sub(r.command.t_sample_ns));
        let deadline_missed = received.is_none_or(|r| r.arrived_ns > deadline_ns);
        let verdict = self.interlock.step(Tick {
            now_ns,
            sample_t_ns: self.sample.t_sample_ns,
            answer: received.map(|r| Answer {
                command: &r.command,
                publisher: r.publisher,
            }),
            reading,
        });
        let rearmed = self.reason != Reason::None && verdict.reason == Reason::None;
        self.applied = verdict.drive;
        self.reason = verdict.reason;
        self.last_latency_ns = latency_ns.unwrap_or(0);
        self.state_flags = verdict.flags;
        if deadline_missed {
            self.state_flags |= sample_flags::DEADLINE_MISSED;
        }
        Settled {
            verdict,
            deadline_missed,
            latency_ns,
            rearmed,
        }
    }

    /// The pinned controller is gone: the next one arms from 0.
    pub fn release_controller(&mut self) {
        self.interlock.release_publisher();
    }

    /// Stops for good: the safe drive to apply first.
    pub fn shutdown(&mut self) -> Drive {
        self.applied = self.interlock.shutdown();
        self.reason = Reason::Shutdown;
        self.applied
    }

    /// The session's last sample, after [`Self::shutdown`]: the drive left applied (pulse width
    /// 0, motor holding) stamped with the moment it was applied, flagged `FINAL`, numbered after
    /// the last tick. It proves in the recording that stimulation went off. Its sensor fields
    /// repeat the last tick's: nothing was sensed after it.
    pub fn final_sample(&self, stopped_at_ns: u64) -> Sample {
        let mut flags = self.simulated | sample_flags::FINAL | sample_flags::INTERLOCK_TRIPPED;
        if self.applied.pw_us > 0.0 {
            flags |= sample_flags::STIMULATING;
        }
        Sample {
            seq: self.sample.seq + u64::from(self.sensed),
            t_sample_ns: stopped_at_ns,
            t_publish_ns: 0,
            pw_us: self.applied.pw_us,
            motor_nm: self.applied.motor.torque_nm(),
            command_latency_ns: 0,
            flags,
            trip_reason: Reason::Shutdown as u32,
            ..self.sample
        }
    }
}
