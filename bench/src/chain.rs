//! The raw baseline: three bare processes A -> B -> C -> A with the pipeline's payloads and the
//! pipeline's wake-up mechanism (iceoryx2 publish-subscribe, an event per message, ppoll on the
//! listener), and nothing else. A ticks like acquisition; B answers each Sample with an Estimate,
//! C each Estimate with a Command. Each node writes its latencies (ns, little-endian u64) and its
//! CPU time to `<out>/<role>.lat` when it stops.

use std::path::Path;
use std::time::Duration;

use fes_runtime::clock::{monotonic_ns, process_cpu_ns, sleep_until};
use fes_runtime::ipc::Ipc;
use fes_runtime::latency::Latency;
use fes_runtime::shutdown::Shutdown;
use fes_runtime::status::{Counters, StatusReporter};
use fes_shared::config::{Rt, WakeMode};
use fes_shared::messages::{Command, Estimate, Process, Sample};

/// What a node measured.
#[derive(Debug, Default)]
pub struct NodeResult {
    pub latencies_ns: Vec<u64>,
    pub misses: u64,
    pub ticks: u64,
    pub cpu_ns: u64,
    pub uptime_ns: u64,
}

fn save(out: &Path, role: &str, r: &NodeResult) -> anyhow::Result<()> {
    let mut bytes = Vec::with_capacity(8 * (r.latencies_ns.len() + 4));
    for v in [r.misses, r.ticks, r.cpu_ns, r.uptime_ns]
        .iter()
        .chain(&r.latencies_ns)
    {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(out.join(format!("{role}.lat")), bytes)?;
    Ok(())
}

pub fn load(out: &Path, role: &str) -> anyhow::Result<NodeResult> {
    let bytes = std::fs::read(out.join(format!("{role}.lat")))?;
    let v: Vec<u64> = bytes
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    anyhow::ensure!(v.len() >= 4, "{role}.lat is truncated");
    Ok(NodeResult {
        misses: v[0],
        ticks: v[1],
        cpu_ns: v[2],
        uptime_ns: v[3],
        latencies_ns: v[4..].to_vec(),
    })
}

/// Runs one node of the chain until SIGTERM (B, C) or for `ticks` ticks (A).
pub fn run_node(
    role: &str,
    namespace: &str,
    wall_tick_ns: u64,
    ticks: u64,
    rt: bool,
    wake: WakeMode,
    out: &Path,
) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let rt_cfg = Rt {
        enabled: rt,
        wake,
        ..Rt::default()
    };
    let (process, prt) = match role {
        "a" => (Process::Acquisition, &rt_cfg.acquisition),
        "b" => (Process::Estimator, &rt_cfg.estimator),
        _ => (Process::Controller, &rt_cfg.controller),
    };
    let report = fes_runtime::rt::setup(&rt_cfg, prt);
    let ipc = Ipc::open(&format!("chain_{role}"), namespace)?
        .with_wake(fes_runtime::ipc::Wake::from_config(&rt_cfg, wall_tick_ns));
    let start = monotonic_ns();
    let mut r = NodeResult {
        latencies_ns: Vec::with_capacity(ticks as usize + 16),
        ..NodeResult::default()
    };
    let idle = Duration::from_millis(100);
    match role {
        "a" => {
            let samples = ipc.publisher::<Sample>()?;
            let commands = ipc.subscriber::<Command>()?;
            let mut status = StatusReporter::new(&ipc, process, &report)?;
            status.ready(&Counters::default(), &Latency::new())?;
            let t0 = monotonic_ns() + 20_000_000;
            for k in 0..ticks {
                let scheduled = t0 + k * wall_tick_ns;
                sleep_until(scheduled);
                if shutdown.requested() {
                    break;
                }
                let wake = monotonic_ns();
                samples.publish(Sample {
                    seq: k,
                    t_sample_ns: wake,
                    ..Sample::default()
                })?;
                let (deadline, until) = (
                    scheduled + wall_tick_ns,
                    (scheduled + wall_tick_ns).max(wake + wall_tick_ns / 2),
                );
                let mut got = None;
                while got.is_none() {
                    while let Some(c) = commands.try_recv()? {
                        if c.seq == k {
                            got = Some(monotonic_ns());
                        }
                    }
                    let now = monotonic_ns();
                    if got.is_some() || now >= until {
                        break;
                    }
                    commands.wait_answer(Duration::from_nanos(until - now))?;
                }
                match got {
                    Some(t) if t <= deadline => r.latencies_ns.push(t - wake),
                    Some(t) => {
                        r.latencies_ns.push(t - wake);
                        r.misses += 1;
                    }
                    None => r.misses += 1,
                }
                r.ticks += 1;
            }
        }
        "b" => {
            let samples = ipc.subscriber::<Sample>()?;
            let estimates = ipc.publisher::<Estimate>()?;
            let mut status = StatusReporter::new(&ipc, process, &report)?;
            status.ready(&Counters::default(), &Latency::new())?;
            while !shutdown.requested() {
                samples.wait(idle)?;
                while let Some(s) = samples.try_recv()? {
                    let t = estimates.publish(Estimate {
                        seq: s.seq,
                        t_sample_ns: s.t_sample_ns,
                        ..Estimate::default()
                    })?;
                    r.latencies_ns.push(t - s.t_sample_ns);
                    r.ticks += 1;
                }
            }
        }
        _ => {
            let estimates = ipc.subscriber::<Estimate>()?;
            let commands = ipc.publisher::<Command>()?;
            let mut status = StatusReporter::new(&ipc, process, &report)?;
            status.ready(&Counters::default(), &Latency::new())?;
            while !shutdown.requested() {
                estimates.wait(idle)?;
                while let Some(e) = estimates.try_recv()? {
                    let t = commands.publish(Command {
                        seq: e.seq,
                        t_sample_ns: e.t_sample_ns,
                        ..Command::default()
                    })?;
                    r.latencies_ns.push(t - e.t_publish_ns);
                    r.ticks += 1;
                }
            }
        }
    }
    r.cpu_ns = process_cpu_ns();
    r.uptime_ns = monotonic_ns() - start;
    save(out, role, &r)
}
