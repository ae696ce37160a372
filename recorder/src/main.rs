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
    /// Rewrite an unfinished recording (the recorder was killed) into a valid, indexed file, and
    /// report what could not be read.
    Recover {
        /// The damaged or unfinished MCAP file.
        input: PathBuf,
        /// Where to write the recovered file (must differ from the input).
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
        Cmd::Recover { input, output } => {
            if input == output {
                anyhow::bail!("the output must be a new file, not the input");
            }
            let report = fes_recorder::recover::recover(&input, &output)?;
            println!("{}: {report}", output.display());
            if report.messages == 0 {
                anyhow::bail!("nothing could be recovered from {}", input.display());
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    fes_shared::cli::exit_code("fes-recorder", run(Args::parse()))
}
