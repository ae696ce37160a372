//! `fes-rogue`: a process that is not the session's, publishing on its topics. For the trust
//! tests: what a leftover of a crashed session, a test tool or a second launch would send.
//!
//! It answers every sample acquisition publishes (or, with `--busy`, polls for them without
//! sleeping) with a forged message on `--topic`, until `--count` messages are out or
//! `--seconds` have passed, then exits 0 and prints how many it sent.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use fes_runtime::ipc::Ipc;
use fes_runtime::trust::Trust;
use fes_shared::messages::{
    Calibration, Command, Estimate, Mode, Process, Sample, Status, sample_flags, status_flags,
};

const USAGE: &str = "usage: fes-rogue --namespace NS --topic command|estimate|sample|status|calibration [--pw US] [--mode protocol|assist] [--count N] [--seconds S] [--busy] [--flood] [--session-of PID]\n  --flood  commands in a tight loop, not one per sample\n  --session-of PID  the session it answers is PID's children (a launcher's); default: its own siblings";

#[derive(Debug)]
struct Args {
    namespace: String,
    topic: String,
    pw_us: f64,
    mode: Mode,
    count: u64,
    seconds: f64,
    busy: bool,
    flood: bool,
    session_of: Option<u32>,
}

fn parse() -> anyhow::Result<Args> {
    let mut a = Args {
        namespace: String::new(),
        topic: String::new(),
        pw_us: 300.0,
        mode: Mode::Protocol,
        count: u64::MAX,
        seconds: f64::INFINITY,
        busy: false,
        flood: false,
        session_of: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().with_context(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--namespace" => a.namespace = value()?,
            "--topic" => a.topic = value()?,
            "--pw" => a.pw_us = value()?.parse()?,
            "--mode" => {
                a.mode = match value()?.as_str() {
                    "protocol" => Mode::Protocol,
                    "assist" => Mode::Assist,
                    m => bail!("unknown mode {m}\n{USAGE}"),
                }
            }
            "--count" => a.count = value()?.parse()?,
            "--seconds" => a.seconds = value()?.parse()?,
            "--busy" => a.busy = true,
            "--flood" => a.flood = true,
            "--session-of" => a.session_of = Some(value()?.parse()?),
            "--help" | "-h" => {
                println!("{USAGE}");
                std::process::exit(0);
            }
            f => bail!("unknown argument {f}\n{USAGE}"),
        }
    }
    if a.namespace.is_empty() || a.topic.is_empty() {
        bail!("{USAGE}");
    }
    Ok(a)
}

/// A command for `s` in every field, with the rogue's pulse width and mode.
fn forged_command(s: &Sample, a: &Args) -> Command {
    Command {
        seq: s.seq,
        t_sample_ns: s.t_sample_ns,
        pw_us: a.pw_us,
        mode: a.mode as u32,
        ..Command::default()
    }
}

/// A calibrated estimate of a strong muscle: assist would start at once on it.
fn forged_estimate(s: &Sample) -> Estimate {
    let x = [4.0, 0.05, 0.0, 100.0];
    Estimate {
        seq: s.seq,
        t_sample_ns: s.t_sample_ns,
        tau_pf_nm: 2.0,
        x_pf: x,
        x_avg: x,
        tau_model_nm: 2.0,
        ess: 50.0,
        flags: 0,
        kind: 1,
        ..Estimate::default()
    }
}

fn run(a: &Args) -> anyhow::Result<u64> {
    // It listens to the session's samples like anyone may; what it sends is the question.
    let trust = a
        .session_of
        .map_or_else(Trust::siblings, Trust::children_of);
    let ipc = Ipc::open_trusting("rogue", &a.namespace, trust)?;
    let samples = ipc.subscriber::<Sample>()?;
    let commands = ipc.publisher::<Command>()?;
    let estimates = ipc.publisher::<Estimate>()?;
    let calibrations = ipc.publisher::<Calibration>()?;
    let forged_samples = ipc.publisher::<Sample>()?;
    let statuses = ipc.publisher::<Status>()?;
    let start = Instant::now();
    let mut sent = 0u64;
    if a.flood {
        // Every sample's stamp is unknown here: the flood carries the latest one seen.
        let mut last = Sample::default();
        while sent < a.count && start.elapsed().as_secs_f64() < a.seconds {
            while let Some(s) = samples.try_recv()? {
                last = s;
            }
            commands.publish(forged_command(&last, a))?;
            sent += 1;
        }
        return Ok(sent);
    }
    while sent < a.count && start.elapsed().as_secs_f64() < a.seconds {
        if !a.busy {
            samples.wait(Duration::from_millis(100))?;
        }
        while let Some(s) = samples.try_recv()? {
            match a.topic.as_str() {
                "command" => {
                    commands.publish(forged_command(&s, a))?;
                }
                "estimate" => {
                    estimates.publish(forged_estimate(&s))?;
                }
                "calibration" => {
                    calibrations.publish(Calibration {
                        seq: s.seq,
                        t_sample_ns: s.t_sample_ns,
                        x: [4.0, 0.05, 0.0, 100.0],
                        rmse_nm: 0.01,
                        spearman_r: 1.0,
                        n_points: 500,
                        ..Calibration::default()
                    })?;
                }
                "sample" => {
                    forged_samples.publish(Sample {
                        seq: s.seq + 1_000_000_000_000,
                        t_sample_ns: s.t_sample_ns,
                        pw_us: 250.0,
                        flags: sample_flags::FINAL,
                        ..s
                    })?;
                }
                "status" => {
                    statuses.publish(Status {
                        ticks: 777_777,
                        process: Process::Acquisition as u32,
                        flags: status_flags::READY | status_flags::FINAL,
                        ..Status::default()
                    })?;
                }
                t => bail!("unknown topic {t}\n{USAGE}"),
            }
            sent += 1;
            if sent >= a.count {
                break;
            }
        }
    }
    Ok(sent)
}

fn main() -> std::process::ExitCode {
    let result = parse().and_then(|a| run(&a));
    match result {
        Ok(sent) => {
            println!("sent {sent}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fes-rogue: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
