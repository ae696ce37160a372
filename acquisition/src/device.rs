//! The device boundary: what acquisition reads from the exoskeleton and what it applies.

/// One reading of the sensors, in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Elbow angle, 0 = arm hanging, positive = flexion (rad).
    pub elbow_rad: f64,
    /// SEA deflection, motor side minus arm side (rad).
    pub sea_deflection_rad: f64,
    /// True FES torque of a simulated subject (N.m); NaN on real hardware.
    pub tau_fes_true_nm: f64,
}

/// What acquisition applies for the next period, after the interlock.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Drive {
    /// Stimulation pulse width (us); 0 = no pulses.
    pub pw_us: f64,
    /// Motor torque (N.m); a stationary motor holds its angle instead.
    pub motor_nm: f64,
}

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
}
