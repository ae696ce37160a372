//! Replay determinism: a session is recorded, its samples are replayed in lock step through the
//! live pipeline, and the replay's estimates and calibration are the recorded ones, bit for bit.
//! A replay with another seed must differ, so the comparison is shown able to fail. The replay's
//! recorder is held up mid-replay, and the replay still records every sample.

use std::process::Command;
use std::time::{Duration, Instant};

use fes_recording::reading::SessionLog;
use fes_runtime::ipc::Sub;
use fes_shared::messages::{Process, Sample, Status, estimate_flags};
use fes_tests::{Launch, Namespace, bin_dir, exclusive, write_config};

/// Ten times real time: the protocol's calibration cycle and a stretch of filtering in ~14 s.
const CONFIG: &str = "[device]\ntime_scale = 10.0\n";

fn compare(a: &std::path::Path, b: &std::path::Path) -> (bool, String) {
    let out = Command::new(bin_dir().join("fes-recorder"))
        .arg("compare")
        .args([a, b])
        .output()
        .expect("run fes-recorder compare");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
    )
}

/// Stops the session's recorder (SIGSTOP) for `hold` once 2000 replayed samples went out, then
/// lets it go on. Checks that the replay was held, not finished: at the end of the hold, at most
/// 1024 samples (acquisition's lead over the recorder) are newer than the last one the recorder
/// said it had recorded before it stopped, and acquisition still runs.
fn hold_up_the_recorder(ns: &Namespace, launch: &Launch, hold: Duration) {
    let start = Instant::now();
    // Subscribe only once the launcher's processes exist: it refuses a namespace in use.
    while launch.child_pid("fes-acquisition").is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the launcher started no acquisition"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let ipc = fes_tests::observer_of("replay_probe", &ns, launch.pid());
    let samples: Sub<Sample> = ipc.polled_subscriber().unwrap();
    let statuses: Sub<Status> = ipc.polled_subscriber().unwrap();
    let mut published: Vec<u64> = Vec::new();
    let mut recorded_ns = 0;
    let listen = |published: &mut Vec<u64>, recorded_ns: &mut u64| {
        while let Some(s) = samples.try_recv().unwrap() {
            published.push(s.t_sample_ns);
        }
        while let Some(st) = statuses.try_recv().unwrap() {
            if st.process == Process::Recorder as u32 {
                *recorded_ns = (*recorded_ns).max(st.t_sample_ns);
            }
        }
    };
    while published.len() < 2000 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "only {} replayed samples seen",
            published.len()
        );
        listen(&mut published, &mut recorded_ns);
        std::thread::sleep(Duration::from_millis(1));
    }
    let recorder = launch.child_pid("fes-recorder").expect("the recorder runs");
    let stopped = Stopped::new(recorder);
    let held = Instant::now();
    while held.elapsed() < hold {
        listen(&mut published, &mut recorded_ns);
        std::thread::sleep(Duration::from_millis(1));
    }
    listen(&mut published, &mut recorded_ns);
    let ahead = published.iter().filter(|&&t| t > recorded_ns).count();
    assert!(
        launch.child_pid("fes-acquisition").is_some(),
        "the replay ended while its recorder was stopped ({} samples seen, {ahead} beyond the recorder)",
        published.len()
    );
    assert!(
        ahead <= 1024,
        "{ahead} samples published beyond what the stopped recorder had recorded: the replay did not wait for it"
    );
    drop(stopped);
}

/// A process stopped by SIGSTOP until dropped (also when the test fails), then SIGCONT.
struct Stopped(rustix::process::Pid);

impl Stopped {
    fn new(pid: u32) -> Self {
        let pid = rustix::process::Pid::from_raw(pid as i32).expect("a PID");
        rustix::process::kill_process(pid, rustix::process::Signal::STOP).expect("SIGSTOP");
        Self(pid)
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        let _ = rustix::process::kill_process(self.0, rustix::process::Signal::CONT);
    }
}

#[test]
fn a_lockstep_replay_reproduces_the_recorded_estimates_bit_for_bit() {
    let _machine = exclusive();
    let ns = Namespace::new("replay");
    let config = write_config(&ns, "fast.toml", CONFIG);
    // 14 s: if the machine's stalls disturb the first calibration cycle so much that its fit is
    // refused, the second one (done 12.2 s in) still leaves filtered estimates to compare.
    let live = Launch::start(&ns, &config, 14.0).wait(Duration::from_secs(90));
    assert!(
        live.status.success(),
        "live session failed:\n{}",
        live.stderr
    );
    let original = live.recording();
    let rec = SessionLog::read(&original).unwrap();
    let cal = rec
        .calibrations
        .last()
        .unwrap_or_else(|| panic!("the session did not calibrate:\n{}", live.stderr));
    let filtered = rec.estimates.iter().filter(|e| e.seq >= cal.seq).count();
    assert!(
        filtered > 500,
        "only {filtered} filtered estimates:\n{}",
        live.stderr
    );
    // The fit takes effect at a fixed sample, not whenever its thread finished.
    assert!(
        rec.estimates
            .iter()
            .filter(|e| e.seq < cal.seq)
            .all(|e| e.flags & estimate_flags::UNCALIBRATED != 0)
    );

    // The end of the file holds the whole hop histograms, the calibration and what the recorder
    // got; the start the revision the software was built from.
    for name in [
        "latency/end_to_end.hgrm",
        "latency/sample_to_estimate.hgrm",
        "latency/estimate_to_command.hgrm",
        "calibration.json",
    ] {
        assert!(rec.attachment(name).is_some(), "no attachment {name}");
    }
    let hgrm = String::from_utf8_lossy(&rec.attachment("latency/end_to_end.hgrm").unwrap().data)
        .into_owned();
    assert!(
        hgrm.contains("Value     Percentile TotalCount 1/(1-Percentile)"),
        "{hgrm}"
    );
    let cal_json: serde_json::Value =
        serde_json::from_slice(&rec.attachment("calibration.json").unwrap().data).unwrap();
    assert_eq!(cal_json["a_nm"].as_f64(), Some(cal.x[0]));
    assert_eq!(
        rec.metadata["recorder"]["sample_written"],
        rec.samples.len().to_string()
    );
    let revision = &rec.metadata["session"]["git_revision"];
    assert!(
        revision.len() >= 40 || revision == "unknown",
        "git revision '{revision}'"
    );

    // The report draws every figure and summarises the session.
    let report_dir = ns.dir.join("report");
    fes_tests::report(&original, &report_dir);
    for fig in [
        "calibration",
        "torque",
        "parameters",
        "stimulation",
        "latency",
    ] {
        let png = std::fs::read(report_dir.join(format!("{fig}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{fig}.png");
        let svg = std::fs::read_to_string(report_dir.join(format!("{fig}.svg"))).unwrap();
        assert!(svg.contains("session time (s)") || fig == "calibration" || fig == "latency");
    }
    let summary = std::fs::read_to_string(report_dir.join("summary.md")).unwrap();
    for line in [
        "| samples | ",
        "| deadline misses | ",
        "particle filter vs measured",
        "Spearman R",
        "| end to end | ",
    ] {
        assert!(summary.contains(line), "summary lacks '{line}':\n{summary}");
    }

    // The replay's recorder is held up for 4 s mid-replay (as by a slow disk's sync): in lock
    // step the pipeline runs thousands of samples a second, far more than the recorder's queue
    // holds in that time, so the replay must wait for the recorder, and nothing is lost.
    let source = format!("replay:{}", original.display());
    let replay = Launch::start_with(
        &ns,
        &config,
        &["--source", &source, "--replay-pace", "lockstep"],
    );
    hold_up_the_recorder(&ns, &replay, Duration::from_secs(4));
    let replay = replay.wait(Duration::from_secs(120));
    assert!(replay.status.success(), "replay failed:\n{}", replay.stderr);
    assert!(
        replay.stderr.contains("replay finished"),
        "{}",
        replay.stderr
    );
    let replayed = SessionLog::read(&replay.recording()).unwrap();
    // On a failure, what the recorder counted as missing upstream tells a queue that overflowed
    // (the recorder starved while the lock-step pipeline ran flat out) from a replay cut short.
    assert_eq!(
        replayed.samples.len(),
        rec.samples.len(),
        "every sample replayed; the recorder's metadata: {:?}\nreplay's log:\n{}",
        replayed.metadata.get("recorder"),
        replay.stderr
    );
    assert_eq!(
        replayed.metadata["session"]["device_source"], source,
        "the replay's recording says what it played"
    );
    let (same, report) = compare(&original, &replay.recording());
    assert!(same, "replay differs from the recording:\n{report}");
    assert!(report.contains("identical"), "{report}");

    // Another seed gives another particle filter: the comparison must see it.
    let other = write_config(
        &ns,
        "seed2.toml",
        &format!("{CONFIG}\n[session]\nseed = 2\n"),
    );
    let replay2 = Launch::start_with(
        &ns,
        &other,
        &["--source", &source, "--replay-pace", "lockstep"],
    )
    .wait(Duration::from_secs(120));
    assert!(
        replay2.status.success(),
        "replay failed:\n{}",
        replay2.stderr
    );
    assert!(
        replay2.stderr.contains("session.seed differs"),
        "the replay warns that the seed is not the recording's:\n{}",
        replay2.stderr
    );
    let (same, report) = compare(&original, &replay2.recording());
    assert!(!same, "a replay with another seed matched:\n{report}");
    assert!(report.contains("first difference at seq"), "{report}");
    drop(ns);
}
