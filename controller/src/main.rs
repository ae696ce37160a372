//! `fes-controller`: answers every Sample k with Command k.

use std::process::ExitCode;

use clap::Parser;

use fes_controller_core::control::Plan;
use fes_runtime::cli::CommonArgs;
use fes_runtime::startup;
use fes_shared::messages::Process;

mod live;

/// Stimulation protocol and control: publishes Command k for every Sample k, as soon as
/// Estimate k arrives.
#[derive(Debug, Parser)]
#[command(version = fes_about::VERSION)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    #[command(flatten)]
    docs: fes_about::Docs,
}

fn run(args: Args) -> anyhow::Result<()> {
    let started = startup::start(&args.common, Process::Controller)?;
    let cfg = &started.cfg;
    let plan = Plan::from_config(cfg);
    let rt = started.realtime();
    live::run(cfg, plan, &rt, &started.shutdown)
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    fes_runtime::cli::exit_code("fes-controller", run(args))
}
