//! The live recorder: drains every subscriber on a timer (it is never woken by the pipeline, so it
//! cannot slow it down), writes what it finds, and closes a chunk at every flush interval so that
//! a crash loses at most that much.

use std::collections::BTreeMap;
use std::path::Path;

use tracing::{info, warn};

use fes_recording::calibration_json;
use fes_recording::recording::{Channel, Recording};
use fes_report::hops::HopHistograms;
use fes_runtime::clock::{NS_PER_MS, monotonic_ns, sleep_until, wall_offset_ns};
use fes_runtime::ipc::{Ipc, Sub};
use fes_runtime::latency::{Hop, Latency};
use fes_runtime::rt::RtReport;
use fes_runtime::shutdown::Shutdown;
use fes_runtime::status::{Counters, StatusReporter};
use fes_shared::config::Config;
use fes_shared::messages::{
    Calibration, Command, Estimate, Link, Process, Sample, Status, link_flags,
};

/// One topic: its subscriber and its channel in the file.
struct Topic<M: fes_runtime::ipc::Topic> {
    sub: Sub<M>,
    ch: Channel<M>,
}

impl<M: fes_runtime::ipc::Topic> Topic<M> {
    fn open(ipc: &Ipc, rec: &mut Recording) -> anyhow::Result<Self> {
        Ok(Self {
            sub: ipc.polled_subscriber::<M>()?,
            ch: rec.add_channel::<M>()?,
        })
    }

    /// Writes everything queued, showing each message to `observe`; returns how many.
    fn drain(&mut self, rec: &mut Recording, mut observe: impl FnMut(&M)) -> anyhow::Result<u64> {
        let mut n = 0;
        while let Some(m) = self.sub.try_recv()? {
            rec.write(&mut self.ch, &m)?;
            observe(&m);
            n += 1;
        }
        Ok(n)
    }
}

struct Topics {
    sample: Topic<Sample>,
    estimate: Topic<Estimate>,
    command: Topic<Command>,
    calibration: Topic<Calibration>,
    status: Topic<Status>,
    link: Topic<Link>,
    hops: HopHistograms,
    last_calibration: Option<Calibration>,
    last_link: Option<Link>,
    /// `seq` and `t_sample_ns` of the last sample written: the recorder's progress in its status.
    last_sample: (u64, u64),
}

impl Topics {
    fn drain(&mut self, rec: &mut Recording) -> anyhow::Result<u64> {
        let hops = &mut self.hops;
        let last = &mut self.last_calibration;
        let last_link = &mut self.last_link;
        let progress = &mut self.last_sample;
        Ok(self.sample.drain(rec, |m| {
            hops.sample(m);
            *progress = (m.seq, m.t_sample_ns);
        })? + self.estimate.drain(rec, |m| hops.estimate(m))?
            + self.command.drain(rec, |m| hops.command(m))?
            + self.calibration.drain(rec, |m| *last = Some(*m))?
            + self.status.drain(rec, |_| {})?
            + self.link.drain(rec, |m| *last_link = Some(*m))?)
    }

    /// What the recorder got per topic, and what it never saw.
    fn stats(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        for (topic, written, gaps) in [
            ("sample", self.sample.ch.written(), self.sample.ch.gaps()),
            (
                "estimate",
                self.estimate.ch.written(),
                self.estimate.ch.gaps(),
            ),
            ("command", self.command.ch.written(), self.command.ch.gaps()),
            ("calibration", self.calibration.ch.written(), 0),
            ("status", self.status.ch.written(), 0),
            ("link", self.link.ch.written(), 0),
        ] {
            m.insert(format!("{topic}_written"), written.to_string());
            if !matches!(topic, "calibration" | "status" | "link") {
                m.insert(format!("{topic}_missing"), gaps.to_string());
            }
        }
        m
    }

    /// The end-of-session attachments: hop histograms and the calibration.
    fn attach(&self, rec: &mut Recording, now_ns: u64) -> anyhow::Result<()> {
        for (name, text) in self.hops.attachments() {
            rec.attach(&name, "text/plain", text.as_bytes(), now_ns)?;
        }
        if let Some(c) = &self.last_calibration {
            rec.attach(
                calibration_json::NAME,
                "application/json",
                calibration_json::to_json(c)?.as_bytes(),
                now_ns,
            )?;
        }
        Ok(())
    }

    /// Messages lost upstream of the file (sequence gaps of the per-tick topics).
    fn gaps(&self) -> u64 {
        self.sample.ch.gaps() + self.estimate.ch.gaps() + self.command.ch.gaps()
    }

    fn report(&self) -> String {
        format!(
            "samples {}, estimates {}, commands {}, calibrations {}, statuses {}",
            self.sample.ch.written(),
            self.estimate.ch.written(),
            self.command.ch.written(),
            self.calibration.ch.written(),
            self.status.ch.written()
        )
    }
}

/// The board and its link at the end of the session (metadata `board`), from acquisition's last
/// `link` report; `final` says whether that was its report after stopping.
fn board_metadata(l: &Link) -> BTreeMap<String, String> {
    let kind = match fes_link::BoardKind::from_u8(l.board_kind as u8) {
        Some(k) => format!("{k:?}"),
        None => format!("unknown ({})", l.board_kind),
    };
    let mut m = BTreeMap::from([
        ("board_kind".to_string(), kind),
        ("firmware_version".into(), l.firmware()),
        ("protocol_version".into(), l.protocol_version.to_string()),
        ("pw_ceiling_us".into(), l.pw_ceiling_us.to_string()),
        ("link_watchdog_ms".into(), l.link_watchdog_ms.to_string()),
        (
            "final".into(),
            (l.flags & link_flags::FINAL != 0).to_string(),
        ),
    ]);
    for (k, v) in [
        ("readings", l.readings),
        ("lost_never_arrived", l.lost_never_arrived),
        ("lost_superseded", l.lost_superseded),
        ("board_missed_drives", l.board_missed_drives),
        ("host_crc_errors", l.host_crc_errors),
        ("host_framing_errors", l.host_framing_errors),
        ("host_resyncs", l.host_resyncs),
        ("nacks", l.nacks),
        ("board_crc_errors", l.board_crc_errors),
        ("board_framing_errors", l.board_framing_errors),
        ("board_drives_accepted", l.board_drives_accepted),
        ("board_drives_rejected", l.board_drives_rejected),
        ("turnaround_p50_ns", l.turnaround_p50_ns),
        ("turnaround_p999_ns", l.turnaround_p999_ns),
        ("turnaround_max_ns", l.turnaround_max_ns),
    ] {
        m.insert(k.to_string(), v.to_string());
    }
    m
}

fn session_metadata(cfg: &Config) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("subject_id".into(), cfg.session.subject_id.clone()),
        ("seed".into(), cfg.session.seed.to_string()),
        ("namespace".into(), cfg.session.namespace.clone()),
        ("software_version".into(), env!("CARGO_PKG_VERSION").into()),
        ("git_revision".into(), fes_about::REVISION.into()),
        ("device_source".into(), cfg.device.source.to_string()),
        ("time_scale".into(), cfg.device.time_scale.to_string()),
    ])
}

pub fn run(cfg: &Config, output: &Path, rt: &RtReport, shutdown: &Shutdown) -> anyhow::Result<()> {
    let mut rec = Recording::create(output, cfg.recorder.compression, wall_offset_ns())?;
    rec.metadata("session", session_metadata(cfg))?;
    rec.metadata(
        "config",
        BTreeMap::from([("toml".to_string(), cfg.to_toml())]),
    )?;

    let ipc = Ipc::open("recorder", &cfg.session.namespace)?;
    let mut topics = Topics {
        sample: Topic::open(&ipc, &mut rec)?,
        estimate: Topic::open(&ipc, &mut rec)?,
        command: Topic::open(&ipc, &mut rec)?,
        calibration: Topic::open(&ipc, &mut rec)?,
        status: Topic::open(&ipc, &mut rec)?,
        link: Topic::open(&ipc, &mut rec)?,
        hops: HopHistograms::default(),
        last_calibration: None,
        last_link: None,
        last_sample: (0, 0),
    };
    rec.flush()?;
    let mut status = StatusReporter::new(&ipc, Process::Recorder, rt)?;
    if cfg.device.lockstep_replay() {
        // A lock-step replay publishes only as far ahead of what is recorded as the queue holds
        // (acquisition's replay waits on this status): report after every poll.
        status = status.with_period(0);
    }
    let mut latency = Latency::new();
    let mut counters = Counters::default();
    status.ready(&counters, &latency)?;
    info!("recording to {}", output.display());

    let poll_ns = cfg.recorder.poll_interval_ms * NS_PER_MS;
    let flush_ns = cfg.recorder.flush_interval_ms * NS_PER_MS;
    let mut next_poll = monotonic_ns();
    let mut next_flush = next_poll + flush_ns;
    let mut last_gaps = 0;
    while !shutdown.requested() {
        next_poll += poll_ns;
        sleep_until(next_poll);
        let woke = monotonic_ns();
        counters.ticks += topics.drain(&mut rec)?;
        if woke >= next_flush {
            rec.flush()?;
            next_flush = woke + flush_ns;
        }
        latency.record(Hop::Compute, monotonic_ns() - woke);
        counters.dropped = topics.gaps();
        (counters.seq, counters.t_sample_ns) = topics.last_sample;
        if counters.dropped > last_gaps {
            warn!("{} messages missing upstream so far", counters.dropped);
            last_gaps = counters.dropped;
        }
        status.tick(monotonic_ns(), &counters, &latency)?;
    }

    // The other processes have stopped (the launcher stops the recorder last): take what is left,
    // then the summary.
    counters.ticks += topics.drain(&mut rec)?;
    status.finish(&counters, &latency)?;
    topics.drain(&mut rec)?; // our own final status
    let now = (monotonic_ns() as i64 + wall_offset_ns()).max(0) as u64;
    topics.attach(&mut rec, now)?;
    rec.metadata("recorder", topics.stats())?;
    if let Some(l) = &topics.last_link {
        rec.metadata("board", board_metadata(l))?;
    }
    rec.finish()?;
    info!(
        "finished {}: {}; {} missing upstream",
        output.display(),
        topics.report(),
        topics.gaps()
    );
    Ok(())
}
