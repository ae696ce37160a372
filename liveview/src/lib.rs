//! The live view: every topic of a running session served to Foxglove over its WebSocket
//! protocol, with the recording's topics, schemas and CDR bytes (so docs/foxglove-layout.json
//! works live unchanged).
//!
//! It is one more subscriber of the pipeline and nothing else: not real-time, outbound only, with
//! bounded queues everywhere, and never a reason for a publisher to wait (see [`relay`]).

pub mod client_guard;
pub mod relay;
pub mod scheduling;
pub mod server;
