//! A whole session through the serial path: `fes-board-sim` on a pty, acquisition with
//! `device.source = "serial"` on it, the estimator and the controller. The pipeline stimulates
//! through the board; acquisition killed with SIGKILL during a stimulation leaves the board on
//! its own, and its watchdog (board time, in the emulator's event log) stops stimulation.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fes_runtime::ipc::Sub;
use fes_shared::messages::{Process, Sample};
use fes_tests::{Namespace, Proc, QUICK_PROTOCOL, bin_dir, exclusive, write_config};

/// fes-board's default link watchdog, which the emulator runs.
const BOARD_WATCHDOG_US: u64 = 30_000;

/// The emulator as a child, killed by PID on drop.
struct BoardSim {
    child: Child,
    pty: String,
    event_log: PathBuf,
}

impl BoardSim {
    fn start(ns: &Namespace) -> Self {
        Self::start_with(ns, &[])
    }

    /// With extra options (the clock faults).
    fn start_with(ns: &Namespace, extra: &[&str]) -> Self {
        let event_log = ns.dir.join("board-events.jsonl");
        let mut child = Command::new(bin_dir().join("fes-board-sim"))
            .args(["--seed", "3", "--event-log"])
            .arg(&event_log)
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .expect("start fes-board-sim");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let pty = line
            .trim()
            .strip_prefix("pty ")
            .expect("pty line")
            .to_string();
        Self {
            child,
            pty,
            event_log,
        }
    }

    /// (t_board_us, pw_us, reason, last_drive_us) of every event line.
    fn events(&self) -> Vec<(u64, f64, String, Option<u64>)> {
        fes_tests::board_events(&self.event_log)
            .into_iter()
            .map(|e| (e.t_board_us, e.pw_us, e.reason, e.last_drive_us))
            .collect()
    }
}

/// The quick protocol on `board`'s port.
fn serial_config(ns: &Namespace, board: &BoardSim) -> PathBuf {
    write_config(
        ns,
        "serial.toml",
        &format!(
            "
[device]
source = \"serial\"

[device.serial]
path = \"{}\"
{QUICK_PROTOCOL}",
            board.pty
        ),
    )
}

impl Drop for BoardSim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn samples_until(
    sub: &Sub<Sample>,
    seen: &mut Vec<Sample>,
    limit: Duration,
    what: &str,
    procs: &[Proc],
    mut done: impl FnMut(&[Sample]) -> bool,
) {
    let start = Instant::now();
    loop {
        while let Some(s) = sub.try_recv().unwrap() {
            seen.push(s);
        }
        if done(seen) {
            return;
        }
        assert!(
            start.elapsed() < limit,
            "timed out waiting for {what}; logs: {:?}",
            procs.iter().map(Proc::lines).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn a_session_stimulates_through_the_board_and_its_watchdog_stops_a_killed_acquisition() {
    let _machine = exclusive();
    let ns = Namespace::new("serial");
    let board = BoardSim::start(&ns);
    let config = serial_config(&ns, &board);
    let ipc = fes_tests::observer("serial_observer", &ns);
    let samples: Sub<Sample> = ipc.polled_subscriber().unwrap();
    let mut procs: Vec<Proc> = [Process::Estimator, Process::Controller]
        .into_iter()
        .map(|p| Proc::spawn(p, &ns, &config))
        .collect();
    std::thread::sleep(Duration::from_millis(500));
    procs.push(Proc::spawn(Process::Acquisition, &ns, &config));

    let mut seen = vec![];
    // Well into a ramp up: the stimulation goes on for a while whatever comes next.
    samples_until(
        &samples,
        &mut seen,
        Duration::from_secs(30),
        "stimulation through the board",
        &procs,
        |s| s.last().is_some_and(|s| (60.0..=200.0).contains(&s.pw_us)),
    );
    let stimulating = seen.iter().filter(|s| s.pw_us > 0.0).count();
    let acquisition = procs.last_mut().unwrap();
    acquisition.kill9();
    std::thread::sleep(Duration::from_millis(300));

    let events = board.events();
    println!("{stimulating} samples with pw > 0 before the kill; board events: {events:?}");
    assert!(stimulating > 5);
    assert!(
        events.iter().any(|e| e.1 >= 60.0 && e.2 != "watchdog"),
        "the board never stimulated: {events:?}"
    );
    let last = events.last().expect("events");
    assert_eq!(last.1, 0.0, "stimulation still on: {events:?}");
    assert_eq!(last.2, "watchdog", "{events:?}");
    let last_drive = last.3.expect("last_drive_us on a watchdog line");
    let delay = last.0 - last_drive;
    println!("board watchdog stopped stimulation {delay} us of board time after the last Drive");
    assert!(
        (BOARD_WATCHDOG_US..=BOARD_WATCHDOG_US + 1000).contains(&delay),
        "watchdog after {delay} us"
    );
}

/// The host checks the board's clock (docs/protocol.md §6): a board whose ticks claim 20 ms or
/// 2 ms, one that restarts (seq and time from 0) and one whose time steps back 40 ms each end
/// the session: acquisition stops stimulation and exits 1 with a line that names the fault.
/// A board announcing limits past the hard bounds is refused the same way. Before, each ran
/// on with `result ok`.
#[test]
fn a_board_whose_clock_or_limits_lie_stops_the_session_naming_it() {
    let _machine = exclusive();
    let cases: [(&[&str], &str); 8] = [
        (&["--clock-scale", "2.0"], "ticks are not 10 ms"),
        (&["--clock-scale", "0.2"], "ticks are not 10 ms"),
        (&["--restart-after", "3"], "restarted"),
        (&["--time-back-after", "3"], "went back"),
        // Frames of another protocol instead of Readings: named as such, not as silence.
        (&["--garble-after", "3"], "cannot read"),
        // A board whose own limits are no second safety layer is refused at the handshake.
        (
            &["--announce-pw-ceiling-us", "6553"],
            "pw_ceiling_us = 6553",
        ),
        (
            &["--announce-slew-us-per-10ms", "65535"],
            "slew_up_us_per_10ms = 65535",
        ),
        (
            &["--announce-watchdog-ms", "65535"],
            "link_watchdog_ms = 65535",
        ),
    ];
    for (args, said) in cases {
        let ns = Namespace::new("clock");
        let board = BoardSim::start_with(&ns, args);
        let config = serial_config(&ns, &board);
        let mut acquisition = Proc::spawn(Process::Acquisition, &ns, &config);
        let start = Instant::now();
        let status = loop {
            if let Some(st) = acquisition.try_wait() {
                break st;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "{args:?}: acquisition ran on: {:?}",
                acquisition.lines()
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        let lines = acquisition.lines().join("\n");
        println!(
            "{args:?}: acquisition exited ({status}) {:.2} s after its start: {}",
            start.elapsed().as_secs_f64(),
            lines
                .lines()
                .find(|l| l.contains(said))
                .unwrap_or("(no line)")
        );
        assert_eq!(status.code(), Some(1), "{args:?}: {lines}");
        assert!(lines.contains(said), "{args:?}: {lines}");
        // Stimulation was never on at the end: the board's own log ends at 0.
        let events = board.events();
        assert!(
            events.last().is_none_or(|e| e.1 == 0.0),
            "{args:?}: the board was left stimulating: {events:?}"
        );
    }
}
