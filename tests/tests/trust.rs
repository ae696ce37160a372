//! Only the session's own processes are trusted (docs/design.md, "Trust"): a process that the
//! session's supervisor did not start (`fes-rogue`, a stand-in for a leftover of a crashed
//! session, a test tool or a second launch) publishes on every topic, and none of it is acted
//! on, recorded or summarised as the session's; all of it is counted and reported.

use std::path::Path;
use std::time::{Duration, Instant};

use fes_runtime::ipc::{Ipc, Sub};
use fes_shared::messages::{
    Calibration, Command, Mode, Process, Sample, Status, TOPICS, sample_flags, status_flags,
};
use fes_tests::{Launch, Namespace, Proc, QUICK_PROTOCOL, Rogue, exclusive, write_config};

fn topic(t: &str) -> usize {
    TOPICS.iter().position(|x| *x == t).unwrap()
}

/// The test's view: every command, calibration and status of the session.
struct Watch {
    commands: Sub<Command>,
    calibrations: Sub<Calibration>,
    statuses: Sub<Status>,
    seen_commands: Vec<Command>,
    calibrated_at_ns: Option<u64>,
    statuses_seen: Vec<Status>,
    _ipc: Ipc,
}

impl Watch {
    fn new(ns: &Namespace) -> Self {
        let ipc = fes_tests::observer("trust_watch", ns);
        Self {
            commands: ipc.polled_subscriber().unwrap(),
            calibrations: ipc.polled_subscriber().unwrap(),
            statuses: ipc.polled_subscriber().unwrap(),
            seen_commands: Vec::new(),
            calibrated_at_ns: None,
            statuses_seen: Vec::new(),
            _ipc: ipc,
        }
    }

    fn drain(&mut self) {
        while let Some(c) = self.commands.try_recv().unwrap() {
            self.seen_commands.push(c);
        }
        while let Some(c) = self.calibrations.try_recv().unwrap() {
            self.calibrated_at_ns.get_or_insert(c.t_publish_ns);
        }
        while let Some(st) = self.statuses.try_recv().unwrap() {
            self.statuses_seen.push(st);
        }
    }

    fn start(&mut self, p: Process, ns: &Namespace, config: &Path) -> Proc {
        let proc = Proc::spawn(p, ns, config);
        let start = Instant::now();
        while !self
            .statuses_seen
            .iter()
            .any(|st| st.process == p as u32 && st.flags & status_flags::READY != 0)
        {
            self.drain();
            assert!(
                start.elapsed() < Duration::from_secs(15),
                "{} did not start: {:?}",
                p.name(),
                proc.lines()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        proc
    }

    fn latest(&self, p: Process) -> Option<&Status> {
        self.statuses_seen
            .iter()
            .rev()
            .find(|st| st.process == p as u32)
    }
}

const ASSIST: &str = "
[controller]
mode = \"assist\"

[assist]
period_s = 4.0
";

/// What acquisition applied in one assist session: every sample's pulse width and motor
/// torque, and the first tick the controller assisted at.
struct Applied {
    pw_us: Vec<f64>,
    first_assist: Option<u64>,
    forged: (u64, u64),
    dropped: (u64, u64),
}

/// An assist session of `ticks` ticks on the virtual subject, with a busy forger of calibrated
/// estimates and one of calibrations from the first tick on if `forged`.
fn assist_session(name: &str, ticks: usize, forged: bool) -> Applied {
    let ns = Namespace::new(name);
    let config = write_config(&ns, "assist.toml", &format!("{QUICK_PROTOCOL}{ASSIST}"));
    let mut w = Watch::new(&ns);
    let samples: Sub<Sample> = w._ipc.polled_subscriber().unwrap();
    let _procs: Vec<Proc> = [Process::Estimator, Process::Controller]
        .into_iter()
        .map(|p| w.start(p, &ns, &config))
        .collect();
    let rogues = forged.then(|| {
        (
            Rogue::start(&ns, &["--topic", "estimate", "--busy", "--seconds", "8"]),
            Rogue::start(&ns, &["--topic", "calibration", "--seconds", "8"]),
        )
    });
    let _acquisition = w.start(Process::Acquisition, &ns, &config);
    let mut seen: Vec<Sample> = Vec::new();
    let start = Instant::now();
    while seen.len() < ticks {
        while let Some(s) = samples.try_recv().unwrap() {
            seen.push(s);
        }
        w.drain();
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "{name}: too slow"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let forged = rogues.map_or((0, 0), |(e, c)| (e.wait(), c.wait()));
    w.drain();
    // Before the estimator's own calibration: the protocol only, never assist, no motor torque.
    let calibrated = w.calibrated_at_ns.unwrap_or(u64::MAX);
    let before: Vec<&Command> = w
        .seen_commands
        .iter()
        .filter(|c| c.t_publish_ns < calibrated)
        .collect();
    assert!(
        before
            .iter()
            .all(|c| c.mode != Mode::Assist as u32 && c.motor_nm == 0.0),
        "{name}: the controller assisted before the estimator's calibration: {:?}",
        before.iter().find(|c| c.mode == Mode::Assist as u32)
    );
    let ctl = w.latest(Process::Controller).expect("a controller status");
    Applied {
        pw_us: seen.iter().take(ticks).map(|s| s.pw_us).collect(),
        first_assist: w
            .seen_commands
            .iter()
            .find(|c| c.mode == Mode::Assist as u32)
            .map(|c| c.seq),
        forged,
        dropped: (
            ctl.foreign[topic("estimate")],
            ctl.foreign[topic("calibration")],
        ),
    }
}

fn describe(a: &Applied) -> String {
    let on: Vec<f64> = a.pw_us.iter().copied().filter(|p| *p > 0.0).collect();
    format!(
        "{} ticks stimulated, mean {:.1} us, max {:.1} us, assist from tick {:?}",
        on.len(),
        on.iter().sum::<f64>() / on.len().max(1) as f64,
        on.iter().copied().fold(0.0, f64::max),
        a.first_assist
    )
}

/// The defect this guards against: a forger on the estimate topic made the controller start
/// assist at tick 12, long before the real calibration, and drive FES and the motor from its
/// numbers. The same assist session twice on the seeded virtual subject, the second with busy
/// forgers of calibrated estimates and of calibrations from the first tick on: the controller
/// stays in the protocol until the estimator's own calibration, counts what it dropped, and
/// what acquisition applies is the same.
#[test]
fn forged_estimates_and_calibrations_never_steer_assist() {
    let _machine = exclusive();
    const TICKS: usize = 1200;
    let clean = assist_session("assist_clean", TICKS, false);
    let forged = assist_session("assist_forged", TICKS, true);
    println!("without a forger: {}", describe(&clean));
    println!(
        "with forgers ({} estimates, {} calibrations sent; {} and {} dropped by the controller): {}",
        forged.forged.0,
        forged.forged.1,
        forged.dropped.0,
        forged.dropped.1,
        describe(&forged)
    );
    assert!(
        forged.forged.0 > 300 && forged.forged.1 > 300,
        "the rogues sent too little"
    );
    assert!(forged.dropped.0 > 0 && forged.dropped.1 > 0);
    // The same prescription: assist starts when the real calibration allows, and the pulse
    // widths applied have the same largest value (the virtual subject is seeded; a tick the
    // machine delays can shift a ramp by a tick, not its peak).
    assert!(
        clean.first_assist.is_some(),
        "no assist within {TICKS} ticks"
    );
    let shift = clean
        .first_assist
        .unwrap()
        .abs_diff(forged.first_assist.unwrap_or(0));
    assert!(shift <= 5, "assist started {shift} ticks apart");
    let max = |a: &Applied| a.pw_us.iter().copied().fold(0.0, f64::max);
    assert!(
        (max(&clean) - max(&forged)).abs() <= 5.0,
        "largest pulse width {} us without a forger, {} us with",
        max(&clean),
        max(&forged)
    );
}

/// Forged samples (a FINAL one among them), a forged status and forged calibrations during a
/// session under the launcher, with a busy rogue answering every sample with a command: the
/// recording holds none of them, the summary is the session's own, every count is honest, the
/// session's stimulation goes on, acquisition's CPU stays bounded, and the result says
/// "warnings", naming the foreign messages, instead of a plain "ok".
#[test]
fn forged_messages_are_neither_recorded_nor_summarised_and_the_result_says_so() {
    let _machine = exclusive();
    let ns = Namespace::new("forged_rec");
    let config = write_config(&ns, "forged.toml", QUICK_PROTOCOL);
    let launch = Launch::start(&ns, &config, 9.0);
    let start = Instant::now();
    while launch.child_pid("fes-acquisition").is_none() {
        assert!(start.elapsed() < Duration::from_secs(60), "no acquisition");
        std::thread::sleep(Duration::from_millis(10));
    }
    let launcher = launch.pid().to_string();
    let rogues: Vec<Rogue> = ["sample", "status", "calibration", "command"]
        .iter()
        .map(|t| {
            let mut args = vec!["--topic", t, "--seconds", "5", "--session-of", &launcher];
            if *t == "command" {
                args.push("--busy");
            }
            Rogue::start(&ns, &args)
        })
        .collect();
    let sent: Vec<u64> = rogues.into_iter().map(Rogue::wait).collect();
    assert!(
        sent.iter().all(|n| *n > 100),
        "the rogues sent too little: {sent:?}"
    );
    let run = launch.wait(Duration::from_secs(120));
    assert!(run.status.success(), "{}\n{}", run.stdout, run.stderr);
    let result = run.result();
    assert_eq!(result["result"], "warnings", "{result:#}");
    let warnings = result["warnings"].to_string();
    assert!(warnings.contains("foreign messages dropped"), "{warnings}");
    assert!(
        run.stdout
            .contains("WARNING          foreign messages dropped")
            && run.stdout.contains("result           ok, with"),
        "{}",
        run.stdout
    );
    assert!(
        !run.stdout.contains("777777"),
        "a forged status: {}",
        run.stdout
    );

    let rec = fes_tests::read_recording(&run.recording());
    assert!(
        rec.samples.iter().all(|s| s.seq < 1_000_000),
        "a forged sample was recorded"
    );
    let finals: Vec<&Sample> = rec
        .samples
        .iter()
        .filter(|s| s.flags & sample_flags::FINAL != 0)
        .collect();
    assert_eq!(finals.len(), 1, "FINAL samples in the recording");
    assert_eq!(
        finals[0].seq,
        rec.samples.iter().map(|s| s.seq).max().unwrap(),
        "the FINAL sample is not the last"
    );
    assert!(rec.statuses.iter().all(|s| s.ticks != 777_777));
    assert!(rec.calibrations.iter().all(|c| c.n_points != 500));
    assert!(
        rec.commands.iter().all(|c| c.pw_us != 300.0),
        "a rogue command was recorded"
    );

    let final_status = |name: &str| {
        result["processes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .map(|p| p["final_status"].clone())
            .unwrap()
    };
    let (acq, est, recorder) = (
        final_status("acquisition"),
        final_status("estimator"),
        final_status("recorder"),
    );
    assert!(
        recorder["foreign"]["sample"].as_u64() > Some(0),
        "{recorder}"
    );
    assert!(acq["foreign"]["command"].as_u64() > Some(0), "{acq}");
    // Honest counters: forged seqs inflate nothing.
    assert!(est["dropped"].as_u64() < Some(100), "{est}");
    assert!(recorder["dropped"].as_u64() < Some(100), "{recorder}");
    // A foreign command stream is drained at a bounded cost (the pinned service is never
    // reopened for it).
    let cpu = acq["cpu_s"].as_f64().unwrap() / acq["uptime_s"].as_f64().unwrap();
    println!(
        "rogues sent {sent:?} (sample, status, calibration, command); acquisition dropped {acq_cmd} commands at {cpu_pct:.2}% CPU; recorder dropped {rec_s} samples; estimator missed {missed}",
        acq_cmd = acq["foreign"]["command"],
        cpu_pct = cpu * 100.0,
        rec_s = recorder["foreign"]["sample"],
        missed = est["dropped"]
    );
    assert!(cpu < 0.03, "acquisition used {:.1}% CPU", cpu * 100.0);
    // The session's own stimulation went on while the rogues sent.
    assert!(rec.samples.iter().any(|s| s.pw_us >= 200.0));
}

/// No real-time thread waits for its log. Acquisition's stderr is a pipe that is full before it
/// starts and that nobody reads (a launcher's stderr left in a pipe): before, it froze in its
/// first log line, published nothing and did not act on a stop; now it ticks on, stops on
/// SIGTERM, and its status counts the lines the full pipe cost.
#[test]
fn a_full_log_pipe_never_stops_the_tick_or_the_stop() {
    use std::io::Write;
    let _machine = exclusive();
    let ns = Namespace::new("full_log");
    let config = write_config(&ns, "log.toml", QUICK_PROTOCOL);
    let mut w = Watch::new(&ns);
    let _procs: Vec<Proc> = [Process::Estimator, Process::Controller]
        .into_iter()
        .map(|p| w.start(p, &ns, &config))
        .collect();
    let samples: Sub<Sample> = w._ipc.polled_subscriber().unwrap();

    let (reader, writer) = std::io::pipe().expect("a pipe");
    let mut filler = writer.try_clone().unwrap();
    // Blocks for good once the pipe is full (64 KiB); fails when the test drops the reader.
    std::thread::spawn(move || while filler.write_all(&[b'x'; 4096]).is_ok() {});
    std::thread::sleep(Duration::from_millis(200));
    let mut acquisition = std::process::Command::new(fes_tests::bin_dir().join("fes-acquisition"))
        .args([
            "--config",
            config.to_str().unwrap(),
            "--namespace",
            &ns.name,
        ])
        .args(["--log-level", "debug"])
        .env(
            fes_runtime::shutdown::SUPERVISOR_ENV,
            std::process::id().to_string(),
        )
        .stdout(std::process::Stdio::null())
        .stderr(writer)
        .spawn()
        .expect("start fes-acquisition");

    // It ticks: samples keep coming while every line it logs has nowhere to go.
    let start = Instant::now();
    let mut seen = 0usize;
    while start.elapsed() < Duration::from_secs(4) {
        while samples.try_recv().unwrap().is_some() {
            seen += 1;
        }
        // What a departed publisher left unread is gone with it: keep up.
        w.drain();
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(seen >= 200, "{seen} samples in 4 s with a full log pipe");

    let pid = rustix::process::Pid::from_raw(acquisition.id() as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).unwrap();
    let stopping = Instant::now();
    let exit = loop {
        w.drain();
        if let Some(st) = acquisition.try_wait().unwrap() {
            break st;
        }
        if stopping.elapsed() > Duration::from_secs(10) {
            let _ = acquisition.kill();
            panic!("acquisition did not act on SIGTERM with its log pipe full");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let stopped_in = stopping.elapsed();
    assert!(exit.success(), "acquisition exited with {exit}");
    w.drain();
    let fin = w
        .statuses_seen
        .iter()
        .rev()
        .find(|st| st.process == Process::Acquisition as u32 && st.flags & status_flags::FINAL != 0)
        .unwrap_or_else(|| {
            panic!(
                "no final status of acquisition; its statuses: {:?}",
                w.statuses_seen
                    .iter()
                    .filter(|st| st.process == Process::Acquisition as u32)
                    .map(|st| (st.ticks, st.flags))
                    .collect::<Vec<_>>()
            )
        });
    println!(
        "full log pipe: {seen} samples in 4 s, {} ticks, {} deadline misses, {} log lines dropped; stopped {:.0} ms after SIGTERM",
        fin.ticks,
        fin.deadline_misses,
        fin.log_dropped,
        stopped_in.as_secs_f64() * 1e3
    );
    drop(reader);
}

/// A management segment that is not iceoryx2's (left by another user, or written over) made
/// start-up fail with "UnableToGenerateUniqueNodeId" and nothing else: the error now names the
/// file and what to do.
#[test]
fn a_spoiled_management_segment_is_named_in_the_start_up_error() {
    let ns = Namespace::new("spoiled_mgmt");
    // The namespace's segment as iceoryx2 leaves it, then written over.
    drop(Ipc::open("first", &ns.name).unwrap());
    let prefix = fes_runtime::ipc::file_prefix(&ns.name);
    let file = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&prefix) && n.ends_with("global_mgmt"))
        })
        .expect("iceoryx2 leaves the namespace's management segment");
    std::fs::write(&file, b"x").unwrap();
    let e = Ipc::open("spoiled", &ns.name).expect_err("a node on a spoiled segment");
    let _ = std::fs::remove_file(&file);
    let source = std::error::Error::source(&e)
        .map(|s| s.to_string())
        .unwrap_or_default();
    assert!(
        source.contains(&file.display().to_string()) && source.contains("remove it"),
        "{e}: {source}"
    );
}

/// Honest endings: a session whose recorder or acquisition was killed (kill -9) leaves a
/// recording without the final sample, and the summary and the result say so in words, not
/// only as an exit status.
#[test]
fn a_kill_9_that_leaves_no_final_sample_is_named_in_the_summary() {
    let _machine = exclusive();
    for (binary, said) in [
        ("fes-recorder", "the recorder did not stop cleanly"),
        ("fes-acquisition", "acquisition did not stop cleanly"),
    ] {
        let ns = Namespace::new("kill9_named");
        let config = write_config(&ns, "kill.toml", QUICK_PROTOCOL);
        let launch = Launch::start(&ns, &config, 60.0);
        let start = Instant::now();
        let pid = loop {
            if let Some(pid) = launch.child_pid(binary) {
                break pid;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "no {binary}");
            std::thread::sleep(Duration::from_millis(10));
        };
        std::thread::sleep(Duration::from_secs(1));
        let pid = rustix::process::Pid::from_raw(pid as i32).unwrap();
        rustix::process::kill_process(pid, rustix::process::Signal::KILL).unwrap();
        let run = launch.wait(Duration::from_secs(60));
        let result = run.result();
        assert_eq!(result["result"], "failed", "{binary}: {result:#}");
        assert!(
            result["warnings"].to_string().contains(said),
            "{binary}: {result:#}"
        );
        assert!(
            run.stdout.contains(&format!("WARNING          {said}")),
            "{binary}: {}",
            run.stdout
        );
    }
}

/// A forger flooding the command topic as fast as it can publish: acquisition keeps its tick
/// (each receive drops a bounded number of foreign messages, then the loop is back at its
/// deadline), applies none of the flood, and stops on SIGTERM; at worst the flood delays the
/// controller's commands and the watchdog stops stimulation (docs/design.md, "Trust").
#[test]
fn a_command_flood_never_holds_up_the_tick() {
    let _machine = exclusive();
    let ns = Namespace::new("flood");
    let config = write_config(&ns, "flood.toml", QUICK_PROTOCOL);
    let mut w = Watch::new(&ns);
    let samples: Sub<Sample> = w._ipc.polled_subscriber().unwrap();
    let mut procs: Vec<Proc> = [
        Process::Estimator,
        Process::Controller,
        Process::Acquisition,
    ]
    .into_iter()
    .map(|p| w.start(p, &ns, &config))
    .collect();
    let flood = Rogue::start(
        &ns,
        &[
            "--topic",
            "command",
            "--flood",
            "--pw",
            "300",
            "--seconds",
            "4",
        ],
    );
    let mut seen: Vec<Sample> = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(4) {
        while let Some(s) = samples.try_recv().unwrap() {
            seen.push(s);
        }
        w.drain();
        std::thread::sleep(Duration::from_millis(5));
    }
    let sent = flood.wait();
    w.drain();
    let acq = w
        .latest(Process::Acquisition)
        .copied()
        .expect("acquisition's status");
    println!(
        "flood: {sent} commands in 4 s; acquisition published {} samples meanwhile, dropped {} foreign commands, {} deadline misses, {} trips",
        seen.len(),
        acq.foreign[topic("command")],
        acq.deadline_misses,
        acq.interlock_trips
    );
    assert!(
        seen.len() >= 200,
        "{} samples in 4 s under a flood",
        seen.len()
    );
    assert!(
        seen.iter().all(|s| s.pw_us <= 250.0),
        "the flood's 300 us was applied"
    );
    assert!(acq.foreign[topic("command")] > 0);
    // It still stops at once on request.
    let acquisition = procs.pop().unwrap();
    let _t = acquisition.signal(rustix::process::Signal::TERM);
    loop {
        w.drain();
        if let Some(st) = w.statuses_seen.iter().find(|st| {
            st.process == Process::Acquisition as u32 && st.flags & status_flags::FINAL != 0
        }) {
            println!(
                "final status: ticks {}, stim_off_ns {}, t_publish_ns {}, signal at {_t}",
                st.ticks, st.stim_off_ns, st.t_publish_ns
            );
            break;
        }
        assert!(
            Instant::now() < start + Duration::from_secs(30),
            "acquisition did not stop after the flood"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}
