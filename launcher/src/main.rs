//! `fes-launch`: the session supervisor behind `launch.sh`.
//!
//! Starts recorder, estimator, controller and acquisition in that order, each once the previous
//! one reports ready; runs for `--duration` or until SIGINT/SIGTERM; stops acquisition first
//! (stimulation off), then the rest; prints one summary. With `--live`, also the live view, which
//! is not essential: the session goes on without it.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

mod board;
mod live_view;
mod parent_death;
mod result;
mod service_manager;
mod session;
mod summary;
mod supervisor;

/// Exit statuses, as a script that runs sessions needs them.
const EXIT_STATUS: &str = "\
Exit status:
  0  the session ran to its end and every process stopped cleanly
  1  the session ran and failed (a process died or stopped unclean, the board stopped);
     its recording, summary and <session>.json are written
  2  the session never ran: bad arguments or config, namespace in use, a process that could
     not be started or did not report ready (then what had started is stopped, and its
     summary and <session>.json say which)";

/// Run one FES session: every process of the pipeline, supervised, recorded, summarised.
#[derive(Debug, Parser)]
#[command(version = fes_about::VERSION, after_help = EXIT_STATUS)]
pub struct Args {
    #[command(flatten)]
    pub common: fes_runtime::cli::CommonArgs,
    /// Wall-clock seconds to run; without it the session runs until Ctrl-C or SIGTERM (a replay
    /// also ends when its file is done).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Directory for the session's files (created if missing): the recording `<session>.mcap`,
    /// the summary `<session>.summary.txt`, the result for programs `<session>.json`, and with
    /// --board the board's event log `<session>.board.jsonl`.
    #[arg(long, default_value = "recordings")]
    pub out: PathBuf,
    /// Directory holding the fes-* binaries [default: the directory of fes-launch]
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Run against a board over the serial link instead of the config's device: `sim` starts
    /// fes-board-sim (the board emulated on this PC), `qemu` the real firmware under QEMU. The
    /// board starts first and stops last; its event log is written beside the recording as
    /// `<session>.board.jsonl`. A board of your own: set device.source = "serial" and
    /// device.serial.path in the config instead.
    #[arg(long, value_enum)]
    pub board: Option<board::BoardChoice>,
    #[command(flatten)]
    pub board_faults: board::BoardFaults,
    /// With --board qemu: the qemu-system-arm binary (launch.sh passes target/qemu/qemu-system-arm).
    #[arg(long)]
    pub qemu: Option<PathBuf>,
    /// With --board qemu: the firmware ELF (launch.sh passes the release build in firmware/target).
    #[arg(long)]
    pub firmware: Option<PathBuf>,
    /// Serve the session live to Foxglove (fes-live) on ADDR [default: 127.0.0.1:8765, this PC
    /// only]; 0.0.0.0:8765 lets other PCs watch. Unauthenticated and read-only. Not essential:
    /// if it dies, the session goes on.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = live_view::DEFAULT_ADDR)]
    pub live: Option<std::net::SocketAddr>,
    /// Print the effective config (the file, FES_CONFIG or --config, with the command line's
    /// overrides applied, validated) as TOML on stdout and exit.
    #[arg(long)]
    pub print_config: bool,
    #[command(flatten)]
    pub docs: fes_about::Docs,
}

/// Exit status 2: the session never ran.
const DID_NOT_START: u8 = 2;

/// `--print-config`: the config every process of the session would run with.
fn print_config(args: &Args) -> ExitCode {
    match args.common.load() {
        Ok(cfg) => {
            print!("{}", cfg.to_toml());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("fes-launch: error: {e}");
            ExitCode::from(DID_NOT_START)
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    if args.print_config {
        return print_config(&args);
    }
    match session::run(&args) {
        Ok(session::Outcome::Ok) => ExitCode::SUCCESS,
        Ok(session::Outcome::Failed) => ExitCode::FAILURE,
        Ok(session::Outcome::DidNotStart) => ExitCode::from(DID_NOT_START),
        Err(e) => {
            eprintln!("fes-launch: error: {e:#}");
            ExitCode::from(DID_NOT_START)
        }
    }
}
