//! The replay source: the samples of a recording, republished through the live pipeline in
//! place of a device. Nothing is sensed and nothing is applied; the commands that come back are
//! counted and timed, never executed.
//!
//! Each sample goes out as recorded except for its stamps (`t_sample_ns`, `t_publish_ns`,
//! `command_latency_ns` are this run's) and the `REPLAYED` flag. With the recorded config and
//! seed, the estimator then computes what it computed live, bit for bit.

use std::time::Duration;

use anyhow::Context;
use tracing::{info, warn};

use fes_recording::reading::SessionLog;
use fes_runtime::clock::{monotonic_ns, sleep_until};
use fes_runtime::ipc::{Ipc, Pub, Sub};
use fes_runtime::latency::{Hop, Latency};
use fes_shared::config::{Config, ReplayPace};
use fes_shared::messages::{Command, Process, Sample, Status, sample_flags};

use crate::tick_loop::wait_for;
use fes_runtime::rt::RtReport;
use fes_runtime::shutdown::Shutdown;
use fes_runtime::status::{Counters, StatusReporter};

/// In lock step, how long one sample may wait for its command before the replay gives up.
const LOCKSTEP_TIMEOUT: Duration = Duration::from_secs(2);
/// Delay before the first sample, as in the live loop (every peer is listening by then).
const START_DELAY_NS: u64 = 20_000_000;
/// In lock step, how far the replay may run ahead of what the recorder has recorded (samples):
/// half its queue, so a recorder held up (a slow disk's sync, a machine's stall) loses nothing.
const RECORDER_LEAD: usize = fes_runtime::ipc::POLLED_BUFFER / 2;
/// In lock step, how long the replay waits for the recorder before it gives up.
const RECORDER_TIMEOUT: Duration = Duration::from_secs(30);

/// Warns when what the estimator's output depends on differs from the recording's: the
/// estimates will then not be the recorded ones.
fn warn_if_config_differs(cfg: &Config, log: &SessionLog) {
    match log.config_toml().map(Config::parse) {
        Some(Ok(recorded)) => {
            // What the estimator computes depends on these alone (the samples are fixed).
            let differs = [
                ("session.seed", recorded.session.seed != cfg.session.seed),
                ("protocol", recorded.protocol != cfg.protocol),
                ("estimator", recorded.estimator != cfg.estimator),
            ];
            for (what, _) in differs.iter().filter(|(_, d)| *d) {
                warn!(
                    "{what} differs from the recording's: the estimates will not be the recorded ones (replay with the recorded config for a bit-exact replay)"
                );
            }
        }
        Some(Err(e)) => warn!("the recording's config does not load in this version: {e}"),
        None => warn!("the recording holds no config; cannot check it matches"),
    }
}

/// The replay's clock: sample i goes out at `t0 + i * period` (recorded pace) or as soon as the
/// last one was answered (lock step).
struct Pace {
    t0: u64,
    period: u64,
    lockstep: bool,
    /// The last command's latency, carried in the next sample as live.
    last_latency_ns: u64,
}

impl Pace {
    fn scheduled(&self, i: u64) -> u64 {
        self.t0 + i * self.period
    }

    /// Books sample `i` (recorded as `seq`, published at `wake`) and its command, which arrived
    /// at `arrived` or not at all: a miss unless it came before the next sample was due (in
    /// lock-step nothing is due, only a command that never came is a miss).
    fn book(
        &mut self,
        i: u64,
        seq: u64,
        wake: u64,
        arrived: Option<u64>,
        counters: &mut Counters,
        latency: &mut Latency,
    ) {
        let missed = arrived.is_none_or(|t| !self.lockstep && t > self.scheduled(i + 1));
        counters.deadline_misses += u64::from(missed);
        self.last_latency_ns = arrived.map_or(0, |t| t - wake);
        if arrived.is_some() {
            latency.record(Hop::EndToEnd, self.last_latency_ns);
        }
        counters.seq = seq;
        counters.t_sample_ns = wake;
        counters.ticks += 1;
    }

    /// Publishes replayed sample `i` at its time with this run's stamps; returns its wake time.
    fn publish(
        &self,
        i: u64,
        recorded: &Sample,
        samples: &Pub<Sample>,
        latency: &mut Latency,
    ) -> anyhow::Result<u64> {
        if !self.lockstep {
            sleep_until(self.scheduled(i));
        }
        let wake = monotonic_ns();
        let t_pub = samples.publish(Sample {
            t_sample_ns: wake,
            command_latency_ns: self.last_latency_ns,
            flags: recorded.flags | sample_flags::REPLAYED,
            ..*recorded
        })?;
        latency.record(Hop::Compute, t_pub - wake);
        Ok(wake)
    }

    /// Waits for Command `k`: until the next tick (or half a period after a late wake-up), or
    /// in lock step until `LOCKSTEP_TIMEOUT`, after which the replay fails. When it arrived.
    fn wait_command(
        &self,
        i: u64,
        k: u64,
        wake: u64,
        commands: &Sub<Command>,
        shutdown: &Shutdown,
    ) -> anyhow::Result<Option<u64>> {
        let until = if self.lockstep {
            wake + LOCKSTEP_TIMEOUT.as_nanos() as u64
        } else {
            self.scheduled(i + 1).max(wake + self.period / 2)
        };
        let arrived = wait_for(commands, until, Some(shutdown), |r| Ok(r.command.seq == k))?
            .map(|r| r.arrived_ns);
        if arrived.is_none() && self.lockstep {
            anyhow::bail!(
                "no command for replayed sample {k} within {} s: is the controller running?",
                LOCKSTEP_TIMEOUT.as_secs()
            );
        }
        Ok(arrived)
    }
}

/// Lock step's back-pressure. The pipeline answers a sample in well under a millisecond, so a
/// lock-step replay runs thousands of samples a second; the recorder drains its queues on a
/// timer and syncs its file on the same thread, and a queue overflows (safe overflow drops the
/// oldest: the replay's recording would miss samples) if it is held up for a fraction of a
/// second. Nothing is stimulated in a replay, so here, unlike live, the source waits: it
/// publishes sample `i` only once the recorder reports (its status after every poll) that it
/// has recorded sample `i - RECORDER_LEAD`.
struct RecorderGate {
    statuses: Sub<Status>,
    /// `t_sample_ns` of the last sample the recorder reported recorded; `None` until heard.
    recorded_ns: Option<u64>,
    /// This run's `t_sample_ns` of the last `RECORDER_LEAD` samples, by `i % RECORDER_LEAD`.
    published: Vec<u64>,
}

impl RecorderGate {
    /// The gate a lock-step replay needs; none at the recorded pace.
    fn for_config(cfg: &Config, ipc: &Ipc) -> anyhow::Result<Option<Self>> {
        if !cfg.device.lockstep_replay() {
            return Ok(None);
        }
        Ok(Some(Self {
            statuses: ipc.polled_subscriber_with_buffer::<Status>(64)?,
            recorded_ns: None,
            published: vec![0; RECORDER_LEAD],
        }))
    }

    fn hear(&mut self) -> anyhow::Result<()> {
        while let Some((st, origin)) = self.statuses.try_recv_from()? {
            // The session's recorder, speaking for itself.
            if st.process == Process::Recorder as u32 && origin.process == Some(Process::Recorder) {
                self.recorded_ns = Some(self.recorded_ns.unwrap_or(0).max(st.t_sample_ns));
            }
        }
        Ok(())
    }

    /// Returns once sample `i` may go out: the recorder has been heard from and has recorded
    /// sample `i - RECORDER_LEAD`. Fails after `RECORDER_TIMEOUT` without that.
    fn wait(&mut self, i: usize, shutdown: &Shutdown) -> anyhow::Result<()> {
        let needed = (i >= RECORDER_LEAD).then(|| self.published[i % RECORDER_LEAD]);
        let until = monotonic_ns() + RECORDER_TIMEOUT.as_nanos() as u64;
        loop {
            self.hear()?;
            let ok = match (self.recorded_ns, needed) {
                (None, _) => false,
                (Some(_), None) => true,
                (Some(got), Some(need)) => got >= need,
            };
            if ok || shutdown.requested() {
                return Ok(());
            }
            if monotonic_ns() > until {
                match needed {
                    None => anyhow::bail!(
                        "no status from the recorder within {} s: a lock-step replay waits for the recorder to keep up (start it with ./launch.sh)",
                        RECORDER_TIMEOUT.as_secs()
                    ),
                    Some(_) => anyhow::bail!(
                        "the recorder has not recorded replayed sample {} within {} s",
                        i - RECORDER_LEAD,
                        RECORDER_TIMEOUT.as_secs()
                    ),
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn published(&mut self, i: usize, t_sample_ns: u64) {
        self.published[i % RECORDER_LEAD] = t_sample_ns;
    }
}

/// The recording's final sample (its proof that stimulation went off) closes the replay's
/// recording too, so both have the same samples; nothing waits for an answer to it.
fn publish_final(log: &SessionLog, samples: &Pub<Sample>) -> anyhow::Result<()> {
    if let Some(last) = log
        .samples
        .iter()
        .rev()
        .find(|s| s.flags & sample_flags::FINAL != 0)
    {
        samples.publish(Sample {
            t_sample_ns: monotonic_ns(),
            flags: last.flags | sample_flags::REPLAYED,
            ..*last
        })?;
    }
    Ok(())
}

/// The recording `cfg` names, read whole; it must hold samples.
fn load(cfg: &Config) -> anyhow::Result<(&std::path::Path, SessionLog)> {
    let file = cfg
        .device
        .replay_file()
        .context("replay needs device.source = replay:<file.mcap>")?;
    let log = SessionLog::read(file)?;
    anyhow::ensure!(
        !log.samples.is_empty(),
        "{} holds no samples to replay",
        file.display()
    );
    warn_if_config_differs(cfg, &log);
    Ok((file, log))
}

pub fn run(cfg: &Config, rt: &RtReport, shutdown: &Shutdown) -> anyhow::Result<()> {
    let (file, log) = load(cfg)?;

    let ipc = Ipc::open("acquisition", &cfg.session.namespace)?.with_wake(
        fes_runtime::ipc::Wake::from_config(&cfg.rt, cfg.device.wall_tick_ns()),
    );
    let samples = ipc.sole_publisher::<Sample>()?;
    let commands = ipc.subscriber::<Command>()?;
    let mut status = StatusReporter::new(&ipc, Process::Acquisition, rt)?;
    let mut latency = Latency::new();
    let mut counters = Counters::default();
    let mut gate = RecorderGate::for_config(cfg, &ipc)?;
    status.ready(&counters, &latency)?;
    info!(
        "replaying {} samples of {} ({} pace)",
        log.samples.len(),
        file.display(),
        if cfg.device.replay_pace == ReplayPace::Lockstep {
            "lock-step"
        } else {
            "recorded"
        }
    );

    let mut pace = Pace {
        t0: monotonic_ns() + START_DELAY_NS,
        period: cfg.device.wall_tick_ns(),
        lockstep: cfg.device.replay_pace == ReplayPace::Lockstep,
        last_latency_ns: 0,
    };
    // Paced by position in the file, not by seq: a recording whose acquisition was restarted
    // starts its seq again from 0.
    // A recorded FINAL sample answers no tick (the recording's proof that stimulation went off).
    let replayed = log
        .samples
        .iter()
        .filter(|s| s.flags & sample_flags::FINAL == 0);
    for (i, recorded) in replayed.enumerate() {
        if shutdown.requested() {
            break;
        }
        if let Some(gate) = &mut gate {
            gate.wait(i, shutdown)?;
            if shutdown.requested() {
                break;
            }
        }
        let wake = pace.publish(i as u64, recorded, &samples, &mut latency)?;
        if let Some(gate) = &mut gate {
            gate.published(i, wake);
        }
        let arrived = pace.wait_command(i as u64, recorded.seq, wake, &commands, shutdown)?;
        pace.book(
            i as u64,
            recorded.seq,
            wake,
            arrived,
            &mut counters,
            &mut latency,
        );
        status.tick(monotonic_ns(), &counters, &latency)?;
    }
    if !shutdown.requested() {
        publish_final(&log, &samples)?;
    }
    info!(
        "replay done: {} of {} samples, {} deadline misses",
        counters.ticks,
        log.samples.len(),
        counters.deadline_misses
    );
    status.finish(&counters, &latency)?;
    Ok(())
}
