//! `fes-live`: serves a running session to Foxglove (ws://127.0.0.1:8765 by default) until
//! SIGINT/SIGTERM. Not real-time, outbound only; see the library's documentation.

use std::net::SocketAddr;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Parser;
use tracing::{info, warn};

use fes_liveview::relay::{POLL_PERIOD_MS, Relays};
use fes_liveview::{scheduling, server};
use fes_runtime::cli::CommonArgs;
use fes_runtime::clock::{NS_PER_MS, monotonic_ns, sleep_until, wall_offset_ns};
use fes_runtime::ipc::Ipc;
use fes_runtime::shutdown::Shutdown;

/// Where the live view listens unless told otherwise: this PC only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

/// Live view of a session in Foxglove: every topic, read-only, over the Foxglove WebSocket
/// protocol. The stream is unauthenticated: anyone who can reach the address can watch.
#[derive(Debug, Parser)]
#[command(name = "fes-live", version = fes_about::VERSION)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    #[command(flatten)]
    docs: fes_about::Docs,
    /// Address and port to serve on; 0.0.0.0:8765 lets other PCs of the network watch.
    #[arg(long, default_value = DEFAULT_LISTEN)]
    listen: SocketAddr,
}

fn run(args: Args) -> anyhow::Result<()> {
    // Before any thread exists, so that none inherits a real-time policy.
    let left_realtime = scheduling::leave_realtime()?;
    let cfg = args.common.load()?;
    let _log = fes_runtime::logging::init(args.common.log_level.as_deref(), "liveview")
        .map_err(anyhow::Error::msg)?;
    if left_realtime {
        warn!("started under a real-time policy; switched to SCHED_OTHER");
    }
    let shutdown = Shutdown::install().context("install signal handlers")?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("fes-live-ws")
        .enable_all()
        .build()
        .context("start the WebSocket runtime")?;
    let ctx = foxglove::Context::new();
    let ipc = Ipc::open("liveview", &cfg.session.namespace)?;
    let mut relays = Relays::open(&ipc, &ctx)?;
    let served = server::start(args.listen, &ctx, runtime.handle())
        .with_context(|| format!("serve on {}", args.listen))?;
    info!(
        "live view of namespace '{}' on {}",
        cfg.session.namespace,
        server::url(args.listen)
    );

    let wall_offset = wall_offset_ns();
    let period = POLL_PERIOD_MS * NS_PER_MS;
    let mut next = monotonic_ns();
    while !shutdown.requested() {
        // After a stall, go on from now instead of catching up in a burst.
        next = (next + period).max(monotonic_ns());
        sleep_until(next);
        relays.forward_all(wall_offset)?;
    }
    served.stop();
    let counts: Vec<String> = relays
        .counts()
        .into_iter()
        .map(|(topic, n)| format!("{topic} {n}"))
        .collect();
    info!("stopped; forwarded {}", counts.join(", "));
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(code) = args.docs.run::<Args>() {
        return code;
    }
    fes_runtime::cli::exit_code("fes-live", run(args))
}
