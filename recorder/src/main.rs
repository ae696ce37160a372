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
#[command(version = fes_about::VERSION, args_conflicts_with_subcommands = true)]
struct Args {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    docs: fes_about::Docs,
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
    /// Compare two recordings message by message, ignoring clock stamps, and print the first
    /// difference. For checking that a replay reproduced a session. Exit status as cmp(1):
    /// 0 identical, 1 different, 2 trouble (a file missing or unreadable).
    #[command(
        after_help = "Exit status: 0 identical, 1 different, 2 trouble (a file missing or unreadable)"
    )]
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

/// Exit status of `compare` for two recordings that differ (1, as cmp and diff).
const DIFFERENT: u8 = 1;
/// Exit status of `compare` when it could not compare (2, as cmp and diff).
const TROUBLE: u8 = 2;

fn run(command: Cmd) -> anyhow::Result<ExitCode> {
    match command {
        Cmd::Record { common, output } => {
            let started = fes_runtime::startup::start(&common, Process::Recorder)?;
            let rt = started.realtime();
            live::run(&started.cfg, &output, &rt, &started.shutdown)?;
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
        }
        Cmd::Report { input, out } => {
            let log = SessionLog::read(&input)?;
            for path in fes_report::report::write_report(&log, &input, &out)? {
                println!("{}", path.display());
            }
        }
        Cmd::Compare { a, b, topics } => {
            let (la, lb) = (SessionLog::read(&a)?, SessionLog::read(&b)?);
            let reports = compare(&la, &lb, &topics);
            for r in &reports {
                println!("{r}");
            }
            if reports.iter().all(|r| r.same()) {
                println!("identical");
            } else {
                eprintln!("fes-recorder: the recordings differ");
                return Ok(ExitCode::from(DIFFERENT));
            }
        }
        Cmd::Dump { input } => dump(&SessionLog::read(&input)?)?,
    }
    Ok(ExitCode::SUCCESS)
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
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    let Some(command) = args.command else {
        return fes_about::missing_subcommand::<Args>();
    };
    let trouble = if matches!(command, Cmd::Compare { .. }) {
        ExitCode::from(TROUBLE)
    } else {
        ExitCode::FAILURE
    };
    match run(command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("fes-recorder: error: {e:#}");
            trouble
        }
    }
}
