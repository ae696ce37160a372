//! `fes-controller`: answers every Sample k with Command k.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;

use fes_controller::control::Plan;
use fes_controller::protocol::Protocol;
use fes_shared::cli::CommonArgs;

mod live;

/// Stimulation protocol and control: publishes Command k for every Sample k, as soon as
/// Estimate k arrives.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn run(args: Args) -> anyhow::Result<()> {
    let cfg = args.common.load()?;
    let _log = fes_shared::logging::init(&args.common.log_level, "controller")
        .map_err(anyhow::Error::msg)?;
    let shutdown = fes_shared::shutdown::Shutdown::install().context("install signal handlers")?;
    let plan = match cfg.controller.mode.as_str() {
        "protocol" => Plan::Protocol(Protocol::new(&cfg.protocol)),
        "idle" => Plan::Idle,
        other => anyhow::bail!("unknown controller mode '{other}'"),
    };
    let rt = fes_shared::rt::setup(&cfg.rt, &cfg.rt.controller);
    rt.log();
    live::run(&cfg, plan, &rt, &shutdown)
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fes-controller: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
