//! The live controller: sleep on sample and estimate events; publish Command k as soon as
//! Estimate k is in, or without it (FES 0) once the estimator has had its share of the tick.

use std::time::Duration;

use tracing::{info, warn};

use fes_controller_core::control::{Controller, Plan};
use fes_runtime::clock::monotonic_ns;
use fes_runtime::ipc::{Ipc, Pub, wait_any};
use fes_runtime::latency::{Hop, Latency};
use fes_runtime::rt::RtReport;
use fes_runtime::shutdown::Shutdown;
use fes_runtime::status::{Counters, StatusReporter};
use fes_shared::config::Config;
use fes_shared::messages::{Calibration, Command, Estimate, Mode, Process, Sample, sample_flags};

/// Longest sleep between checks of the shutdown flag and the status timer.
const IDLE_WAIT: Duration = Duration::from_millis(100);

/// The controller's side of one tick: its pure core, and the port and counters its answers go
/// through.
struct Answers {
    controller: Controller,
    commands: Pub<Command>,
    latency: Latency,
    counters: Counters,
    /// The sample whose estimate has not come yet.
    pending: Option<Sample>,
    late_estimates: u64,
}

impl Answers {
    /// Answers `sample` with a command: with its estimate, or without (FES 0).
    fn publish(
        &mut self,
        sample: &Sample,
        estimate: Option<&Estimate>,
        woke: u64,
    ) -> anyhow::Result<()> {
        let c = &mut self.controller;
        let before = (c.assist().map(|a| a.fatigue().rests()), c.last_mode());
        let cmd = c.step(sample, estimate);
        let t_pub = self.commands.publish(cmd)?;
        log_changes(c, before, &cmd);
        if let Some(e) = estimate {
            self.latency
                .record(Hop::EstimateToCommand, t_pub.saturating_sub(e.t_publish_ns));
        }
        self.latency
            .record(Hop::Compute, t_pub.saturating_sub(woke));
        self.counters.ticks += 1;
        self.counters.seq = sample.seq;
        self.counters.t_sample_ns = sample.t_sample_ns;
        Ok(())
    }

    /// A new sample; one that overtook a sample still waiting for its estimate answers that one
    /// without it.
    fn sample(&mut self, s: Sample, woke: u64) -> anyhow::Result<()> {
        if let Some(old) = self.pending.replace(s) {
            self.publish(&old, None, woke)?;
        }
        Ok(())
    }

    /// An estimate: answers its sample, or counts it as too late.
    fn estimate(&mut self, e: &Estimate, woke: u64) -> anyhow::Result<()> {
        match self.pending {
            Some(s) if s.seq == e.seq => {
                self.publish(&s, Some(e), woke)?;
                self.pending = None;
            }
            _ => self.late_estimates += 1,
        }
        Ok(())
    }

    /// Answers the pending sample without its estimate once the estimator's share of the tick
    /// is over.
    fn give_up_waiting(&mut self, estimate_wait_ns: u64, woke: u64) -> anyhow::Result<()> {
        if let Some(s) = self.pending
            && monotonic_ns() >= s.t_sample_ns + estimate_wait_ns
        {
            if self.counters.dropped == 0 {
                warn!(
                    "estimate for tick {} late; commanding FES 0 (counted from now on)",
                    s.seq
                );
            }
            self.counters.dropped += 1;
            self.publish(&s, None, woke)?;
            self.pending = None;
        }
        Ok(())
    }
}

pub fn run(cfg: &Config, plan: Plan, rt: &RtReport, shutdown: &Shutdown) -> anyhow::Result<()> {
    let ipc = Ipc::open("controller", &cfg.session.namespace)?.with_wake(
        fes_runtime::ipc::Wake::from_config(&cfg.rt, cfg.device.wall_tick_ns()),
    );
    let samples = ipc.subscriber::<Sample>()?;
    let estimates = ipc.subscriber::<Estimate>()?;
    // Published just before the first calibrated estimate, and kept in history for a restarted
    // controller: drained before the estimates, never woken for.
    let calibrations = ipc.polled_subscriber::<Calibration>()?;
    let mut status = StatusReporter::new(&ipc, Process::Controller, rt)?;
    let mut a = Answers {
        controller: Controller::new(plan),
        // Refused when another controller already commands this namespace's acquisition.
        commands: ipc.sole_publisher::<Command>()?,
        latency: Latency::new(),
        counters: Counters::default(),
        pending: None,
        late_estimates: 0,
    };
    let estimate_wait_ns =
        (cfg.device.wall_tick_ns() as f64 * cfg.controller.estimate_wait_fraction) as u64;
    status.ready(&a.counters, &a.latency)?;
    info!(
        "answering samples; estimate wait {:.2} ms",
        estimate_wait_ns as f64 / 1e6
    );

    while !shutdown.requested() {
        let timeout = match &a.pending {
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
            if a.pending.is_some() {
                None
            } else {
                estimates.next_due_ns()
            },
        )?;
        let woke = monotonic_ns();
        samples.clear_wakeups();
        estimates.clear_wakeups();

        while let Some(s) = samples.try_recv()? {
            // The final sample (acquisition has stopped) answers no tick.
            if s.flags & sample_flags::FINAL == 0 {
                a.sample(s, woke)?;
            }
        }
        while let Some(c) = calibrations.try_recv()? {
            a.controller.calibrated(&c);
        }
        while let Some(e) = estimates.try_recv()? {
            a.estimate(&e, woke)?;
        }
        a.give_up_waiting(estimate_wait_ns, woke)?;
        status.tick(monotonic_ns(), &a.counters, &a.latency)?;
    }

    info!(
        "{} commands, {} without estimate, {} estimates too late",
        a.counters.ticks, a.counters.dropped, a.late_estimates
    );
    for line in a.latency.report() {
        info!("latency {line}");
    }
    status.finish(&a.counters, &a.latency)?;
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
