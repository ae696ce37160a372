//! Whole sessions on a board, as the lab runs them: `fes-launch --board sim` (the board emulated on
//! this PC) and `--board qemu` (the real firmware under QEMU). The board starts first and stops
//! last; its event log lands beside the recording; the link's statistics reach the summary and
//! the recording. Acquisition killed with SIGKILL leaves the board on its own, and the board's
//! watchdog (board time, in its event log) stops stimulation. The emulator's injected faults go
//! through the whole pipeline: a corrupted stream never moves the pulse width, a silent board
//! ends the session with a message that says so.
//!
//! The QEMU test needs the firmware ELF (`cd firmware && cargo build --release`) and QEMU
//! (`firmware/qemu/fetch.sh`); without them it prints a line starting `SKIPPED`, unless
//! `FES_REQUIRE_QEMU=1` (CI) makes their absence a failure.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use fes_runtime::ipc::Sub;
use fes_shared::messages::{Sample, link_flags, sample_flags};
use fes_tests::{
    BoardEvent, Finished, Launch, Namespace, QUICK_PROTOCOL, board_events, exclusive,
    read_recording, write_config,
};

const CONFIG: &str = QUICK_PROTOCOL;

/// fes-board's default link watchdog (the emulator's and the firmware's).
const BOARD_WATCHDOG_US: u64 = 30_000;

/// Every pulse width the board applied on command is one the recording shows the host drove
/// (to the wire's 0.1 us), and the board's log ends at 0.
fn assert_board_applied_only_what_the_host_drove(events: &[BoardEvent], samples: &[Sample]) {
    for e in events.iter().filter(|e| e.reason == "command") {
        assert!(
            samples.iter().any(|s| (s.pw_us - e.pw_us).abs() <= 0.051),
            "the board applied {} us, which the host never drove",
            e.pw_us
        );
    }
    assert_eq!(events.last().map(|e| e.pw_us), Some(0.0), "{events:?}");
}

fn recordings(ns: &Namespace) -> PathBuf {
    ns.dir.join("recordings")
}

/// The one file in the recordings directory whose name ends with `suffix`.
fn output(ns: &Namespace, suffix: &str, run: &Finished) -> PathBuf {
    let dir = recordings(ns);
    std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with(suffix))
        .unwrap_or_else(|| {
            panic!(
                "no *{suffix} in {}:\n{}\n{}",
                dir.display(),
                run.stdout,
                run.stderr
            )
        })
}

/// The repository's QEMU and firmware, or why the QEMU test cannot run here.
fn qemu_and_firmware() -> Result<(PathBuf, PathBuf), String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let qemu = root.join("target/qemu/qemu-system-arm");
    let elf = root.join("firmware/target/thumbv7em-none-eabihf/release/fes-firmware");
    for (p, how) in [
        (&qemu, "run firmware/qemu/fetch.sh"),
        (&elf, "cd firmware && cargo build --release"),
    ] {
        if !p.is_file() {
            return Err(format!("{} is missing ({how})", p.display()));
        }
    }
    Ok((qemu, elf))
}

/// Waits until the launcher runs acquisition, then watches samples until one stimulates at
/// 60-200 us (well into a ramp: stimulation goes on for a while whatever comes next).
fn until_stimulating(ns: &Namespace, launch: &Launch, limit: Duration) -> Vec<Sample> {
    let start = Instant::now();
    // Subscribe only once the launcher's processes exist: it refuses a namespace in use.
    while launch.child_pid("fes-acquisition").is_none() {
        assert!(
            start.elapsed() < limit,
            "the launcher started no acquisition"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let ipc = fes_tests::observer_of("board_observer", &ns, launch.pid());
    let samples: Sub<Sample> = ipc.polled_subscriber().unwrap();
    let mut seen = Vec::new();
    loop {
        while let Some(s) = samples.try_recv().unwrap() {
            seen.push(s);
        }
        if seen
            .last()
            .is_some_and(|s| (60.0..=200.0).contains(&s.pw_us))
        {
            return seen;
        }
        assert!(
            start.elapsed() < limit,
            "no stimulation through the board: {} samples, the last {:?}",
            seen.len(),
            seen.last().map(|s| (
                s.seq,
                s.pw_us,
                format!("flags {:#x}", s.flags),
                s.trip_reason
            ))
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Kills the launcher's acquisition by PID.
fn kill_acquisition(launch: &Launch) {
    let pid = launch.child_pid("fes-acquisition").expect("acquisition");
    let pid = rustix::process::Pid::from_raw(pid as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::KILL).unwrap();
}

/// The board's event log after acquisition died: it stimulated, and its last change is its own
/// watchdog's pulse width 0 within `BOARD_WATCHDOG_US` + 1 ms of board time after the last
/// valid Drive. Returns that delay (us).
fn check_board_watchdog(events: &[BoardEvent]) -> u64 {
    assert!(
        events
            .iter()
            .any(|e| e.pw_us >= 60.0 && e.reason == "command"),
        "the board never stimulated: {events:?}"
    );
    // The last watchdog line is the one the kill caused. An earlier one is the board's watchdog
    // doing its job while the machine did not run acquisition for 30 ms of board time (seen
    // with QEMU on a loaded machine), after which the host re-armed it.
    let last = events
        .iter()
        .rposition(|e| e.reason == "watchdog")
        .unwrap_or_else(|| panic!("no watchdog stop in the board's log: {events:?}"));
    let stop = &events[last];
    assert_eq!(stop.pw_us, 0.0, "{stop:?}");
    let delay = stop.t_board_us
        - stop
            .last_drive_us
            .expect("last_drive_us on a watchdog line");
    assert!(
        (BOARD_WATCHDOG_US..=BOARD_WATCHDOG_US + 1000).contains(&delay),
        "the board's watchdog stopped stimulation {delay} us of board time after the last Drive"
    );
    // Nothing stimulated after it (the launcher stopped the board only after the others).
    let after: Vec<&BoardEvent> = events[last..].iter().filter(|e| e.pw_us > 0.0).collect();
    assert!(
        after.is_empty(),
        "stimulation after the watchdog: {after:?}"
    );
    delay
}

#[test]
fn a_session_on_the_emulated_board_records_the_board_its_link_and_its_log() {
    let _machine = exclusive();
    let ns = Namespace::new("board_sim");
    let config = write_config(&ns, "board.toml", CONFIG);
    let run = Launch::start_with(&ns, &config, &["--board", "sim", "--duration", "8"])
        .wait(Duration::from_secs(90));
    assert!(run.status.success(), "{}\n{}", run.stdout, run.stderr);
    let result = run.result();
    assert_eq!(result["result"], "ok");
    assert_eq!(result["link"]["board_kind"], "PcEmulator");
    assert_eq!(result["link"]["final"], true);
    assert!(
        result["board"]["event_log"]
            .as_str()
            .is_some_and(|p| p.ends_with(".board.jsonl"))
    );
    let summary = &run.stdout;
    for line in [
        "board            PcEmulator, firmware",
        "link             ",
        "board log        ",
    ] {
        assert!(
            summary.contains(line),
            "no '{line}' in the summary:\n{summary}"
        );
    }

    let log = read_recording(&run.recording());
    assert!(log.samples.len() > 500, "{} samples", log.samples.len());
    let last = log.links.last().expect("link reports in the recording");
    assert!(
        last.flags & link_flags::FINAL != 0,
        "no final link report: {last:?}"
    );
    assert!(last.flags & link_flags::EMULATED != 0);
    assert!(last.readings as usize >= log.samples.len() - 1, "{last:?}");
    assert_eq!(last.host_crc_errors + last.board_crc_errors, 0, "{last:?}");
    let board = &log.metadata["board"];
    assert_eq!(board["board_kind"], "PcEmulator");
    assert_eq!(board["final"], "true");
    assert_eq!(board["readings"], last.readings.to_string());

    // The board applied what the host drove: every pulse width its log shows for a command is
    // one the recording shows (to the wire's 0.1 us), and it ended at 0.
    let events = board_events(&output(&ns, ".board.jsonl", &run));
    assert!(
        events
            .iter()
            .any(|e| e.reason == "command" && e.pw_us >= 60.0),
        "{events:?}"
    );
    assert_board_applied_only_what_the_host_drove(&events, &log.samples);
}

#[test]
fn acquisition_killed_on_the_emulated_board_its_own_watchdog_stops_stimulation() {
    let _machine = exclusive();
    let ns = Namespace::new("board_kill");
    let config = write_config(&ns, "board.toml", CONFIG);
    let launch = Launch::start_with(&ns, &config, &["--board", "sim", "--duration", "60"]);
    until_stimulating(&ns, &launch, Duration::from_secs(30));
    kill_acquisition(&launch);
    let run = launch.wait(Duration::from_secs(60));
    assert!(
        !run.status.success(),
        "a session whose acquisition died is a failure"
    );
    let result = run.result();
    assert_eq!(result["result"], "failed");
    assert!(
        result["failure"]
            .as_str()
            .is_some_and(|f| f.contains("acquisition exited unexpectedly")),
        "{result:#}"
    );
    assert_eq!(
        result["board"]["clean"], true,
        "the board stopped last, on request"
    );
    let delay = check_board_watchdog(&board_events(&output(&ns, ".board.jsonl", &run)));
    eprintln!("emulated board: its watchdog stopped stimulation {delay} us after the last Drive");
}

#[test]
fn acquisition_killed_on_the_firmware_under_qemu_its_own_watchdog_stops_stimulation() {
    let (qemu, elf) = match qemu_and_firmware() {
        Ok(paths) => paths,
        Err(why) if std::env::var_os("FES_REQUIRE_QEMU").is_some_and(|v| v == "1") => {
            panic!("FES_REQUIRE_QEMU=1 but {why}")
        }
        Err(why) => {
            // Straight to stderr: the harness captures println!, and a skip must be seen.
            let _ = std::io::Write::write_fmt(
                &mut std::io::stderr(),
                format_args!("SKIPPED acquisition killed under QEMU: {why}\n"),
            );
            return;
        }
    };
    let _machine = exclusive();
    let ns = Namespace::new("board_qemu");
    let config = write_config(&ns, "board.toml", CONFIG);
    let (qemu, elf) = (qemu.to_str().unwrap(), elf.to_str().unwrap());
    let launch = Launch::start_with(
        &ns,
        &config,
        &[
            "--board",
            "qemu",
            "--qemu",
            qemu,
            "--firmware",
            elf,
            "--duration",
            "90",
        ],
    );
    // QEMU is not real time: the bound is a hang guard, the assertions count board time.
    until_stimulating(&ns, &launch, Duration::from_secs(60));
    kill_acquisition(&launch);
    let run = launch.wait(Duration::from_secs(60));
    assert!(!run.status.success());
    assert_eq!(run.result()["link"]["board_kind"], "QemuEmulation");
    assert!(
        run.stdout.contains("board            QemuEmulation"),
        "{}",
        run.stdout
    );
    let delay = check_board_watchdog(&board_events(&output(&ns, ".board.jsonl", &run)));
    eprintln!(
        "firmware under QEMU: its watchdog stopped stimulation {delay} us of board time after the last Drive"
    );
}

#[test]
fn a_corrupted_and_lossy_stream_never_moves_the_pulse_width() {
    let _machine = exclusive();
    let ns = Namespace::new("board_noise");
    let config = write_config(&ns, "board.toml", CONFIG);
    let run = Launch::start_with(
        &ns,
        &config,
        &[
            "--board",
            "sim",
            "--board-corrupt",
            "0.05",
            "--board-drop",
            "0.02",
            "--duration",
            "8",
        ],
    )
    .wait(Duration::from_secs(90));
    let log = read_recording(&output(&ns, ".mcap", &run));
    let link = log.links.last().expect("link reports");
    eprintln!(
        "5% corrupted, 2% dropped: {} readings, {} host CRC errors, {} never arrived; session {}",
        link.readings,
        link.host_crc_errors,
        link.lost_never_arrived,
        if run.status.success() { "ok" } else { "failed" }
    );
    // The faults were there and were caught, not passed on.
    assert!(
        link.host_crc_errors > 0 && link.lost_never_arrived > 0,
        "{link:?}"
    );
    // The host never read a corrupted Reading as a sensor value: every sample is plausible and
    // finite (the virtual subject's elbow stays inside the interlock's range).
    assert!(
        log.samples
            .iter()
            .all(|s| s.flags & sample_flags::SENSOR_FAULT == 0 && s.elbow_rad.is_finite()),
        "a corrupted frame reached the samples"
    );
    // And the board never applied a pulse width the host did not drive.
    let events = board_events(&output(&ns, ".board.jsonl", &run));
    assert_board_applied_only_what_the_host_drove(&events, &log.samples);
}

#[test]
fn a_board_that_goes_silent_ends_the_session_safely_and_says_so() {
    let _machine = exclusive();
    let ns = Namespace::new("board_silent");
    // One long ramp: over 60 us from 2.6 s to past 9 s of session time, so the board goes
    // silent (6 s after it started, 4-5 s into the session) while stimulating.
    let config = write_config(
        &ns,
        "board.toml",
        "
[protocol]
peaks_us = [250.0]
up_steps = 13
step_ms = 700.0
lead_in_s = 0.5

[safety]
max_continuous_stim_s = 30.0
",
    );
    let run = Launch::start_with(
        &ns,
        &config,
        &[
            "--board",
            "sim",
            "--board-silent-after",
            "6",
            "--duration",
            "30",
        ],
    )
    .wait(Duration::from_secs(90));
    assert!(!run.status.success(), "a silent board is a failed session");
    assert!(
        run.stderr.contains("the board went silent"),
        "no message about the silent board:\n{}",
        run.stderr
    );
    let log = read_recording(&output(&ns, ".mcap", &run));
    let last = log.samples.last().expect("samples");
    assert!(
        last.flags & sample_flags::FINAL != 0 && last.pw_us == 0.0,
        "{last:?}"
    );
    // The board, still running but unheard, got no more Drives: its own watchdog stopped it.
    let events = board_events(&output(&ns, ".board.jsonl", &run));
    check_board_watchdog(&events);
}
