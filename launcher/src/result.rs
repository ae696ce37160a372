//! `<session>.json`: the session's result for programs (tests, the benchmark, a lab's scripts),
//! beside the summary that is for people. Logs are for people too: nothing here is parsed from
//! them, and rewording a log line changes nothing a program reads.
//!
//! Format 1 (add fields freely; rename or remove only with a new `format`):
//! ```json
//! { "format": 1, "session_id": "20261216-135302-bsim1", "result": "ok", "failure": null,
//!   "warnings": [],
//!   "wall_s": 20.0, "recording": "recordings/….mcap", "summary": "recordings/….summary.txt",
//!   "processes": [ { "name": "acquisition", "pid": 29011, "exit": "exit status: 0",
//!                    "exit_code": 0, "signal": null, "killed": false, "clean": true,
//!                    "exited_after_s": 20.003, "final_status": { "ticks": 1996, ... } }, … ],
//!   "board": { "name": "board (fes-board-sim)", "event_log": "….board.jsonl", "clean": true },
//!   "link": { "readings": 2007, "lost": 9, … },
//!   "live_view": { "url": "ws://127.0.0.1:8765", "pid": 29008, "exit": "stopped (exit status: 0)",
//!                  "exit_code": 0, "signal": null, "died_during_session": false } }
//! ```

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};

use serde::Serialize;

use fes_shared::messages::{Link, Status, link_flags, status_flags};

use crate::summary::{ProcessEnd, Summary};

#[derive(Debug, Serialize)]
pub struct SessionResult {
    pub format: u32,
    pub session_id: String,
    /// "ok" when every process started, ran and stopped cleanly with nothing to warn of;
    /// "warnings" when it did but `warnings` says what else went wrong (both exit status 0);
    /// "failed" otherwise.
    pub result: &'static str,
    pub failure: Option<String>,
    /// One sentence per thing that went wrong without failing the session (foreign messages
    /// dropped, log lines dropped, a process that left no final sample).
    pub warnings: Vec<String>,
    pub wall_s: f64,
    pub recording: PathBuf,
    pub summary: PathBuf,
    pub processes: Vec<ProcessResult>,
    pub board: Option<BoardResult>,
    pub link: Option<LinkResult>,
    pub calibration: Option<CalibrationResult>,
    /// With `--live` only; how it ended does not change `result`.
    pub live_view: Option<LiveViewResult>,
}

#[derive(Debug, Serialize)]
pub struct LiveViewResult {
    pub url: String,
    pub pid: u32,
    pub exit: String,
    pub exit_code: Option<i32>,
    pub signal: Option<i32>,
    /// It ended before the launcher stopped it (the session went on).
    pub died_during_session: bool,
}

/// The estimator's calibration (eq. 1's parameters), when it finished.
#[derive(Debug, Serialize)]
pub struct CalibrationResult {
    pub a_nm: f64,
    pub b_per_us: f64,
    pub c_nm: f64,
    pub d_us: f64,
    pub rmse_nm: f64,
    pub spearman_r: f64,
    pub n_points: u64,
}

#[derive(Debug, Serialize)]
pub struct ProcessResult {
    pub name: &'static str,
    pub pid: Option<u32>,
    pub exit: String,
    pub exit_code: Option<i32>,
    pub signal: Option<i32>,
    pub killed: bool,
    pub clean: bool,
    /// Seconds from the session's start to the launcher seeing it exit.
    pub exited_after_s: Option<f64>,
    pub final_status: Option<StatusResult>,
}

/// The counters of a process's last status.
#[derive(Debug, Serialize)]
pub struct StatusResult {
    /// It was the final status of a clean exit.
    pub r#final: bool,
    pub ticks: u64,
    pub deadline_misses: u64,
    pub late_wakeups: u64,
    pub interlock_trips: u64,
    pub dropped: u64,
    pub skipped_inputs: u64,
    /// Monotonic time (ns) at which acquisition last turned stimulation off; 0 if never (and
    /// in the other processes).
    pub stim_off_ns: u64,
    /// Messages from outside the session, dropped, per topic (`sample`, `command`, ...; only
    /// those with any).
    pub foreign: std::collections::BTreeMap<&'static str, u64>,
    pub foreign_publishers: u64,
    /// Log lines lost to a log reader that did not keep up.
    pub log_dropped: u64,
    pub cpu_s: f64,
    pub uptime_s: f64,
}

#[derive(Debug, Serialize)]
pub struct BoardResult {
    pub name: String,
    pub event_log: PathBuf,
    pub clean: bool,
}

#[derive(Debug, Serialize)]
pub struct LinkResult {
    pub r#final: bool,
    /// `Silicon`, `QemuEmulation` or `PcEmulator`.
    pub board_kind: String,
    pub firmware_version: String,
    pub protocol_version: u32,
    pub readings: u64,
    pub lost: u64,
    pub lost_never_arrived: u64,
    pub lost_superseded: u64,
    pub board_missed_drives: u64,
    pub host_crc_errors: u64,
    pub host_framing_errors: u64,
    pub host_resyncs: u64,
    pub board_crc_errors: u64,
    pub board_framing_errors: u64,
    pub board_drives_rejected: u64,
    pub nacks: u64,
    pub turnaround_p50_us: f64,
    pub turnaround_p999_us: f64,
    pub turnaround_max_us: f64,
}

impl SessionResult {
    pub fn new(s: &Summary, summary_path: &Path) -> Self {
        Self {
            format: 1,
            session_id: s.session_id.clone(),
            result: s.verdict(),
            failure: s.failure.clone(),
            warnings: s.warnings(),
            wall_s: s.wall.as_secs_f64(),
            recording: s.recording.clone(),
            summary: summary_path.into(),
            processes: s.ends.iter().map(process).collect(),
            board: s.board.as_ref().map(|(name, log, clean)| BoardResult {
                name: name.clone(),
                event_log: log.clone(),
                clean: *clean,
            }),
            link: s.link.as_ref().map(link),
            calibration: s.calibration.as_ref().map(|c| {
                let [a, b, cc, d] = c.x;
                CalibrationResult {
                    a_nm: a,
                    b_per_us: b,
                    c_nm: cc,
                    d_us: d,
                    rmse_nm: c.rmse_nm,
                    spearman_r: c.spearman_r,
                    n_points: c.n_points,
                }
            }),
            live_view: s.live.as_ref().map(|l| LiveViewResult {
                url: l.url.clone(),
                pid: l.pid,
                exit: l.exit.clone(),
                exit_code: l.exit_status.and_then(|st| st.code()),
                signal: l.exit_status.and_then(|st| st.signal()),
                died_during_session: l.died_during_session,
            }),
        }
    }
}

fn process(e: &ProcessEnd) -> ProcessResult {
    ProcessResult {
        name: e.process.name(),
        pid: e.pid,
        exit: e.exit.clone(),
        exit_code: e.exit_status.and_then(|s| s.code()),
        signal: e.exit_status.and_then(|s| s.signal()),
        killed: e.killed,
        clean: e.clean,
        exited_after_s: e.exited_after.map(|d| d.as_secs_f64()),
        final_status: e.status.as_ref().map(status),
    }
}

fn status(s: &Status) -> StatusResult {
    StatusResult {
        r#final: s.flags & status_flags::FINAL != 0,
        ticks: s.ticks,
        deadline_misses: s.deadline_misses,
        late_wakeups: s.late_wakeups,
        interlock_trips: s.interlock_trips,
        dropped: s.dropped,
        skipped_inputs: s.skipped_inputs,
        stim_off_ns: s.stim_off_ns,
        foreign: fes_shared::messages::TOPICS
            .iter()
            .zip(s.foreign)
            .filter(|(_, n)| *n > 0)
            .map(|(t, n)| (*t, n))
            .collect(),
        foreign_publishers: s.foreign_publishers,
        log_dropped: s.log_dropped,
        cpu_s: s.cpu_ns as f64 / 1e9,
        uptime_s: s.uptime_ns as f64 / 1e9,
    }
}

fn link(l: &Link) -> LinkResult {
    LinkResult {
        r#final: l.flags & link_flags::FINAL != 0,
        board_kind: fes_link::BoardKind::from_u8(l.board_kind as u8)
            .map_or(format!("unknown ({})", l.board_kind), |k| format!("{k:?}")),
        firmware_version: l.firmware(),
        protocol_version: l.protocol_version,
        readings: l.readings,
        lost: l.lost(),
        lost_never_arrived: l.lost_never_arrived,
        lost_superseded: l.lost_superseded,
        board_missed_drives: l.board_missed_drives,
        host_crc_errors: l.host_crc_errors,
        host_framing_errors: l.host_framing_errors,
        host_resyncs: l.host_resyncs,
        board_crc_errors: l.board_crc_errors,
        board_framing_errors: l.board_framing_errors,
        board_drives_rejected: l.board_drives_rejected,
        nacks: l.nacks,
        turnaround_p50_us: l.turnaround_p50_ns as f64 / 1e3,
        turnaround_p999_us: l.turnaround_p999_ns as f64 / 1e3,
        turnaround_max_us: l.turnaround_max_ns as f64 / 1e3,
    }
}
