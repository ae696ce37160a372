//! Every fault ends stimulation, proven on the real binaries: each process is started on its own,
//! killed with SIGKILL during a stimulation and started again; rogue commands and a failing
//! sensor are injected. Times to stimulation off are measured from monotonic stamps and printed
//! (`--nocapture`); a time over the bound is excused only where an independent probe saw the
//! machine itself stall.

use std::path::Path;
use std::time::{Duration, Instant};

use fes_runtime::ipc::{Ipc, Sub};
use fes_shared::messages::{
    Command, Mode, Process, Sample, Status, command_flags, sample_flags, status_flags,
};
use fes_tests::{
    Launch, Namespace, Proc, QUICK_PROTOCOL, Rogue, StallProbe, exclusive, write_config,
};

const CONFIG: &str = QUICK_PROTOCOL;

const WATCHDOG_NS: u64 = 30_000_000;
/// The acquisition loop's own wake-up and device write after the watchdog expires.
const SLACK_NS: u64 = 2_000_000;

/// The test's view of the pipeline: every sample, command and status.
struct Observer {
    samples: Sub<Sample>,
    commands: Sub<Command>,
    statuses: Sub<Status>,
    seen: Vec<Sample>,
    seen_commands: Vec<Command>,
    statuses_seen: Vec<Status>,
    _ipc: Ipc,
}

impl Observer {
    fn new(ns: &Namespace) -> Self {
        Self::with(fes_tests::observer("fault_observer", ns))
    }

    /// Watching the session of the launcher `pid` (its children).
    fn of_launcher(ns: &Namespace, pid: u32) -> Self {
        Self::with(fes_tests::observer_of("fault_observer", ns, pid))
    }

    fn with(ipc: Ipc) -> Self {
        Self {
            samples: ipc.polled_subscriber().unwrap(),
            commands: ipc.polled_subscriber().unwrap(),
            statuses: ipc.polled_subscriber().unwrap(),
            seen: Vec::new(),
            seen_commands: Vec::new(),
            statuses_seen: Vec::new(),
            _ipc: ipc,
        }
    }

    fn drain(&mut self) {
        while let Some(s) = self.samples.try_recv().unwrap() {
            self.seen.push(s);
        }
        while let Some(c) = self.commands.try_recv().unwrap() {
            self.seen_commands.push(c);
        }
        while let Some(st) = self.statuses.try_recv().unwrap() {
            self.statuses_seen.push(st);
        }
    }

    /// Waits (draining) until `done` holds; panics after `limit` with `what`.
    fn until(&mut self, limit: Duration, what: &str, mut done: impl FnMut(&Self) -> bool) {
        let start = Instant::now();
        loop {
            self.drain();
            if done(self) {
                return;
            }
            assert!(start.elapsed() < limit, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Starts `p` and waits for its READY status.
    fn start(&mut self, p: Process, ns: &Namespace, config: &Path) -> Proc {
        let proc = Proc::spawn(p, ns, config);
        let start = Instant::now();
        let from = self.statuses_seen.len();
        loop {
            self.drain();
            if self.statuses_seen[from..]
                .iter()
                .any(|st| st.process == p as u32 && st.flags & status_flags::READY != 0)
            {
                break;
            }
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

    /// The first moment after `t` (monotonic ns, the same clock as ours) at which acquisition
    /// turned stimulation off, if it said so yet: its status carries the moment of its last stop
    /// and goes out at once at every stop.
    fn stimulation_off_after(&mut self, t: u64) -> Option<u64> {
        self.drain();
        self.statuses_seen
            .iter()
            .filter(|st| st.process == Process::Acquisition as u32)
            .map(|st| st.stim_off_ns)
            .find(|&off| off > t)
    }

    /// Waits (at most 5 s) for [`Self::stimulation_off_after`] `t`.
    fn until_stimulation_off_after(&mut self, t: u64) -> u64 {
        let start = Instant::now();
        loop {
            if let Some(off) = self.stimulation_off_after(t) {
                return off;
            }
            assert!(
                start.elapsed() < Duration::from_secs(5),
                "stimulation never stopped"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Waits until acquisition applies at least `pw_us` (a stimulation is under way).
    fn until_stimulating(&mut self, pw_us: f64) {
        let from = self.seen.len();
        self.until(Duration::from_secs(20), "stimulation", |o| {
            o.seen[from..].iter().any(|s| s.pw_us >= pw_us)
        });
    }

    /// Waits until the latest tick is early on a ramp up (40-150 us of the 250 us peak): the
    /// stimulation then goes on for at least a second whatever the protocol does next.
    fn until_ramping_up(&mut self) {
        self.until(Duration::from_secs(20), "a ramp up", |o| {
            o.seen
                .last()
                .is_some_and(|s| (40.0..=150.0).contains(&s.pw_us))
        });
    }
}

fn start_pipeline(ns: &Namespace, config: &Path) -> (Observer, Vec<Proc>) {
    let mut obs = Observer::new(ns);
    let procs = [
        Process::Estimator,
        Process::Controller,
        Process::Acquisition,
    ]
    .into_iter()
    .map(|p| obs.start(p, ns, config))
    .collect();
    (obs, procs)
}

fn stalled(stalls: &[(u64, u64)], from: u64, to: u64) -> bool {
    stalls.iter().any(|&(a, b)| a < to && b > from)
}

/// Prints the times from fault to stimulation off, and checks each against `bound_ns` unless the
/// probe saw the machine stall in between. `checks` holds (repetition, fault time, off time).
fn check_times(name: &str, checks: &[(usize, u64, u64)], stalls: &[(u64, u64)], bound_ns: u64) {
    let times: Vec<f64> = checks
        .iter()
        .map(|(_, a, b)| (b - a) as f64 / 1e6)
        .collect();
    summary(name, &times);
    for &(rep, t_fault, t_off) in checks {
        assert!(
            t_off - t_fault <= bound_ns || stalled(stalls, t_fault, t_off),
            "{name}, rep {rep}: stimulation off {:.1} ms after the fault with no machine stall to explain it \
             (stalls seen within 100 ms: {:?})",
            (t_off - t_fault) as f64 / 1e6,
            stalls
                .iter()
                .filter(|&&(a, b)| stalled(
                    &[(a, b)],
                    t_fault.saturating_sub(100_000_000),
                    t_off + 100_000_000
                ))
                .map(|&(a, b)| ((a as f64 - t_fault as f64) / 1e6, (b - a) as f64 / 1e6))
                .collect::<Vec<_>>()
        );
    }
}

fn summary(name: &str, times_ms: &[f64]) {
    let mut t = times_ms.to_vec();
    t.sort_by(f64::total_cmp);
    eprintln!(
        "{name}: {} repetitions, time to stimulation off min {:.1} ms, median {:.1} ms, max {:.1} ms",
        t.len(),
        t[0],
        t[t.len() / 2],
        t[t.len() - 1]
    );
}

#[test]
fn killing_the_controller_stops_stimulation_at_the_watchdog_and_a_restart_rejoins() {
    let _machine = exclusive();
    let ns = Namespace::new("kill_ctl");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let probe = StallProbe::start(Duration::from_millis(1));
    let (mut obs, mut procs) = start_pipeline(&ns, &config);
    let mut checks = Vec::new();
    for rep in 0..20 {
        obs.until_ramping_up();
        let controller = procs.iter_mut().find(|p| p.process == Process::Controller);
        let t_kill = controller.unwrap().kill9();
        // Acquisition says when it turned stimulation off (its monotonic clock, as ours):
        // whichever came first, the stop while waiting (watchdog expiry inside a tick) or the
        // interlock's verdict at a tick's end.
        let start = Instant::now();
        let t_off = loop {
            if let Some(t) = obs.stimulation_off_after(t_kill) {
                break Some(t);
            }
            // A machine stall can trip the watchdog just before the kill: then no stop follows
            // it, and every sample sensed after the kill already has no stimulation.
            let after: Vec<&Sample> = obs.seen.iter().filter(|s| s.t_sample_ns > t_kill).collect();
            if after.len() >= 50 && after.iter().all(|s| s.pw_us == 0.0) {
                eprintln!(
                    "rep {rep}: stimulation was already off at the kill (tripped just before)"
                );
                break None;
            }
            assert!(
                start.elapsed() < Duration::from_secs(5),
                "rep {rep}: stimulation never stopped"
            );
            std::thread::sleep(Duration::from_millis(2));
        };
        // And it stayed off: every sample sensed after that has no stimulation, and the
        // watchdog has tripped (a stop asked for by the dead controller's last command comes
        // before the trip).
        let t_ref = t_off.unwrap_or(t_kill);
        obs.until(Duration::from_secs(2), "samples after the stop", |o| {
            o.seen.iter().filter(|s| s.t_sample_ns > t_ref).count() >= 20
        });
        assert!(
            obs.seen
                .iter()
                .filter(|s| s.t_sample_ns > t_ref)
                .all(|s| s.pw_us == 0.0),
            "rep {rep}: stimulation after the stop"
        );
        // The watchdog tripped after the kill and stayed tripped (latched) until the restart.
        let after_kill: Vec<&Sample> = obs.seen.iter().filter(|s| s.t_sample_ns > t_kill).collect();
        let tripped = after_kill
            .iter()
            .position(|s| s.flags & sample_flags::WATCHDOG != 0)
            .unwrap_or_else(|| panic!("rep {rep}: the watchdog did not trip after the kill"));
        assert!(
            after_kill[tripped..]
                .iter()
                .all(|s| s.pw_us == 0.0 && s.flags & sample_flags::WATCHDOG != 0),
            "rep {rep}: the watchdog's trip did not hold"
        );
        // The dead controller's last command may itself have turned stimulation off (pulse
        // width 0 asked for, e.g. a step of the protocol or an estimate missing): then the
        // first sample after the kill, which reports the drive of the period the kill fell in,
        // already has none, and the watchdog's trip later stops nothing. There is no stop to
        // time then; that it stayed off is checked above.
        let last_asked_none = obs
            .seen_commands
            .iter()
            .rfind(|c| c.t_publish_ns < t_kill)
            .is_some_and(|c| c.pw_us == 0.0);
        let off_at_kill = last_asked_none
            && obs
                .seen
                .iter()
                .find(|s| s.t_sample_ns > t_kill)
                .is_some_and(|s| s.pw_us == 0.0);
        if off_at_kill {
            eprintln!("rep {rep}: stimulation was off at the kill (the last command asked for 0)");
        }
        if let Some(t_off) = t_off.filter(|_| !off_at_kill) {
            // What a slow stop looked like, for the person reading a failure.
            let slow = t_off - t_kill > WATCHDOG_NS + SLACK_NS;
            let last_cmd = obs.seen_commands.iter().rfind(|c| c.t_publish_ns < t_kill);
            let ticks: Vec<String> = obs
                .seen
                .iter()
                .filter(|s| {
                    s.t_sample_ns + 40_000_000 > t_kill && s.t_sample_ns < t_off + 20_000_000
                })
                .map(|s| {
                    format!(
                        "{:+.1}:{}",
                        (s.t_sample_ns as f64 - t_kill as f64) / 1e6,
                        s.pw_us
                    )
                })
                .collect();
            slow.then(|| eprintln!(
                "rep {rep}: off {:.1} ms after the kill; last command published {:.1} ms before it; samples {}",
                (t_off - t_kill) as f64 / 1e6,
                last_cmd.map_or(f64::NAN, |c| (t_kill - c.t_publish_ns) as f64 / 1e6),
                ticks.join(" ")
            ));
            checks.push((rep, t_kill, t_off));
        }
        procs.retain(|p| p.process != Process::Controller);
        procs.push(obs.start(Process::Controller, &ns, &config));
    }
    obs.until_stimulating(40.0); // the last restart rejoined too
    drop(procs);
    let stalls = probe.finish();
    check_times(
        "controller killed",
        &checks,
        &stalls,
        WATCHDOG_NS + SLACK_NS,
    );
}

/// Rule 3 when the wake-up never comes. A controller killed or preempted between its send and
/// its notify (what made the test above fail once in CI: stimulation off 39.8 ms after the kill,
/// the last command sent 0.0 ms before it) leaves a command that acquisition finds only when its
/// wait for the answer times out at the tick's deadline. The watchdog must still count from the
/// command's send, not from that late discovery. The test is the session's controller: it
/// answers every sample at 100 us until stimulation is steady, then sends one last command
/// without its wake-up and falls silent, ten times over.
#[test]
fn a_last_command_without_its_wake_up_does_not_lengthen_the_watchdog() {
    let _machine = exclusive();
    let ns = Namespace::new("unannounced");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let probe = StallProbe::start(Duration::from_millis(1));
    let mut obs = Observer::new(&ns);
    let ipc = fes_tests::observer("test_controller", &ns);
    let commands = ipc.sole_publisher::<Command>().unwrap();
    let samples = ipc.subscriber::<Sample>().unwrap();
    let _acquisition = obs.start(Process::Acquisition, &ns, &config);
    let answer = |s: &Sample| Command {
        seq: s.seq,
        t_sample_ns: s.t_sample_ns,
        pw_us: 100.0,
        mode: Mode::Protocol as u32,
        ..Command::default()
    };
    let mut checks = Vec::new();
    for rep in 0..10 {
        // Re-arm (the streak, the ramp from 0), then five ticks at 100 us.
        let mut steady = 0;
        let t_last = 'answering: loop {
            samples.wait(Duration::from_millis(100)).unwrap();
            while let Some(s) = samples.try_recv().unwrap() {
                steady = if s.pw_us == 100.0 { steady + 1 } else { 0 };
                if steady == 5 {
                    break 'answering commands.publish_unannounced(answer(&s)).unwrap();
                }
                commands.publish(answer(&s)).unwrap();
            }
            obs.drain();
        };
        let t_off = obs.until_stimulation_off_after(t_last);
        // The late command was applied (it answered its sample), then nothing: the samples
        // sensed after the stop show none.
        obs.until(Duration::from_secs(2), "samples after the stop", |o| {
            o.seen.iter().filter(|s| s.t_sample_ns > t_off).count() >= 10
        });
        assert!(
            obs.seen
                .iter()
                .filter(|s| s.t_sample_ns > t_off)
                .all(|s| s.pw_us == 0.0 && s.flags & sample_flags::WATCHDOG != 0),
            "rep {rep}: stimulation after the watchdog stop"
        );
        checks.push((rep, t_last, t_off));
        // Drop what came while silent: the next answers are for new samples.
        while samples.try_recv().unwrap().is_some() {}
    }
    let stalls = probe.finish();
    check_times(
        "last command without its wake-up",
        &checks,
        &stalls,
        WATCHDOG_NS + SLACK_NS,
    );
}

#[test]
fn killing_the_estimator_holds_fes_at_zero_and_a_restart_rejoins() {
    let _machine = exclusive();
    let ns = Namespace::new("kill_est");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let probe = StallProbe::start(Duration::from_millis(1));
    let (mut obs, mut procs) = start_pipeline(&ns, &config);
    let mut checks = Vec::new();
    for rep in 0..5 {
        obs.until_ramping_up();
        let estimator = procs.iter_mut().find(|p| p.process == Process::Estimator);
        let t_kill = estimator.unwrap().kill9();
        // The controller answers every sample without an estimate: FES 0, motor only.
        obs.until(Duration::from_secs(2), "commands without estimate", |o| {
            o.seen.iter().filter(|s| s.t_sample_ns > t_kill).count() >= 25
        });
        let later: Vec<&Command> = obs
            .seen_commands
            .iter()
            .filter(|c| c.t_publish_ns > t_kill && c.flags & command_flags::ESTIMATE_LATE != 0)
            .collect();
        assert!(
            later.len() >= 20 && later.iter().all(|c| c.pw_us == 0.0),
            "rep {rep}: FES commanded without estimates"
        );
        // Stimulation is off from the first of them that acquisition applied (one answered
        // after a late wake-up's grace is not applied, and the next one is): sample k+1 shows
        // what command k did.
        let applied = |c: &&&Command| {
            obs.seen
                .iter()
                .find(|s| s.seq == c.seq + 1)
                .is_some_and(|s| s.pw_us == 0.0)
        };
        let first = **later
            .iter()
            .find(applied)
            .expect("a command without estimate applied");
        let stimulated: Vec<(u64, f64, u32)> = obs
            .seen
            .iter()
            .filter(|s| s.seq > first.seq && s.pw_us != 0.0)
            .map(|s| (s.seq, s.pw_us, s.flags))
            .collect();
        assert!(
            stimulated.is_empty(),
            "rep {rep}: stimulation without estimates after command {first:?}: {stimulated:?}"
        );
        checks.push((rep, t_kill, first.t_publish_ns));
        procs.retain(|p| p.process != Process::Estimator);
        procs.push(obs.start(Process::Estimator, &ns, &config));
    }
    obs.until_stimulating(40.0);
    drop(procs);
    let stalls = probe.finish();
    check_times("estimator killed", &checks, &stalls, WATCHDOG_NS + SLACK_NS);
}

#[test]
fn acquisition_restarted_after_kill_9_runs_with_the_same_peers() {
    let _machine = exclusive();
    let ns = Namespace::new("kill_acq");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let (mut obs, mut procs) = start_pipeline(&ns, &config);
    obs.until_stimulating(40.0);
    let acquisition = procs.iter_mut().find(|p| p.process == Process::Acquisition);
    let t_kill = acquisition.unwrap().kill9();
    procs.retain(|p| p.process != Process::Acquisition);
    procs.push(obs.start(Process::Acquisition, &ns, &config));
    // The new acquisition starts from tick 0, unarmed, and the old peers answer it: it arms and
    // stimulates again.
    obs.until(
        Duration::from_secs(20),
        "commands for the new acquisition",
        |o| {
            o.seen_commands
                .iter()
                .filter(|c| c.t_sample_ns > t_kill && c.pw_us > 0.0)
                .count()
                > 10
        },
    );
    obs.until_stimulating(40.0);
    for p in &procs {
        assert!(
            !p.lines()
                .iter()
                .any(|l| l.contains("ERROR") || l.contains("panicked")),
            "{}: {:?}",
            p.process.name(),
            p.lines()
        );
    }
}

/// Reason code of `Reason::ForeignPublisher`.
const FOREIGN_PUBLISHER: u32 = 7;

/// Waits for a rest between stimulations (the controller asks for 0) well before the next one.
fn until_resting(obs: &mut Observer) {
    obs.until(Duration::from_secs(20), "a rest", |o| {
        let n = o.seen_commands.len();
        n > 5
            && o.seen_commands[n - 5..].iter().all(|c| c.pw_us == 0.0)
            && o.seen.last().is_some_and(|s| s.pw_us == 0.0)
    });
}

/// Rule 6: commands only from the session's one controller. A rogue process (not started by
/// the session's supervisor) answers every sample with a command that is perfect in every
/// field (its seq, its stamp, protocol mode), invalid ones too: none is ever applied, none
/// stops the session's own stimulation (a foreign publisher cannot deny service), and
/// acquisition counts every one it dropped.
#[test]
fn commands_from_any_publisher_but_the_sessions_controller_are_never_applied() {
    let _machine = exclusive();
    let ns = Namespace::new("rogue");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let (mut obs, _procs) = start_pipeline(&ns, &config);
    let rogues = [
        ("valid, 300 us during a rest", "300", true),
        ("above the limit", "1000", false),
        ("NaN", "NaN", false),
    ];
    for (name, pw, in_rest) in rogues {
        obs.until_stimulating(40.0);
        if in_rest {
            until_resting(&mut obs);
        }
        let from = obs.seen.len();
        let sent = Rogue::start(&ns, &["--topic", "command", "--pw", pw, "--count", "300"]).wait();
        assert_eq!(sent, 300, "{name}: the rogue did not send its commands");
        obs.until(Duration::from_secs(2), "samples after the rogue", |o| {
            o.seen.len() > from + 320
        });
        let during = &obs.seen[from..];
        // Never applied: where the controller asked for no stimulation, there was none.
        for s in during {
            let asked = obs.seen_commands.iter().find(|c| c.seq + 1 == s.seq);
            if asked.is_some_and(|c| c.pw_us == 0.0) {
                assert_eq!(
                    s.pw_us, 0.0,
                    "{name}: tick {} applied the rogue's command",
                    s.seq
                );
            }
        }
        assert!(
            obs.seen.iter().all(|s| s.pw_us <= 250.0),
            "{name}: stimulation above the protocol's peak: the rogue's"
        );
        // Not a denial of service: no tick was held at 0 on the rogue's account, and the
        // controller's stimulation went on while the rogue sent (3 s hold a ramp of the quick
        // protocol).
        assert!(
            during.iter().all(|s| s.trip_reason != FOREIGN_PUBLISHER),
            "{name}: the rogue's commands reached the interlock"
        );
        assert!(
            during.iter().any(|s| s.pw_us >= 40.0),
            "{name}: no stimulation while the rogue sent"
        );
    }
    // Every dropped command is counted, in acquisition's status.
    obs.until(Duration::from_secs(3), "the count in the status", |o| {
        o.statuses_seen
            .iter()
            .filter(|st| st.process == Process::Acquisition as u32)
            .any(|st| st.foreign[1] >= 900)
    });
}

/// Rule 6: a second controller started into a running session refuses to start, and the
/// session goes on under its own controller.
#[test]
fn a_second_controller_refuses_to_join_a_running_session() {
    let _machine = exclusive();
    let ns = Namespace::new("second_ctl");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let (mut obs, _procs) = start_pipeline(&ns, &config);
    obs.until_stimulating(40.0);
    let mut second = Proc::spawn(Process::Controller, &ns, &config);
    let start = Instant::now();
    let status = loop {
        if let Some(status) = second.try_wait() {
            break status;
        }
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "a second controller is running beside the first"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(
        !status.success(),
        "the second controller exited with success"
    );
    let said = second.lines().join("\n");
    assert!(
        said.contains("already has") && said.contains("controller"),
        "the refusal does not say why: {said}"
    );
    let before = obs.seen.len();
    obs.until(Duration::from_secs(20), "stimulation goes on", |o| {
        o.seen[before..].iter().any(|s| s.pw_us >= 40.0)
    });
    assert!(
        obs.seen.iter().all(|s| s.trip_reason != FOREIGN_PUBLISHER),
        "the second controller's commands reached acquisition"
    );
}

/// Rule 7 (issue 11 §1): a controller silent for 31-39 ms, longer than the 30 ms watchdog, that
/// then answers again must not get its stimulation back at once: the expired watchdog is a
/// latched trip, left only by the streak of valid commands and the ramp from 0.
///
/// The watchdog measures silence that acquisition listened to. When the machine does not run
/// acquisition itself during part of the stall (a shared VM does that for tens of ms), the
/// controller's answer reaches it late and the silence it heard can be shorter than 30 ms: no
/// trip is then the right verdict. So a stall is judged only when the samples show acquisition
/// ticking on its grid from before the stop to past the watchdog's expiry, and the test stalls
/// until 12 stalls were judged.
#[test]
fn a_controller_stalled_past_the_watchdog_gets_stimulation_back_only_by_rearming() {
    const JUDGED: usize = 12;
    const ATTEMPTS: usize = 40;
    let _machine = exclusive();
    let ns = Namespace::new("stall_ctl");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let (mut obs, procs) = start_pipeline(&ns, &config);
    let controller = procs
        .iter()
        .find(|p| p.process == Process::Controller)
        .unwrap();
    let mut rng_state = 0x5eed_u64;
    let mut judged = 0;
    let mut not_judged = Vec::new();
    for rep in 0..ATTEMPTS {
        if judged == JUDGED {
            break;
        }
        obs.until_stimulating(100.0);
        // 31-39 ms, from a small seeded generator (the stall's length within the tick varies).
        rng_state = rng_state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let stall_ms = 31 + (rng_state >> 33) % 9;
        let t_stop = controller.signal(rustix::process::Signal::STOP);
        std::thread::sleep(Duration::from_millis(stall_ms));
        let t_cont = controller.signal(rustix::process::Signal::CONT);
        obs.until(Duration::from_secs(2), "samples after the stall", |o| {
            o.seen.iter().filter(|s| s.t_sample_ns > t_cont).count() >= 8
        });
        // From the watchdog's expiry (at most 30 ms after the stop, plus the loop's slack) to
        // 50 ms after the controller answers again (half the 10-command streak).
        let expiry = t_stop + WATCHDOG_NS + SLACK_NS;
        if let Err(gap) = ticked_on_grid(&obs.seen, t_stop, expiry) {
            not_judged.push((rep, gap));
            continue;
        }
        judged += 1;
        let window = expiry..=t_cont + 50_000_000;
        let after: Vec<&Sample> = obs
            .seen
            .iter()
            .filter(|s| window.contains(&s.t_sample_ns))
            .collect();
        assert!(!after.is_empty(), "rep {rep}: no samples after the stall");
        assert!(
            after
                .iter()
                .all(|s| s.pw_us == 0.0 && s.flags & sample_flags::WATCHDOG != 0),
            "rep {rep}: a {stall_ms} ms stall, acquisition ticking through it: stimulation \
             came back without re-arming: {:?}",
            after
                .iter()
                .map(|s| (s.seq, s.pw_us, s.trip_reason))
                .collect::<Vec<_>>()
        );
    }
    if !not_judged.is_empty() {
        eprintln!("stalls not judged (rep, widest step between ticks in ms): {not_judged:?}");
    }
    assert_eq!(
        judged, JUDGED,
        "in {ATTEMPTS} stalls the machine ran acquisition through only {judged}; the others \
         (rep, the gap between its ticks in ms): {not_judged:?}"
    );
    // Every stall was a trip, counted (in the next 1 Hz status).
    let last_cont = obs.seen.last().map_or(0, |s| s.t_sample_ns);
    obs.until(
        Duration::from_secs(3),
        "a status after the last stall",
        |o| {
            o.statuses_seen
                .iter()
                .any(|st| st.process == Process::Acquisition as u32 && st.t_publish_ns > last_cont)
        },
    );
    let trips = obs
        .statuses_seen
        .iter()
        .filter(|st| st.process == Process::Acquisition as u32)
        .map(|st| st.interlock_trips)
        .max()
        .unwrap_or(0);
    assert!(
        trips >= JUDGED as u64,
        "{trips} trips counted for {JUDGED} judged stalls"
    );
}

/// Whether acquisition woke on its 10 ms grid from the tick before `from` to past `to`: every
/// step between consecutive samples' wake stamps at most 12 ms. `Err` carries the largest
/// step (ms) when not.
fn ticked_on_grid(seen: &[Sample], from: u64, to: u64) -> Result<(), f64> {
    let first = seen.iter().rposition(|s| s.t_sample_ns <= from);
    let last = seen.iter().position(|s| s.t_sample_ns >= to);
    let (Some(first), Some(last)) = (first, last) else {
        return Err(f64::INFINITY);
    };
    let widest = seen[first..=last]
        .windows(2)
        .map(|w| w[1].t_sample_ns.saturating_sub(w[0].t_sample_ns))
        .max()
        .unwrap_or(u64::MAX);
    if widest <= 12_000_000 {
        Ok(())
    } else {
        Err(widest as f64 / 1e6)
    }
}

/// Rule 7 (issue 11 §4): slew counts monotonic time. Acquisition stopped for 20-25 ms (within
/// the watchdog) in the middle of a ramp catches up the missed ticks back to back; the pulse
/// width must not rise faster in real time than the slew limit allows.
#[test]
fn after_a_stall_of_acquisition_the_ramp_rises_no_faster_in_real_time() {
    let _machine = exclusive();
    let ns = Namespace::new("stall_acq");
    // The protocol asks for a full slew step every tick, so caught-up ticks would each rise one.
    let config = write_config(
        &ns,
        "faults.toml",
        &(CONFIG.replace("step_ms = 100.0", "step_ms = 10.0") + "slew_up_us_per_10ms = 12.5\n"),
    );
    let slew = 12.5;
    let (mut obs, procs) = start_pipeline(&ns, &config);
    let acquisition = procs
        .iter()
        .find(|p| p.process == Process::Acquisition)
        .unwrap();
    let mut stalls = 0;
    for rep in 0..10 {
        obs.until(Duration::from_secs(20), "a ramp up", |o| {
            o.seen
                .last()
                .is_some_and(|s| (25.0..=100.0).contains(&s.pw_us))
        });
        let t_stop = acquisition.signal(rustix::process::Signal::STOP);
        std::thread::sleep(Duration::from_millis(20 + rep % 6));
        acquisition.signal(rustix::process::Signal::CONT);
        obs.until(Duration::from_secs(2), "samples after the stall", |o| {
            o.seen.iter().filter(|s| s.t_sample_ns > t_stop).count() >= 10
        });
        stalls += 1;
    }
    // Sample k shows the pulse width settled at the end of tick k-1: between samples i and j
    // it rose at most one slew step per 10 ms between the settling ticks (their sample stamps
    // stand for them), plus one step for the stamps' jitter.
    let s = &obs.seen;
    let mut worst: f64 = 0.0;
    for i in 1..s.len() {
        for j in i + 1..(i + 6).min(s.len()) {
            if s[j].seq != s[i].seq + (j - i) as u64 {
                continue;
            }
            let dt = s[j - 1].t_sample_ns.saturating_sub(s[i - 1].t_sample_ns) as f64 / 1e7;
            let rise = s[j].pw_us - s[i].pw_us;
            worst = worst.max(rise / (slew * (dt + 1.0)));
            assert!(
                rise <= slew * (dt + 1.0) + 1e-9,
                "pulse width rose {rise} us between ticks {} and {} settled {:.2} ms apart",
                s[i].seq,
                s[j].seq,
                dt * 10.0
            );
        }
    }
    eprintln!(
        "{stalls} stalls of acquisition in a ramp; worst rise {:.2} of the bound",
        worst
    );
}

#[test]
fn an_implausible_sensor_reading_stops_stimulation_in_its_own_tick() {
    let _machine = exclusive();
    let ns = Namespace::new("sensor");
    // The encoder fails for 0.3 s, 1.5 s into the first stimulation (0.5 s lead-in, then the
    // ramp).
    let config = write_config(
        &ns,
        "faults.toml",
        &format!("{CONFIG}\n[subject]\nsensor_fault_at_s = 2.0\nsensor_fault_s = 0.3\n"),
    );
    let (mut obs, _procs) = start_pipeline(&ns, &config);
    obs.until(Duration::from_secs(20), "the sensor fault and after", |o| {
        o.seen.iter().any(|s| s.seq > 260)
    });
    let faulty: Vec<&Sample> = obs.seen.iter().filter(|s| s.elbow_rad.is_nan()).collect();
    assert!(faulty.len() >= 25, "{} faulty samples", faulty.len());
    // The controller kept asking for stimulation through the fault (more valid commands than it
    // takes to re-arm after a trip): only the sensor rule can hold it at 0.
    let asked = obs
        .seen_commands
        .iter()
        .filter(|c| c.pw_us > 0.0 && faulty.iter().any(|s| s.seq == c.seq))
        .count();
    assert!(
        asked >= 20,
        "the controller asked for stimulation in only {asked} faulty ticks"
    );
    for s in &faulty {
        assert_eq!(s.pw_us, 0.0, "tick {}: stimulating on a NaN reading", s.seq);
        // The first faulty tick stops stimulation before the interlock's verdict flags it.
        assert!(s.flags & sample_flags::SENSOR_FAULT != 0 || s.seq == faulty[0].seq);
    }
}

#[test]
fn a_session_starts_cleanly_over_the_remains_of_a_crashed_one() {
    let _machine = exclusive();
    let ns = Namespace::new("stale");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let (mut obs, mut procs) = start_pipeline(&ns, &config);
    obs.until_stimulating(40.0);
    // Every process of the session dies at once, leaving its nodes and shared memory behind.
    for p in &mut procs {
        p.kill9();
    }
    drop(obs);
    assert!(
        !ns.leftover_files().is_empty(),
        "a crash leaves files: the test must see them"
    );
    // The next session in the same namespace cleans the dead nodes, runs, and leaves nothing.
    let run = Launch::start(&ns, &config, 3.0).wait(Duration::from_secs(60));
    assert!(
        run.status.success(),
        "session after a crash failed:\n{}",
        run.stderr
    );
    let left = ns.leftover_files();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// The fault config in assist mode: one 2.5 s stimulation calibrates (in about 4 s), then
/// flexion-extension every 4 s with FES in the flexion half.
fn assist_config() -> String {
    format!(
        "{CONFIG}
[controller]
mode = \"assist\"

[assist]
period_s = 4.0
fatigue_managed = false  # FES in every flexion: a fatigue rest would leave no stimulation to break

[subject]
fatigue_factor = 1.0

[estimator.pf]
walk_only_while_stimulating = true
"
    )
}

/// Waits until assist is stimulating (FES on in a flexion half) with the arm above `elbow_rad`.
fn until_assisting_with_fes(obs: &mut Observer, elbow_rad: f64) {
    let what = format!("assist with FES above {elbow_rad} rad");
    obs.until(Duration::from_secs(60), &what, |o| {
        o.seen_commands
            .last()
            .is_some_and(|c| c.mode == Mode::Assist as u32 && c.pw_us >= 100.0)
            && o.seen
                .last()
                .is_some_and(|s| s.pw_us >= 100.0 && s.elbow_rad > elbow_rad)
    });
}

#[test]
fn in_assist_a_dead_estimator_leaves_the_motor_in_charge_and_a_dead_controller_holds_the_arm() {
    let _machine = exclusive();
    let ns = Namespace::new("assist_faults");
    let config = write_config(&ns, "assist_faults.toml", &assist_config());
    let probe = StallProbe::start(Duration::from_millis(1));
    let (mut obs, mut procs) = start_pipeline(&ns, &config);

    // The estimator dies while FES helps a flexion.
    until_assisting_with_fes(&mut obs, 0.0);
    let estimator = procs.iter_mut().find(|p| p.process == Process::Estimator);
    let t_kill = estimator.unwrap().kill9();
    obs.until(
        Duration::from_secs(8),
        "two seconds without estimates",
        |o| o.seen.iter().filter(|s| s.t_sample_ns > t_kill).count() >= 200,
    );
    let late: Vec<&Command> = obs
        .seen_commands
        .iter()
        .filter(|c| c.t_publish_ns > t_kill && c.flags & command_flags::ESTIMATE_LATE != 0)
        .collect();
    assert!(
        late.len() >= 90
            && late
                .iter()
                .all(|c| c.pw_us == 0.0 && c.mode == Mode::Assist as u32),
        "assist without estimates must command FES 0 and go on"
    );
    let first = late
        .iter()
        .find(|c| {
            obs.seen
                .iter()
                .any(|s| s.seq == c.seq + 1 && s.pw_us == 0.0)
        })
        .expect("a command without estimate applied");
    let est_check = (0, t_kill, first.t_publish_ns);
    // The motor took the whole need (after its rate limit), except for the ticks after a stall's
    // trip, which holds the motor and lets its torque ramp back.
    let tripped: Vec<u64> = obs
        .seen
        .iter()
        .filter(|s| s.flags & sample_flags::INTERLOCK_TRIPPED != 0)
        .map(|s| s.seq)
        .collect();
    let clean: Vec<&&Command> = late[late.len() / 3..]
        .iter()
        .filter(|c| !tripped.iter().any(|&t| (t..=t + 15).contains(&c.seq)))
        .collect();
    assert!(clean.len() >= 20, "only {} undisturbed ticks", clean.len());
    for c in &clean {
        assert!(
            (c.motor_nm - c.needed_nm).abs() < 0.2,
            "tick {}: motor {} N.m for a need of {} N.m",
            c.seq,
            c.motor_nm,
            c.needed_nm
        );
    }
    let after: Vec<&Sample> = obs.seen.iter().filter(|s| s.seq > first.seq).collect();
    assert!(after.iter().all(|s| s.pw_us == 0.0));
    let driven = after
        .iter()
        .filter(|s| s.flags & sample_flags::MOTOR_TORQUE != 0)
        .count();
    // Judged at the end, against the machine's stalls: a watchdog trip in between holds the
    // motor for a while (safe) and is a failure only if nothing explains it.
    let motor_trips: Vec<(u64, u64)> = after
        .iter()
        .filter(|s| s.flags & sample_flags::INTERLOCK_TRIPPED != 0)
        .map(|s| (s.seq, s.t_sample_ns))
        .collect();
    let motor_samples = after.len();

    // A new estimator is uncalibrated: the controller calibrates again, then assists again.
    procs.retain(|p| p.process != Process::Estimator);
    procs.push(obs.start(Process::Estimator, &ns, &config));
    let restarted = obs.seen_commands.len();
    obs.until(
        Duration::from_secs(30),
        "calibration, then assist again",
        |o| {
            let again = &o.seen_commands[restarted..];
            again
                .iter()
                .any(|c| c.flags & command_flags::CALIBRATING != 0)
                && again.last().is_some_and(|c| c.mode == Mode::Assist as u32)
        },
    );

    // The controller dies while FES helps a flexion: stimulation stops at the watchdog and the
    // motor holds its angle, so the arm stays where it was instead of falling. High in the
    // flexion, so that a fall would show.
    until_assisting_with_fes(&mut obs, 0.8);
    let elbow_before = obs.seen.last().unwrap().elbow_rad;
    let controller = procs.iter_mut().find(|p| p.process == Process::Controller);
    let t_kill = controller.unwrap().kill9();
    let t_off = obs.until_stimulation_off_after(t_kill);
    obs.until(Duration::from_secs(3), "a second after the stop", |o| {
        o.seen.iter().filter(|s| s.t_sample_ns > t_off).count() >= 100
    });
    let after: Vec<&Sample> = obs.seen.iter().filter(|s| s.t_sample_ns > t_off).collect();
    assert!(
        after.iter().all(|s| s.pw_us == 0.0),
        "stimulation after the stop"
    );
    // Once the watchdog tripped (at the stop, or just after it when the dead controller's last
    // command already asked for no FES), the motor holds the arm.
    let held: Vec<&Sample> = after
        .into_iter()
        .skip_while(|s| s.flags & sample_flags::WATCHDOG == 0)
        .collect();
    assert!(
        held.len() >= 90,
        "the watchdog tripped only {} samples before the end",
        held.len()
    );
    assert!(
        held.iter()
            .all(|s| s.flags & sample_flags::WATCHDOG != 0
                && s.flags & sample_flags::MOTOR_TORQUE == 0),
        "the motor did not hold the arm after the watchdog tripped"
    );
    let moved = held
        .iter()
        .map(|s| (s.elbow_rad - elbow_before).abs())
        .fold(0.0, f64::max);
    // The arm was moving (up to 0.8 rad/s) and its FES (about 1.5 N.m) fades on the 20 N.m/rad
    // spring: it settles within about 0.2 rad (twice 0.4-0.45 in twenty runs). Torque 0 instead
    // of a hold would let it fall from above 0.8 rad toward hanging at 0.
    assert!(
        moved < 0.55,
        "the arm moved {moved:.2} rad after the controller died: from {elbow_before:.3}, then {:?}",
        held.iter()
            .step_by(5)
            .map(|s| (
                s.seq,
                (s.elbow_rad * 1000.0).round() / 1000.0,
                (s.sea_deflection_rad * 1000.0).round() / 1000.0,
                s.flags
            ))
            .collect::<Vec<_>>()
    );
    eprintln!(
        "assist: estimator killed, FES 0 commanded {:.1} ms later; controller killed, stimulation off {:.1} ms later, the held arm moved {moved:.3} rad",
        (est_check.2 - est_check.1) as f64 / 1e6,
        (t_off - t_kill) as f64 / 1e6
    );
    drop(procs);
    let stalls = probe.finish();
    // A trip at tick k follows at least three ticks without a command: a stall in the 100 ms
    // before it explains it.
    let unexplained: Vec<u64> = motor_trips
        .iter()
        .filter(|&&(_, t)| !stalled(&stalls, t.saturating_sub(100_000_000), t))
        .map(|&(seq, _)| seq)
        .collect();
    eprintln!(
        "assist without estimator: motor torque-driven in {driven} of {motor_samples} samples; {} tripped, {} of them unexplained by a machine stall",
        motor_trips.len(),
        unexplained.len()
    );
    assert!(
        driven > motor_samples * 9 / 10 || unexplained.is_empty(),
        "the motor drove its torque in only {driven} of {motor_samples} samples; trips without a stall at {unexplained:?}"
    );
    check_times(
        "assist, estimator killed",
        &[est_check],
        &stalls,
        WATCHDOG_NS + SLACK_NS,
    );
    check_times(
        "assist, controller killed",
        &[(0, t_kill, t_off)],
        &stalls,
        WATCHDOG_NS + SLACK_NS,
    );
}

/// Rule 3 in the record (issue 11 §2): a controller killed under the launcher ends the session,
/// and the recording itself shows that stimulation went off, within 30 ms of the kill: its last
/// sample is acquisition's final one (pulse width 0, the motor holding), stamped when the
/// stimulator was set to 0.
#[test]
fn a_recording_shows_stimulation_off_after_the_controller_is_killed_under_the_launcher() {
    let _machine = exclusive();
    let ns = Namespace::new("final_rec");
    let config = write_config(&ns, "faults.toml", CONFIG);
    let probe = StallProbe::start(Duration::from_millis(1));
    let launch = Launch::start(&ns, &config, 120.0);
    // Watch only once the launcher has started its processes: it refuses a namespace in which
    // someone else (our observer) is already running.
    let start = Instant::now();
    while launch.child_pid("fes-acquisition").is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the launcher started no acquisition"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut obs = Observer::of_launcher(&ns, launch.pid());
    obs.until_ramping_up();
    let pid = launch
        .child_pid("fes-controller")
        .expect("the launcher's controller");
    let pid = rustix::process::Pid::from_raw(pid as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::KILL).unwrap();
    let t_kill = fes_runtime::clock::monotonic_ns();
    let run = launch.wait(Duration::from_secs(60));
    drop(obs);
    let stalls = probe.finish();
    // The session ran and failed: exit status 1 (2 would say it never started).
    assert_eq!(run.status.code(), Some(1), "{}", run.stderr);
    let dir = ns.dir.join("recordings");
    let recording = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap_or_else(|| panic!("no recording in {}:\n{}", dir.display(), run.stderr));
    let log = fes_tests::read_recording(&recording);
    let last = log.samples.last().expect("samples");
    assert!(
        last.flags & sample_flags::FINAL != 0,
        "the recording does not end with acquisition's final sample: {last:?}"
    );
    assert_eq!(last.pw_us, 0.0);
    assert_eq!(
        last.flags & sample_flags::MOTOR_TORQUE,
        0,
        "the motor must hold"
    );
    assert!(
        log.samples
            .iter()
            .filter(|s| s.flags & sample_flags::FINAL != 0)
            .count()
            == 1
    );
    let off = log
        .samples
        .iter()
        .find(|s| s.t_sample_ns > t_kill && s.pw_us == 0.0)
        .unwrap();
    let after_ms = (off.t_sample_ns - t_kill) as f64 / 1e6;
    eprintln!(
        "controller killed under the launcher: the recording shows pulse width 0 {after_ms:.1} ms after the kill ({})",
        if off.flags & sample_flags::FINAL != 0 {
            "the final sample"
        } else {
            "a tick's sample"
        }
    );
    assert!(
        off.t_sample_ns - t_kill <= WATCHDOG_NS || stalled(&stalls, t_kill, off.t_sample_ns),
        "stimulation off only {after_ms:.1} ms after the kill in the recording"
    );
}
