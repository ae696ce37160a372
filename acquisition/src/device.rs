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

/// What the motor does for the next period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Motor {
    /// Hold the motor's current angle: the arm rests on the SEA spring. The safe state, and the
    /// stationary motor of the paper's protocol.
    #[default]
    Hold,
    /// Drive this SEA torque on the arm (N.m, positive in flexion).
    Torque(f64),
}

impl Motor {
    /// The commanded torque, 0 while holding.
    pub fn torque_nm(self) -> f64 {
        match self {
            Self::Hold => 0.0,
            Self::Torque(nm) => nm,
        }
    }
}

/// What acquisition applies for the next period, after the interlock.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Drive {
    /// Stimulation pulse width (us); 0 = no pulses.
    pub pw_us: f64,
    pub motor: Motor,
}

impl Drive {
    /// Stimulation at `pw_us` with the motor holding.
    pub fn stimulation(pw_us: f64) -> Self {
        Self {
            pw_us,
            motor: Motor::Hold,
        }
    }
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
