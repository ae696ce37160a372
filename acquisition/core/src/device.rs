//! The device boundary: what acquisition reads from the exoskeleton and what it applies.
//!
//! [`Reading`], [`Drive`] and [`Motor`] are `fes-subject`'s (the board speaks them too) and are
//! re-exported here under their old path; the [`Device`] trait and its errors are std's side.

pub use fes_subject::{Drive, Motor, Reading};

#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("device read failed: {0}")]
    Read(String),
    #[error("device write failed: {0}")]
    Write(String),
}

/// A backend: the virtual subject now, the serial exoskeleton and replay later.
pub trait Device {
    /// True when readings come from a simulation (their true FES torque is known).
    fn simulated(&self) -> bool;
    /// Reads the sensors at the current tick. A simulated device first advances its model by one
    /// tick with the drive applied since the previous tick.
    fn read(&mut self) -> Result<Reading, DeviceError>;
    /// Applies a drive until the next call.
    fn apply(&mut self, drive: Drive) -> Result<(), DeviceError>;
    /// True when `read` blocks until the device's own next reading (a board on its own timer):
    /// the loop then takes the reading's arrival as the tick's wake time instead of sleeping.
    fn paced_by_device(&self) -> bool {
        false
    }
    /// Called once at shutdown after the shutdown drive was applied, for a device that has an
    /// explicit stop of its own (the board's STOP, which latches it off).
    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
    /// The board and its link's statistics, for a device behind a link (the `link` topic).
    fn link_report(&self) -> Option<fes_shared::messages::Link> {
        None
    }
}
