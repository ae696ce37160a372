//! `fes-estimator`: calibrates eq. 1 on the first stimulation cycle, then publishes an Estimate
//! for every Sample.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;

use fes_shared::cli::CommonArgs;

mod live;

/// Calibration and live estimation of the FES torque.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn run(args: Args) -> anyhow::Result<()> {
    let cfg = args.common.load()?;
    let _log = fes_shared::logging::init(&args.common.log_level, "estimator")
        .map_err(anyhow::Error::msg)?;
    let shutdown = fes_shared::shutdown::Shutdown::install().context("install signal handlers")?;
    // The fitter thread starts before real-time setup so that it keeps normal scheduling and
    // never competes with the per-sample path.
    let fitter = live::Fitter::spawn();
    let rt = fes_shared::rt::setup(&cfg.rt, &cfg.rt.estimator);
    rt.log();
    live::run(&cfg, fitter, &rt, &shutdown)
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fes-estimator: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
