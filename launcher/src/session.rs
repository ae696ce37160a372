//! One supervised session, start to summary.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::prelude::*;
use tracing::{error, info, warn};

use fes_runtime::ipc::{Ipc, Sub, iceoryx_config};
use fes_runtime::latency::{Hop, Percentiles};
use fes_runtime::shutdown::Shutdown;
use fes_runtime::trust::Trust;
use fes_shared::messages::{Calibration, Link, Process, Status, status_flags};

use crate::Args;
use crate::board::{Board, BoardSpec};
use crate::live_view::LiveView;
use crate::summary::{Ended, Summary};
use crate::supervisor::{Managed, READY_TIMEOUT, binary};

/// Start order: every consumer is listening before its producer starts.
const START_ORDER: [Process; 4] = [
    Process::Recorder,
    Process::Estimator,
    Process::Controller,
    Process::Acquisition,
];
/// Stop order: acquisition first, so stimulation is off before anything else stops.
pub const STOP_ORDER: [Process; 4] = [
    Process::Acquisition,
    Process::Controller,
    Process::Estimator,
    Process::Recorder,
];
const PROGRESS_PERIOD: Duration = Duration::from_secs(10);

/// What the launcher hears on the status and calibration topics.
#[derive(Debug)]
pub struct Monitor {
    statuses: Sub<Status>,
    calibrations: Sub<Calibration>,
    links: Sub<Link>,
    pub latest: HashMap<Process, Status>,
    pub calibration: Option<Calibration>,
    /// Acquisition's latest report of the board's link (sessions on a board only).
    pub link: Option<Link>,
}

impl Monitor {
    fn drain(&mut self) {
        while let Ok(Some((st, origin))) = self.statuses.try_recv_from() {
            // Each process speaks for itself only.
            if let Some(p) = Process::from_u32(st.process)
                && origin.process == Some(p)
            {
                self.latest.insert(p, st);
            }
        }
        while let Ok(Some(c)) = self.calibrations.try_recv() {
            self.calibration = Some(c);
        }
        while let Ok(Some(l)) = self.links.try_recv() {
            self.link = Some(l);
        }
    }

    fn ready(&self, p: Process) -> bool {
        self.latest
            .get(&p)
            .is_some_and(|s| s.flags & status_flags::READY != 0)
    }
}

/// UTC date and time as `YYYYmmdd-HHMMSS`, for file names.
fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Refuses a namespace in which live processes already run (another session would mix with
/// ours); dead ones are cleaned by iceoryx2 when our processes create their nodes.
fn check_namespace_free(ns: &str) -> anyhow::Result<()> {
    let cfg = iceoryx_config(ns)?;
    let mut alive = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Alive(_) = state {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("list iceoryx2 nodes: {e:?}"))?;
    if alive > 0 {
        bail!(
            "namespace '{ns}' is in use by {alive} running process(es); stop that session or pass --namespace"
        );
    }
    Ok(())
}

/// iceoryx2 removes a namespace's services with their last user, but leaves its small
/// `*global_mgmt` segment in /dev/shm. Once no node of the namespace remains, remove it too, so a
/// session leaves nothing behind.
fn remove_namespace_leftovers(ns: &str) {
    let Ok(cfg) = iceoryx_config(ns) else { return };
    let mut nodes = 0;
    let listed = Node::<ipc::Service>::list(&cfg, |_| {
        nodes += 1;
        CallbackProgression::Continue
    });
    if listed.is_err() || nodes > 0 {
        return;
    }
    let prefix = fes_runtime::ipc::file_prefix(ns);
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(&prefix) && name.ends_with("global_mgmt") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

fn bin_dir(args: &Args) -> anyhow::Result<PathBuf> {
    let dir = match &args.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("launcher has no directory")?
            .to_path_buf(),
    };
    for p in START_ORDER {
        let bin = binary(&dir, p);
        if !bin.is_file() {
            bail!(
                "{} is missing: build with `cargo build --release --workspace` (launch.sh does)",
                bin.display()
            );
        }
    }
    Ok(dir)
}

/// Waits until `p` reports ready; Err with the reason otherwise.
fn wait_ready(
    monitor: &mut Monitor,
    child: &mut Managed,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let start = Instant::now();
    loop {
        monitor.drain();
        if monitor.ready(child.process) {
            return Ok(());
        }
        if let Some(st) = child.poll() {
            bail!("{} exited during start-up ({st})", child.process.name());
        }
        if shutdown.requested() {
            bail!("interrupted during start-up");
        }
        if start.elapsed() > READY_TIMEOUT {
            bail!(
                "{} did not report ready within {} s",
                child.process.name(),
                READY_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn progress(monitor: &Monitor, elapsed: Duration) {
    let Some(acq) = monitor.latest.get(&Process::Acquisition) else {
        return;
    };
    let e2e = Percentiles::from_status(acq, Hop::EndToEnd);
    let cal = if monitor.calibration.is_some() {
        "calibrated"
    } else {
        "calibrating"
    };
    info!(
        "t={:.0}s ticks={} misses={} e2e p99={:.0}us max={:.0}us trips={} {cal}",
        elapsed.as_secs_f64(),
        acq.ticks,
        acq.deadline_misses,
        e2e.p99 as f64 / 1e3,
        e2e.max as f64 / 1e3,
        acq.interlock_trips
    );
}

/// How a session ended, for the exit status (`fes-launch --help` documents it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// It ran to its end and every process stopped cleanly.
    Ok,
    /// It ran, and something failed: a process died or exited unclean, the board stopped.
    Failed,
    /// It never ran: a process did not start or did not report ready.
    DidNotStart,
}

/// What runs during a session besides the four processes, and what the launcher hears.
struct Session<'a> {
    args: &'a Args,
    shutdown: Shutdown,
    ipc: Ipc,
    monitor: Monitor,
    // Fields drop in this order on an early return: the live view, then the board, last.
    live: Option<LiveView>,
    board: Option<Board>,
    /// A replay ends when acquisition has published the whole file.
    replay: bool,
    /// The arguments every process gets ([`process_args`]).
    common: Vec<String>,
}

/// Runs a whole session: set up, start in order, supervise, stop in order, summarise.
pub fn run(args: &Args) -> anyhow::Result<Outcome> {
    let cfg = args.common.load()?;
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration must be a positive number of seconds, got {d}");
    }
    let _log = fes_runtime::logging::init(args.common.log_level.as_deref(), "launcher")
        .map_err(anyhow::Error::msg)?;
    let shutdown = Shutdown::install().context("install signal handlers")?;
    let ns = cfg.session.namespace.clone();
    let bins = bin_dir(args)?;
    check_namespace_free(&ns)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("create {}", args.out.display()))?;
    let session_id = format!("{}-{ns}", utc_stamp());
    let recording = args.out.join(format!("{session_id}.mcap"));
    let mut session = Session::open(args, &cfg, &bins, &session_id, &recording, shutdown)?;

    // Newest first: if any path drops this early, Vec drops front to back, so acquisition is
    // still stopped before the others.
    let mut children: Vec<Managed> = Vec::new();
    let mut failure = session.start_processes(&bins, &recording, &mut children);
    let started_all = failure.is_none();
    let start = Instant::now();
    if started_all {
        crate::service_manager::ready(&session_id);
        info!(
            "all processes ready; running {}",
            match args.duration {
                Some(d) => format!("for {d} s"),
                None => "until Ctrl-C".to_string(),
            }
        );
        failure = session.supervise(&mut children, start);
    }
    let wall = start.elapsed();
    if let Some(f) = &failure {
        error!("{f}");
    }
    crate::service_manager::stopping();
    session.stop(&mut children);

    let summary = Summary::new(
        &cfg,
        &Ended {
            session_id: &session_id,
            started: start,
            wall,
            recording: &recording,
            failure: failure.as_deref(),
        },
        &session.monitor,
        &children,
    )
    .with_board(session.board.as_ref())
    .with_live(session.live.as_ref());
    let summary = match session.ipc.ledger().lock() {
        Ok(l) => summary.with_launcher_foreign(l.by_topic(), l.publishers()),
        Err(_) => summary,
    };
    drop(session);
    remove_namespace_leftovers(&ns);
    write_outputs(args, &session_id, &summary);
    Ok(if !started_all {
        Outcome::DidNotStart
    } else if summary.ok() {
        Outcome::Ok
    } else {
        Outcome::Failed
    })
}

/// The arguments every process gets, so that all see the same config: the file plus the
/// launcher's overrides.
fn process_args(
    args: &Args,
    cfg: &fes_shared::config::Config,
    board: Option<&Board>,
) -> Vec<String> {
    let mut common = vec![
        "--config".to_string(),
        args.common.config.display().to_string(),
        "--namespace".into(),
        cfg.session.namespace.clone(),
        "--source".into(),
        if board.is_some() {
            "serial".to_string()
        } else {
            cfg.device.source.to_string()
        },
    ];
    match board {
        Some(b) => common.extend(["--serial-path".into(), b.pty.clone()]),
        // `--source serial --serial-path X` (or the config's path): every process must see the
        // same effective config, and acquisition must open that port.
        None if cfg.device.source == fes_shared::config::Source::Serial => {
            common.extend(["--serial-path".into(), cfg.device.serial.path.clone()]);
        }
        None => {}
    }
    // Without --log-level every process reads the RUST_LOG it inherits, as the launcher did.
    if let Some(level) = &args.common.log_level {
        common.extend(["--log-level".into(), level.clone()]);
    }
    if let Some(pace) = args.common.replay_pace {
        common.extend(["--replay-pace".into(), format!("{pace:?}").to_lowercase()]);
    }
    common
}

/// The live view, if `--live` asks for it; if it cannot start, the session goes on without it.
fn start_live_view(args: &Args, bins: &Path, common: &[String]) -> Option<LiveView> {
    let addr = args.live?;
    match LiveView::start(bins, addr, common) {
        Ok(l) => {
            info!(
                "live view started (pid {}): open Foxglove and connect to {}",
                l.pid(),
                l.url()
            );
            Some(l)
        }
        Err(e) => {
            warn!("no live view: {e:#}");
            None
        }
    }
}

impl<'a> Session<'a> {
    /// Sets up what the processes need before the first starts: the board first (every process
    /// after it talks to it, docs/board.md), the launcher's own IPC node and subscribers, and
    /// the live view, so that it sees the first sample.
    fn open(
        args: &'a Args,
        cfg: &fes_shared::config::Config,
        bins: &Path,
        session_id: &str,
        recording: &Path,
        shutdown: Shutdown,
    ) -> anyhow::Result<Self> {
        let board = start_board(args, cfg, bins, session_id)?;
        // The session is what this launcher starts: a status, calibration or link report from
        // any other process is dropped and counted, never summarised.
        let ipc = Ipc::open_trusting("launcher", &cfg.session.namespace, Trust::own_children())?;
        let monitor = Monitor {
            statuses: ipc.polled_subscriber::<Status>()?,
            calibrations: ipc.polled_subscriber::<Calibration>()?,
            links: ipc.polled_subscriber::<Link>()?,
            latest: HashMap::new(),
            calibration: None,
            link: None,
        };
        let common = process_args(args, cfg, board.as_ref());
        info!(
            "session {session_id}: config {}, recording {}",
            args.common.config.display(),
            recording.display()
        );
        Ok(Self {
            args,
            shutdown,
            ipc,
            monitor,
            replay: board.is_none() && cfg.device.replay_file().is_some(),
            board,
            live: start_live_view(args, bins, &common),
            common,
        })
    }

    /// Starts the processes in [`START_ORDER`], each once the one before reported ready. The
    /// reason when one could not be started or did not report ready (the session then stops
    /// what runs and writes its summary, as after any failure).
    fn start_processes(
        &mut self,
        bins: &Path,
        recording: &Path,
        children: &mut Vec<Managed>,
    ) -> Option<String> {
        for p in START_ORDER {
            let mut argv = self.common.clone();
            match p {
                Process::Recorder => {
                    argv.splice(0..0, ["record".to_string()]);
                    argv.extend(["--output".to_string(), recording.display().to_string()]);
                }
                Process::Estimator => argv.splice(0..0, ["live".to_string()]).for_each(drop),
                _ => {}
            }
            let mut child = match Managed::spawn(bins, p, &argv) {
                Ok(c) => c,
                Err(e) => return Some(format!("start-up failed: {e:#}")),
            };
            let ready = wait_ready(&mut self.monitor, &mut child, &self.shutdown);
            info!("{} started (pid {})", p.name(), child.pid());
            children.insert(0, child);
            if let Err(e) = ready {
                return Some(format!("start-up failed: {e:#}"));
            }
        }
        None
    }

    /// Runs until the duration is over, a stop is requested, a replay is done, or something
    /// dies; the failure, if it was one.
    fn supervise(&mut self, children: &mut [Managed], start: Instant) -> Option<String> {
        let mut next_progress = start + PROGRESS_PERIOD;
        loop {
            // A dead process is noticed within 5 ms: the session, acquisition first, stops then.
            std::thread::sleep(Duration::from_millis(5));
            self.monitor.drain();
            if self.shutdown.requested() {
                info!("stop requested");
                return None;
            }
            if self
                .args
                .duration
                .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
            {
                return None;
            }
            if let Some((p, st)) = children
                .iter_mut()
                .find_map(|c| c.poll().map(|st| (c.process, st)))
            {
                if self.replay && p == Process::Acquisition && st.success() {
                    info!("replay finished: every recorded sample was published");
                    return None;
                }
                return Some(format!("{} exited unexpectedly ({st})", p.name()));
            }
            if let Some(l) = &mut self.live
                && l.poll()
            {
                // A killed live view leaves its iceoryx2 node behind, and nobody else would
                // clean it up before the session ends.
                self.ipc.cleanup_dead_nodes();
            }
            if let Some(st) = self.board.as_mut().and_then(Board::poll) {
                return Some(format!("the board exited unexpectedly ({st})"));
            }
            if Instant::now() >= next_progress {
                progress(&self.monitor, start.elapsed());
                next_progress += PROGRESS_PERIOD;
            }
        }
    }

    /// Stops the processes in [`STOP_ORDER`] (acquisition first: stimulation off), then the
    /// live view, then the board.
    fn stop(&mut self, children: &mut [Managed]) {
        for p in STOP_ORDER {
            if let Some(child) = children.iter_mut().find(|c| c.process == p) {
                let st = child.stop(|| self.monitor.drain());
                if child.killed {
                    warn!(
                        "{} did not stop within the timeout and was killed",
                        p.name()
                    );
                } else if !st.success() {
                    warn!("{} exited with {st}", p.name());
                }
            }
        }
        self.monitor.drain();
        if let Some(l) = &mut self.live {
            l.stop();
        }
        // The board last, after the recorder: a real board is never stopped by the PC.
        if let Some(b) = &mut self.board {
            let st = b.stop();
            if b.killed {
                warn!(
                    "{} did not stop within the timeout and was killed",
                    b.name()
                );
            } else if !b.clean() {
                warn!("{} exited with {st}", b.name());
            }
        }
    }
}

/// The summary on stdout and beside the recording, and the result for programs.
fn write_outputs(args: &Args, session_id: &str, summary: &Summary) {
    let text = summary.render();
    println!("{text}");
    let summary_path = args.out.join(format!("{session_id}.summary.txt"));
    if let Err(e) = std::fs::write(&summary_path, &text) {
        warn!("could not write {}: {e}", summary_path.display());
    }
    let result_path = args.out.join(format!("{session_id}.json"));
    let result = crate::result::SessionResult::new(summary, &summary_path);
    let written = serde_json::to_string_pretty(&result)
        .map_err(anyhow::Error::from)
        .and_then(|json| Ok(std::fs::write(&result_path, json + "\n")?));
    if let Err(e) = written {
        warn!("could not write {}: {e:#}", result_path.display());
    }
}

/// Starts the board `--board` asks for, if any.
fn start_board(
    args: &Args,
    cfg: &fes_shared::config::Config,
    bins: &Path,
    session_id: &str,
) -> anyhow::Result<Option<Board>> {
    let Some(choice) = args.board else {
        if args.board_faults != crate::board::BoardFaults::default() {
            bail!(
                "--board-drop, --board-corrupt, --board-delay-ms and --board-silent-after need --board sim"
            );
        }
        return Ok(None);
    };
    let spec = BoardSpec {
        choice,
        bin_dir: bins,
        config: &args.common.config,
        seed: cfg.session.seed,
        event_log: args.out.join(format!("{session_id}.board.jsonl")),
        faults: &args.board_faults,
        qemu: args.qemu.as_deref(),
        firmware: args.firmware.as_deref(),
    };
    let board = Board::start(&spec).context("start the board")?;
    info!(
        "{} started (pid {}) on {}; its event log: {}",
        board.name(),
        board.pid(),
        board.pty,
        board.event_log.display()
    );
    Ok(Some(board))
}

/// Size of a file in MiB, if it exists.
pub fn size_mib(path: &Path) -> Option<f64> {
    std::fs::metadata(path)
        .ok()
        .map(|m| m.len() as f64 / (1024.0 * 1024.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// `fes-launch --source serial --serial-path X` without `--board`: every process gets the
    /// port (before, acquisition opened the config's path instead).
    #[test]
    fn a_serial_path_on_the_command_line_reaches_every_process() {
        let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/default.toml");
        let args = Args::try_parse_from([
            "fes-launch",
            "--config",
            config,
            "--source",
            "serial",
            "--serial-path",
            "/dev/ttyACM7",
        ])
        .unwrap();
        let cfg = args.common.load().unwrap();
        let argv = process_args(&args, &cfg, None);
        let at = argv
            .iter()
            .position(|a| a == "--serial-path")
            .expect("--serial-path passed on");
        assert_eq!(argv[at + 1], "/dev/ttyACM7");
        let source = argv.iter().position(|a| a == "--source").unwrap();
        assert_eq!(argv[source + 1], "serial");
    }
}
