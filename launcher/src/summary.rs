//! The one summary a session prints at the end.

use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fes_shared::config::{Config, TICK_S};
use fes_shared::latency::{Hop, Percentiles};
use fes_shared::messages::{Calibration, Process, Status, status_flags};

use crate::session::{Monitor, size_mib};
use crate::supervisor::Managed;

#[derive(Debug)]
pub struct Summary {
    session_id: String,
    wall: Duration,
    time_scale: f64,
    finals: Vec<(Process, Option<Status>, String, bool)>,
    calibration: Option<Calibration>,
    stimulations_per_cycle: usize,
    recording: PathBuf,
    failure: Option<String>,
}

impl Summary {
    pub fn new(
        cfg: &Config,
        session_id: &str,
        wall: Duration,
        monitor: &Monitor,
        children: &[Managed],
        recording: &Path,
        failure: Option<&str>,
    ) -> Self {
        let finals = Process::ALL
            .into_iter()
            .map(|p| {
                let child = children.iter().find(|c| c.process == p);
                let exit = match child {
                    None => "not started".to_string(),
                    Some(c) if c.killed => "killed after stop timeout".to_string(),
                    Some(c) => c.exit.map_or("running".to_string(), |s| s.to_string()),
                };
                let clean = child.is_some_and(Managed::clean);
                let st = monitor.latest.get(&p).copied();
                (
                    p,
                    st,
                    exit,
                    clean && st.is_some_and(|s| s.flags & status_flags::FINAL != 0),
                )
            })
            .collect();
        Self {
            session_id: session_id.into(),
            wall,
            time_scale: cfg.device.time_scale,
            finals,
            calibration: monitor.calibration,
            stimulations_per_cycle: cfg.protocol.peaks_us.len(),
            recording: recording.into(),
            failure: failure.map(str::to_owned),
        }
    }

    /// Every process started, stopped on request with status 0, and sent its final status.
    pub fn ok(&self) -> bool {
        self.failure.is_none() && self.finals.iter().all(|f| f.3)
    }

    fn status(&self, p: Process) -> Option<&Status> {
        self.finals
            .iter()
            .find(|f| f.0 == p)
            .and_then(|f| f.1.as_ref())
    }

    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "\n=== FES session {} ===", self.session_id);
        match self.status(Process::Acquisition) {
            Some(acq) => {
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
                let _ = writeln!(
                    s,
                    "tick jitter      {}",
                    Percentiles::from_status(acq, Hop::TickJitter)
                );
            }
            None => {
                let _ = writeln!(s, "acquisition      no status received");
            }
        }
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
        let rt: Vec<String> = self
            .finals
            .iter()
            .filter_map(|(p, st, _, _)| {
                st.map(|st| {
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
                })
            })
            .collect();
        let _ = writeln!(s, "scheduling       {}", rt.join(", "));
        let exits: Vec<String> = self
            .finals
            .iter()
            .map(|(p, _, e, _)| format!("{} {e}", p.name()))
            .collect();
        let _ = writeln!(s, "processes        {}", exits.join(", "));
        if let Some(f) = &self.failure {
            let _ = writeln!(s, "FAILED           {f}");
        }
        let _ = write!(
            s,
            "result           {}",
            if self.ok() { "ok" } else { "FAILED" }
        );
        s
    }
}
