//! `fes-recorder`: records every topic of a session into one MCAP file.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use fes_recording::compare::{Topic, compare};
use fes_recording::fields::{fields, to_json};
use fes_recording::reading::SessionLog;
use fes_recording::recording::topic_of;
use fes_runtime::cli::CommonArgs;
use fes_shared::messages::{Message, Process};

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
        /// The MCAP file to write (its directory must exist; an existing file is an error: a
        /// recording is never overwritten).
        #[arg(long)]
        output: PathBuf,
    },
    /// Rewrite an unfinished recording (the recorder was killed) into a valid, indexed file, and
    /// report what could not be read.
    Recover {
        /// The damaged or unfinished MCAP file.
        input: PathBuf,
        /// Where to write the recovered file (must not exist).
        output: PathBuf,
    },
    /// Write the session's figures (PNG and SVG: calibration, torque, parameters, stimulation,
    /// latency) and summary.md into a directory.
    Report {
        /// The recording.
        input: PathBuf,
        /// Directory for the figures and the summary (created if missing).
        #[arg(long, default_value = "report")]
        out: PathBuf,
    },
    /// Compare two recordings message by message, ignoring clock stamps; exit status 1 and the
    /// first difference if they differ. For checking that a replay reproduced a session.
    Compare {
        /// The first recording (for example the original session).
        a: PathBuf,
        /// The second recording (for example its replay).
        b: PathBuf,
        /// Topics to compare.
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "estimate,calibration"
        )]
        topics: Vec<Topic>,
    },
    /// Print every message as one JSON object per line: topic, index and each schema field
    /// (non-finite floats as "NaN", "inf", "-inf").
    Dump {
        /// The recording.
        input: PathBuf,
    },
}

fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Cmd::Record { common, output } => {
            let started = fes_runtime::startup::start(&common, Process::Recorder)?;
            let rt = started.realtime();
            live::run(&started.cfg, &output, &rt, &started.shutdown)
        }
        Cmd::Recover { input, output } => {
            if input == output {
                anyhow::bail!("the output must be a new file, not the input");
            }
            let report = fes_recording::recover::recover(&input, &output)?;
            println!("{}: {report}", output.display());
            if report.messages == 0 {
                anyhow::bail!("nothing could be recovered from {}", input.display());
            }
            Ok(())
        }
        Cmd::Report { input, out } => {
            let log = SessionLog::read(&input)?;
            for path in fes_report::report::write_report(&log, &input, &out)? {
                println!("{}", path.display());
            }
            Ok(())
        }
        Cmd::Compare { a, b, topics } => {
            let (la, lb) = (SessionLog::read(&a)?, SessionLog::read(&b)?);
            let reports = compare(&la, &lb, &topics);
            for r in &reports {
                println!("{r}");
            }
            if reports.iter().all(|r| r.same()) {
                println!("identical");
                Ok(())
            } else {
                Err(anyhow::anyhow!("the recordings differ"))
            }
        }
        Cmd::Dump { input } => dump(&SessionLog::read(&input)?),
    }
}

/// `dump`: one line per message, in topic order.
fn dump(log: &SessionLog) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    fn topic<M: Message>(out: &mut impl Write, ms: &[M]) -> anyhow::Result<()> {
        let fields = fields::<M>();
        let name = topic_of::<M>();
        for (i, m) in ms.iter().enumerate() {
            let line =
                serde_json::json!({"topic": name, "index": i, "fields": to_json(&fields, m)});
            writeln!(out, "{line}")?;
        }
        Ok(())
    }
    topic(&mut out, &log.samples)?;
    topic(&mut out, &log.estimates)?;
    topic(&mut out, &log.commands)?;
    topic(&mut out, &log.calibrations)?;
    topic(&mut out, &log.statuses)?;
    topic(&mut out, &log.links)?;
    out.flush()?;
    Ok(())
}

fn main() -> ExitCode {
    fes_runtime::cli::exit_code("fes-recorder", run(Args::parse()))
}
