//! Everything the four FES processes agree on: the payloads they exchange and the topics they use,
//! the one TOML config, the monotonic clock, latency histograms, real-time setup, and the logistic
//! FES-torque model of the paper (eq. 1) with its inverse (eq. 2).
//!
//! Nothing here does I/O on the 100 Hz path except the clock; the algorithms live in the process
//! crates as pure structs, and this crate only gives them a common language.

pub mod arm;
pub mod cli;
pub mod clock;
pub mod config;
pub mod ipc;
pub mod ipc_root;
pub mod latency;
pub mod logging;
pub mod messages;
pub mod model;
pub mod rt;
pub mod shutdown;
pub mod startup;
pub mod status;

pub use config::Config;
pub use messages::{Calibration, Command, Estimate, Message, Sample, Status};
