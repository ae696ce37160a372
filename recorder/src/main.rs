//! `fes-recorder`: records every topic of a session into one MCAP file.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use fes_shared::cli::CommonArgs;
use fes_shared::messages::Process;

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
            let started = fes_shared::startup::start(&common, Process::Recorder)?;
            let rt = started.realtime();
            live::run(&started.cfg, &output, &rt, &started.shutdown)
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
