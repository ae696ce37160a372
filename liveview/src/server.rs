//! The Foxglove WebSocket server, outbound only.
//!
//! It advertises no capability at all: no client publishing (so no browser can put a message on
//! any topic, the command topic least of all: the live view has no publisher to put it on
//! anyway), no services, no parameters, no assets. A client that tries any of them gets the
//! server's error status and nothing else happens.

use std::net::SocketAddr;
use std::sync::Arc;

use foxglove::websocket::Capability;
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};

/// Messages queued per client before the oldest are dropped: about 3 s of a session at time
/// scale 1 (three 100 Hz topics plus statuses). A slow client loses messages; nobody waits.
pub const CLIENT_BACKLOG: usize = 1024;

/// Starts serving `ctx`'s channels on `addr` with `runtime`'s threads.
pub fn start(
    addr: SocketAddr,
    ctx: &Arc<Context>,
    runtime: &tokio::runtime::Handle,
) -> Result<WebSocketServerHandle, foxglove::FoxgloveError> {
    WebSocketServer::new()
        .name(concat!("fes-exo live view ", env!("CARGO_PKG_VERSION")))
        .bind(addr.ip().to_string(), addr.port())
        .capabilities(std::iter::empty::<Capability>())
        .message_backlog_size(CLIENT_BACKLOG)
        .context(ctx)
        .tokio_runtime(runtime)
        .start_blocking()
}

/// The URL a Foxglove client connects to.
pub fn url(addr: SocketAddr) -> String {
    format!("ws://{addr}")
}
