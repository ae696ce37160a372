//! Everything the FES crates agree on: the payloads the processes exchange and the topics they use,
//! the one TOML config, the logistic FES-torque model of the paper (eq. 1) with its inverse
//! (eq. 2), and the arm's statics.
//!
//! Pure data and maths: no IPC, no clock, and no I/O but `Config::load` reading its file. The process side (iceoryx2 ports, clock, histograms, real-time
//! setup) is `fes-runtime`, which turns on this crate's `ipc` feature so that iceoryx2 can move
//! the payloads through shared memory.

pub mod arm;
pub mod config;
pub mod messages;
pub mod model;

pub use config::Config;
pub use messages::{Calibration, Command, Estimate, Message, Sample, Status};
