//! What the live view reads from a client, capped: its WebSocket upgrade request and its
//! frames, checked as they stream through, before the Foxglove server parses any of it.
//!
//! The Foxglove server takes what its WebSocket library allows (16 MiB frames, 64 MiB
//! messages, from any client that can reach the port), and offers no setting for it. A client
//! of this live view never needs more than a few KiB: it subscribes and unsubscribes. So every
//! connection goes through a small proxy (`server.rs`) that feeds the client's bytes to a
//! [`ClientGuard`] and closes the connection on the first byte past a limit.

/// The longest upgrade request accepted (bytes, up to and including the blank line).
pub const MAX_REQUEST_BYTES: usize = 8 * 1024;
/// The longest message a client may send (bytes of payload, summed over its fragments).
pub const MAX_MESSAGE_BYTES: u64 = 64 * 1024;

/// Why a client's connection was closed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    #[error("upgrade request longer than {MAX_REQUEST_BYTES} bytes")]
    RequestTooLong,
    #[error("a message of at least {announced} bytes (at most {MAX_MESSAGE_BYTES})")]
    MessageTooLong { announced: u64 },
}

/// Where the guard is in the client's byte stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// In the HTTP upgrade request; how many of its bytes so far, and how many of "\r\n\r\n"
    /// have just been seen.
    Request { read: usize, matched: usize },
    /// In a frame header: its bytes so far.
    Header { have: usize },
    /// In a frame's payload: bytes left.
    Payload { left: u64 },
}

/// Follows a client's stream (request, then frames) and refuses it past the limits.
#[derive(Debug, Clone)]
pub struct ClientGuard {
    phase: Phase,
    header: [u8; 14],
    /// Payload of the data message being assembled from fragments.
    message: u64,
}

impl Default for ClientGuard {
    fn default() -> Self {
        Self {
            phase: Phase::Request {
                read: 0,
                matched: 0,
            },
            header: [0; 14],
            message: 0,
        }
    }
}

impl ClientGuard {
    /// Takes the next bytes from the client; Err at the first one past a limit (nothing of
    /// this chunk may then be forwarded).
    pub fn feed(&mut self, mut bytes: &[u8]) -> Result<(), Refused> {
        while !bytes.is_empty() {
            match self.phase {
                Phase::Request { read, matched } => {
                    let b = bytes[0];
                    bytes = &bytes[1..];
                    if read + 1 > MAX_REQUEST_BYTES {
                        return Err(Refused::RequestTooLong);
                    }
                    let matched = match (matched, b) {
                        (0 | 2, b'\r') => matched + 1,
                        (1 | 3, b'\n') => matched + 1,
                        (_, b'\r') => 1,
                        _ => 0,
                    };
                    self.phase = if matched == 4 {
                        Phase::Header { have: 0 }
                    } else {
                        Phase::Request {
                            read: read + 1,
                            matched,
                        }
                    };
                }
                Phase::Header { have } => {
                    self.header[have] = bytes[0];
                    bytes = &bytes[1..];
                    let have = have + 1;
                    self.phase = match self.frame_length(have) {
                        None => Phase::Header { have },
                        Some(len) => self.start_payload(len)?,
                    };
                }
                Phase::Payload { left } => {
                    let n = (bytes.len() as u64).min(left);
                    bytes = &bytes[n as usize..];
                    self.phase = if left == n {
                        Phase::Header { have: 0 }
                    } else {
                        Phase::Payload { left: left - n }
                    };
                }
            }
        }
        Ok(())
    }

    /// The payload length once the header's `have` bytes hold all of it (RFC 6455 §5.2:
    /// 7 bits, or 126 + 16 bits, or 127 + 64 bits, then the mask key if the mask bit is set).
    fn frame_length(&self, have: usize) -> Option<u64> {
        if have < 2 {
            return None;
        }
        let masked = self.header[1] & 0x80 != 0;
        let (len_bytes, len) = match self.header[1] & 0x7f {
            126 => (2, None),
            127 => (8, None),
            n => (0, Some(u64::from(n))),
        };
        let need = 2 + len_bytes + if masked { 4 } else { 0 };
        if have < need {
            return None;
        }
        Some(len.unwrap_or_else(|| {
            self.header[2..2 + len_bytes]
                .iter()
                .fold(0u64, |acc, b| (acc << 8) | u64::from(*b))
        }))
    }

    fn start_payload(&mut self, len: u64) -> Result<Phase, Refused> {
        let fin = self.header[0] & 0x80 != 0;
        let control = self.header[0] & 0x08 != 0;
        if control {
            // Control frames are at most 125 bytes by the RFC; the server enforces it.
            if len > 125 {
                return Err(Refused::MessageTooLong { announced: len });
            }
        } else {
            self.message = self.message.saturating_add(len);
            if self.message > MAX_MESSAGE_BYTES {
                return Err(Refused::MessageTooLong {
                    announced: self.message,
                });
            }
            if fin {
                self.message = 0;
            }
        }
        Ok(if len == 0 {
            Phase::Header { have: 0 }
        } else {
            Phase::Payload { left: len }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQUEST: &[u8] = b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n\r\n";

    /// A masked client frame of `payload` bytes with opcode `op` (0x1 text, 0x0 continuation).
    fn frame(op: u8, fin: bool, payload: usize) -> Vec<u8> {
        let mut f = vec![op | if fin { 0x80 } else { 0 }];
        match payload {
            0..=125 => f.push(0x80 | payload as u8),
            126..=65535 => {
                f.push(0x80 | 126);
                f.extend((payload as u16).to_be_bytes());
            }
            _ => {
                f.push(0x80 | 127);
                f.extend((payload as u64).to_be_bytes());
            }
        }
        f.extend([1, 2, 3, 4]);
        f.extend(std::iter::repeat_n(b'x', payload));
        f
    }

    #[test]
    fn a_subscription_sized_client_passes_byte_by_byte_too() {
        let mut stream = REQUEST.to_vec();
        stream.extend(frame(0x1, true, 300));
        stream.extend(frame(0x9, true, 4)); // ping
        stream.extend(frame(0x1, false, 40_000));
        stream.extend(frame(0x0, true, 20_000));
        let mut g = ClientGuard::default();
        assert_eq!(g.feed(&stream), Ok(()));
        let mut g = ClientGuard::default();
        for b in &stream {
            assert_eq!(g.feed(std::slice::from_ref(b)), Ok(()));
        }
    }

    #[test]
    fn a_16_mib_frame_is_refused_at_its_header() {
        let mut g = ClientGuard::default();
        g.feed(REQUEST).unwrap();
        let mut header = vec![0x81, 0x80 | 127];
        header.extend((16u64 << 20).to_be_bytes());
        header.extend([1, 2, 3, 4]);
        assert_eq!(
            g.feed(&header),
            Err(Refused::MessageTooLong {
                announced: 16 << 20
            })
        );
    }

    #[test]
    fn fragments_count_together_and_a_long_request_is_refused() {
        let mut g = ClientGuard::default();
        g.feed(REQUEST).unwrap();
        g.feed(&frame(0x1, false, 60_000)).unwrap();
        assert!(g.feed(&frame(0x0, true, 10_000)).is_err());
        let mut g = ClientGuard::default();
        let long = vec![b'a'; MAX_REQUEST_BYTES + 1];
        assert_eq!(g.feed(&long), Err(Refused::RequestTooLong));
    }
}
