//! The live controller: sleep on sample and estimate events; publish Command k as soon as
//! Estimate k is in, or without it (FES 0) once the estimator has had its share of the tick.

use std::time::Duration;

use tracing::{info, warn};

use fes_controller_core::control::{Controller, Plan};
use fes_runtime::clock::monotonic_ns;
use fes_runtime::ipc::{Ipc, wait_any};
use fes_runtime::latency::{Hop, Latency};
use fes_runtime::rt::RtReport;
use fes_runtime::shutdown::Shutdown;
use fes_runtime::status::{Counters, StatusReporter};
use fes_shared::config::Config;
use fes_shared::messages::{Calibration, Command, Estimate, Mode, Process, Sample, sample_flags};

/// Longest sleep between checks of the shutdown flag and the status timer.
const IDLE_WAIT: Duration = Duration::from_millis(100);

pub fn run(cfg: &Config, plan: Plan, rt: &RtReport, shutdown: &Shutdown) -> anyhow::Result<()> {
    let ipc = Ipc::open("controller", &cfg.session.namespace)?.with_wake(
        fes_runtime::ipc::Wake::from_config(&cfg.rt, cfg.device.wall_tick_ns()),
    );
    let samples = ipc.subscriber::<Sample>()?;
    let estimates = ipc.subscriber::<Estimate>()?;
    // Published just before the first calibrated estimate, and kept in history for a restarted
    // controller: drained before the estimates, never woken for.
    let calibrations = ipc.polled_subscriber::<Calibration>()?;
    // Refused when another controller already commands this namespace's acquisition.
    let commands = ipc.sole_publisher::<Command>()?;
    let mut status = StatusReporter::new(&ipc, Process::Controller, rt)?;

    let mut controller = Controller::new(plan);
    let estimate_wait_ns =
        (cfg.device.wall_tick_ns() as f64 * cfg.controller.estimate_wait_fraction) as u64;
    let mut latency = Latency::new();
    let mut counters = Counters::default();
    let mut pending: Option<Sample> = None;
    let mut late_estimates = 0u64;
    status.ready(&counters, &latency)?;
    info!(
        "answering samples; estimate wait {:.2} ms",
        estimate_wait_ns as f64 / 1e6
    );

    while !shutdown.requested() {
        let timeout = match &pending {
            Some(s) => Duration::from_nanos(
                (s.t_sample_ns + estimate_wait_ns).saturating_sub(monotonic_ns()),
            ),
            None => IDLE_WAIT,
        };
        wait_any(
            &[samples.listener(), estimates.listener()],
            timeout,
            ipc.wake(),
            // Only the estimate is on the critical path (the sample always comes first): with a
            // sample pending its estimate is due now, else when the next estimate is. Spinning
            // for samples too would put three spinners on a two-core machine.
            if pending.is_some() {
                None
            } else {
                estimates.next_due_ns()
            },
        )?;
        let woke = monotonic_ns();
        samples.clear_wakeups();
        estimates.clear_wakeups();

        while let Some(s) = samples.try_recv()? {
            if s.flags & sample_flags::FINAL != 0 {
                // Acquisition has stopped: the final sample answers no tick.
                continue;
            }
            if let Some(old) = pending.replace(s) {
                // A newer sample overtook one that never got its estimate: answer it without.
                publish(
                    &commands,
                    &mut controller,
                    &old,
                    None,
                    &mut latency,
                    &mut counters,
                    woke,
                )?;
            }
        }
        while let Some(c) = calibrations.try_recv()? {
            controller.calibrated(&c);
        }
        while let Some(e) = estimates.try_recv()? {
            match pending {
                Some(s) if s.seq == e.seq => {
                    publish(
                        &commands,
                        &mut controller,
                        &s,
                        Some(&e),
                        &mut latency,
                        &mut counters,
                        woke,
                    )?;
                    pending = None;
                }
                _ => late_estimates += 1,
            }
        }
        if let Some(s) = pending
            && monotonic_ns() >= s.t_sample_ns + estimate_wait_ns
        {
            if counters.dropped == 0 {
                warn!(
                    "estimate for tick {} late; commanding FES 0 (counted from now on)",
                    s.seq
                );
            }
            counters.dropped += 1;
            publish(
                &commands,
                &mut controller,
                &s,
                None,
                &mut latency,
                &mut counters,
                woke,
            )?;
            pending = None;
        }
        status.tick(monotonic_ns(), &counters, &latency)?;
    }

    info!(
        "{} commands, {} without estimate, {} estimates too late",
        counters.ticks, counters.dropped, late_estimates
    );
    for line in latency.report() {
        info!("latency {line}");
    }
    status.finish(&counters, &latency)?;
    Ok(())
}

fn publish(
    commands: &fes_runtime::ipc::Pub<Command>,
    controller: &mut Controller,
    sample: &Sample,
    estimate: Option<&Estimate>,
    latency: &mut Latency,
    counters: &mut Counters,
    woke: u64,
) -> anyhow::Result<()> {
    let before = (
        controller.assist().map(|a| a.fatigue().rests()),
        controller.last_mode(),
    );
    let cmd = controller.step(sample, estimate);
    let t_pub = commands.publish(cmd)?;
    log_changes(controller, before, &cmd);
    if let Some(e) = estimate {
        latency.record(Hop::EstimateToCommand, t_pub.saturating_sub(e.t_publish_ns));
    }
    latency.record(Hop::Compute, t_pub.saturating_sub(woke));
    counters.ticks += 1;
    counters.seq = sample.seq;
    counters.t_sample_ns = sample.t_sample_ns;
    Ok(())
}

/// Logs what a lab user needs to follow an assist session: its start and every FES rest
/// (state changes only; nothing per tick).
fn log_changes(
    controller: &Controller,
    (rests_before, mode_before): (Option<u32>, u32),
    cmd: &Command,
) {
    let Some(assist) = controller.assist() else {
        if rests_before.is_some() {
            warn!(
                "tick {}: the estimator lost its calibration (restarted?); calibrating again with the protocol, FES off until then",
                cmd.seq
            );
        }
        return;
    };
    let fatigue = assist.fatigue();
    match rests_before {
        None => info!(
            "assist started at tick {} (calibrated); FES share {:.2}",
            cmd.seq, cmd.fes_share
        ),
        Some(n) if fatigue.rests() > n => info!(
            "FES rest {} at tick {}: fatigue index {:.2}; the motor carries the exercise",
            fatigue.rests(),
            cmd.seq,
            fatigue.index()
        ),
        _ => {}
    }
    let safe = Mode::Safe as u32;
    if cmd.mode == safe && mode_before != safe {
        warn!(
            "tick {}: sensors unusable, safe mode (no FES, motor holds)",
            cmd.seq
        );
    } else if cmd.mode != safe && mode_before == safe {
        info!("tick {}: sensors usable again, assisting", cmd.seq);
    }
}
