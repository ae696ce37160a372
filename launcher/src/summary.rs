//! The one summary a session prints at the end.

use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use fes_runtime::latency::{Hop, Percentiles};
use fes_shared::config::{Config, TICK_S};
use fes_shared::messages::{Calibration, Link, Process, Status, TOPICS, link_flags, status_flags};

use crate::board::Board;
use crate::live_view::LiveView;
use crate::session::{Monitor, size_mib};
use crate::supervisor::Managed;

/// What the session loop knows when it ends.
#[derive(Debug)]
pub struct Ended<'a> {
    pub session_id: &'a str,
    /// When the last process was ready (the session's start).
    pub started: Instant,
    pub wall: Duration,
    pub recording: &'a Path,
    pub failure: Option<&'a str>,
}

/// How one process of the session ended.
#[derive(Debug, Clone)]
pub struct ProcessEnd {
    pub process: Process,
    pub pid: Option<u32>,
    /// Its last status message (the final one after a clean stop).
    pub status: Option<Status>,
    /// The exit as people read it: "exit status: 0", "not started", "killed after stop timeout".
    pub exit: String,
    pub exit_status: Option<ExitStatus>,
    pub killed: bool,
    /// From the session's start to the launcher seeing it exit.
    pub exited_after: Option<Duration>,
    /// Stopped on request with status 0 and sent its final status.
    pub clean: bool,
}

impl ProcessEnd {
    fn new(p: Process, child: Option<&Managed>, status: Option<Status>, started: Instant) -> Self {
        let exit = match child {
            None => "not started".to_string(),
            Some(c) if c.killed => "killed after stop timeout".to_string(),
            Some(c) => c.exit.map_or("running".to_string(), |s| s.to_string()),
        };
        let clean = child.is_some_and(Managed::clean)
            && status.is_some_and(|s| s.flags & status_flags::FINAL != 0);
        Self {
            process: p,
            pid: child.map(Managed::pid),
            status,
            exit,
            exit_status: child.and_then(|c| c.exit),
            killed: child.is_some_and(|c| c.killed),
            exited_after: child
                .and_then(|c| c.exited_at)
                .map(|t| t.saturating_duration_since(started)),
            clean,
        }
    }
}

#[derive(Debug)]
pub struct Summary {
    pub session_id: String,
    pub wall: Duration,
    time_scale: f64,
    pub ends: Vec<ProcessEnd>,
    pub calibration: Option<Calibration>,
    stimulations_per_cycle: usize,
    pub recording: PathBuf,
    /// The board's name, event log and whether it stopped cleanly, with `--board`.
    pub board: Option<(String, PathBuf, bool)>,
    pub link: Option<Link>,
    pub failure: Option<String>,
    /// With `--live`: the live view's URL, PID and how it ended (it is not essential: it does
    /// not count in [`Summary::ok`]).
    pub live: Option<LiveEnd>,
    /// The foreign messages the launcher itself dropped (status, calibration, link), per topic,
    /// and from how many publishers.
    pub launcher_foreign: ([u64; TOPICS.len()], u64),
}

/// How the live view of a session ended.
#[derive(Debug, Clone)]
pub struct LiveEnd {
    pub url: String,
    pub pid: u32,
    /// As people read it: "stopped (exit status: 0)", "died after 3.2 s (signal: 9 ...)".
    pub exit: String,
    pub exit_status: Option<ExitStatus>,
    /// It ended before the launcher stopped it.
    pub died_during_session: bool,
}

impl Summary {
    pub fn new(cfg: &Config, ended: &Ended, monitor: &Monitor, children: &[Managed]) -> Self {
        let ends = Process::ALL
            .into_iter()
            .map(|p| {
                let child = children.iter().find(|c| c.process == p);
                ProcessEnd::new(p, child, monitor.latest.get(&p).copied(), ended.started)
            })
            .collect();
        Self {
            session_id: ended.session_id.into(),
            wall: ended.wall,
            time_scale: cfg.device.time_scale,
            ends,
            calibration: monitor.calibration,
            stimulations_per_cycle: cfg.protocol.peaks_us.len(),
            recording: ended.recording.into(),
            board: None,
            link: monitor.link,
            failure: ended.failure.map(str::to_owned),
            live: None,
            launcher_foreign: ([0; TOPICS.len()], 0),
        }
    }

    /// The foreign messages the launcher's own subscribers dropped.
    pub fn with_launcher_foreign(mut self, by_topic: [u64; TOPICS.len()], publishers: u64) -> Self {
        self.launcher_foreign = (by_topic, publishers);
        self
    }

    /// What went wrong in a session that otherwise ran as prescribed, one sentence each: the
    /// summary prints them, the result carries them, and `result` is then not a plain "ok".
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let mut foreign: Vec<(String, [u64; TOPICS.len()], u64)> = self
            .ends
            .iter()
            .filter_map(|e| {
                e.status.map(|st| {
                    (
                        e.process.name().to_string(),
                        st.foreign,
                        st.foreign_publishers,
                    )
                })
            })
            .collect();
        foreign.push((
            "launcher".into(),
            self.launcher_foreign.0,
            self.launcher_foreign.1,
        ));
        let seen: Vec<String> = foreign
            .iter()
            .filter(|(_, by, _)| by.iter().any(|n| *n > 0))
            .map(|(who, by, publishers)| {
                let topics: Vec<String> = TOPICS
                    .iter()
                    .zip(by)
                    .filter(|(_, n)| **n > 0)
                    .map(|(t, n)| format!("{n} {t}"))
                    .collect();
                format!(
                    "{who} {} (from {publishers} process(es))",
                    topics.join(", ")
                )
            })
            .collect();
        if !seen.is_empty() {
            w.push(format!(
                "foreign messages dropped: {}; sent by processes that are not this session's, never used or recorded",
                seen.join("; ")
            ));
        }
        for e in &self.ends {
            if let Some(st) = e.status
                && st.log_dropped > 0
            {
                w.push(format!(
                    "{} dropped {} log lines: its log's reader did not keep up",
                    e.process.name(),
                    st.log_dropped
                ));
            }
        }
        for p in [Process::Acquisition, Process::Recorder] {
            let end = self.ends.iter().find(|e| e.process == p);
            if end.is_some_and(|e| e.pid.is_some() && !e.clean) {
                w.push(match p {
                    Process::Acquisition => format!(
                        "acquisition did not stop cleanly ({}): the recording has no final sample, so it does not show stimulation going off",
                        end.map_or("", |e| e.exit.as_str())
                    ),
                    _ => format!(
                        "the recorder did not stop cleanly ({}): the recording was not finished (no final sample, no summary); `fes-recorder recover` rebuilds what it holds",
                        end.map_or("", |e| e.exit.as_str())
                    ),
                });
            }
        }
        w
    }

    /// "ok", "warnings" (it ran as prescribed, but see [`Self::warnings`]) or "failed".
    pub fn verdict(&self) -> &'static str {
        if !self.ok() {
            "failed"
        } else if self.warnings().is_empty() {
            "ok"
        } else {
            "warnings"
        }
    }

    /// The session had a live view (`--live`).
    pub fn with_live(mut self, live: Option<&LiveView>) -> Self {
        self.live = live.map(|l| LiveEnd {
            url: l.url(),
            pid: l.pid(),
            exit: l.describe(),
            exit_status: l.exit,
            died_during_session: l.died_after.is_some(),
        });
        self
    }

    /// The session ran on `board` (`--board`): its log and how it stopped.
    pub fn with_board(mut self, board: Option<&Board>) -> Self {
        self.board = board.map(|b| (b.name().to_string(), b.event_log.clone(), b.clean()));
        self
    }

    /// Every process started, stopped on request with status 0, and sent its final status.
    pub fn ok(&self) -> bool {
        self.failure.is_none()
            && self.ends.iter().all(|e| e.clean)
            && self.board.as_ref().is_none_or(|b| b.2)
    }

    fn status(&self, p: Process) -> Option<&Status> {
        self.ends
            .iter()
            .find(|e| e.process == p)
            .and_then(|e| e.status.as_ref())
    }

    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "\n=== FES session {} ===", self.session_id);
        self.acquisition_lines(&mut s);
        self.hop_lines(&mut s);
        self.calibration_line(&mut s);
        self.recording_lines(&mut s);
        self.process_lines(&mut s);
        let warnings = self.warnings();
        for w in &warnings {
            let _ = writeln!(s, "WARNING          {w}");
        }
        if let Some(f) = &self.failure {
            let _ = writeln!(s, "FAILED           {f}");
        }
        let _ = write!(
            s,
            "result           {}",
            match (self.ok(), warnings.len()) {
                (false, _) => "FAILED".to_string(),
                (true, 0) => "ok".to_string(),
                (true, n) => format!("ok, with {n} warning(s) above"),
            }
        );
        s
    }

    /// Ticks, misses, trips and the loop's own latencies, from acquisition's final status.
    fn acquisition_lines(&self, s: &mut String) {
        let Some(acq) = self.status(Process::Acquisition) else {
            let _ = writeln!(s, "acquisition      no status received");
            return;
        };
        let _ = writeln!(
            s,
            "ticks            {} ({:.1} s of session in {:.1} s wall, time scale {})",
            acq.ticks,
            acq.ticks as f64 * TICK_S,
            self.wall.as_secs_f64(),
            self.time_scale
        );
        let _ = writeln!(
            s,
            "deadline misses  {} (command k not at acquisition before tick k+1)",
            acq.deadline_misses
        );
        let _ = writeln!(
            s,
            "late wake-ups    {} (ticks at which the OS woke acquisition over half a period late)",
            acq.late_wakeups
        );
        let _ = writeln!(s, "interlock trips  {}", acq.interlock_trips);
        let _ = writeln!(
            s,
            "end-to-end       {}",
            Percentiles::from_status(acq, Hop::EndToEnd)
        );
        let jitter = Percentiles::from_status(acq, Hop::TickJitter);
        if jitter.count == 0 && self.link.is_some() {
            let _ = writeln!(
                s,
                "tick jitter      none here: the board's Readings pace the ticks"
            );
        } else {
            let _ = writeln!(s, "tick jitter      {jitter}");
        }
    }

    /// The estimator's and the controller's hops, and what each had to skip.
    fn hop_lines(&self, s: &mut String) {
        if let Some(est) = self.status(Process::Estimator) {
            let _ = writeln!(
                s,
                "sample->estimate {}",
                Percentiles::from_status(est, Hop::SampleToEstimate)
            );
            if est.skipped_inputs > 0 {
                let _ = writeln!(
                    s,
                    "skipped inputs   {} (samples with a non-finite pulse width or torque; no FES for them)",
                    est.skipped_inputs
                );
            }
        }
        if let Some(ctl) = self.status(Process::Controller) {
            let _ = writeln!(
                s,
                "estimate->command {}",
                Percentiles::from_status(ctl, Hop::EstimateToCommand)
            );
            if ctl.dropped > 0 {
                let _ = writeln!(
                    s,
                    "commands without estimate {} (FES held at 0)",
                    ctl.dropped
                );
            }
        }
    }

    fn calibration_line(&self, s: &mut String) {
        match &self.calibration {
            Some(c) => {
                let [a, b, cc, d] = c.x;
                let _ = writeln!(
                    s,
                    "calibration      a={a:.3} N.m b={b:.5} 1/us c={cc:.3} N.m d={d:.1} us; RMSE {:.3} N.m, Spearman R {:.3} ({} points, ticks {}..={})",
                    c.rmse_nm, c.spearman_r, c.n_points, c.first_seq, c.last_seq
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "calibration      not finished (needs the first {} stimulations to complete)",
                    self.stimulations_per_cycle
                );
            }
        }
    }

    /// The recording, the board's link and its event log.
    fn recording_lines(&self, s: &mut String) {
        let size =
            size_mib(&self.recording).map_or("missing".to_string(), |m| format!("{m:.2} MiB"));
        match self.status(Process::Recorder) {
            Some(r) => {
                let _ = writeln!(
                    s,
                    "recording        {} ({size}, {} messages, {} missing upstream)",
                    self.recording.display(),
                    r.ticks,
                    r.dropped
                );
            }
            None => {
                let _ = writeln!(s, "recording        {} ({size})", self.recording.display());
            }
        }
        if let Some(l) = &self.link {
            link_lines(s, l);
        }
        if let Some((name, log, _)) = &self.board {
            let lines = std::fs::read_to_string(log).map_or(0, |t| t.lines().count());
            let _ = writeln!(
                s,
                "board log        {} ({name}, {lines} pulse-width changes)",
                log.display()
            );
        }
    }

    /// How each process was scheduled and how it ended, and the live view.
    fn process_lines(&self, s: &mut String) {
        let rt: Vec<String> = self
            .ends
            .iter()
            .filter_map(|e| e.status.map(|st| scheduling(e.process, &st)))
            .collect();
        let _ = writeln!(s, "scheduling       {}", rt.join(", "));
        let exits: Vec<String> = self
            .ends
            .iter()
            .map(|e| format!("{} {}", e.process.name(), e.exit))
            .collect();
        let _ = writeln!(s, "processes        {}", exits.join(", "));
        if let Some(l) = &self.live {
            let _ = writeln!(s, "live view        {} (pid {}, {})", l.url, l.pid, l.exit);
        }
    }
}

/// "acquisition FIFO+mlock 12.3% CPU": the scheduling a process got and the CPU it used.
fn scheduling(p: Process, st: &Status) -> String {
    let fifo = if st.flags & status_flags::RT_SCHED != 0 {
        "FIFO"
    } else {
        "normal"
    };
    let lock = if st.flags & status_flags::RT_MLOCK != 0 {
        "+mlock"
    } else {
        ""
    };
    let cpu_pct = 100.0 * st.cpu_ns as f64 / st.uptime_ns.max(1) as f64;
    format!("{} {fifo}{lock} {cpu_pct:.1}% CPU", p.name())
}

/// The board and its link, from acquisition's last report.
fn link_lines(s: &mut String, l: &Link) {
    let kind = fes_link::BoardKind::from_u8(l.board_kind as u8)
        .map_or(format!("kind {}", l.board_kind), |k| format!("{k:?}"));
    let _ = writeln!(
        s,
        "board            {kind}, firmware {}, protocol {}; pw ceiling {} us, link watchdog {} ms{}",
        l.firmware(),
        l.protocol_version,
        l.pw_ceiling_us,
        l.link_watchdog_ms,
        if l.flags & link_flags::FINAL != 0 {
            ""
        } else {
            " (no final report: acquisition did not stop cleanly)"
        }
    );
    let _ = writeln!(
        s,
        "link             {} readings, {} lost ({} never arrived, {} superseded), {} ticks the board ran without a fresh drive",
        l.readings,
        l.lost(),
        l.lost_never_arrived,
        l.lost_superseded,
        l.board_missed_drives
    );
    let _ = writeln!(
        s,
        "link errors      host: {} CRC, {} framing, {} resyncs; board: {} CRC, {} framing, {} drives rejected, {} nacks",
        l.host_crc_errors,
        l.host_framing_errors,
        l.host_resyncs,
        l.board_crc_errors,
        l.board_framing_errors,
        l.board_drives_rejected,
        l.nacks
    );
    let _ = writeln!(
        s,
        "link turnaround  p50 {:.0} us, p99.9 {:.0} us, max {:.0} us (reading in to drive out, on this PC)",
        l.turnaround_p50_ns as f64 / 1e3,
        l.turnaround_p999_ns as f64 / 1e3,
        l.turnaround_max_ns as f64 / 1e3
    );
}
