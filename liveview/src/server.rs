//! The Foxglove WebSocket server, outbound only.
//!
//! It advertises no capability at all: no client publishing (so no browser can put a message on
//! any topic, the command topic least of all: the live view has no publisher to put it on
//! anyway), no services, no parameters, no assets. A client that tries any of them gets the
//! server's error status and nothing else happens.

//!
//! Clients never reach the Foxglove server directly: it listens on an ephemeral loopback port,
//! and every connection to the live view's address is relayed to it through a
//! [`ClientGuard`], which closes a client that sends more than a live view ever needs.

use std::net::SocketAddr;
use std::sync::Arc;

use foxglove::websocket::Capability;
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tracing::warn;

use crate::client_guard::ClientGuard;

/// Why the live view could not serve.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("the Foxglove server: {0}")]
    Foxglove(#[from] foxglove::FoxgloveError),
    #[error("listen on {addr}: {source}")]
    Listen {
        addr: SocketAddr,
        source: std::io::Error,
    },
}

/// The running server: Foxglove's handle, and the address clients connect to.
#[derive(Debug)]
pub struct Served {
    handle: WebSocketServerHandle,
    pub local_addr: SocketAddr,
}

impl Served {
    /// Stops serving (the relays end with the runtime).
    pub fn stop(self) {
        self.handle.stop().wait_blocking();
    }
}

/// Messages queued per client before the oldest are dropped: about 3 s of a session at time
/// scale 1 (three 100 Hz topics plus statuses). A slow client loses messages; nobody waits.
pub const CLIENT_BACKLOG: usize = 1024;

/// Starts serving `ctx`'s channels on `addr` with `runtime`'s threads.
pub fn start(
    addr: SocketAddr,
    ctx: &Arc<Context>,
    runtime: &tokio::runtime::Handle,
) -> Result<Served, ServeError> {
    let handle = WebSocketServer::new()
        .name(concat!("fes-exo live view ", env!("CARGO_PKG_VERSION")))
        .bind("127.0.0.1", 0)
        .capabilities(std::iter::empty::<Capability>())
        .message_backlog_size(CLIENT_BACKLOG)
        .context(ctx)
        .tokio_runtime(runtime)
        .start_blocking()?;
    let inner = SocketAddr::from(([127, 0, 0, 1], handle.port()));
    let listener = runtime
        .block_on(TcpListener::bind(addr))
        .map_err(|source| ServeError::Listen { addr, source })?;
    let local_addr = listener
        .local_addr()
        .map_err(|source| ServeError::Listen { addr, source })?;
    runtime.spawn(accept(listener, inner));
    Ok(Served { handle, local_addr })
}

/// Relays every client to the Foxglove server at `inner`.
async fn accept(listener: TcpListener, inner: SocketAddr) {
    loop {
        match listener.accept().await {
            Ok((client, peer)) => {
                tokio::spawn(relay(client, peer, inner));
            }
            Err(e) => {
                warn!("live view: accept failed: {e}");
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
        }
    }
}

/// One client: the server's bytes go out as they are; the client's only through the guard.
async fn relay(client: TcpStream, peer: SocketAddr, inner: SocketAddr) {
    let Ok(server) = TcpStream::connect(inner).await else {
        return;
    };
    let _ = client.set_nodelay(true);
    let _ = server.set_nodelay(true);
    let (mut from_client, mut to_client) = client.into_split();
    let (mut from_server, mut to_server) = server.into_split();
    let outbound = tokio::spawn(async move {
        let _ = tokio::io::copy(&mut from_server, &mut to_client).await;
        let _ = to_client.shutdown().await;
    });
    let mut guard = ClientGuard::default();
    let mut buf = vec![0u8; 4096];
    loop {
        let n = match from_client.read(&mut buf).await {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        if let Err(e) = guard.feed(&buf[..n]) {
            warn!("live view: closed the connection of {peer}: {e}");
            break;
        }
        if to_server.write_all(&buf[..n]).await.is_err() {
            break;
        }
    }
    let _ = to_server.shutdown().await;
    outbound.abort();
}

/// The URL a Foxglove client connects to.
pub fn url(addr: SocketAddr) -> String {
    format!("ws://{addr}")
}

#[cfg(test)]
mod tests {
    use std::io::{Read, Write};
    use std::time::Duration;

    use super::*;

    /// A client that announces a 16 MiB text frame is cut off at the frame's header; the
    /// Foxglove server behind would have waited for all of it.
    #[test]
    fn a_client_announcing_a_16_mib_frame_is_disconnected_at_once() {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let ctx = Context::new();
        let served = start("127.0.0.1:0".parse().unwrap(), &ctx, runtime.handle()).unwrap();
        let mut client = std::net::TcpStream::connect(served.local_addr).unwrap();
        // A hang guard, not a timing claim.
        client
            .set_read_timeout(Some(Duration::from_secs(20)))
            .unwrap();
        client
            .write_all(
                b"GET / HTTP/1.1\r\nHost: localhost\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
                  Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
                  Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n",
            )
            .unwrap();
        let mut response = Vec::new();
        let mut byte = [0u8; 1];
        while !response.ends_with(b"\r\n\r\n") {
            client.read_exact(&mut byte).unwrap();
            response.push(byte[0]);
        }
        assert!(
            response.starts_with(b"HTTP/1.1 101"),
            "{}",
            String::from_utf8_lossy(&response)
        );
        let mut header = vec![0x81, 0x80 | 127];
        header.extend((16u64 << 20).to_be_bytes());
        header.extend([1, 2, 3, 4]);
        client.write_all(&header).unwrap();
        client.write_all(&[b'x'; 1024]).ok();
        // Whatever the server had queued (its hello), then the end of the stream.
        let mut rest = Vec::new();
        let end = client.read_to_end(&mut rest);
        assert!(
            end.is_ok()
                || end
                    .as_ref()
                    .is_err_and(|e| e.kind() == std::io::ErrorKind::ConnectionReset),
            "the connection was not closed: {end:?}"
        );
        served.stop();
    }
}
