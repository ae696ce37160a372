//! `fes-acquisition`: the 100 Hz loop between the exoskeleton and the pipeline.
//!
//! Setup (config, real-time, device, ports), the tick loop, shutdown with stimulation off first.

use std::process::ExitCode;

use clap::Parser;

use fes_acquisition_core::device::Device;
use fes_acquisition_core::virtual_subject::VirtualSubject;
use fes_runtime::cli::CommonArgs;
use fes_runtime::startup;
use fes_serial::SerialDevice;
use fes_shared::config::Source;
use fes_shared::messages::Process;

mod replay;
mod tick_loop;

/// The only process that drives the stimulator and the motor. Publishes Sample k at every tick,
/// applies Command k through the safety interlock, and stops stimulation on any fault.
#[derive(Debug, Parser)]
#[command(version = fes_about::VERSION)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    #[command(flatten)]
    docs: fes_about::Docs,
}

fn run(args: Args) -> anyhow::Result<()> {
    let started = startup::start(&args.common, Process::Acquisition)?;
    let rt = started.realtime();
    let cfg = &started.cfg;
    let device: Box<dyn Device> = match &cfg.device.source {
        // A replay republishes recorded samples: no device, nothing is stimulated.
        Source::Replay(_) => return replay::run(cfg, &rt, &started.shutdown),
        Source::Virtual => Box::new(VirtualSubject::new(&cfg.subject, cfg.session.seed)),
        Source::Serial => Box::new(SerialDevice::open(&cfg.device.serial, &cfg.safety)?),
    };
    tick_loop::run(cfg, device, &rt, &started.shutdown)
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    fes_runtime::cli::exit_code("fes-acquisition", run(args))
}
