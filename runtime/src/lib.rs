//! The process side of every FES process: what wires a pure core to the other processes and to
//! the machine. iceoryx2 publishers and subscribers on the payloads of `fes-shared`
//! ([`ipc`]), the monotonic clock ([`clock`]), latency histograms ([`latency`]), real-time
//! scheduling ([`rt`]), the 1 Hz [`status`], signals ([`shutdown`]), logging, the command line
//! every process shares ([`cli`]) and the start-up that ties them together ([`startup`]).
//!
//! The algorithms never depend on this crate: they are pure structs in the `*-core` crates, and
//! tests, offline tools and benchmarks run them without shared memory or a clock.

pub mod cli;
pub mod clock;
pub mod ipc;
pub mod ipc_root;
pub mod latency;
pub mod logging;
pub mod rt;
pub mod scratch;
pub mod shutdown;
pub mod startup;
pub mod status;
pub mod trust;
