//! `fes-estimator`: live calibration and estimation in the pipeline. The offline tools that
//! were its subcommands are `fes-offline` now, so that this process links none of them.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use fes_runtime::cli::CommonArgs;
use fes_shared::messages::Process;

mod live;

/// Calibration and estimation of the FES torque (eq. 1 and the particle filter of eqs. 3-11).
#[derive(Debug, Parser)]
#[command(version = fes_about::VERSION, args_conflicts_with_subcommands = true)]
struct Args {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    docs: fes_about::Docs,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Run in the pipeline: calibrate on the first cycle, then publish an estimate per sample.
    /// (The offline tools, `simulate` and `offline`, moved to `fes-offline`.)
    Live {
        #[command(flatten)]
        common: CommonArgs,
    },
}

fn run(command: Cmd) -> anyhow::Result<()> {
    match command {
        Cmd::Live { common } => {
            let started = fes_runtime::startup::start(&common, Process::Estimator)?;
            // The fitter thread starts before real-time setup so that it keeps normal scheduling
            // and never competes with the per-sample path.
            let fitter = live::Fitter::spawn();
            let rt = started.realtime();
            live::run(&started.cfg, fitter, &rt, &started.shutdown)
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    let Some(command) = args.command else {
        return fes_about::missing_subcommand::<Args>();
    };
    fes_runtime::cli::exit_code("fes-estimator", run(command))
}
