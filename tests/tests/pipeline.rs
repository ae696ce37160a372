//! The whole pipeline, as real processes, on the virtual subject.
//!
//! Each test has its own iceoryx2 namespace and removes its files afterwards; waits are bounded
//! by hang guards, and no test asserts how long anything took.

use std::collections::HashSet;
use std::path::Path;
use std::time::Duration;

use fes_estimator_core::estimate::KIND_PAPER;
use fes_offline::evaluate::calibrate;
use fes_offline::trial::Trial;
use fes_shared::config::{Config, TICK_NS};
use fes_shared::messages::{Process, sample_flags};
use fes_tests::{Launch, Namespace, StallProbe, has_summary, read_recording, write_config};

/// One whole cycle of the default protocol (four stimulations, 64.4 s of session) plus its
/// lead-in, in real time: the 10 ms budget is the one the lab runs with.
const CYCLE_CONFIG: &str = r#"
[protocol]
cycles = 1
"#;
const CYCLE_WALL_S: f64 = 67.0;

fn assert_no_leftovers(ns: &Namespace, pids: &[u32]) {
    for pid in pids {
        assert!(
            !Path::new(&format!("/proc/{pid}")).exists(),
            "process {pid} is still alive after the session"
        );
    }
    let files = ns.leftover_files();
    assert!(
        files.is_empty(),
        "shared-memory files left behind: {files:?}"
    );
}

#[test]
fn a_whole_protocol_cycle_runs_with_every_message_recorded_and_nothing_left_behind() {
    let _machine = fes_tests::exclusive();
    let ns = Namespace::new("cycle");
    let config = write_config(&ns, "cycle.toml", CYCLE_CONFIG);
    let cfg = Config::load(&config).unwrap();
    let wall_tick = cfg.device.wall_tick_ns();

    // A thread above the pipeline's priority that wakes 1 ms late means the machine itself did not
    // run it (cyclictest's measure); on a healthy PC that never happens.
    let probe = StallProbe::start(Duration::from_millis(1));
    let run = Launch::start(&ns, &config, CYCLE_WALL_S).wait(Duration::from_secs(180));
    let stalls = probe.finish();
    assert!(
        run.status.success(),
        "launch failed: {}\n{}\n{}",
        run.status,
        run.stdout,
        run.stderr
    );
    let result = run.result();
    assert_eq!(result["result"], "ok", "{result:#}");
    assert!(
        result["calibration"]["a_nm"].is_f64(),
        "calibration missing from the session result:\n{result:#}"
    );
    assert!(
        run.stdout.contains("calibration      a="),
        "calibration missing from the summary people read:\n{}",
        run.stdout
    );

    let mut rec = read_recording(&run.recording());
    assert!(
        has_summary(&run.recording()),
        "the recording was not finished"
    );
    // The last sample is acquisition's proof that stimulation went off; it answers no tick.
    take_final_sample(&mut rec.samples);

    // Every tick has a sample, in order, without gaps...
    let n = rec.samples.len() as u64;
    let session_ticks = (2.0 + 64.4) / (TICK_NS as f64 * 1e-9);
    assert!(
        n as f64 > session_ticks,
        "only {n} ticks: the cycle did not complete"
    );
    let gap = rec
        .samples
        .iter()
        .enumerate()
        .find(|(i, s)| s.seq != *i as u64);
    assert!(
        gap.is_none(),
        "sample sequence has a gap at index {:?}",
        gap.map(|(i, s)| (i, s.seq))
    );
    // ...and an estimate and a command for the same tick.
    let est: HashSet<u64> = rec.estimates.iter().map(|e| e.seq).collect();
    let cmd: HashSet<u64> = rec.commands.iter().map(|c| c.seq).collect();
    for s in &rec.samples {
        assert!(est.contains(&s.seq), "tick {} has no estimate", s.seq);
        assert!(cmd.contains(&s.seq), "tick {} has no command", s.seq);
    }
    assert_eq!(rec.estimates.len() as u64, n, "one estimate per sample");
    assert_eq!(rec.commands.len() as u64, n, "one command per sample");

    // The protocol stimulated the subject up to its last peak, and calibration fit that cycle.
    // The controller commanded the last peak; the interlock applied stimulation without ever
    // exceeding it (on a machine that stalls, a watchdog trip may cut a peak short).
    let commanded = rec.commands.iter().map(|c| c.pw_us).fold(0.0, f64::max);
    assert_eq!(
        commanded, 300.0,
        "the last stimulation's peak was never commanded"
    );
    let applied = rec.samples.iter().map(|s| s.pw_us).fold(0.0, f64::max);
    assert!(
        (200.0..=300.0).contains(&applied),
        "highest applied pulse width {applied} us"
    );
    let true_peak = rec
        .samples
        .iter()
        .map(|s| s.tau_fes_true_nm)
        .fold(0.0, f64::max);
    assert!(
        (1.5..4.5).contains(&true_peak),
        "virtual subject peak torque {true_peak} N.m"
    );
    assert_eq!(rec.calibrations.len(), 1);
    let cal = rec.calibrations[0];
    assert!(cal.x.iter().all(|v| v.is_finite()));
    assert!(
        cal.rmse_nm < 0.5 && cal.spearman_r > 0.5,
        "poor calibration: {cal:?}"
    );
    assert!(
        (1.0..6.0).contains(&(cal.x[0] + cal.x[2])),
        "saturation torque a + c = {}",
        cal.x[0] + cal.x[2]
    );

    // After calibration the particle filter estimates every tick.
    let after: Vec<_> = rec.estimates.iter().filter(|e| e.seq >= cal.seq).collect();
    assert!(!after.is_empty());
    for e in &after {
        assert_eq!(
            e.kind, KIND_PAPER,
            "tick {}: not the particle filter",
            e.seq
        );
        assert_eq!(e.flags, 0, "tick {}: flags {:#x}", e.seq, e.flags);
        assert!(
            e.tau_pf_nm.is_finite()
                && e.tau_model_nm.is_finite()
                && e.x_avg.iter().all(|v| v.is_finite())
        );
        assert!(e.ess > 0.0 && e.ess <= 50.0 + 1e-9, "ESS {}", e.ess);
    }
    // The offline tool, run on the recording, finds exactly the calibration the live estimator made.
    let trial = Trial::load(&run.recording()).unwrap();
    let offline = calibrate(
        &trial,
        cfg.protocol.peaks_us.len(),
        cfg.estimator.calibration_min_points as usize,
    )
    .unwrap();
    assert_eq!(
        offline.x.map(f64::to_bits),
        cal.x.map(f64::to_bits),
        "offline {:?} vs live {:?}",
        offline.x,
        cal.x
    );

    // Every process sent a final status; acquisition's counts match the recorded flags.
    for p in Process::ALL {
        assert!(
            rec.final_status(p).is_some(),
            "{} sent no final status",
            p.name()
        );
    }
    let acq = rec.final_status(Process::Acquisition).unwrap();
    assert_eq!(acq.ticks, n);
    let flagged: Vec<u64> = rec
        .samples
        .iter()
        .filter(|s| s.flags & sample_flags::DEADLINE_MISSED != 0)
        .map(|s| s.seq - 1)
        .collect();
    assert!(
        acq.deadline_misses as usize >= flagged.len(),
        "misses {} < flagged {}",
        acq.deadline_misses,
        flagged.len()
    );

    // No deadline miss that the machine does not explain: each one must fall where the stall
    // probe saw the machine itself not running a thread on time.
    let t_of = |k: u64| rec.samples[k as usize].t_sample_ns;
    // Tick k was scheduled at t0 + k * period; t0 is the earliest (least late) wake-up minus its
    // offset. A miss is the machine's if the probe saw a stall between the tick's scheduled time
    // (a tick still catching up after a stall is late from its schedule, not from its wake-up)
    // and two periods after it was sensed.
    let t0 = rec
        .samples
        .iter()
        .map(|s| s.t_sample_ns - s.seq * wall_tick)
        .min()
        .unwrap();
    let unexplained: Vec<u64> = flagged
        .iter()
        .copied()
        .filter(|&k| {
            let lo = (t0 + k * wall_tick).saturating_sub(wall_tick);
            let hi = t_of(k) + 2 * wall_tick;
            !stalls.iter().any(|&(a, b)| a < hi && b > lo)
        })
        .collect();
    eprintln!(
        "{n} ticks, {} deadline misses, {} machine stalls seen by the probe (longest {:.1} ms)",
        acq.deadline_misses,
        stalls.len(),
        stalls.iter().map(|(a, b)| b - a).max().unwrap_or(0) as f64 / 1e6
    );
    if let Some(&k) = unexplained.first() {
        for s in
            &rec.samples[(k as usize).saturating_sub(3)..(k as usize + 4).min(rec.samples.len())]
        {
            eprintln!(
                "tick {} t={:.3} ms latency {:.3} ms flags {:#x} trip {}",
                s.seq,
                (s.t_sample_ns - t_of(0)) as f64 / 1e6,
                s.command_latency_ns as f64 / 1e6,
                s.flags,
                s.trip_reason
            );
        }
    }
    // On a virtual machine the probe's 1 ms sampling can miss a short stall; allow one such tick
    // in a thousand. A pipeline that is itself too slow misses far more than that.
    assert!(
        unexplained.len() as u64 <= n / 1000,
        "{} deadline misses without a machine stall (allowed {}) at ticks {unexplained:?}",
        unexplained.len(),
        n / 1000
    );

    assert_no_leftovers(&ns, &run.child_pids());
}

#[test]
fn sigterm_to_the_launcher_stops_the_session_safely_and_finishes_the_recording() {
    let _machine = fes_tests::exclusive();
    let ns = Namespace::new("sigterm");
    let config = write_config(&ns, "long.toml", "[device]\ntime_scale = 2.0\n");
    let launch = Launch::start(&ns, &config, 600.0);
    let pid = launch.pid();
    // Let it run a few seconds, then ask it to stop as a lab user's Ctrl-C or a service manager would.
    std::thread::sleep(Duration::from_secs(5));
    rustix::process::kill_process(
        rustix::process::Pid::from_raw(pid as i32).unwrap(),
        rustix::process::Signal::TERM,
    )
    .unwrap();
    let run = launch.wait(Duration::from_secs(60));
    assert!(
        run.status.success(),
        "launch after SIGTERM: {}\n{}\n{}",
        run.status,
        run.stdout,
        run.stderr
    );
    assert!(run.stderr.contains("stop requested"));
    // Acquisition stopped first: the session's result says when the launcher saw each exit.
    let exited = |name: &str| {
        run.result()["processes"]
            .as_array()
            .and_then(|ps| ps.iter().find(|p| p["name"] == name))
            .and_then(|p| p["exited_after_s"].as_f64())
            .unwrap_or_else(|| panic!("no exit time of {name} in {}", run.result()))
    };
    let acquisition = exited("acquisition");
    for other in ["controller", "estimator", "recorder"] {
        assert!(
            exited(other) > acquisition,
            "{other} exited before acquisition stopped stimulation"
        );
    }
    let mut rec = read_recording(&run.recording());
    assert!(
        has_summary(&run.recording()),
        "recording not finished after SIGTERM"
    );
    take_final_sample(&mut rec.samples);
    assert!(rec.samples.len() > 100);
    // The estimator and the controller were still running when acquisition stopped: they
    // answered its last sample.
    let final_ticks = |p: Process| {
        rec.final_status(p)
            .map(|s| s.ticks)
            .unwrap_or_else(|| panic!("no final status from {}", p.name()))
    };
    let n = final_ticks(Process::Acquisition);
    assert_eq!(n, rec.samples.len() as u64);
    assert_eq!(
        final_ticks(Process::Estimator),
        n,
        "the estimator stopped before acquisition"
    );
    assert_eq!(
        final_ticks(Process::Controller),
        n,
        "the controller stopped before acquisition"
    );
    assert_no_leftovers(&ns, &run.child_pids());
}

#[test]
fn an_invalid_config_is_refused_before_anything_starts_and_names_the_field() {
    let ns = Namespace::new("badcfg");
    let config = write_config(&ns, "bad.toml", "[safety]\npw_max_us = 900.0\n");
    let run = Launch::start(&ns, &config, 5.0).wait(Duration::from_secs(30));
    assert!(!run.status.success());
    assert!(
        run.stderr.contains("safety.pw_max_us"),
        "error does not name the field: {}",
        run.stderr
    );
    assert!(
        run.child_pids().is_empty(),
        "processes were started with an invalid config"
    );
    assert_no_leftovers(&ns, &[]);
}

/// Removes the recording's last sample after checking it is acquisition's final one: flagged,
/// pulse width 0, the motor holding, stamped after the last tick.
fn take_final_sample(samples: &mut Vec<fes_shared::messages::Sample>) {
    let last = samples.pop().expect("samples");
    assert!(
        last.flags & sample_flags::FINAL != 0,
        "the recording does not end with the final sample: {last:?}"
    );
    assert_eq!(last.pw_us, 0.0);
    assert_eq!(last.flags & sample_flags::MOTOR_TORQUE, 0);
    let prev = samples.last().expect("ticks before the final sample");
    assert_eq!(last.seq, prev.seq + 1);
    assert!(last.t_sample_ns >= prev.t_sample_ns);
    assert!(samples.iter().all(|s| s.flags & sample_flags::FINAL == 0));
}
