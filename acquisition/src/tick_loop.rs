//! The absolute-time tick loop: wake at `t0 + k * period`, read, publish Sample k, wait for
//! Command k until the next tick, pass it through the interlock, apply.

use std::time::Duration;

use anyhow::Context;
use tracing::{info, warn};

use fes_acquisition::device::{Device, Drive};
use fes_acquisition::interlock::{Interlock, Limits, Reason};
use fes_acquisition::torque::MeasuredTorque;
use fes_shared::clock::{monotonic_ns, sleep_until};
use fes_shared::config::Config;
use fes_shared::ipc::{Ipc, Sub};
use fes_shared::latency::{Hop, Latency};
use fes_shared::messages::{Command, Process, Sample, sample_flags};
use fes_shared::rt::RtReport;
use fes_shared::shutdown::Shutdown;
use fes_shared::status::{Counters, StatusReporter};

/// Time between the process being ready and tick 0, so the first tick is not late (ns).
const START_DELAY_NS: u64 = 20_000_000;

pub fn run(
    cfg: &Config,
    mut device: Box<dyn Device>,
    rt: &RtReport,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let ipc = Ipc::open("acquisition", &cfg.session.namespace)?
        .with_wake(cfg.rt.wake(cfg.device.wall_tick_ns()));
    let samples = ipc.publisher::<Sample>()?;
    let commands = ipc.subscriber::<Command>()?;
    let mut status = StatusReporter::new(&ipc, Process::Acquisition, rt)?;

    let mut eq6 = MeasuredTorque::new(&cfg.subject);
    let mut interlock = Interlock::new(Limits::from_config(&cfg.safety));
    let mut latency = Latency::new();
    let mut counters = Counters::default();
    let period = cfg.device.wall_tick_ns();
    let simulated = if device.simulated() {
        sample_flags::SIMULATED
    } else {
        0
    };

    // Nothing is applied before the first valid commands arm the interlock.
    device
        .apply(Drive::default())
        .context("device: initial safe state")?;
    status.ready(&counters, &latency)?;
    info!(
        "ticking every {:.3} ms wall (time scale {}), namespace '{}'",
        period as f64 / 1e6,
        cfg.device.time_scale,
        cfg.session.namespace
    );

    let mut applied = Drive::default();
    let mut state_flags = 0u32;
    let mut reason = Reason::NotArmed;
    let mut last_latency_ns = 0u64;
    let t0 = monotonic_ns() + START_DELAY_NS;

    // The loop runs under catch_unwind so that even a panic in it (a bug) reaches the line that
    // turns stimulation off before the process goes down.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(
        || -> anyhow::Result<()> {
            for k in 0u64.. {
                let scheduled = t0 + k * period;
                sleep_until(scheduled);
                let wake = monotonic_ns();
                if shutdown.requested() {
                    break;
                }
                latency.record(Hop::TickJitter, wake - scheduled);

                let reading = device.read().context("device read")?;
                if !interlock.sensor_plausible(&reading) && applied != Drive::default() {
                    // Do not wait for the controller: stimulation off and the motor holding now;
                    // the interlock flags it below.
                    applied = Drive::default();
                    device
                        .apply(applied)
                        .context("device: stop on sensor fault")?;
                }
                let t = eq6.step(&reading);
                let mut flags = simulated | state_flags;
                if applied.pw_us > 0.0 {
                    flags |= sample_flags::STIMULATING;
                }
                let sample = Sample {
                    seq: k,
                    t_sample_ns: wake,
                    t_publish_ns: 0,
                    pw_us: applied.pw_us,
                    elbow_rad: reading.elbow_rad,
                    sea_deflection_rad: reading.sea_deflection_rad,
                    tau_g_nm: t.tau_g_nm,
                    tau_a_nm: t.tau_a_nm,
                    z_nm: t.z_nm,
                    motor_nm: applied.motor.torque_nm(),
                    tau_fes_true_nm: reading.tau_fes_true_nm,
                    command_latency_ns: last_latency_ns,
                    flags,
                    trip_reason: reason as u32,
                };
                let t_pub = samples.publish(sample)?;
                latency.record(Hop::Compute, t_pub - wake);

                // Command k is due before tick k+1. If the OS woke us late, the chain still gets half
                // a period to answer, so a stall costs the ticks it covers and no more.
                let deadline = scheduled + period;
                let late_wakeup = wake - scheduled > period / 2;
                if late_wakeup {
                    counters.late_wakeups += 1;
                }
                let until = deadline.max(wake + period / 2);
                let mut command = None;
                // Rule 3 at once: if the watchdog expires while we wait, stimulation stops at
                // that moment; the verdict below then trips the interlock.
                if applied.pw_us > 0.0
                    && let Some(expiry) = interlock.watchdog_expiry_ns()
                    && expiry < until
                {
                    command = wait_for_command(&commands, k, expiry)?;
                    if command.is_none() {
                        applied.pw_us = 0.0;
                        device.apply(applied).context("device: stop on watchdog")?;
                        warn!(
                            "stimulation off at t_mono_ns={}: no valid command for {} ms (tick {k})",
                            monotonic_ns(),
                            cfg.safety.watchdog_ms
                        );
                    }
                }
                if command.is_none() {
                    command = wait_for_command(&commands, k, until)?;
                }
                let now = monotonic_ns();
                state_flags = 0;
                last_latency_ns = 0;
                if let Some((c, arrived)) = &command {
                    last_latency_ns = arrived.saturating_sub(c.t_sample_ns);
                    latency.record(Hop::EndToEnd, last_latency_ns);
                }
                if command
                    .as_ref()
                    .is_none_or(|(_, arrived)| *arrived > deadline)
                {
                    counters.deadline_misses += 1;
                    state_flags |= sample_flags::DEADLINE_MISSED;
                }

                let verdict = interlock.step(now, command.as_ref().map(|(c, _)| c), &reading);
                device.apply(verdict.drive).context("device write")?;
                if verdict.newly_tripped {
                    // The stamp (monotonic, after the device write) lets tests time the stop.
                    warn!(
                        "interlock tripped at tick {k}: {}; stimulation off at t_mono_ns={}",
                        verdict.reason.describe(),
                        monotonic_ns()
                    );
                } else if reason != Reason::None && verdict.reason == Reason::None {
                    info!("interlock armed at tick {k}: valid commands");
                }
                applied = verdict.drive;
                reason = verdict.reason;
                state_flags |= verdict.flags;

                counters.seq = k;
                counters.t_sample_ns = wake;
                counters.ticks = k + 1;
                counters.interlock_trips = interlock.trips();
                status.tick(now, &counters, &latency)?;
            }
            Ok(())
        },
    ));

    // Rule 4: stimulation off before anything else shuts down, also after an error or a panic.
    let off = device.apply(interlock.shutdown());
    let result = match result {
        Ok(r) => r,
        Err(panic) => {
            // Stimulation is off (or the device is beyond reach); report the bug itself.
            drop(off);
            std::panic::resume_unwind(panic);
        }
    };
    info!(
        "stimulation off; {} ticks, {} deadline misses, {} late wake-ups, {} interlock trips",
        counters.ticks, counters.deadline_misses, counters.late_wakeups, counters.interlock_trips
    );
    for line in latency.report() {
        info!("latency {line}");
    }
    status.finish(&counters, &latency)?;
    off.context("device: stimulation off at shutdown")?;
    result
}

/// Waits for Command `k` until `until_ns`; returns it with its arrival time. Older commands
/// (answers to earlier ticks that came late) are discarded. The replay source waits the same way.
pub(crate) fn wait_for_command(
    commands: &Sub<Command>,
    k: u64,
    until_ns: u64,
) -> anyhow::Result<Option<(Command, u64)>> {
    loop {
        while let Some(c) = commands.try_recv()? {
            if c.seq == k {
                return Ok(Some((c, monotonic_ns())));
            }
        }
        let now = monotonic_ns();
        if now >= until_ns {
            return Ok(None);
        }
        commands.wait_answer(Duration::from_nanos(until_ns - now))?;
    }
}
