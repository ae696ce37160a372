//! The raw baseline: three bare processes A -> B -> C -> A with the pipeline's payloads and the
//! pipeline's wake-up mechanism (iceoryx2 publish-subscribe, an event per message, ppoll on the
//! listener), and nothing else. A ticks like acquisition; B answers each Sample with an Estimate,
//! C each Estimate with a Command. Each node writes its latencies (ns, little-endian u64) and its
//! CPU time to `<out>/<role>.lat` when it stops.

use std::path::Path;
use std::time::Duration;

use fes_runtime::clock::{monotonic_ns, process_cpu_ns, sleep_until};
use fes_runtime::ipc::{Ipc, Pub, Sub, Topic};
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

/// Node A: publishes sample k every `wall_tick_ns` and waits for command k until the tick's
/// deadline (or half a period after a late wake-up), as acquisition does; counts the misses.
fn drive_chain(
    samples: &Pub<Sample>,
    commands: &Sub<Command>,
    shutdown: &Shutdown,
    wall_tick_ns: u64,
    ticks: u64,
    r: &mut NodeResult,
) -> anyhow::Result<()> {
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
        let deadline = scheduled + wall_tick_ns;
        let until = deadline.max(wake + wall_tick_ns / 2);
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
        if let Some(t) = got {
            r.latencies_ns.push(t - wake);
        }
        if got.is_none_or(|t| t > deadline) {
            r.misses += 1;
        }
        r.ticks += 1;
    }
    Ok(())
}

/// Nodes B and C: answer every message at once until SIGTERM. `answer` gives the reply and the
/// stamp its hop is measured from (the sample's for B, the estimate's publish for C, as the
/// pipeline's hops are).
fn relay<I: Topic, O: Topic>(
    input: &Sub<I>,
    output: &Pub<O>,
    shutdown: &Shutdown,
    r: &mut NodeResult,
    answer: impl Fn(&I) -> (O, u64),
) -> anyhow::Result<()> {
    while !shutdown.requested() {
        input.wait(Duration::from_millis(100))?;
        while let Some(m) = input.try_recv()? {
            let (reply, from_ns) = answer(&m);
            let t = output.publish(reply)?;
            r.latencies_ns.push(t - from_ns);
            r.ticks += 1;
        }
    }
    Ok(())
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
    // The three stand-ins are all fes-bench: trust the benchmark's children by PID, any binary.
    let ipc = Ipc::open_trusting(
        &format!("chain_{role}"),
        namespace,
        fes_runtime::trust::Trust::siblings().any_binary(),
    )?
    .with_wake(fes_runtime::ipc::Wake::from_config(&rt_cfg, wall_tick_ns));
    let start = monotonic_ns();
    let mut r = NodeResult {
        latencies_ns: Vec::with_capacity(ticks as usize + 16),
        ..NodeResult::default()
    };
    let mut status = StatusReporter::new(&ipc, process, &report)?;
    match role {
        "a" => {
            let samples = ipc.publisher::<Sample>()?;
            let commands = ipc.subscriber::<Command>()?;
            status.ready(&Counters::default(), &Latency::new())?;
            drive_chain(&samples, &commands, &shutdown, wall_tick_ns, ticks, &mut r)?;
        }
        "b" => {
            let samples = ipc.subscriber::<Sample>()?;
            let estimates = ipc.publisher::<Estimate>()?;
            status.ready(&Counters::default(), &Latency::new())?;
            relay(&samples, &estimates, &shutdown, &mut r, |s| {
                let e = Estimate {
                    seq: s.seq,
                    t_sample_ns: s.t_sample_ns,
                    ..Estimate::default()
                };
                (e, s.t_sample_ns)
            })?;
        }
        _ => {
            let estimates = ipc.subscriber::<Estimate>()?;
            let commands = ipc.publisher::<Command>()?;
            status.ready(&Counters::default(), &Latency::new())?;
            relay(&estimates, &commands, &shutdown, &mut r, |e| {
                let c = Command {
                    seq: e.seq,
                    t_sample_ns: e.t_sample_ns,
                    ..Command::default()
                };
                (c, e.t_publish_ns)
            })?;
        }
    }
    r.cpu_ns = process_cpu_ns();
    r.uptime_ns = monotonic_ns() - start;
    save(out, role, &r)
}
