//! The absolute-time tick loop: wake at `t0 + k * period`, read, publish Sample k, wait for
//! Command k until the next tick, settle it through the interlock ([`TickCore`]), apply.
//!
//! The loop owns only the waiting, the device and the ports; every decision is the core's.

use std::time::Duration;

use anyhow::Context;
use tracing::{info, warn};

use fes_acquisition_core::device::{Device, DeviceError, Drive};
use fes_acquisition_core::interlock::PublisherId;
use fes_acquisition_core::tick::{Received, TickCore};
use fes_runtime::clock::{monotonic_ns, sleep_until};
use fes_runtime::ipc::{Ipc, Pub, Sub};
use fes_runtime::latency::{Hop, Latency};
use fes_runtime::rt::RtReport;
use fes_runtime::shutdown::Shutdown;
use fes_runtime::status::{Counters, StatusReporter};
use fes_shared::config::Config;
use fes_shared::messages::{Command, Link, Process, Sample, link_flags};

/// Time between the process being ready and tick 0, so the first tick is not late (ns).
const START_DELAY_NS: u64 = 20_000_000;
/// Ticks between two reports of a board's link (one second at 100 Hz).
const LINK_REPORT_TICKS: u64 = 100;

/// The loop's ports and bookkeeping, apart from the core's decisions.
struct Ports<'a> {
    ipc: &'a Ipc,
    shutdown: &'a Shutdown,
    samples: Pub<Sample>,
    /// The board's link statistics, when the device is a board behind one.
    link: Option<Pub<Link>>,
    commands: Sub<Command>,
    status: StatusReporter,
    latency: Latency,
    counters: Counters,
    /// The last drive the loop applied stimulated.
    stimulating: bool,
}

impl Ports<'_> {
    /// Applies `drive` to the device. When it turns stimulation off, the moment (after the
    /// write) goes into the counters' `stim_off_ns` and a status goes out at once: whoever
    /// times a stop reads it there, not in the log.
    fn apply(&mut self, device: &mut dyn Device, drive: Drive) -> Result<(), DeviceError> {
        device.apply(drive)?;
        let was = std::mem::replace(&mut self.stimulating, drive.pw_us > 0.0);
        if was && !self.stimulating {
            self.counters.stim_off_ns = monotonic_ns();
            if let Err(e) = self.status.now(&self.counters, &self.latency) {
                warn!("could not publish the status of a stop: {e}");
            }
        }
        Ok(())
    }
}

pub fn run(
    cfg: &Config,
    mut device: Box<dyn Device>,
    rt: &RtReport,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let ipc = Ipc::open("acquisition", &cfg.session.namespace)?.with_wake(
        fes_runtime::ipc::Wake::from_config(&cfg.rt, cfg.device.wall_tick_ns()),
    );
    // Refused when another acquisition publishes samples in this namespace.
    let samples = ipc.sole_publisher::<Sample>()?;
    let commands = ipc.subscriber::<Command>()?;
    let status = StatusReporter::new(&ipc, Process::Acquisition, rt)?;
    let link = match device.link_report() {
        Some(_) => Some(ipc.publisher::<Link>()?),
        None => None,
    };
    let mut ports = Ports {
        ipc: &ipc,
        shutdown,
        samples,
        link,
        commands,
        status,
        latency: Latency::new(),
        counters: Counters::default(),
        stimulating: false,
    };
    let mut core = TickCore::new(cfg, device.simulated());

    // Nothing is applied before the first valid commands arm the interlock.
    ports
        .apply(device.as_mut(), Drive::default())
        .context("device: initial safe state")?;
    ports.status.ready(&ports.counters, &ports.latency)?;
    info!(
        "ticking every {:.3} ms wall (time scale {}), namespace '{}'",
        cfg.device.wall_tick_ns() as f64 / 1e6,
        cfg.device.time_scale,
        cfg.session.namespace
    );

    // The loop runs under catch_unwind so that even a panic in it (a bug) reaches the line that
    // turns stimulation off before the process goes down.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        tick_until_stopped(cfg, &mut core, device.as_mut(), &mut ports, shutdown)
    }));

    let (off, final_sent, stopped_at) = stop_stimulation(&mut core, device.as_mut(), &mut ports);
    let result = match result {
        Ok(r) => r,
        Err(panic) => {
            // Stimulation is off (or the device is beyond reach); report the bug itself.
            drop((off, final_sent));
            std::panic::resume_unwind(panic);
        }
    };
    let c = &ports.counters;
    info!(
        "stimulation off at t_mono_ns={stopped_at}; {} ticks, {} deadline misses, {} late wake-ups, {} interlock trips, {} foreign commands",
        c.ticks,
        c.deadline_misses,
        c.late_wakeups,
        c.interlock_trips,
        core.interlock().foreign_commands()
    );
    if let Err(e) = &final_sent {
        warn!("could not publish the final sample: {e}");
    }
    for line in ports.latency.report() {
        info!("latency {line}");
    }
    ports.status.finish(&ports.counters, &ports.latency)?;
    off.context("device: stimulation off at shutdown")?;
    result
}

/// Rule 4: stimulation off before anything else shuts down, also after an error or a panic;
/// then the board's STOP, and the final sample (the recording's proof that stimulation went
/// off) with the link's final report. Returns the stop's outcome, the final sample's, and when
/// stimulation went off (monotonic ns).
fn stop_stimulation(
    core: &mut TickCore,
    device: &mut dyn Device,
    ports: &mut Ports,
) -> (
    Result<(), DeviceError>,
    Result<u64, fes_runtime::ipc::IpcError>,
    u64,
) {
    let off = device.apply(core.shutdown());
    // A board also gets its explicit STOP; its own watchdog covers a failure of this one.
    if let Err(e) = device.stop() {
        warn!("device stop after the shutdown drive: {e}");
    }
    let stopped_at = monotonic_ns();
    // No status of its own here (it would come between the stop and the final sample, outside
    // the panic guard): the final status carries the moment.
    if off.is_ok() && std::mem::take(&mut ports.stimulating) {
        ports.counters.stim_off_ns = stopped_at;
    }
    // Best effort: after an IPC failure there may be nobody to send it to.
    let final_sent = ports.samples.publish(core.final_sample(stopped_at));
    if let (Some(link), Some(mut report)) = (&ports.link, device.link_report()) {
        report.flags |= link_flags::FINAL;
        if let Err(e) = link.publish(report) {
            warn!("could not publish the link's final report: {e}");
        }
    }
    (off, final_sent, stopped_at)
}

fn tick_until_stopped(
    cfg: &Config,
    core: &mut TickCore,
    device: &mut dyn Device,
    ports: &mut Ports,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let period = cfg.device.wall_tick_ns();
    let t0 = monotonic_ns() + START_DELAY_NS;
    // A board on its own timer paces the loop (docs/design.md): its Reading's arrival is the
    // tick's wake time, and the command deadline runs from it.
    let paced = device.paced_by_device();
    for k in 0u64.. {
        let mut scheduled = t0 + k * period;
        let mut paced_reading = None;
        if paced {
            paced_reading = Some(device.read().context("device read")?);
            scheduled = monotonic_ns();
        } else {
            sleep_until(scheduled);
        }
        let wake = monotonic_ns();
        if shutdown.requested() {
            break;
        }
        if !paced {
            ports.latency.record(Hop::TickJitter, wake - scheduled);
        }

        let reading = match paced_reading {
            Some(r) => r,
            None => device.read().context("device read")?,
        };
        let (sample, stop) = core.sense(k, wake, &reading);
        if let Some(drive) = stop {
            ports
                .apply(device, drive)
                .context("device: stop on sensor fault")?;
        }
        let t_pub = ports.samples.publish(sample)?;
        ports.latency.record(Hop::Compute, t_pub - wake);

        // Command k is due before tick k+1. If the OS woke us late, the chain still gets half
        // a period to answer, so a stall costs the ticks it covers and no more.
        let deadline = scheduled + period;
        if wake - scheduled > period / 2 {
            ports.counters.late_wakeups += 1;
        }
        let until = deadline.max(wake + period / 2);
        let received = wait_settling_watchdog(cfg, core, device, ports, k, until)?;
        if shutdown.requested() {
            // SIGTERM while waiting: stop now, not at the next tick.
            break;
        }
        let now = monotonic_ns();
        let settled = core.settle(now, deadline, received.as_ref(), &reading);
        ports
            .apply(device, settled.verdict.drive)
            .context("device write")?;
        report_tick(core, device, ports, &settled, k, wake, now)?;
    }
    Ok(())
}

/// What a settled tick leaves behind: the log line of a trip or a re-arm, the end-to-end
/// latency, the counters, the 1 Hz status and, every second, the link's report.
fn report_tick(
    core: &TickCore,
    device: &dyn Device,
    ports: &mut Ports,
    settled: &fes_acquisition_core::tick::Settled,
    k: u64,
    wake: u64,
    now: u64,
) -> anyhow::Result<()> {
    if settled.verdict.newly_tripped {
        // The stamp (monotonic, after the device write) lets people time the stop.
        warn!(
            "interlock tripped at tick {k}: {}; stimulation off at t_mono_ns={}",
            settled.verdict.reason.describe(),
            monotonic_ns()
        );
    } else if settled.rearmed {
        info!("interlock armed at tick {k}: valid commands");
    }
    if let Some(l) = settled.latency_ns {
        ports.latency.record(Hop::EndToEnd, l);
    }
    let c = &mut ports.counters;
    c.deadline_misses += u64::from(settled.deadline_missed);
    c.seq = k;
    c.t_sample_ns = wake;
    c.ticks = k + 1;
    c.interlock_trips = core.interlock().trips();
    ports.status.tick(now, &ports.counters, &ports.latency)?;
    if k % LINK_REPORT_TICKS == 0
        && let (Some(link), Some(report)) = (&ports.link, device.link_report())
    {
        link.publish(report)?;
    }
    Ok(())
}

/// Waits for the answer to Sample k until `until_ns`. Rule 3 at once: if the watchdog expires
/// while stimulating and waiting, stimulation stops at that moment, and the core latches the
/// trip, so an answer that arrives later in the tick does not resume it.
fn wait_settling_watchdog(
    cfg: &Config,
    core: &mut TickCore,
    device: &mut dyn Device,
    ports: &mut Ports,
    k: u64,
    until_ns: u64,
) -> anyhow::Result<Option<Received>> {
    if let Some(expiry) = core.watchdog_deadline_ns().filter(|e| *e < until_ns) {
        if let Some(r) = wait_for_command(ports, core, k, expiry)? {
            return Ok(Some(r));
        }
        let (drive, _) = core.watchdog_stop(monotonic_ns());
        ports
            .apply(device, drive)
            .context("device: stop on watchdog")?;
        warn!(
            "stimulation off at t_mono_ns={}: no valid command for {} ms (tick {k})",
            monotonic_ns(),
            cfg.safety.watchdog_ms
        );
    }
    wait_for_command(ports, core, k, until_ns)
}

/// Waits for the pinned controller's Command `k` until `until_ns`, or returns at once a command
/// from any other publisher while the pinned one lives (the interlock rejects it and trips).
/// A pinned controller that has gone (a restarted one takes its place) is released: the new one
/// arms the interlock from 0. Older commands of the controller (answers that came late) are
/// discarded.
fn wait_for_command(
    ports: &Ports,
    core: &mut TickCore,
    k: u64,
    until_ns: u64,
) -> anyhow::Result<Option<Received>> {
    wait_for(
        &ports.commands,
        until_ns,
        Some(ports.shutdown),
        |received| {
            let publisher = received.publisher;
            match core.interlock().pinned_publisher() {
                Some(p) if p != publisher => {
                    if pinned_is_gone(ports.ipc, p)? {
                        info!(
                            "the session's controller is gone; a new one must arm the interlock from 0"
                        );
                        core.release_controller();
                        Ok(received.command.seq == k)
                    } else {
                        warn!(
                            "command from publisher {publisher:#x}, not the session's controller {p:#x}: rejected"
                        );
                        Ok(true)
                    }
                }
                _ => Ok(received.command.seq == k),
            }
        },
    )
}

/// Receives commands until `accept` takes one, `until_ns` (monotonic) passes or a shutdown is
/// requested. The replay source waits the same way.
pub(crate) fn wait_for(
    commands: &Sub<Command>,
    until_ns: u64,
    shutdown: Option<&Shutdown>,
    mut accept: impl FnMut(&Received) -> anyhow::Result<bool>,
) -> anyhow::Result<Option<Received>> {
    loop {
        if shutdown.is_some_and(Shutdown::requested) {
            return Ok(None);
        }
        while let Some((command, publisher)) = commands.try_recv_with_origin()? {
            let received = Received {
                command,
                publisher,
                arrived_ns: monotonic_ns(),
            };
            if accept(&received)? {
                return Ok(Some(received));
            }
        }
        let now = monotonic_ns();
        if now >= until_ns {
            return Ok(None);
        }
        commands.wait_answer(Duration::from_nanos(until_ns - now))?;
    }
}

/// True when the pinned controller's publisher has left the command topic (its node died and
/// was cleaned up, or it shut down). Only on the rare path of a command from someone else.
fn pinned_is_gone(ipc: &Ipc, pinned: PublisherId) -> anyhow::Result<bool> {
    Ok(!ipc.publisher_ids::<Command>()?.contains(&pinned))
}
