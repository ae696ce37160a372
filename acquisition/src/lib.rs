//! Acquisition: the 100 Hz loop, the device backends, eq. 6, and the safety interlock.
//!
//! This is the only process that drives the stimulator and the motor. Everything it decides
//! about stimulation passes through [`interlock::Interlock`], a pure struct that knows nothing of
//! the controller, so every safety rule can be tested by breaking it on purpose.

pub mod device;
pub mod interlock;
pub mod serial;
pub mod tick;
pub mod torque;
pub mod virtual_subject;
