//! `fes-recorder`: records every topic of a session into one MCAP file.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

use fes_shared::cli::CommonArgs;

mod live;

/// MCAP recorder of an FES session.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Record every topic of the namespace until SIGINT/SIGTERM, then finish the file.
    Record {
        #[command(flatten)]
        common: CommonArgs,
        /// The MCAP file to write (its directory must exist; an existing file is replaced).
        #[arg(long)]
        output: PathBuf,
    },
}

fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Cmd::Record { common, output } => {
            let cfg = common.load()?;
            let _log = fes_shared::logging::init(&common.log_level, "recorder")
                .map_err(anyhow::Error::msg)?;
            let shutdown =
                fes_shared::shutdown::Shutdown::install().context("install signal handlers")?;
            let rt = fes_shared::rt::setup(&cfg.rt, &cfg.rt.recorder);
            rt.log();
            live::run(&cfg, &output, &rt, &shutdown)
        }
    }
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fes-recorder: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
