//! Acquisition's pure core: the tick (sense a reading into a Sample, settle the answer into a
//! drive), the device boundary, eq. 6, the virtual subject as a device, and the safety interlock.
//! No IPC and no clock: `fes-acquisition` wires this to iceoryx2 and the monotonic clock, and
//! the offline tools, bench and the allocation test run the same code.
//!
//! Acquisition is the only process that drives the stimulator and the motor. Everything it decides
//! about stimulation passes through [`interlock::Interlock`], a pure struct that knows nothing of
//! the controller, so every safety rule can be tested by breaking it on purpose.

pub mod device;
pub mod interlock;
pub mod tick;
pub mod torque;
pub mod virtual_subject;
